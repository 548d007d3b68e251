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
    """A parameter vector of the wrong shape or with non-finite entries.

    Examples
    --------
    >>> from walkbmi.control import XiError, check_xi
    >>> try:
    ...     check_xi(np.zeros(3))
    ... except XiError as exc:
    ...     print(exc)
    xi must have shape (275,), got (3,)
    """


def _offsets():
    out, k = {}, 0
    for name, n in SIZES.items():
        out[name] = (k, k + n)
        k += n
    return out


OFFSETS = _offsets()


def check_xi(xi) -> np.ndarray:
    """Return xi as a float array, or raise :class:`XiError` naming the problem.

    Parameters
    ----------
    xi : array_like
        Candidate controller parameters.

    Returns
    -------
    ndarray, shape (275,)
        ``xi`` as floats.

    Raises
    ------
    XiError
        If the shape is not (275,) or an entry is not finite (the message lists them).

    Examples
    --------
    >>> from walkbmi.control import check_xi, xi0
    >>> check_xi(list(xi0())).dtype
    dtype('float64')
    >>> xi = xi0()
    >>> xi[[4, 7]] = np.nan
    >>> check_xi(xi)
    Traceback (most recent call last):
    ...
    walkbmi.control.params.XiError: xi has non-finite entries at [4, 7]
    """
    xi = np.asarray(xi, dtype=float)
    if xi.shape != (N_XI,):
        raise XiError(f"xi must have shape ({N_XI},), got {xi.shape}")
    if not np.all(np.isfinite(xi)):
        raise XiError(f"xi has non-finite entries at {np.flatnonzero(~np.isfinite(xi)).tolist()}")
    return xi


def unpack(xi) -> dict:
    """Unpack xi into the full output and feedback matrices of the three phases.

    Parameters
    ----------
    xi : array_like or casadi.SX or casadi.MX
        The 275 parameters; a CasADi vector gives CasADi matrices (for AD in xi).

    Returns
    -------
    dict
        ``H1`` (8x14), ``H2`` (7x14), ``K2`` (1x28), ``H3`` (8x14), with zero translational
        columns (x, y, z positions; for ``K2`` also their velocities).

    Raises
    ------
    XiError
        If a numeric ``xi`` has the wrong shape or non-finite entries.

    Examples
    --------
    >>> from walkbmi.control import unpack, xi0
    >>> M = unpack(xi0())
    >>> {k: v.shape for k, v in M.items()}
    {'H1': (8, 14), 'H2': (7, 14), 'H3': (8, 14), 'K2': (1, 28)}
    >>> M["H1"][:, 6:]  # xi0: the outputs are the actuated joints
    array([[1., 0., 0., 0., 0., 0., 0., 0.],
           [0., 1., 0., 0., 0., 0., 0., 0.],
           [0., 0., 1., 0., 0., 0., 0., 0.],
           [0., 0., 0., 1., 0., 0., 0., 0.],
           [0., 0., 0., 0., 1., 0., 0., 0.],
           [0., 0., 0., 0., 0., 1., 0., 0.],
           [0., 0., 0., 0., 0., 0., 1., 0.],
           [0., 0., 0., 0., 0., 0., 0., 1.]])
    """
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
    """Inverse of :func:`unpack`; the translational columns must be zero.

    Parameters
    ----------
    H1, H3 : array_like, shape (8, 14)
        Output matrices of phases 1 and 3.
    H2 : array_like, shape (7, 14)
        Output matrix of phase 2.
    K2 : array_like, shape (1, 28) or (28,)
        State feedback of the stance ankle torque in phase 2.

    Returns
    -------
    ndarray, shape (275,)
        ``xi = (vec H1, vec H2, K2, vec H3)`` over the non-translational columns,
        column-major.

    Raises
    ------
    XiError
        If a translational column (x, y, z, or their velocities in ``K2``) is not zero.

    Examples
    --------
    >>> from walkbmi.control import pack, unpack, xi0
    >>> xi = xi0()
    >>> bool(np.array_equal(pack(**unpack(xi)), xi))
    True
    >>> H1 = unpack(xi)["H1"]
    >>> H1[0, 0] = 1.0
    >>> pack(H1, unpack(xi)["H2"], np.zeros(28), H1)
    Traceback (most recent call last):
    ...
    walkbmi.control.params.XiError: H1: translational columns must be zero
    """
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
    """The shape-only parameters xi0: outputs are the actuated joints, no ankle feedback.

    ``H1 = H3`` select the 8 actuated joints, ``H2`` the 7 of them other than the stance ankle
    (whose torque is the nominal ``u_A*`` in phase 2), and ``K2 = 0``.

    Returns
    -------
    ndarray, shape (275,)
        The parameter vector.

    Examples
    --------
    >>> from walkbmi.control import N_XI, xi0
    >>> xi = xi0()
    >>> xi.shape == (N_XI,), int(xi.sum())  # 8 + 7 + 8 ones
    (True, 23)
    """
    H = np.zeros((N_U, N_Q))
    H[:, N_Q - N_U:] = np.eye(N_U)
    H2 = np.zeros((N_U - 1, N_Q))
    for r, j in enumerate(H2_JOINTS):
        H2[r, j] = 1.0
    return pack(H, H2, np.zeros(2 * N_Q), H)


def phase_slices() -> dict:
    """Where each phase's parameters xi_i sit in xi.

    Returns
    -------
    dict
        Phase (1, 2, 3) -> slice of xi; ``xi_2 = (vec H2, K2)``.

    Examples
    --------
    >>> from walkbmi.control import phase_slices
    >>> {i: (s.start, s.stop) for i, s in phase_slices().items()}
    {1: (0, 88), 2: (88, 187), 3: (187, 275)}
    """
    return {1: slice(*OFFSETS["H1"]), 2: slice(OFFSETS["H2"][0], OFFSETS["K2"][1]),
            3: slice(*OFFSETS["H3"])}
