"""Physical admissibility of contact wrenches and foot clearance (the domains D_i of (1)).

For each phase the constraint forces ``lam`` of equation (4) are read as a contact wrench:

* phase 1: the heel force ``F``: normal ``F_z >= 0`` and friction ``|F_t| <= mu F_z``;
* phase 2: heel force ``F`` and moment ``tau`` about the heel (the rotation rows): normal,
  friction, and the centre of pressure ``r = (-tau_y, tau_x) / F_z`` (from the heel) inside the
  foot triangle (heel, right toe, left toe);
* phase 3: right-toe force (3) and left-toe force (y, z); both normal components ``>= 0`` (the
  centre of pressure on the toe segment) and total friction ``|F_t| <= mu F_z``. The lateral split
  between the toes is indeterminate for rigid contact and is carried by the right toe.
* every phase: the swing foot points above the ground.

Violations are collected as :class:`Violation` records, never ignored.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from walkbmi.coordinates import N_Q

#: a foot point within this distance of the ground counts as on it (m). Polished orbits land the
#: foot with a roll of ~1e-4 rad (the toe-strike guard is the toe midpoint), which leaves the
#: toes a few micrometres off the plane.
GROUND_TOL = 1e-5


@dataclass
class Violation:
    """One admissibility violation (the worst value of a quantity within one phase visit).

    Parameters
    ----------
    t : float
        Time (s) of the worst sample.
    phase, step : int
        The phase visit.
    quantity : str
        What is violated (``"friction_ratio"``, ``"min_normal_force_N"``, ...).
    value : float
        Its worst value in the visit.
    limit : float
        The bound it breaks.

    Examples
    --------
    >>> from walkbmi.hybrid.admissibility import Violation
    >>> print(Violation(0.25, 2, 0, "friction_ratio", 0.8, 0.6))
    step 0 phase 2 t=0.2500 s: friction_ratio = 0.8 (limit 0.6)
    """

    t: float
    phase: int
    step: int
    quantity: str
    value: float
    limit: float

    def __str__(self):
        return (f"step {self.step} phase {self.phase} t={self.t:.4f} s: {self.quantity} = "
                f"{self.value:.4g} (limit {self.limit:.4g})")


def wrench(phase: int, lam) -> dict:
    """Contact force (world, 3), moment about the heel (phase 2) and per-toe normals."""
    lam = np.asarray(lam)
    if phase == 1:
        return {"force": lam[:3], "normals": lam[2:3]}
    if phase == 2:
        return {"force": lam[:3], "moment": lam[3:6], "normals": lam[2:3]}
    F = lam[:3] + np.array([0.0, lam[3], lam[4]])
    return {"force": F, "normals": np.array([lam[2], lam[4]])}


def in_triangle(p, a, b, c) -> float:
    """Signed margin (m) of point p inside triangle abc in the plane: >= 0 inside."""
    def edge(u, v, w):
        n = np.array([-(v - u)[1], (v - u)[0]])
        n /= np.linalg.norm(n)
        if n @ (w - u) < 0:
            n = -n
        return n @ (p - u)
    return min(edge(a, b, c), edge(b, c, a), edge(c, a, b))


def check_sample(model, phase: int, q, lam, mu: float) -> dict:
    """Admissibility quantities at one sample: name -> (value, limit, ok)."""
    w = wrench(phase, lam)
    F = w["force"]
    out = {}
    fz = F[2]
    out["min_normal_force_N"] = (float(np.min(w["normals"])), 0.0,
                                 bool(np.min(w["normals"]) >= 0))
    ratio = float(np.hypot(F[0], F[1]) / fz) if fz > 0 else np.inf
    out["friction_ratio"] = (ratio, mu, ratio <= mu)
    pts = model.points(q)
    if phase == 2 and fz > 0:
        tau = w["moment"]
        heel = pts["st_h"][:2]
        cop = heel + np.array([-tau[1], tau[0]]) / fz
        margin = in_triangle(cop, heel, pts["st_rt"][:2], pts["st_lt"][:2])
        out["cop_margin_m"] = (float(margin), 0.0, margin >= -1e-9)
    if phase == 3:
        heel_z = pts["st_h"][2]
        out["stance_heel_clearance_m"] = (float(heel_z), 0.0, heel_z >= -GROUND_TOL)
    swing_z = min(pts[f"sw_{k}"][2] for k in ("h", "rt", "lt"))
    out["swing_clearance_m"] = (float(swing_z), 0.0, swing_z >= -GROUND_TOL)
    return out


def is_worse(name: str, value, than) -> bool:
    """Whether ``value`` of quantity ``name`` is less admissible than ``than`` (None: yes).
    The friction ratio is bad when high, every other quantity when low."""
    if than is None:
        return True
    return value > than if name == "friction_ratio" else value < than


def merge_extremes(into: dict, new: dict) -> dict:
    """Keep, per quantity, the least admissible of the values in ``into`` and ``new``."""
    for name, value in new.items():
        if is_worse(name, value, into.get(name)):
            into[name] = value
    return into


def check_segment(model, phase, step, ts, xs, lams, mu) -> tuple[list, dict]:
    """Check samples of one phase visit; return violations and the extreme values.

    Parameters
    ----------
    model : BipedModel
    phase, step : int
        The phase visit.
    ts : array_like (N,)
        Sample times (s).
    xs : array_like (N, 28)
        Sample states.
    lams : array_like (N, k)
        Constraint forces of equation (4) at the samples.
    mu : float
        Friction coefficient.

    Returns
    -------
    violations : list of Violation
        One per violated quantity, at its worst sample.
    extremes : dict
        The least admissible value of each quantity over the samples.

    Examples
    --------
    The unactuated heel-roll at the orbit's section state: the heel force points up and into
    the friction cone, and a friction coefficient of 0.01 is too small for it.

    >>> from walkbmi.hybrid.admissibility import check_segment
    >>> x = orbit.x_star
    >>> _, lam = hybrid.domains[1].dynamics(x[:14], x[14:], np.zeros(8))
    >>> viol, ext = check_segment(model, 1, 0, [0.0], [x], [lam], mu=0.01)
    >>> [v.quantity for v in viol], round(ext["friction_ratio"], 3)
    (['friction_ratio'], 0.393)
    """
    worst: dict = {}
    extremes: dict = {}
    for t, x, lam in zip(ts, xs, lams):
        for name, (value, limit, ok) in check_sample(model, phase, x[:N_Q], lam, mu).items():
            merge_extremes(extremes, {name: value})
            if not ok and is_worse(name, value, getattr(worst.get(name), "value", None)):
                worst[name] = Violation(float(t), phase, step, name, float(value), limit)
    return list(worst.values()), extremes
