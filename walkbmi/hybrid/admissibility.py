"""Physical admissibility: one rule for the gait NLP, both simulators, validation, the BMI and
the robustness study (the domains D_i of (1) made explicit).

**Contact wrench of each phase.** The constraint forces ``lam`` of equation (4) act on a support:

* phase 1 (heel roll), a **point**: the heel force ``F``;
* phase 2 (flat foot), the **foot** triangle (heel, right toe, left toe): ``F`` at the heel and a
  couple ``M`` (the rotation rows); the centre of pressure (CoP) is ``heel + (-M_y, M_x) / F_z``;
* phase 3 (toe roll), the **toe line**: right-toe force (3) and left-toe force (y, z); the CoP
  lies on the toe segment where the two normal forces put it. (The lateral split between the
  toes is indeterminate for rigid contact and is carried by the right toe.)

The impulse of each impact is read the same way on its post-impact support
(:mod:`walkbmi.hybrid.impulses`): the toe strike's on the foot, the heel strike's on a point.

**The conditions**, each with a named, configurable limit in :class:`Limits` (N, N s, m, m/s):
normal force ``F_z >= normal_force_N``; friction ratio ``|F_xy| / F_z <= friction_ratio``; CoP at
least ``cop_margin_m`` inside every edge of the support (a point has no CoP condition; on the toe
line the distance from each end); the same three for impulses; contacts an impact releases
separating at ``separation_mps`` or faster; foot points off the support above the ground.

:func:`wrench_terms` is the single source of these quantities. It is plain arithmetic, so it
serves floats (the simulators' checks) and CasADi expressions (the gait NLP's constraints,
written by :func:`conditions` in the smooth form ``g >= 0``: ``F_z - N``,
``(r F_z)^2 - |F_xy|^2``, ``F_z d_k - m F_z``).

**Ground tolerance (sole compliance).** A real sole compresses by millimetres under body weight,
and the model's foot lands with the attitude its heel-roll phase left it in: there is no ankle
roll joint to level it, so a foot that lands with a small roll ``phi`` keeps one toe
``w phi / 2`` below the plane and the other as much above it (``w`` the toe width, ~0.1 m) through
flat foot and toe roll, and that toe still sits there when the heel strike releases it. We read
a foot point within :data:`GROUND_TOL` (1 mm) of the plane as in contact through the sole's
compression: a landing roll of 0.1 deg (0.17 mm) is a contact, not a fall. A support point
farther than that from the plane at toe strike (a roll above ~0.6 deg) is an inadmissible
landing, and a point of a free foot more than 1 mm below the plane has gone through it.

Violations are collected as :class:`Violation` records (time, phase, quantity, value, limit),
never ignored.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from walkbmi.coordinates import N_Q

#: a foot point within this distance (m) of the ground is on it: the sole's compliance (see the
#: module doc). Also the fall margins' penetration tolerance.
GROUND_TOL = 1e-3

#: the support of each phase's contact wrench
SUPPORT = {1: "point", 2: "foot", 3: "toe line"}


@dataclass(frozen=True)
class Limits:
    """The limits of admissibility, in SI units; :meth:`physical` (the ground's own) by default.

    Parameters
    ----------
    normal_force_N : float
        Least normal contact force (N).
    friction_ratio : float
        Largest ``|F_xy| / F_z`` of the contact force (at most the friction coefficient).
    cop_margin_m : float
        Least distance (m) of the CoP inside each edge of the support (foot triangle; toe
        segment ends).
    normal_impulse_Ns : float
        Least normal impulse of an impact (N s).
    impulse_friction_ratio : float
        Largest ``|F_xy| / F_z`` of an impulse.
    impulse_cop_margin_m : float
        Least distance (m) of an impulse's CoP inside its post-impact support.
    separation_mps : float
        Least upward velocity (m/s) of each contact point an impact releases.
    ground_tolerance_m : float
        How far (m) a contact point may be off the ground, or a free point below it
        (:data:`GROUND_TOL`).

    Examples
    --------
    >>> from walkbmi.hybrid.admissibility import Limits
    >>> Limits.physical(0.6).friction_ratio, Limits.physical(0.6).normal_force_N
    (0.6, 0.0)
    >>> d = Limits.design(model)
    >>> round(d.normal_force_N, 1), d.cop_margin_m, d.friction_ratio
    (110.4, 0.015, 0.5)
    """

    normal_force_N: float = 0.0
    friction_ratio: float = 0.6
    cop_margin_m: float = 0.0
    normal_impulse_Ns: float = 0.0
    impulse_friction_ratio: float = 0.6
    impulse_cop_margin_m: float = 0.0
    separation_mps: float = 0.0
    ground_tolerance_m: float = GROUND_TOL

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"Limits.{name} must be finite and >= 0, got {value}")
        for name in ("friction_ratio", "impulse_friction_ratio"):
            if getattr(self, name) <= 0:
                raise ValueError(f"Limits.{name} must be > 0, got {getattr(self, name)}")

    @classmethod
    def physical(cls, mu: float) -> "Limits":
        """What the ground itself requires: push, stay in the cone of ``mu``, CoP in the support.

        Parameters
        ----------
        mu : float
            Friction coefficient.

        Returns
        -------
        Limits

        Examples
        --------
        >>> from walkbmi.hybrid.admissibility import Limits
        >>> Limits.physical(0.8).impulse_friction_ratio
        0.8
        """
        return cls(friction_ratio=mu, impulse_friction_ratio=mu)

    @classmethod
    def design(cls, model, weight_fraction: float = 0.15, cop_margin_m: float = 0.015,
               friction_ratio: float = 0.5, separation_mps: float = 0.02) -> "Limits":
        """The margins a designed gait keeps (the defaults of :class:`walkbmi.gait.GaitOptions`).

        Parameters
        ----------
        model : BipedModel
            Its weight ``m g`` scales the normal-force margin.
        weight_fraction : float
            Least normal force as a fraction of the weight.
        cop_margin_m : float
            CoP margin of the contact wrench and of both impulses (m).
        friction_ratio : float
            Largest friction ratio of the contact wrench and of both impulses.
        separation_mps : float
            Released contacts' least separation velocity (m/s).

        Returns
        -------
        Limits

        Examples
        --------
        >>> from walkbmi.hybrid.admissibility import Limits
        >>> Limits.design(model, cop_margin_m=0.02).impulse_cop_margin_m
        0.02
        """
        weight = model.params.mass_kg * model.params["g"]
        return cls(normal_force_N=weight_fraction * weight, friction_ratio=friction_ratio,
                   cop_margin_m=cop_margin_m, impulse_friction_ratio=friction_ratio,
                   impulse_cop_margin_m=cop_margin_m, separation_mps=separation_mps)


def wrench_terms(support: str, lam, pts) -> tuple:
    """Normal force, tangential force and ``F_z`` times the CoP's distance inside each edge.

    Plain arithmetic on the entries: ``lam`` and the point coordinates may be floats or CasADi
    expressions (the gait NLP's constraints are built from this same function).

    Parameters
    ----------
    support : str
        ``"point"``, ``"foot"`` or ``"toe line"`` (:data:`SUPPORT` of the phase; the toe strike's
        impulse acts on the foot, the heel strike's on a point).
    lam : sequence
        The wrench's rows as the phase's (or impact's) constraint forces order them.
    pts : dict
        ``"h"``, ``"rt"``, ``"lt"`` -> (x, y) of the stance foot's heel and toes (unused for a
        point).

    Returns
    -------
    fz : float or casadi expression
        Normal force (or impulse).
    ft : tuple of 2
        Tangential force (x, y).
    fz_d : list
        ``F_z d_k`` for each edge ``k`` of the support, ``d_k`` the signed distance (m) of the
        CoP inside it (>= 0 inside); empty for a point.

    Examples
    --------
    Half the weight on each toe puts the CoP mid-segment, 5 cm from either end of a 10 cm line:

    >>> from walkbmi.hybrid.admissibility import wrench_terms
    >>> pts = {"rt": (0.05, 0.2), "lt": (-0.05, 0.2)}
    >>> fz, ft, fz_d = wrench_terms("toe line", [0.0, 0.0, 300.0, 0.0, 300.0], pts)
    >>> fz, [round(v / fz, 6) for v in fz_d]
    (600.0, [0.05, 0.05])
    """
    if support == "point":
        return lam[2], (lam[0], lam[1]), []
    if support == "toe line":
        (rx, ry), (lx, ly) = _xy(pts["rt"]), _xy(pts["lt"])
        width = ((rx - lx) ** 2 + (ry - ly) ** 2) ** 0.5
        # CoP from the right toe: width * F_lt / F_z; from the left toe: width * F_rt / F_z
        return lam[2] + lam[4], (lam[0], lam[1] + lam[3]), [lam[4] * width, lam[2] * width]
    if support != "foot":
        raise ValueError(f"unknown support {support!r}; expected one of {sorted(set(SUPPORT.values()))}")
    fz = lam[2]
    verts = [_xy(pts[k]) for k in ("h", "rt", "lt")]
    heel = verts[0]
    # fz * (cop - heel) from the couple's horizontal part
    rel = (-lam[4], lam[3])
    (ax, ay), (bx, by), (cx, cy) = verts
    area2 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    orient = ca.sign(area2)  # +1 for a counter-clockwise heel, right toe, left toe
    out = []
    for (ux, uy), (vx, vy) in ((verts[0], verts[1]), (verts[1], verts[2]), (verts[2], verts[0])):
        ex, ey = vx - ux, vy - uy
        px, py = fz * (heel[0] - ux) + rel[0], fz * (heel[1] - uy) + rel[1]
        out.append(orient * (ex * py - ey * px) / (ex ** 2 + ey ** 2) ** 0.5)
    return fz, (lam[0], lam[1]), out


def _xy(p) -> tuple:
    """(x, y) of a point given as a sequence or a CasADi vector."""
    return p[0], p[1]


def quantities(support: str, lam, pts) -> dict:
    """The physical quantities of a contact wrench (or impulse): floats, SI units.

    Parameters
    ----------
    support, lam, pts
        As for :func:`wrench_terms` (numbers).

    Returns
    -------
    dict
        ``normal`` (N or N s), ``friction_ratio`` (inf unless ``F_z > 0``) and, for a foot or a
        toe line, ``cop_margin`` (m; -inf unless ``F_z > 0``).

    Examples
    --------
    >>> from walkbmi.hybrid.admissibility import quantities
    >>> pts = {"h": (0.0, 0.0), "rt": (0.05, 0.2), "lt": (-0.05, 0.2)}
    >>> q = quantities("foot", [30.0, 0.0, 600.0, 0.0, 0.0, 0.0], pts)  # all on the heel
    >>> q["normal"], q["friction_ratio"], q["cop_margin"]
    (600.0, 0.05, 0.0)
    """
    fz, (fx, fy), fz_d = wrench_terms(support, [float(v) for v in lam], pts)
    out = {"normal": float(fz),
           "friction_ratio": float(np.hypot(fx, fy) / fz) if fz > 0 else np.inf}
    if fz_d:
        out["cop_margin"] = float(min(fz_d) / fz) if fz > 0 else -np.inf
    return out


def conditions(support: str, lam, pts, normal: float, friction_ratio: float,
               cop_margin: float) -> list:
    """The admissibility conditions of a wrench as smooth expressions ``g >= 0``.

    Parameters
    ----------
    support, lam, pts
        As for :func:`wrench_terms` (CasADi expressions or numbers).
    normal : float
        Least normal force (same unit as ``lam``).
    friction_ratio : float
        Largest friction ratio.
    cop_margin : float
        Least CoP distance inside each edge (m).

    Returns
    -------
    list of (str, expression)
        ``("normal", F_z - normal)``, ``("friction", (r F_z)^2 - |F_xy|^2)`` and one
        ``("cop", F_z d_k - m F_z)`` per support edge. The friction form is equivalent to the
        ratio for ``F_z >= 0``, which the first condition imposes.

    Examples
    --------
    >>> from walkbmi.hybrid.admissibility import conditions
    >>> [(n, float(g)) for n, g in conditions("point", [3.0, 4.0, 10.0], {}, 2.0, 0.6, 0.0)]
    [('normal', 8.0), ('friction', 11.0)]
    """
    fz, (fx, fy), fz_d = wrench_terms(support, lam, pts)
    out = [("normal", fz - normal), ("friction", (friction_ratio * fz) ** 2 - fx ** 2 - fy ** 2)]
    out += [("cop", d - cop_margin * fz) for d in fz_d]
    return out


def stance_points_xy(model, q) -> dict:
    """``"h"``, ``"rt"``, ``"lt"`` -> (x, y) of the stance foot's points at ``q`` (numbers)."""
    pts = model.points(q)
    return {k: tuple(pts[f"st_{k}"][:2]) for k in ("h", "rt", "lt")}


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
    t_first : float, optional
        When the bound was first broken in the visit (s); ``t`` when not given.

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
    t_first: float | None = None

    def __post_init__(self):
        if self.t_first is None:
            self.t_first = self.t

    def __str__(self):
        return (f"step {self.step} phase {self.phase} t={self.t:.4f} s: {self.quantity} = "
                f"{self.value:.4g} (limit {self.limit:.4g})")


def wrench(phase: int, lam) -> dict:
    """Contact force (world, 3), moment about the heel (phase 2) and per-toe normals.

    Parameters
    ----------
    phase : int
    lam : array_like
        The phase's constraint forces of equation (4).

    Returns
    -------
    dict
        ``force`` (3,), ``normals`` (1 or 2 point normals) and, in phase 2, ``moment`` (3,).

    Examples
    --------
    >>> from walkbmi.hybrid.admissibility import wrench
    >>> wrench(3, [1.0, 2.0, 300.0, 4.0, 200.0])["force"]
    array([  1.,   6., 500.])
    """
    lam = np.asarray(lam)
    if phase == 1:
        return {"force": lam[:3], "normals": lam[2:3]}
    if phase == 2:
        return {"force": lam[:3], "moment": lam[3:6], "normals": lam[2:3]}
    F = lam[:3] + np.array([0.0, lam[3], lam[4]])
    return {"force": F, "normals": np.array([lam[2], lam[4]])}


def in_triangle(p, a, b, c) -> float:
    """Signed margin (m) of point p inside triangle abc in the plane: >= 0 inside.

    Parameters
    ----------
    p, a, b, c : array_like (2,)

    Returns
    -------
    float
        The least signed distance of ``p`` inside the three edges.

    Examples
    --------
    >>> from walkbmi.hybrid.admissibility import in_triangle
    >>> in_triangle([0.1, 0.1], [0, 0], [1, 0], [0, 1])
    0.1
    """
    pts = {"h": tuple(a), "rt": tuple(b), "lt": tuple(c)}
    rel = np.asarray(p, dtype=float) - np.asarray(a, dtype=float)
    # a unit normal force at p: F = (0, 0, 1) at a with the couple that moves it to p
    return round(quantities("foot", [0.0, 0.0, 1.0, rel[1], -rel[0], 0.0], pts)["cop_margin"],
                 15)


def check_sample(model, phase: int, q, lam, limits, swing_ground: float = 0.0) -> dict:
    """Admissibility quantities at one sample: name -> (value, limit, ok).

    Parameters
    ----------
    model : BipedModel
    phase : int
    q : array_like (14,)
    lam : array_like
        The phase's constraint forces of equation (4).
    limits : Limits or float
        The limits; a float is read as the friction coefficient of :meth:`Limits.physical`.
    swing_ground : float
        Height (m, <= 0) of the lowest ground under the swing foot on uneven ground
        (:meth:`walkbmi.hybrid.disturbance.Disturbance.swing_ground`); the swing clearance is
        measured from it.

    Returns
    -------
    dict
        ``min_normal_force_N``, ``friction_ratio``, ``cop_margin_m`` (phases 2, 3),
        ``stance_heel_clearance_m`` (phase 3), ``swing_clearance_m``.

    Examples
    --------
    >>> from walkbmi.hybrid.admissibility import check_sample
    >>> x = orbit.x_star
    >>> _, lam = hybrid.domains[1].dynamics(x[:14], x[14:], np.zeros(8))
    >>> sorted(check_sample(model, 1, x[:14], lam, 0.6))
    ['friction_ratio', 'min_normal_force_N', 'swing_clearance_m']
    """
    lim = limits if isinstance(limits, Limits) else Limits.physical(float(limits))
    pts = model.points(q)
    xy = {k: tuple(pts[f"st_{k}"][:2]) for k in ("h", "rt", "lt")}
    qty = quantities(SUPPORT[phase], lam, xy)
    out = {"min_normal_force_N": (qty["normal"], lim.normal_force_N,
                                  qty["normal"] >= lim.normal_force_N),
           "friction_ratio": (qty["friction_ratio"], lim.friction_ratio,
                              qty["friction_ratio"] <= lim.friction_ratio)}
    if "cop_margin" in qty:
        # 1e-9 m: a CoP on an edge (all weight on the heel) is inside up to round-off
        out["cop_margin_m"] = (qty["cop_margin"], lim.cop_margin_m,
                               qty["cop_margin"] >= lim.cop_margin_m - 1e-9)
    tol = lim.ground_tolerance_m
    if phase == 3:
        heel_z = float(pts["st_h"][2])
        out["stance_heel_clearance_m"] = (heel_z, -tol, heel_z >= -tol)
    swing_z = float(min(pts[f"sw_{k}"][2] for k in ("h", "rt", "lt"))) - swing_ground
    out["swing_clearance_m"] = (swing_z, -tol, swing_z >= -tol)
    return out


def is_worse(name: str, value, than) -> bool:
    """Whether ``value`` of quantity ``name`` is less admissible than ``than`` (None: yes).
    Friction ratios and the landing tilt are bad when high, every other quantity when low."""
    if than is None:
        return True
    return value > than if name.endswith(("friction_ratio", "landing_tilt_m")) else value < than


def merge_extremes(into: dict, new: dict) -> dict:
    """Keep, per quantity, the least admissible of the values in ``into`` and ``new``."""
    for name, value in new.items():
        if is_worse(name, value, into.get(name)):
            into[name] = value
    return into


def check_segment(model, phase, step, ts, xs, lams, limits,
                  swing_ground: float = 0.0) -> tuple[list, dict]:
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
    limits : Limits or float
        The limits (:class:`Limits`); a float is the friction coefficient of
        :meth:`Limits.physical`.
    swing_ground : float
        The lowest ground under the swing foot (m; :func:`check_sample`).

    Returns
    -------
    violations : list of Violation
        One per violated quantity, at its worst sample, with the first violating time.
    extremes : dict
        The least admissible value of each quantity over the samples.

    Examples
    --------
    The unactuated heel-roll at the orbit's section state: the heel force points up and into
    the friction cone, and a friction coefficient of 0.01 is too small for it.

    >>> from walkbmi.hybrid.admissibility import check_segment
    >>> x = orbit.x_star
    >>> _, lam = hybrid.domains[1].dynamics(x[:14], x[14:], np.zeros(8))
    >>> viol, ext = check_segment(model, 1, 0, [0.0], [x], [lam], 0.01)
    >>> [v.quantity for v in viol], round(ext["friction_ratio"], 3)
    (['friction_ratio'], 0.255)
    """
    worst: dict = {}
    extremes: dict = {}
    for t, x, lam in zip(ts, xs, lams):
        for name, (value, limit, ok) in check_sample(model, phase, x[:N_Q], lam, limits,
                                                     swing_ground).items():
            merge_extremes(extremes, {name: value})
            if ok:
                continue
            if name not in worst:
                worst[name] = Violation(float(t), phase, step, name, float(value), limit,
                                        t_first=float(t))
            elif is_worse(name, value, worst[name].value):
                worst[name].t, worst[name].value = float(t), float(value)
    return list(worst.values()), extremes
