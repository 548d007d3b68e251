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
    """A state that is not on the section S_{1->2}.

    Examples
    --------
    >>> from walkbmi.poincare import SectionError, check_on_section
    >>> try:
    ...     check_on_section(model, np.zeros(27))
    ... except SectionError as err:
    ...     print(err)
    a section state must be 28 finite numbers, got shape (27,)
    """


def to_coordinates(x) -> np.ndarray:
    """28-state on the section -> 21 coordinates.

    Parameters
    ----------
    x : array_like (28,)
        A state on S_{1->2}.

    Returns
    -------
    numpy.ndarray (21,)
        The 10 non-translational angles other than the stance ankle, then the 11
        non-translational rates.

    Examples
    --------
    >>> from walkbmi.poincare import to_coordinates
    >>> to_coordinates(orbit.x_star).shape
    (21,)
    """
    return np.asarray(x)[list(COORDS)]


def _toe_height(model, q):
    return 0.5 * (model.point("st_rt", q)[2] + model.point("st_lt", q)[2])


def _pin_heel(model, q):
    q = q.copy()
    q[:3] -= model.point("st_h", q)
    return q


def from_coordinates(model, z, ankle_guess: float = 0.0, tol: float = 1e-13) -> np.ndarray:
    """21 coordinates -> 28-state on the section (Newton on the stance ankle angle).

    Parameters
    ----------
    model : BipedModel
    z : array_like (21,)
        Section coordinates (:func:`to_coordinates`).
    ankle_guess : float
        Start of the Newton iteration for the stance ankle angle (rad).
    tol : float
        Toe-midpoint height (m) accepted as on the ground.

    Returns
    -------
    numpy.ndarray (28,)
        The state: stance heel at the origin, toes on the ground, ``J_1 qd = 0``.

    Raises
    ------
    SectionError
        For ``z`` of the wrong shape, or if no stance ankle angle puts the toes on the ground.

    Examples
    --------
    The chart inverts :func:`to_coordinates` on the section:

    >>> from walkbmi.poincare import from_coordinates, to_coordinates
    >>> x = from_coordinates(model, to_coordinates(orbit.x_star))
    >>> bool(np.allclose(x, orbit.x_star, rtol=0, atol=1e-12))
    True
    """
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
    """Raise :class:`SectionError` unless x is a heel-roll state at toe strike.

    Parameters
    ----------
    model : BipedModel
    x : array_like (28,)
    tol : float
        Bound on the heel position (m), the toe-midpoint height (m) and, relative to
        ``max(1, |qd|)``, the heel velocity.

    Raises
    ------
    SectionError
        If ``x`` is not 28 finite numbers, its stance heel is not pinned at the origin (at
        rest), or its toes are not on the ground.

    Examples
    --------
    >>> from walkbmi.poincare import SectionError, check_on_section
    >>> check_on_section(model, orbit.x_star)              # on the section: no error
    >>> x = orbit.x_star.copy()
    >>> x[0] += 0.1                                         # move the robot sideways
    >>> try:
    ...     check_on_section(model, x)
    ... except SectionError as err:
    ...     print(str(err)[:16])
    stance heel at [
    """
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
    1e-12; no dynamics involved).

    Parameters
    ----------
    model : BipedModel
    x : array_like (28,)
        A state on the section.
    h : float
        Difference step in the section coordinates.

    Returns
    -------
    numpy.ndarray (28, 21)
        ``d x / d z``; its section rows (:data:`COORDS`) are the identity.

    Examples
    --------
    >>> from walkbmi.poincare import tangent_basis
    >>> from walkbmi.poincare.section import COORDS
    >>> T = tangent_basis(model, orbit.x_star)
    >>> T.shape, bool(np.allclose(T[list(COORDS)], np.eye(21)))
    ((28, 21), True)
    """
    z = to_coordinates(x)
    ankle = x[ELIMINATED]
    cols = []
    for k in range(DIM):
        e = np.zeros(DIM)
        e[k] = h
        cols.append((from_coordinates(model, z + e, ankle) - from_coordinates(model, z - e, ankle))
                    / (2 * h))
    return np.array(cols).T
