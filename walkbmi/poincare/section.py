"""Local coordinates of the Poincare section S_{1->2} (dimension 2 n_q - 7 = 21).

A point of the section is a heel-roll state (stance heel pinned at the origin, ``J_1 qd = 0``)
at toe strike (stance toe midpoint on the ground). Its 21 coordinates ``z`` are the 11
non-translational angles without the stance ankle, then their 11 rates: the stance ankle angle
is solved from the toe-strike condition, the base position from the pinned heel and the base
velocity from ``J_1 qd = 0``.
"""
from __future__ import annotations

import numpy as np

from walkbmi.coordinates import IDX, N_Q, NON_TRANSLATIONAL

DIM = 2 * N_Q - 7  # 21
ELIMINATED = IDX["st_ankle"]
POS = tuple(j for j in NON_TRANSLATIONAL if j != ELIMINATED)  # 10 angles
VEL = tuple(N_Q + j for j in NON_TRANSLATIONAL)  # 11 rates
COORDS = POS + VEL  # indices into the 28-state


class SectionError(ValueError):
    """A state that is not on the section S_{1->2}."""


def to_coordinates(x) -> np.ndarray:
    """28-state on the section -> 21 coordinates."""
    return np.asarray(x)[list(COORDS)]


def _toe_height(model, q):
    return 0.5 * (model.point("st_rt", q)[2] + model.point("st_lt", q)[2])


def _pin_heel(model, q):
    q = q.copy()
    q[:3] -= model.point("st_h", q)
    return q


def from_coordinates(model, z, ankle_guess: float = 0.0, tol: float = 1e-13) -> np.ndarray:
    """21 coordinates -> 28-state on the section (Newton on the stance ankle angle)."""
    z = np.asarray(z, dtype=float)
    if z.shape != (DIM,):
        raise SectionError(f"section coordinates must have shape ({DIM},), got {z.shape}")
    q = np.zeros(N_Q)
    q[list(POS)] = z[:len(POS)]
    q[ELIMINATED] = ankle_guess
    for _ in range(30):
        q = _pin_heel(model, q)
        g = _toe_height(model, q)
        if abs(g) < tol:
            break
        J = 0.5 * (model.point_jacobian("st_rt", q)[2] + model.point_jacobian("st_lt", q)[2])
        Jh = model.point_jacobian("st_h", q)
        # toe height change per ankle change with the heel kept pinned (base moves with it)
        dg = J[ELIMINATED] - J[:3] @ Jh[:, ELIMINATED]
        q[ELIMINATED] -= g / dg
    else:
        raise SectionError(f"no stance ankle angle puts the toes on the ground (residual {g:.2e})")
    qd = np.zeros(N_Q)
    qd[[j - N_Q for j in VEL]] = z[len(POS):]
    Jh = model.point_jacobian("st_h", q)
    qd[:3] = -Jh[:, 3:] @ qd[3:]  # J[:, :3] is the identity for the base translation
    return np.concatenate([q, qd])


def check_on_section(model, x, tol: float = 1e-8) -> None:
    """Raise :class:`SectionError` unless x is a heel-roll state at toe strike."""
    x = np.asarray(x, dtype=float)
    if x.shape != (2 * N_Q,) or not np.all(np.isfinite(x)):
        raise SectionError(f"a section state must be 28 finite numbers, got shape {x.shape}")
    q, qd = x[:N_Q], x[N_Q:]
    heel = model.point("st_h", q)
    if np.max(np.abs(heel)) > tol:
        raise SectionError(f"stance heel at {heel}, not pinned at the origin")
    if abs(_toe_height(model, q)) > tol:
        raise SectionError(f"toe midpoint height {_toe_height(model, q):.2e} m: not at toe strike")
    v = model.point_jacobian("st_h", q) @ qd
    if np.max(np.abs(v)) > tol * max(1.0, np.max(np.abs(qd))):
        raise SectionError(f"stance heel velocity {v}: not a heel-roll state")


def tangent_basis(model, x, h: float = 1e-6) -> np.ndarray:
    """28 x 21 matrix whose columns span the section's tangent space at x (d x / d z).

    Central differences of the algebraic chart :func:`from_coordinates` (exact to O(h^2) ~
    1e-12; no dynamics involved)."""
    z = to_coordinates(x)
    ankle = x[ELIMINATED]
    cols = []
    for k in range(DIM):
        e = np.zeros(DIM)
        e[k] = h
        cols.append((from_coordinates(model, z + e, ankle) - from_coordinates(model, z - e, ankle))
                    / (2 * h))
    return np.array(cols).T
