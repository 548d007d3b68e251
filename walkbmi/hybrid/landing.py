"""A toe strike under unilateral contact: flat at once, or heel and one toe first.

The toe-strike impact of the hybrid model stops the whole stance foot at once (six rows: the
heel point and the foot's rotation, :func:`walkbmi.hybrid.impacts.toe_strike_impact`). That is
the rigid-body impact only if the ground pushes at every foot point; decomposed on the heel and
the two toes (:func:`walkbmi.hybrid.impulses.decompose_on_points`) its normal components are
``F_z`` times the barycentric coordinates of the impulse's centre of pressure, so a CoP outside
the foot means a point the ground would have to pull down. A foot that lands rolling (there is
no ankle roll joint: its roll rate at landing is that of the whole leg) needs such a couple:
0.005 rad perturbations of the start moved the flat impulse's CoP 0.07-0.28 m sideways.

Under unilateral contact the pulling toe does not take part in the first impact: the foot lands
on the heel and the other toe (its rotation about that line stays free), and rolls onto the
second toe through a second impact that stops the foot entirely. This is the sequential model
of simultaneous rigid impacts (the impacts are resolved one contact set after the other within
the same instant, e.g. Ivanov 1995, Pfeiffer and Glocker 1996), chosen here because it keeps
every impulse pushing where the flat one cannot:

1. impact on the heel point (3 rows) and the first toe's lateral and vertical velocity (2 rows;
   its forward velocity follows by rigidity): ``Lam_1``;
2. the flat-foot impact (the phase-2 rows) from the velocity after step 1: ``Lam_2``. If the
   second toe moves down after step 1, it lands and ``Lam_2`` must be admissible on the foot
   triangle. If it moves up (at mm/s in the basin's landings), the foot starts to roll onto
   its edge; under the foot's load, whose centre of pressure the flat-foot phase keeps inside
   the foot (checked on every sample), it settles back within ``v^2 / (2 g)``: such a landing
   is flat if that rise stays within the sole's compliance (``ground_tolerance_m``), and
   ``Lam_2`` (the small settling impulse, recorded) is not a landing impulse to check. A larger
   rise would be a rolling-on-the-edge contact mode the model does not have: inadmissible.

Each impulse must be admissible on its own support (:mod:`walkbmi.hybrid.admissibility`): the
first on the heel-toe segment (both normal impulses pushing, the CoP on the segment with the
impulse CoP margin, friction), the second on the foot triangle. Where the flat impulse is
admissible, nothing changes (the orbit's own landing, hence A(xi), is the flat one); at the
boundary, where the pulling toe's normal impulse is zero, both models give the same velocity,
so the reset is continuous. Bilateral runs keep the flat impact.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from walkbmi.coordinates import N_Q
from walkbmi.hybrid.admissibility import Limits, Violation, quantities
from walkbmi.hybrid.impacts import ImpactResult
from walkbmi.hybrid.impulses import decompose_on_points

TOES = ("st_rt", "st_lt")


@dataclass
class SequentialLanding(ImpactResult):
    """A toe strike resolved as heel and first toe, then the whole foot.

    Parameters
    ----------
    qd_plus, impulse, kinetic_energy_loss, residual
        As for :class:`walkbmi.hybrid.impacts.ImpactResult`; ``impulse`` is the total as the
        flat impact's rows read it (force at the heel, couple), for the records.
    first_toe : str
        The toe that lands with the heel.
    line_impulses : numpy.ndarray (2, 3)
        The first impact's impulses on the heel and the first toe (N s, world).
    second_toe_velocity : float
        Vertical velocity (m/s) of the other toe after the first impact (< 0: it lands; >= 0:
        the foot settles flat, see the module doc).
    foot_impulse : numpy.ndarray (6,)
        The second impact's ``Lam_2`` (flat-foot rows).
    points_xy : dict
        ``"h"``, ``"rt"``, ``"lt"`` -> (x, y) of the foot points.
    gravity : float
        g (m/s^2), for the settling rise.

    Examples
    --------
    >>> from walkbmi.hybrid.landing import SequentialLanding
    >>> from walkbmi.hybrid.impacts import ImpactResult
    >>> issubclass(SequentialLanding, ImpactResult)
    True
    """

    first_toe: str = ""
    line_impulses: np.ndarray = field(default_factory=lambda: np.zeros((2, 3)))
    second_toe_velocity: float = 0.0
    foot_impulse: np.ndarray = field(default_factory=lambda: np.zeros(6))
    points_xy: dict = field(default_factory=dict)
    gravity: float = 9.81

    def violations(self, limits: Limits, t: float, step: int) -> list:
        """The conditions of ``limits`` the two impulses break (quantities named
        ``toe strike <first toe> first ...``).

        Parameters
        ----------
        limits : walkbmi.hybrid.admissibility.Limits
        t : float
            Time of the impact (s).
        step : int

        Returns
        -------
        list of walkbmi.hybrid.admissibility.Violation
        """
        name = f"toe strike {self.first_toe} first"
        heel, toe = self.line_impulses
        total = heel + toe
        out = []

        def check(quantity, value, limit, lower=True):
            if not ((value >= limit) if lower else (value <= limit)):
                out.append(Violation(float(t), 1, int(step), f"{name} {quantity}", float(value),
                                     float(limit)))

        check("normal_impulse_Ns", total[2], limits.normal_impulse_Ns)
        fz = total[2]
        length = float(np.hypot(*np.subtract(self.points_xy[self.first_toe[3:]],
                                             self.points_xy["h"])))
        line_margin = min(heel[2], toe[2]) / fz * length if fz > 0 else -np.inf
        check("line_impulse_cop_margin_m", line_margin, limits.impulse_cop_margin_m)
        check("line_impulse_friction_ratio", quantities("point", total, {})["friction_ratio"],
              limits.impulse_friction_ratio, lower=False)
        if self.second_toe_velocity >= 0:  # the foot settles flat if the toe rises within the sole
            rise = self.second_toe_velocity ** 2 / (2 * self.gravity)
            check("second_toe_rise_m", rise, limits.ground_tolerance_m, lower=False)
            return out
        q2 = quantities("foot", self.foot_impulse, self.points_xy)
        check("second_impulse_cop_margin_m", q2["cop_margin"], limits.impulse_cop_margin_m)
        check("second_impulse_friction_ratio", q2["friction_ratio"],
              limits.impulse_friction_ratio, lower=False)
        return out


def _impact(D, J, qd):
    """``(Lam, qd+)`` of the impact stopping the rows ``J`` (equation (5)-(6))."""
    DiJt = np.linalg.solve(D, J.T)
    lam = -np.linalg.solve(J @ DiJt, J @ qd)
    return lam, qd + DiJt @ lam


def sequential_toe_strike(hybrid, x_minus, flat: ImpactResult):
    """The toe strike under unilateral contact (see the module doc).

    Parameters
    ----------
    hybrid : walkbmi.hybrid.HybridModel
        Its model and flat-foot domain.
    x_minus : array_like (28,)
        The state on the toe-strike guard.
    flat : walkbmi.hybrid.impacts.ImpactResult
        The flat impact at ``x_minus`` (``hybrid.impacts[1](x_minus)[1]``).

    Returns
    -------
    SequentialLanding or None
        None when the flat impact pushes at every foot point (it is the rigid-body impact), or
        when the heel would pull (the foot would land on its toes: no sequence of this model
        helps, and the flat impact's violation stands).

    Examples
    --------
    The orbit's own landing is flat:

    >>> from walkbmi.hybrid.landing import sequential_toe_strike
    >>> flat = hybrid.impacts[1](orbit.x_star)[1]
    >>> sequential_toe_strike(hybrid, orbit.x_star, flat) is None
    True
    """
    model = hybrid.model
    x_minus = np.asarray(x_minus, dtype=float)
    q, qd = x_minus[:N_Q], x_minus[N_Q:]
    pts = model.points(q)
    names = ("st_h", *TOES)
    positions = np.array([pts[n] for n in names])
    lam = np.asarray(flat.impulse, dtype=float)
    normals = decompose_on_points(positions, lam[:3], lam[3:6])[:, 2]
    if np.all(normals >= 0) or normals[0] < 0 or np.all(normals[1:] < 0):
        return None
    first = TOES[int(np.argmax(normals[1:]))]
    second = TOES[1 - TOES.index(first)]
    D = model.mass_matrix(q)
    J_line = np.vstack([model.point_jacobian("st_h", q),
                        model.point_jacobian(first, q)[[0, 2]]])
    lam1, qd1 = _impact(D, J_line, qd)
    line = np.array([lam1[:3], [lam1[3], 0.0, lam1[4]]])
    ke = lambda v: 0.5 * v @ D @ v  # noqa: E731
    v2 = float(model.point_jacobian(second, q)[2] @ qd1)
    xy = {k: tuple(pts[f"st_{k}"][:2]) for k in ("h", "rt", "lt")}
    # the total as the flat rows read it: force at the heel, couple about it
    r_toe = pts[first] - pts["st_h"]
    total = np.concatenate([line.sum(axis=0), np.cross(r_toe, line[1])])
    J2 = hybrid.domains[2].jacobian(q)[0]
    lam2, qd2 = _impact(D, J2, qd1)
    total = total + lam2
    return SequentialLanding(qd2, total, ke(qd) - ke(qd2), float(np.max(np.abs(J2 @ qd2))),
                             first, line, v2, lam2, xy, float(model.params["g"]))
