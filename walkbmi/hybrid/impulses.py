"""The impulse of an impact read as a physical impulsive wrench on the post-impact support.

An :class:`walkbmi.hybrid.impacts.ImpactMap` returns the impulse ``Lam`` of the contact rows that
come to rest (``D (qd+ - qd-) = J^T Lam``). Here it becomes what the ground has to deliver, in
N s, m and m/s (world frame: x lateral, y forward, z up):

* **toe strike** ``1 -> 2``: the rows are those of phase 2, the stance heel point (3) and the
  stance foot's world angular velocity (3), so ``Lam = (F, M)`` is a linear impulse ``F`` at the
  heel and an impulsive couple ``M``. The post-impact support is the foot triangle (heel, right
  toe, left toe). The impulse's centre of pressure is the ground point about which the
  horizontal moment vanishes, ``r = heel + (-M_y, M_x) / F_z``, and its signed distance inside
  the triangle is the CoP margin. The wrench is also split on the three foot points
  (:func:`decompose_on_points`).
* **swing-heel strike** ``3 -> 1``: the row is the swing heel point, so ``Lam`` is the impulse on
  that point, the whole post-impact support; a point carries no moment, so there is no CoP
  condition, only the normal impulse and the friction ratio. The old stance toes are released
  and must separate: their vertical velocity just after the impact must be ``>= 0``.

For both, the landing velocity of the striking point (toe strike: the toe midpoint of the guard;
heel strike: the swing heel) is reported, normal (``v_z``, negative when approaching) and
tangential (``|v_xy|``). The friction ratio is that of the net impulse, ``|F_xy| / F_z``: for a
flat foot it is necessary for the impulse to lie in the contact's friction cone, not sufficient
(the torsional part ``M_z`` is not tested).

Nothing here changes a simulation: :func:`impulsive_wrench` reads an impact and
:meth:`ImpulsiveWrench.violations` reports the impact conditions of
:class:`walkbmi.hybrid.admissibility.Limits` (the one admissibility rule; CoP and friction come
from :func:`walkbmi.hybrid.admissibility.quantities`, as for the phases' contact wrenches) as
:class:`walkbmi.hybrid.admissibility.Violation` records. A toe strike also needs both toes on
the ground within the sole's compliance ``ground_tolerance_m`` (a landing roll of the foot).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from walkbmi.coordinates import N_Q
from walkbmi.hybrid.admissibility import Limits, Violation, quantities

#: post-impact support of each impact (by source phase) and the point its rows hold
SUPPORT = {1: ("st_h", "st_rt", "st_lt"), 3: ("sw_h",)}
#: the points whose contact the impact releases (they must separate)
RELEASED = {1: (), 3: ("st_rt", "st_lt")}


def released_velocities(model, phase: int, q, qd_plus) -> dict:
    """Vertical velocity (m/s) after the impact ending ``phase`` of each contact point it
    releases (the old stance toes at heel strike; none at toe strike): >= 0 when they separate.

    Parameters
    ----------
    model : BipedModel
        The biped.
    phase : int
        The phase the impact ends (1 toe strike, 3 heel strike).
    q : array_like, shape (14,)
        The configuration at the impact.
    qd_plus : array_like, shape (14,)
        The post-impact velocity.

    Returns
    -------
    dict
        Point name -> vertical velocity (m/s).

    Examples
    --------
    >>> from walkbmi.hybrid.impulses import released_velocities
    >>> released_velocities(model, 1, np.zeros(14), np.zeros(14))
    {}
    """
    return {n: float(model.point_jacobian(n, q)[2] @ qd_plus) for n in RELEASED[phase]}


@dataclass
class ImpulsiveWrench:
    """One impact's impulse as a wrench on its post-impact support (SI: N s, m, m/s, world).

    Built by :func:`impulsive_wrench`; ``normal_impulse`` (``F_z``), ``tangential_impulse``
    (``|F_xy|``), ``friction_ratio`` (``|F_xy| / F_z``, inf when ``F_z <= 0``),
    ``landing_normal_velocity`` and ``landing_tangential_speed`` are derived properties.

    Parameters
    ----------
    kind : str
        The impact's name (``"toe strike"``, ``"swing-heel strike"``).
    phase : int
        The phase the impact ends (1 or 3).
    t : float
        Time of the impact (s), for the violation records.
    step : int
        Step of the impact.
    impulse : ndarray
        The impact's ``Lam`` as computed (rows of its contact Jacobian).
    support_points : tuple of str
        Post-impact contact points (heel first).
    support_positions : ndarray (k, 3)
        Their world positions.
    net_impulse : ndarray (3,)
        Total linear impulse the ground gives (N s).
    moment : ndarray (3,)
        Angular impulse about the first support point (N m s).
    cop : ndarray (2,) or None
        Ground (x, y) of the impulse's centre of pressure (flat-foot support; nan when
        ``F_z <= 0``; None for a point support).
    cop_margin : float or None
        Signed distance of ``cop`` inside the support triangle (m; -inf when ``F_z <= 0``;
        None for a point support).
    point_impulses : ndarray (k, 3)
        The wrench split on the support points (:func:`decompose_on_points`).
    landing_point : str
        The striking point (``"st_toe_mid"``, the toe-strike guard's point, or ``"sw_h"``).
    landing_velocity : ndarray (3,)
        Its velocity just before the impact (m/s).
    released_velocity_z : dict
        Released point -> its vertical velocity just after the impact (m/s).
    support_heights : dict
        Support point -> its height above the ground at the impact (m).
    kinetic_energy_loss : float
        ``KE(qd-) - KE(qd+)`` (J).

    Examples
    --------
    >>> from walkbmi.hybrid import Limits, impulsive_wrench
    >>> w = impulsive_wrench(model, orbit.closed_loop.hybrid.impacts[1], orbit.x_star)
    >>> w.kind, w.phase, w.landing_point, w.cop.shape
    ('toe strike', 1, 'st_toe_mid', (2,))
    """

    kind: str
    phase: int
    t: float
    step: int
    impulse: np.ndarray
    support_points: tuple
    support_positions: np.ndarray
    net_impulse: np.ndarray
    moment: np.ndarray
    cop: np.ndarray | None
    cop_margin: float | None
    point_impulses: np.ndarray
    landing_point: str
    landing_velocity: np.ndarray
    released_velocity_z: dict = field(default_factory=dict)
    support_heights: dict = field(default_factory=dict)
    kinetic_energy_loss: float = 0.0

    @property
    def normal_impulse(self) -> float:
        """``F_z`` of the net impulse (N s)."""
        return float(self.net_impulse[2])

    @property
    def tangential_impulse(self) -> float:
        """``|F_xy|`` of the net impulse (N s)."""
        return float(np.hypot(*self.net_impulse[:2]))

    @property
    def friction_ratio(self) -> float:
        """``|F_xy| / F_z`` (inf when the normal impulse is not positive)."""
        return quantities("point", self.net_impulse, {})["friction_ratio"]

    @property
    def landing_normal_velocity(self) -> float:
        """``v_z`` of the striking point before the impact (m/s; negative: approaching)."""
        return float(self.landing_velocity[2])

    @property
    def landing_tangential_speed(self) -> float:
        """``|v_xy|`` of the striking point before the impact (m/s)."""
        return float(np.hypot(*self.landing_velocity[:2]))

    def summary(self) -> dict:
        """The figures as plain floats (the ``impacts`` of ``walkbmi gait --json`` and of
        :func:`walkbmi.gait.verify_exact`).

        Returns
        -------
        dict
            ``normal_impulse_Ns``, ``impulse_cop_margin_m`` (None for a point support),
            ``impulse_friction_ratio``, ``landing_normal_velocity_mps``,
            ``landing_tangential_speed_mps``, ``min_point_normal_impulse_Ns`` and, per released
            point, ``<point>_separation_velocity_mps``.

        Examples
        --------
        >>> from walkbmi.hybrid import Limits, impulsive_wrench
        >>> x = np.concatenate([gait.phases[3]["q"][-1], gait.phases[3]["qd"][-1]])
        >>> w = impulsive_wrench(model, hybrid.impacts[3], x)  # the gait's heel strike
        >>> sorted(w.summary())[:3]
        ['impulse_cop_margin_m', 'impulse_friction_ratio', 'landing_normal_velocity_mps']
        """
        out = {"normal_impulse_Ns": self.normal_impulse,
               "impulse_cop_margin_m": None if self.cop_margin is None else float(self.cop_margin),
               "impulse_friction_ratio": float(self.friction_ratio),
               "landing_normal_velocity_mps": self.landing_normal_velocity,
               "landing_tangential_speed_mps": self.landing_tangential_speed,
               "min_point_normal_impulse_Ns": float(np.min(self.point_impulses[:, 2]))}
        for name, vz in self.released_velocity_z.items():
            out[f"{name}_separation_velocity_mps"] = float(vz)
        if self.phase == 1:
            out["landing_tilt_m"] = self.landing_tilt
        return out

    @property
    def landing_tilt(self) -> float:
        """Largest distance (m) of a support point from the ground at the impact."""
        return float(max((abs(z) for z in self.support_heights.values()), default=0.0))

    def violations(self, limits: Limits | None = None) -> list:
        """The impact conditions of ``limits`` this impact breaks, one record each.

        Parameters
        ----------
        limits : walkbmi.hybrid.admissibility.Limits, optional
            ``normal_impulse_Ns``, ``impulse_cop_margin_m``, ``impulse_friction_ratio``,
            ``separation_mps`` and ``ground_tolerance_m`` are used; the physical limits for
            mu = 0.6 by default.

        Returns
        -------
        list of walkbmi.hybrid.admissibility.Violation
            ``(t, phase, step, quantity, value, limit)``; ``quantity`` is the impact's name and
            one of ``normal_impulse_Ns``, ``impulse_cop_margin_m``, ``impulse_friction_ratio``,
            ``<point>_separation_velocity_mps``, ``landing_tilt_m``. Empty when admissible.

        Examples
        --------
        >>> from walkbmi.hybrid import Limits, impulsive_wrench
        >>> x = np.concatenate([gait.phases[3]["q"][-1], gait.phases[3]["qd"][-1]])
        >>> w = impulsive_wrench(model, hybrid.impacts[3], x)  # the gait's heel strike
        >>> strict = Limits(impulse_friction_ratio=0.5 * w.friction_ratio)
        >>> [v.quantity for v in w.violations(strict)]
        ['swing-heel strike impulse_friction_ratio']
        """
        lim = limits if limits is not None else Limits.physical(0.6)
        checks = [("normal_impulse_Ns", self.normal_impulse, lim.normal_impulse_Ns, +1),
                  ("impulse_friction_ratio", self.friction_ratio, lim.impulse_friction_ratio, -1)]
        if self.cop_margin is not None:
            checks.append(("impulse_cop_margin_m", self.cop_margin, lim.impulse_cop_margin_m, +1))
        checks += [(f"{name}_separation_velocity_mps", vz, lim.separation_mps, +1)
                   for name, vz in self.released_velocity_z.items()]
        if self.support_heights:
            checks.append(("landing_tilt_m", self.landing_tilt, lim.ground_tolerance_m, -1))
        out = []
        for name, value, limit, sense in checks:
            # sense +1: a lower bound, -1: an upper bound; a nan value is never admissible
            if not sense * (value - limit) >= 0:
                out.append(Violation(float(self.t), self.phase, self.step, f"{self.kind} {name}",
                                     float(value), float(limit)))
        return out


def decompose_on_points(positions, force, moment, reference=None) -> np.ndarray:
    """Split a wrench into point forces at ``positions``: the minimum-norm exact split.

    Solves ``sum f_i = force`` and ``sum (p_i - reference) x f_i = moment`` for the point
    forces ``f_i`` with least ``sum |f_i|^2``.

    For three non-collinear points this system (6 equations, 9 unknowns) has rank 6; its null
    space is the three internal forces ``c (p_i - p_j)`` pushing/pulling along the triangle's
    edges. For a rigid foot on the ground plane those are horizontal, so the **normal**
    components are determinate (``F_z`` times the barycentric coordinates of the centre of
    pressure: all ``>= 0`` iff the CoP is inside the triangle) while the **tangential** split
    is not (rigid contact cannot say which point carries the friction; the minimum norm is a
    choice, not physics).

    Parameters
    ----------
    positions : array_like (k, 3)
        World positions of the points (k >= 3 for a moment with a vertical part).
    force : array_like (3,)
        Net force (or impulse) of the wrench.
    moment : array_like (3,)
        Its moment about ``reference``.
    reference : array_like (3,), optional
        The moment's point (default: the first position).

    Returns
    -------
    ndarray (k, 3)
        Point forces (the same unit as ``force``).

    Raises
    ------
    ValueError
        If the points cannot carry the wrench (the system is inconsistent: collinear points and
        a moment about their line).

    Examples
    --------
    A vertical 3 N s at the centroid of a right triangle splits evenly:

    >>> p = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.3, 0.0]])
    >>> f = decompose_on_points(p, [0.0, 0.0, 3.0], [0.3, -0.3, 0.0])
    >>> f[:, 2].round(12)
    array([1., 1., 1.])
    """
    p = np.asarray(positions, dtype=float)
    ref = p[0] if reference is None else np.asarray(reference, dtype=float)
    w = np.concatenate([np.asarray(force, dtype=float), np.asarray(moment, dtype=float)])
    G = np.zeros((6, 3 * len(p)))
    for i, pi in enumerate(p):
        r = pi - ref
        G[:3, 3 * i:3 * i + 3] = np.eye(3)
        G[3:, 3 * i:3 * i + 3] = [[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]
    f = np.linalg.pinv(G) @ w
    if np.linalg.norm(G @ f - w) > 1e-9 * max(1.0, np.linalg.norm(w)):
        raise ValueError(f"the points cannot carry this wrench (residual "
                         f"{np.linalg.norm(G @ f - w):.2e})")
    return f.reshape(len(p), 3)


def impulse_cop(heel, force, moment):
    """Ground (x, y) where the horizontal moment of ``(force at heel, moment)`` vanishes.

    Parameters
    ----------
    heel : array_like (3,)
        The point the force acts at and the moment is taken about (on the ground).
    force, moment : array_like (3,)
        The impulse and its angular impulse about ``heel``.

    Returns
    -------
    ndarray (2,)
        ``heel_xy + (-M_y, M_x) / F_z``; nan when ``F_z <= 0`` (no pushing impulse has a CoP).

    Examples
    --------
    >>> impulse_cop([0.0, 0.0, 0.0], [0.0, 0.0, 10.0], [1.0, -2.0, 0.0])
    array([0.2, 0.1])
    """
    heel, force, moment = (np.asarray(v, dtype=float) for v in (heel, force, moment))
    if not force[2] > 0:
        return np.full(2, np.nan)
    return heel[:2] + np.array([-moment[1], moment[0]]) / force[2]


def impulsive_wrench(model, impact, x_minus, result=None, t: float = 0.0,
                     step: int = 0) -> ImpulsiveWrench:
    """Read the impulse of ``impact`` at ``x_minus`` as a wrench on its post-impact support.

    Parameters
    ----------
    model : BipedModel
        The model (foot points, their Jacobians).
    impact : walkbmi.hybrid.impacts.ImpactMap
        ``hybrid.impacts[1]`` (toe strike) or ``hybrid.impacts[3]`` (swing-heel strike); its
        ``source`` fixes the row layout of ``Lam`` and the support.
    x_minus : array_like (28,)
        The pre-impact state (before any relabeling).
    result : walkbmi.hybrid.impacts.ImpactResult, optional
        ``impact(x_minus)[1]`` when already computed (a simulator's event); computed otherwise.
    t : float
        Time of the impact, kept for the violation records.
    step : int
        Step of the impact, kept for the violation records.

    Returns
    -------
    ImpulsiveWrench

    Raises
    ------
    ValueError
        If ``impact`` is neither the toe strike nor the swing-heel strike, or ``result``'s
        impulse does not have the impact's rows.

    Examples
    --------
    >>> from walkbmi.hybrid import Limits, impulsive_wrench
    >>> w = impulsive_wrench(model, orbit.closed_loop.hybrid.impacts[1], orbit.x_star)
    >>> w.support_points, w.point_impulses.shape
    (('st_h', 'st_rt', 'st_lt'), (3, 3))
    >>> bool(np.isclose(w.point_impulses[:, 2].sum(), w.normal_impulse))
    True
    """
    phase = impact.source
    if phase not in SUPPORT:
        raise ValueError(f"no impulsive wrench for the impact {impact.name!r} "
                         f"({impact.source} -> {impact.target})")
    x_minus = np.asarray(x_minus, dtype=float)
    if result is None:
        result = impact(x_minus)[1]
    lam = np.asarray(result.impulse, dtype=float)
    n_rows = 6 if phase == 1 else 3
    if lam.shape != (n_rows,):
        raise ValueError(f"{impact.name}: impulse has shape {lam.shape}, expected ({n_rows},)")
    q, qd_minus, qd_plus = x_minus[:N_Q], x_minus[N_Q:], np.asarray(result.qd_plus)
    pts = model.points(q)
    names = SUPPORT[phase]
    positions = np.array([pts[n] for n in names])
    force = lam[:3]
    moment = lam[3:6] if phase == 1 else np.zeros(3)  # the couple of the rotation rows
    if phase == 1:
        cop = impulse_cop(positions[0], force, moment)
        xy = {k: tuple(p[:2]) for k, p in zip(("h", "rt", "lt"), positions)}
        margin = quantities("foot", lam, xy)["cop_margin"]
        heights = {n: float(p[2]) for n, p in zip(names, positions)}
        split = decompose_on_points(positions, force, moment)
        landing_point = "st_toe_mid"
        v_land = 0.5 * (model.point_jacobian("st_rt", q)
                        + model.point_jacobian("st_lt", q)) @ qd_minus
    else:
        cop, margin, split = None, None, force[None, :].copy()
        heights = {}
        landing_point = "sw_h"
        v_land = model.point_jacobian("sw_h", q) @ qd_minus
    released = released_velocities(model, phase, q, qd_plus)
    return ImpulsiveWrench(impact.name, phase, float(t), int(step), lam, names, positions,
                           force.copy(), moment, cop, margin, split, landing_point, v_land,
                           released, heights, float(result.kinetic_energy_loss))
