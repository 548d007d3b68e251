"""Controller parameters xi in R^275 and their packing (paper Section V-A).

xi = (vec H1, vec H2, K2, vec H3), each over the non-translational columns only (the torso
Euler angles and the 8 joints, coordinates 3..13; the x, y, z columns are fixed at zero, so the
feedback does not depend on the translational state):

* H1, H3 in R^{8x14}: 8 x 11 free entries each, vec = column-major (column 3 first);
* H2 in R^{7x14}: 7 x 11 free entries;
* K2 in R^{1x28}: 22 free entries, the 11 non-translational position columns then the 11
  non-translational velocity columns.

88 + 77 + 22 + 88 = 275. ``xi0`` makes the outputs the actuated joints (H2 drops the stance
ankle, whose torque is u_A) and K2 = 0.
"""
from __future__ import annotations

import numpy as np

from walkbmi.coordinates import IDX, N_Q, N_U, NON_TRANSLATIONAL

N_NT = len(NON_TRANSLATIONAL)  # 11
SIZES = {"H1": N_U * N_NT, "H2": (N_U - 1) * N_NT, "K2": 2 * N_NT, "H3": N_U * N_NT}
N_XI = sum(SIZES.values())  # 275
#: row of u that is the stance ankle torque u_A (phase 2)
ANKLE_INPUT = IDX["st_ankle"] - (N_Q - N_U)
#: the joints whose outputs H2 keeps at xi0 (all actuated joints but the stance ankle)
H2_JOINTS = tuple(j for j in range(N_Q - N_U, N_Q) if j != IDX["st_ankle"])


class XiError(ValueError):
    """A parameter vector of the wrong shape or with non-finite entries."""


def _offsets():
    out, k = {}, 0
    for name, n in SIZES.items():
        out[name] = (k, k + n)
        k += n
    return out


OFFSETS = _offsets()


def check_xi(xi) -> np.ndarray:
    """Return xi as a float array, or raise :class:`XiError` naming the problem."""
    xi = np.asarray(xi, dtype=float)
    if xi.shape != (N_XI,):
        raise XiError(f"xi must have shape ({N_XI},), got {xi.shape}")
    if not np.all(np.isfinite(xi)):
        raise XiError(f"xi has non-finite entries at {np.flatnonzero(~np.isfinite(xi)).tolist()}")
    return xi


def unpack(xi) -> dict:
    """xi -> dict of full matrices ``H1`` (8x14), ``H2`` (7x14), ``K2`` (1x28), ``H3``.

    Works on numpy arrays and on CasADi symbols (then the matrices are CasADi expressions)."""
    import casadi as ca

    symbolic = isinstance(xi, (ca.SX, ca.MX))
    if not symbolic:
        xi = check_xi(xi)
    out = {}
    for name, rows in (("H1", N_U), ("H2", N_U - 1), ("H3", N_U)):
        a, b = OFFSETS[name]
        block = xi[a:b]
        if symbolic:
            M = ca.reshape(block, rows, N_NT)
            out[name] = ca.horzcat(type(xi).zeros(rows, 3), M)
        else:
            out[name] = np.hstack([np.zeros((rows, 3)), block.reshape((rows, N_NT), order="F")])
    a, b = OFFSETS["K2"]
    k = xi[a:b]
    if symbolic:
        z = type(xi).zeros(1, 3)
        out["K2"] = ca.horzcat(z, ca.reshape(k[:N_NT], 1, N_NT), z, ca.reshape(k[N_NT:], 1, N_NT))
    else:
        out["K2"] = np.concatenate([np.zeros(3), k[:N_NT], np.zeros(3), k[N_NT:]])[None, :]
    return out


def pack(H1, H2, K2, H3) -> np.ndarray:
    """Inverse of :func:`unpack`; the translational columns must be zero."""
    H1, H2, H3 = (np.asarray(M, dtype=float) for M in (H1, H2, H3))
    K2 = np.asarray(K2, dtype=float).reshape(1, 2 * N_Q)
    for name, M in (("H1", H1), ("H2", H2), ("H3", H3)):
        if np.any(M[:, :3] != 0):
            raise XiError(f"{name}: translational columns must be zero")
    if np.any(K2[0, :3] != 0) or np.any(K2[0, N_Q:N_Q + 3] != 0):
        raise XiError("K2: translational columns must be zero")
    k2 = np.concatenate([K2[0, 3:N_Q], K2[0, N_Q + 3:]])
    return np.concatenate([H1[:, 3:].ravel(order="F"), H2[:, 3:].ravel(order="F"), k2,
                           H3[:, 3:].ravel(order="F")])


def xi0() -> np.ndarray:
    """Shape-only outputs (actuated joints; H2 without the stance ankle), K2 = 0."""
    H = np.zeros((N_U, N_Q))
    H[:, N_Q - N_U:] = np.eye(N_U)
    H2 = np.zeros((N_U - 1, N_Q))
    for r, j in enumerate(H2_JOINTS):
        H2[r, j] = 1.0
    return pack(H, H2, np.zeros(2 * N_Q), H)


def phase_slices() -> dict:
    """phase -> slice of xi holding xi_i (xi_2 = (vec H2, K2))."""
    return {1: slice(*OFFSETS["H1"]), 2: slice(OFFSETS["H2"][0], OFFSETS["K2"][1]),
            3: slice(*OFFSETS["H3"])}
