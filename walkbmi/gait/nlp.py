"""Multi-domain direct collocation of a periodic walking gait (CasADi Opti + IPOPT).

One step = one period: phase 1 (heel-roll) -> toe-strike impact -> phase 2 (flat-foot) ->
heel lift -> phase 3 (toe-roll) -> swing-heel impact -> relabeling (mirror + swap + re-origin)
-> back to the start of phase 1, so the gait is left-right symmetric.

Per phase ``i`` with ``N_i`` intervals, Hermite-Simpson collocation (separated form) on the
``2 N_i + 1`` nodes and midpoints, with decision variables ``q, qd, qdd`` (14 each), inputs ``u``
(8) and contact forces ``lam`` (``k_i``) at every point and a free duration ``T_i``. At every
point the dynamics hold in inverse-dynamics form, ``ID(q, qd, qdd) = B u + J_i^T lam`` (recursive
Newton-Euler, :mod:`walkbmi.model.rnea`), with ``J_i qdd + dJ_i/dt qd = 0``; the position and
velocity levels of the holonomic constraints are imposed where each contact is made (the
relabeled start of phase 1 has the stance heel at the origin, the end of phase 1 has both toes on
the ground, the impacts enforce ``J qd+ = 0``), and hold in between through the collocated
acceleration constraint up to the discretization error (reported by the re-simulation).

Inequalities at every point: the admissibility rule of :mod:`walkbmi.hybrid.admissibility`
with the design margins of :meth:`GaitOptions.limits` (normal force, friction ratio, centre of
pressure inside the foot triangle (phase 2) or the toe segment (phase 3), the same
:func:`~walkbmi.hybrid.admissibility.conditions` the simulators check), swing foot above the
ground and ``clearance`` above it mid-swing, stance toes (phase 1) / heel (phase 3) above the
ground, joint and torque limits; guards crossed transversally; both impulses admissible by the
same rule on their post-impact supports (normal impulse, friction ratio, CoP inside the foot for
the toe strike); old stance toes lifting at heel strike. Cost: integrated squared torque (plus a
small acceleration regularization).

Optionally (``between_checks``) the contact and clearance conditions hold at points between the
collocation points as well, with the dynamics solved there: the exact orbit's forces follow the
replayed input between the points, where the points alone do not constrain them.

The polish to an exact orbit moves forces and impulses a little (the collocation's
discretization error, and what happens between the points); :func:`walkbmi.gait.make_gait`
re-solves with the margins it lost added on top, and with ``between_checks``, so that the
polished gait keeps the margins asked for. The margins are parameters of the
built problem (:class:`GaitNLP`), so a re-solve reuses the solver.
"""
from __future__ import annotations

import dataclasses
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from walkbmi.coordinates import IDX, N_Q, N_U
from walkbmi.gait.blas import pinned_blas_threads
from walkbmi.gait.guess import initial_guess
from walkbmi.hybrid.admissibility import SUPPORT, Limits, conditions, wrench_terms
from walkbmi.hybrid.domains import walking_domains
from walkbmi.hybrid.impacts import mirror_matrix
from walkbmi.model.rnea import inverse_dynamics_function

U_SCALE = 100.0  # N m per unit of the scaled input variable


class GaitSolveError(RuntimeError):
    """IPOPT did not find a gait; the message carries its status and the worst constraint.

    Requests that the bounds make infeasible are refused with this error before IPOPT runs.

    Examples
    --------
    >>> from walkbmi.gait import GaitOptions, GaitSolveError, solve_gait
    >>> try:
    ...     solve_gait(model, GaitOptions(speed=-1.0))
    ... except GaitSolveError as exc:
    ...     print(exc)
    speed must be positive, got -1.0
    """


@dataclass
class GaitOptions:
    """Parameters of the gait NLP (SI units, radians).

    Parameters
    ----------
    speed : float
        Average forward speed of the step, step length / step duration (m/s).
    intervals : tuple of 3 int
        Collocation intervals ``N_i`` of phases 1, 2, 3.
    durations_guess : tuple of 3 float
        Phase durations of the built-in initial guess (s).
    duration_bounds : tuple of 3 (float, float)
        Bounds on each phase duration (s).
    step_length_bounds : (float, float)
        Bounds on the step length (m).
    mu : float
        Friction coefficient of the ground (the simulators' physical limit).
    normal_force_fraction : float
        Smallest normal contact force, as a fraction of the weight ``m g``.
    friction_ratio : float
        Largest ``|F_xy| / F_z`` of the contact force and of both impulses (at most ``mu``).
    cop_margin : float
        Centre of pressure this far (m) inside the support: the foot triangle (phase 2 and the
        toe-strike impulse), the toe segment's ends (phase 3).
    clearance : float
        Height of the swing foot's points above the ground mid-swing (m).
    swing_knee_flexion : float
        Smallest flexion of the swing knee mid-swing (rad, at the clearance point; 0: no
        constraint). A person flexes it about 60 degrees; the torque cost alone keeps it near
        straight.
    transversal_speed : float
        The guards are crossed at least this fast (m/s).
    toe_lift_speed : float
        The old stance toes leave the ground at least this fast after heel strike (m/s).
    toe_strike_impulse : float
        Least normal impulse of the toe strike in the NLP (N s; 0: only the design margin on
        every impulse, ``Limits.normal_impulse_Ns``). Not a margin of the ground: it keeps the
        impulse's CoP well conditioned. The polish moves the impulse's moment by about as much
        whatever the impulse, so the CoP moves by that over the normal impulse; asked more CoP
        margin, the NLP otherwise shrinks the impulse towards 0 and the exact orbit loses the
        margin again (see :func:`walkbmi.gait.make_gait`).
    extra_margins : dict
        Added on top of the margins in the NLP only (``normal_force_N``, ``friction_ratio``
        (subtracted), ``cop_margin_m``, ``impulse_friction_ratio`` (subtracted),
        ``impulse_cop_margin_m``, ``separation_mps``):
        what :func:`walkbmi.gait.make_gait` adds when the polish lost some of a margin. By
        default 1 mm on both CoP margins, a reserve for the polish's loss (0.2-0.4 mm measured
        at 0.8 m/s).
    torque_limits : dict
        Joint name (``hip_roll``, ``hip_pitch``, ``knee``, ``ankle``) -> torque bound (N m),
        both legs.
    joint_limits : dict
        Coordinate (``yaw``, ``roll``, ``pitch``) or joint name -> (lower, upper) (rad).
    max_iter : int
        IPOPT iteration limit.
    tol : float
        IPOPT tolerance.
    print_level : int
        IPOPT print level (0: silent).
    regularization : float
        Weight of the squared accelerations added to the integrated squared torques.
    between_checks : int or tuple of 3 int
        Points in each half of every collocation interval (between node and midpoint) where
        the contact and clearance conditions are imposed too, with the dynamics solved there
        (new ``qdd`` and force variables; the state from the collocation polynomials, the input
        from the quadratic the polish replays): 0 checks the collocation points only. A tuple
        gives phases 1, 2, 3 their own (:meth:`between_per_phase`). The exact orbit's forces
        follow the input between the points, and at 0.5 m/s they broke the margins there: a
        friction ratio of 0.76 between points held at 0.485, a CoP margin of 9.4 mm between
        points at 14.4 mm (see :func:`walkbmi.gait.make_gait`).

    Examples
    --------
    >>> from walkbmi.gait import GaitOptions
    >>> opts = GaitOptions(speed=0.9)
    >>> opts.speed, opts.intervals, opts.torque_limits["knee"]
    (0.9, (8, 10, 6), 200.0)
    """

    speed: float = 0.8
    intervals: tuple = (8, 10, 6)  # 4 heel-roll ones lost 0.6-1.6 mm of CoP margin in the polish
    durations_guess: tuple = (0.08, 0.30, 0.17)
    duration_bounds: tuple = ((0.06, 0.20), (0.15, 0.50), (0.10, 0.30))
    step_length_bounds: tuple = (0.40, 0.80)
    mu: float = 0.6
    normal_force_fraction: float = 0.15
    friction_ratio: float = 0.5
    cop_margin: float = 0.015
    clearance: float = 0.02
    swing_knee_flexion: float = 0.0
    transversal_speed: float = 0.01  # m/s: guards are crossed at least this fast
    toe_lift_speed: float = 0.02  # m/s: old stance toes leave the ground after heel strike
    toe_strike_impulse: float = 0.0  # N s: conditions the toe-strike impulse's CoP
    # the polish to an exact orbit costs the CoP margins 0.2-0.4 mm at 0.8 m/s (see make_gait)
    extra_margins: dict = field(default_factory=lambda: {"cop_margin_m": 0.001,
                                                         "impulse_cop_margin_m": 0.001})
    torque_limits: dict = field(default_factory=lambda: {
        "hip_roll": 150.0, "hip_pitch": 200.0, "knee": 200.0, "ankle": 200.0})
    joint_limits: dict = field(default_factory=lambda: {
        "yaw": (-0.4, 0.4), "roll": (-0.4, 0.4), "pitch": (-0.5, 0.5),
        "hip_roll": (-0.5, 0.5), "hip_pitch": (-0.8, 1.2), "knee": (-2.0, 0.0),
        "ankle": (-0.8, 0.6)})
    max_iter: int = 1000
    tol: float = 1e-8
    print_level: int = 0
    regularization: float = 1e-4
    between_checks: int | tuple = 0

    def between_per_phase(self) -> tuple:
        """:attr:`between_checks` of phases 1, 2, 3.

        Returns
        -------
        tuple of 3 int

        Raises
        ------
        ValueError
            If it is neither an int nor three of them, or one is negative.

        Examples
        --------
        >>> from walkbmi.gait import GaitOptions
        >>> GaitOptions(between_checks=1).between_per_phase()
        (1, 1, 1)
        >>> GaitOptions(between_checks=(0, 0, 1)).between_per_phase()
        (0, 0, 1)
        """
        b = self.between_checks
        per = (b,) * 3 if isinstance(b, (int, np.integer)) else (
            tuple(b) if isinstance(b, (tuple, list)) else ())
        if len(per) != 3 or not all(isinstance(n, (int, np.integer)) and n >= 0 for n in per):
            raise ValueError("between_checks must be an int >= 0 or three of them (phases 1, "
                             f"2, 3), got {b!r}")
        return tuple(int(n) for n in per)

    def limits(self, model) -> Limits:
        """The design margins as :class:`walkbmi.hybrid.admissibility.Limits` (without
        ``extra_margins``): what the polished gait must keep.

        Parameters
        ----------
        model : BipedModel
            Its weight scales the normal-force margin.

        Returns
        -------
        walkbmi.hybrid.admissibility.Limits

        Examples
        --------
        >>> from walkbmi.gait import GaitOptions
        >>> lim = GaitOptions().limits(model)
        >>> round(lim.normal_force_N, 1), lim.impulse_cop_margin_m, lim.separation_mps
        (110.4, 0.015, 0.02)
        """
        return Limits.design(model, self.normal_force_fraction, self.cop_margin,
                             self.friction_ratio, self.toe_lift_speed)

    def nlp_limits(self, model) -> Limits:
        """:meth:`limits` with ``extra_margins`` added: what the NLP imposes.

        Parameters
        ----------
        model : BipedModel
            Its weight scales the normal-force margin.

        Returns
        -------
        walkbmi.hybrid.admissibility.Limits

        Raises
        ------
        GaitSolveError
            If ``extra_margins`` names an unknown margin.

        Examples
        --------
        >>> from walkbmi.gait import GaitOptions
        >>> GaitOptions().nlp_limits(model).cop_margin_m  # 1.5 cm and the polish's reserve
        0.016
        """
        lim = self.limits(model)
        extra = self.extra_margins
        unknown = set(extra) - {"normal_force_N", "friction_ratio", "cop_margin_m",
                                "impulse_friction_ratio", "impulse_cop_margin_m",
                                "separation_mps"}
        if unknown:
            raise GaitSolveError(f"unknown extra_margins {sorted(unknown)}")
        return dataclasses.replace(
            lim, normal_force_N=lim.normal_force_N + extra.get("normal_force_N", 0.0),
            friction_ratio=lim.friction_ratio - extra.get("friction_ratio", 0.0),
            cop_margin_m=lim.cop_margin_m + extra.get("cop_margin_m", 0.0),
            impulse_friction_ratio=(lim.impulse_friction_ratio
                                    - extra.get("impulse_friction_ratio", 0.0)),
            impulse_cop_margin_m=(lim.impulse_cop_margin_m
                                  + extra.get("impulse_cop_margin_m", 0.0)),
            separation_mps=lim.separation_mps + extra.get("separation_mps", 0.0))


@dataclass
class GaitSolution:
    """Raw NLP solution: per phase ``t, q, qd, qdd, u, lam`` (points x dim) and impacts.

    Parameters
    ----------
    phases : dict
        Phase -> dict of arrays over the ``2 N_i + 1`` collocation points: ``t`` (step time,
        from 0 at the start of phase 1), ``q``, ``qd``, ``qdd`` (P x 14), ``u`` (P x 8),
        ``lam`` (P x k_i).
    durations : ndarray, shape (3,)
        Phase durations (s).
    impulses : dict
        ``"1->2"`` (6,) and ``"3->1"`` (3,) impact impulses (N s).
    qd_plus_heel_strike : ndarray, shape (14,)
        Velocity right after the swing-heel impact, before the relabeling.
    stats : dict
        IPOPT status, iteration count, timings, histories, largest constraint violation.
    options : GaitOptions
        The options solved for.

    Examples
    --------
    >>> import dataclasses
    >>> from walkbmi.gait import GaitSolution
    >>> [f.name for f in dataclasses.fields(GaitSolution)]
    ['phases', 'durations', 'impulses', 'qd_plus_heel_strike', 'stats', 'options']
    """

    phases: dict
    durations: np.ndarray
    impulses: dict
    qd_plus_heel_strike: np.ndarray
    stats: dict
    options: GaitOptions


def _point_functions(model):
    q = model.q_sx
    pts = {n: ca.Function(f"p_{n}", [q], [model.sx(f"p_{n}")]) for n in
           ("st_h", "st_rt", "st_lt", "sw_h", "sw_rt", "sw_lt")}
    Js = {n: ca.Function(f"J_{n}", [q], [model.sx(f"J_{n}")]) for n in
          ("st_rt", "st_lt", "sw_h")}
    return pts, Js


#: the options a built :class:`GaitNLP` takes as parameters or initial values: a problem of
#: the same structure at another speed (the library's continuation) reuses its solver
PROBLEM_FIELDS = ("speed", "step_length_bounds", "extra_margins", "durations_guess")

#: the NLP's margins (:class:`walkbmi.hybrid.admissibility.Limits` fields) that are parameters
#: of the built problem: :func:`walkbmi.gait.make_gait`'s re-solves with more margin change their
#: values, not the problem, and so reuse the solver IPOPT was built with (10-40 s each)
NLP_MARGINS = ("normal_force_N", "friction_ratio", "cop_margin_m", "normal_impulse_Ns",
               "impulse_friction_ratio", "impulse_cop_margin_m", "separation_mps")


#: IPOPT's linear solver: MUMPS with the approximate minimum fill ordering (``mumps_pivot_order``
#: 2) in place of its automatic choice (7). bench/bench_gait_nlp.py, on the human-like library's
#: warm-started solves at 0.6, 0.9 and 1.0 m/s: 0.75-0.99 of the time per iteration, 53-60
#: iterations against 88-114, 0.80 of the time in all, the same gaits (durations to 2e-7 s). The
#: iteration counts are not always lower: in a first trial at 0.7 m/s it took 194 against 93.
IPOPT_LINEAR_SOLVER = {"linear_solver": "mumps", "mumps_pivot_order": 2}


def _phase_functions(model, domain, ID, opts: GaitOptions):
    """Per-point residual and inequality functions of one phase (scaled variables); the
    inequalities' last input is the contact margins (the first three of :data:`NLP_MARGINS`)."""
    q, qd = model.q_sx, model.qd_sx
    qdd = ca.SX.sym("qdd", N_Q)
    uv = ca.SX.sym("uv", N_U)
    k = domain.n_constraints
    lv = ca.SX.sym("lv", k)
    Mg = model.params.mass_kg * model.params["g"]
    J, dJ = domain.sx_jacobian()
    lam = Mg * lv
    u = U_SCALE * uv
    tau = ID(q, qd, qdd)
    Bu = ca.vertcat(ca.SX.zeros(N_Q - N_U), u)
    residual = ca.vertcat((tau - Bu - J.T @ lam) / Mg, J @ qdd + dJ)
    margins = ca.SX.sym("margins", 3)
    pts = {k: model.sx(f"p_st_{k}")[:2] for k in ("h", "rt", "lt")}
    # the admissibility rule, scaled: forces by m g, the friction cone by (m g)^2
    ineq = [g / (Mg**2 if name == "friction" else Mg)
            for name, g in conditions(SUPPORT[domain.index], lam, pts, margins[0],
                                      margins[1], margins[2])]
    if domain.index == 1:
        ineq += [model.sx("p_st_rt")[2], model.sx("p_st_lt")[2]]
    elif domain.index == 3:
        ineq += [model.sx("p_st_h")[2]]
    ineq += [model.sx(f"p_sw_{p}")[2] for p in ("h", "rt", "lt")]
    cost = ca.sumsqr(uv) + opts.regularization * ca.sumsqr(qdd)
    args = [q, qd, qdd, uv, lv]
    names = ["q", "qd", "qdd", "uv", "lv"]
    return (ca.Function(f"res{domain.index}", args, [residual], names, ["r"]),
            ca.Function(f"ineq{domain.index}", args + [margins], [ca.vertcat(*ineq)],
                        names + ["margins"], ["g"]),
            ca.Function(f"cost{domain.index}", args, [cost], names, ["c"]))


def between_fractions(per_half: int) -> np.ndarray:
    """Where :attr:`GaitOptions.between_checks` puts its points: fractions of a collocation
    interval, ``per_half`` evenly inside each half (node to midpoint, midpoint to node).

    Parameters
    ----------
    per_half : int
        Points in each half.

    Returns
    -------
    ndarray, shape (2 per_half,)

    Examples
    --------
    >>> from walkbmi.gait.nlp import between_fractions
    >>> between_fractions(1)
    array([0.25, 0.75])
    """
    inner = np.arange(1, per_half + 1) / (2 * (per_half + 1))
    return np.concatenate([inner, 0.5 + inner])


def _quadratic_basis(s):
    """The quadratics through node, midpoint and node (s = 0, 1/2, 1) at ``s``, and their
    integrals from 0: the Hermite-Simpson interpolants of the input and the accelerations, and
    of the velocities and positions they integrate to."""
    L = (2 * s**2 - 3 * s + 1, 4 * s - 4 * s**2, 2 * s**2 - s)
    I = (2 * s**3 / 3 - 3 * s**2 / 2 + s, 2 * s**2 - 4 * s**3 / 3, 2 * s**3 / 3 - s**2 / 2)
    return L, I


def _combine(X, basis):
    """``basis`` (of :func:`_quadratic_basis`) applied to the columns node, midpoint, node of
    every interval of ``X`` (d x 2N+1, CasADi or numpy): d x N. Slices without a negative
    stop, which CasADi reads otherwise than numpy."""
    Xn = X[:, 0::2]
    return basis[0] * Xn[:, :-1] + basis[1] * X[:, 1::2] + basis[2] * Xn[:, 1:]


def _between(v, h, fractions):
    """``q, qd, uv`` at ``fractions`` of every interval of a phase's variables ``v`` (columns:
    the intervals at the first fraction, then at the next, ...)."""
    cols = {"q": [], "qd": [], "uv": []}
    for s in fractions:
        L, I = _quadratic_basis(s)
        cols["q"].append(v["q"][:, 0::2][:, :-1] + h * _combine(v["qd"], I))
        cols["qd"].append(v["qd"][:, 0::2][:, :-1] + h * _combine(v["qdd"], I))
        cols["uv"].append(_combine(v["uv"], L))
    return [ca.horzcat(*cols[key]) for key in ("q", "qd", "uv")]


def _between_values(points, fractions):
    """The quadratics through node, midpoint, node of ``points`` (P x d) at ``fractions``, as
    (d x intervals * fractions) in :func:`_between`'s column order."""
    X = np.asarray(points).T
    return np.hstack([_combine(X, _quadratic_basis(s)[0]) for s in fractions])


def _bounds(opts: GaitOptions):
    lo, hi = np.full(N_Q, -np.inf), np.full(N_Q, np.inf)
    for name, (a, b) in opts.joint_limits.items():
        for full in ([name] if name in IDX else [f"st_{name}", f"sw_{name}"]):
            lo[IDX[full]], hi[IDX[full]] = a, b
    ulim = np.array([opts.torque_limits[n.split("_", 1)[1]] for n in
                     [f"{leg}_{j}" for leg in ("st", "sw")
                      for j in ("hip_roll", "hip_pitch", "knee", "ankle")]])
    return lo, hi, ulim / U_SCALE


def solve_gait(model, opts: GaitOptions | None = None, progress=None, guess=None) -> GaitSolution:
    """Solve the multi-domain gait NLP.

    Parameters
    ----------
    model : BipedModel
        The biped.
    opts : GaitOptions, optional
        NLP parameters; the defaults (0.8 m/s) when omitted.
    progress : callable, optional
        Called with (iteration, objective) at every IPOPT iteration.
    guess : GaitSolution, optional
        Warm start (e.g. a gait at a nearby speed); the built-in kinematic guess otherwise.

    Returns
    -------
    GaitSolution
        The collocation solution (periodic up to the discretization error; see
        :func:`walkbmi.gait.make_gait` for the exact orbit).

    Raises
    ------
    GaitSolveError
        If the request is infeasible by its bounds, or IPOPT does not converge (naming its
        status and the most violated constraint group).

    Examples
    --------
    >>> from walkbmi.gait import GaitOptions, solve_gait
    >>> sol = solve_gait(model)  # doctest: +SKIP
    >>> sol.stats["return_status"], sol.durations.round(3)  # doctest: +SKIP
    ('Solve_Succeeded', array([0.129, 0.271, 0.1  ]))

    (skipped: IPOPT takes 30-50 s). A request the bounds cannot meet fails at once:

    >>> solve_gait(model, GaitOptions(speed=3.0))
    Traceback (most recent call last):
    ...
    walkbmi.gait.nlp.GaitSolveError: infeasible request: 3.0 m/s needs a step of 0.93-3.00 m ...
    """
    return GaitNLP(model, opts, guess=guess).solve(progress=progress)


class GaitNLP:
    """The gait NLP, built once and solved for one or more problems of its structure.

    Building the problem and IPOPT's solver (the expanded graph, its exact Hessian) takes
    10-40 s. The margins of :data:`NLP_MARGINS`, the speed and the step-length bounds are
    parameters of the built problem and the initial guess is set per problem
    (:meth:`set_problem`), so a re-solve with more margin (what :func:`walkbmi.gait.make_gait`
    does when the polish lost some) or at another speed on the same mesh (the library's next
    gait, :func:`gait_nlp`) reuses the solver.

    Parameters
    ----------
    model : BipedModel
        The biped.
    opts : GaitOptions, optional
        NLP parameters; the defaults (0.8 m/s) when omitted.
    guess : GaitSolution, optional
        Warm start (e.g. a gait at a nearby speed); the built-in kinematic guess otherwise.

    Raises
    ------
    GaitSolveError
        If the request is infeasible by its bounds.

    Examples
    --------
    >>> from walkbmi.gait import GaitNLP, GaitOptions
    >>> nlp = GaitNLP(model, GaitOptions())
    >>> sol = nlp.solve()  # doctest: +SKIP
    >>> more = nlp.solve({"cop_margin_m": 0.003})  # the same solver, 3 mm more  # doctest: +SKIP

    (skipped: each solve takes 10-50 s).
    """

    def __init__(self, model, opts: GaitOptions | None = None, guess=None):
        opts = opts or GaitOptions()
        _check_request(opts)
        t_setup = time.perf_counter()
        domains = walking_domains(model)
        ID = inverse_dynamics_function(model.params)
        pts, Js = _point_functions(model)
        S = ca.DM(mirror_matrix())
        opti = ca.Opti()
        lo, hi, ulim = _bounds(opts)
        Mg = model.params.mass_kg * model.params["g"]
        margins = opti.parameter(len(NLP_MARGINS))
        speed, step_bounds = opti.parameter(), opti.parameter(2)
        V = {}
        groups = {}  # name -> list of constraint expressions (for the failure report)

        def con(group, expr):
            opti.subject_to(expr)
            groups.setdefault(group, []).append(expr)

        cost = 0
        between = opts.between_per_phase()
        for i in (1, 2, 3):
            N = opts.intervals[i - 1]
            P = 2 * N + 1
            k = domains[i].n_constraints
            v = {"q": opti.variable(N_Q, P), "qd": opti.variable(N_Q, P),
                 "qdd": opti.variable(N_Q, P), "uv": opti.variable(N_U, P),
                 "lv": opti.variable(k, P), "T": opti.variable()}
            V[i] = v
            a, b = opts.duration_bounds[i - 1]
            opti.subject_to(opti.bounded(a, v["T"], b))
            h = v["T"] / N
            for key, dkey in (("q", "qd"), ("qd", "qdd")):
                X, Xd = v[key], v[dkey]
                Xn, Xm, Xdn, Xdm = X[:, 0::2], X[:, 1::2], Xd[:, 0::2], Xd[:, 1::2]
                con(f"collocation {i}", Xm == (Xn[:, :-1] + Xn[:, 1:]) / 2
                    + h / 8 * (Xdn[:, :-1] - Xdn[:, 1:]))
                con(f"collocation {i}", Xn[:, 1:] - Xn[:, :-1]
                    == h / 6 * (Xdn[:, :-1] + 4 * Xdm + Xdn[:, 1:]))
            res, ineq, cst = _phase_functions(model, domains[i], ID, opts)
            args = [v["q"], v["qd"], v["qdd"], v["uv"], v["lv"]]
            con(f"dynamics {i}", res.map(P)(*args) == 0)
            con(f"contact/clearance {i}",
                ca.vec(ineq.map(P)(*args, ca.repmat(margins[:3], 1, P))) >= 0)
            if between[i - 1]:
                fr = between_fractions(between[i - 1])
                E = N * len(fr)
                # the points' own variables, tied to the polynomials by linear constraints:
                # the nonlinear conditions then see one point each, and the Lagrangian's
                # Hessian stays as sparse as at the collocation points (with the polynomials
                # inside them a coarse-mesh solve took 29.9 s, against 13.9 s; 5.6 s without
                # the points between)
                bv = {key: opti.variable(n, E) for key, n in
                      (("q", N_Q), ("qd", N_Q), ("uv", N_U), ("qdd", N_Q), ("lv", k))}
                for key, poly in zip(("q", "qd", "uv"), _between(v, h, fr)):
                    con(f"collocation {i} between points", bv[key] == poly)
                v["between"] = bv
                bargs = [bv[key] for key in ("q", "qd", "qdd", "uv", "lv")]
                con(f"dynamics {i} between points", res.map(E)(*bargs) == 0)
                con(f"contact/clearance {i} between points",
                    ca.vec(ineq.map(E)(*bargs, ca.repmat(margins[:3], 1, E))) >= 0)
            for j in range(N_Q):
                if np.isfinite(lo[j]):
                    opti.subject_to(opti.bounded(lo[j], v["q"][j, :], hi[j]))
            for j in range(N_U):
                opti.subject_to(opti.bounded(-ulim[j], v["uv"][j, :], ulim[j]))
            c = cst.map(P)(*args)
            w = np.ones(P)
            w[1::2] = 4
            w[2:-1:2] = 2
            cost = cost + h / 6 * ca.dot(ca.DM(w), c.T)
        q1, q2, q3 = V[1]["q"], V[2]["q"], V[3]["q"]
        # 1 -> 2: toes touch down (foot flat), impact stops the whole foot
        qa = q1[:, -1]
        con("toe strike", pts["st_rt"](qa)[2] == 0)
        con("toe strike", pts["st_lt"](qa)[2] == 0)
        toe_vz = (Js["st_rt"](qa)[2, :] + Js["st_lt"](qa)[2, :]) @ V[1]["qd"][:, -1] / 2
        con("transversality", toe_vz <= -opts.transversal_speed)
        con("continuity", q2[:, 0] == qa)
        lam12 = opti.variable(6)
        J2 = ca.Function("J2", [model.q_sx], [domains[2].sx_jacobian()[0]])(qa)
        Dq = ca.Function("D", [model.q_sx], [model.sx("D")])
        con("impact 1->2", Dq(qa) @ (V[2]["qd"][:, 0] - V[1]["qd"][:, -1]) / Mg == J2.T @ lam12)
        con("impact 1->2", J2 @ V[2]["qd"][:, 0] == 0)
        foot_a = {k: pts[f"st_{k}"](qa)[:2] for k in ("h", "rt", "lt")}
        for name, g in conditions("foot", lam12, foot_a, margins[3] / Mg,
                                  margins[4], margins[5]):
            con(f"toe-strike impulse {name}", g >= 0)
        if opts.toe_strike_impulse > 0:
            con("toe-strike impulse floor",
                wrench_terms("foot", lam12, foot_a)[0] >= opts.toe_strike_impulse / Mg)
        # 2 -> 3: identity
        con("continuity", q3[:, 0] == q2[:, -1])
        con("continuity", V[3]["qd"][:, 0] == V[2]["qd"][:, -1])
        # 3 -> 1: swing heel strike, impact, relabel
        qb = q3[:, -1]
        con("heel strike", pts["sw_h"](qb)[2] == 0)
        con("transversality", Js["sw_h"](qb)[2, :] @ V[3]["qd"][:, -1] <= -opts.transversal_speed)
        qdp = opti.variable(N_Q)
        lam31 = opti.variable(3)
        Jb = Js["sw_h"](qb)
        con("impact 3->1", Dq(qb) @ (qdp - V[3]["qd"][:, -1]) / Mg == Jb.T @ lam31)
        con("impact 3->1", Jb @ qdp == 0)
        for name, g in conditions("point", lam31, {}, margins[3] / Mg,
                                  margins[4], margins[5]):
            con(f"heel-strike impulse {name}", g >= 0)
        con("impact 3->1", Js["st_rt"](qb)[2, :] @ qdp >= margins[6])
        con("impact 3->1", Js["st_lt"](qb)[2, :] @ qdp >= margins[6])
        Sq = S @ qb
        con("periodicity", q1[2:, 0] == Sq[2:])
        con("periodicity", pts["st_h"](q1[:, 0])[:2] == 0)
        con("periodicity", V[1]["qd"][:, 0] == S @ qdp)
        # speed and clearance
        T_step = V[1]["T"] + V[2]["T"] + V[3]["T"]
        step_length = pts["sw_h"](qb)[1]
        con("speed", step_length == speed * T_step)
        con("speed", opti.bounded(step_bounds[0], step_length, step_bounds[1]))
        mid = q2[:, q2.shape[1] // 2]
        for p in ("h", "rt", "lt"):
            con("clearance", pts[f"sw_{p}"](mid)[2] >= opts.clearance)
        if opts.swing_knee_flexion > 0:  # the knee angle is negative in flexion
            con("swing-knee flexion", mid[IDX["sw_knee"]] <= -opts.swing_knee_flexion)
        opti.minimize(cost)
        nodes = {i: 2 * opts.intervals[i - 1] + 1 for i in (1, 2, 3)}

        def callback(it):
            if self._first_iteration is None:  # CasADi builds the solver in the first solve
                self._first_iteration = time.perf_counter()
            if self._progress is not None:
                self._progress(it, float(opti.debug.value(cost)))
            if self._max_iter is not None and it >= self._max_iter:
                # IPOPT's own max_iter is fixed when its solver is built; an exception in the
                # callback stops it ("User_Requested_Stop"; CasADi prints a warning) and keeps the
                # built solver
                raise _IterationCap(it)

        opti.callback(callback)
        opti.solver("ipopt", {"print_time": False, "expand": True},
                    {"max_iter": opts.max_iter, "tol": opts.tol,
                     "print_level": opts.print_level, "sb": "yes", "mu_strategy": "adaptive",
                     **IPOPT_LINEAR_SOLVER})
        self.model, self.opti, self.V, self.groups = model, opti, V, groups
        self._cost, self._margins, self._nodes, self._Mg = cost, margins, nodes, Mg
        self._speed, self._step_bounds = speed, step_bounds
        self._domains, self._ID, self._S = domains, ID, S
        self._impulses, self._qdp = (lam12, lam31), qdp
        self._structure = self.structure(opts)
        self._progress = self._first_iteration = self._max_iter = None
        self.set_problem(opts, guess)
        self.setup_seconds = time.perf_counter() - t_setup

    @staticmethod
    def structure(opts: GaitOptions) -> str:
        """What of ``opts`` the built problem holds fixed: all but :data:`PROBLEM_FIELDS`.

        Parameters
        ----------
        opts : GaitOptions
            Gait NLP options.

        Returns
        -------
        str
            Equal for two options exactly when one built NLP serves both.

        Examples
        --------
        >>> import dataclasses
        >>> from walkbmi.gait import GaitNLP, GaitOptions
        >>> a = GaitOptions(speed=0.8)
        >>> GaitNLP.structure(a) == GaitNLP.structure(dataclasses.replace(a, speed=1.1))
        True
        >>> GaitNLP.structure(a) == GaitNLP.structure(dataclasses.replace(a, clearance=0.05))
        False
        """
        fields = dataclasses.asdict(opts)
        fields["between_checks"] = opts.between_per_phase()  # 1 builds what (1, 1, 1) does
        return repr(sorted((k, v) for k, v in fields.items() if k not in PROBLEM_FIELDS))

    def set_problem(self, opts: GaitOptions, guess=None) -> None:
        """Point the built NLP at ``opts`` (of the same :meth:`structure`) and ``guess``.

        Parameters
        ----------
        opts : GaitOptions
            May differ from the built options in :data:`PROBLEM_FIELDS` only.
        guess : GaitSolution, optional
            The initial guess (the built-in kinematic guess for ``opts`` otherwise).

        Raises
        ------
        GaitSolveError
            If the request is infeasible by its bounds.
        ValueError
            If ``opts`` differ in a field the built problem holds fixed.

        Examples
        --------
        >>> import dataclasses
        >>> from walkbmi.gait import GaitNLP, GaitOptions
        >>> nlp = GaitNLP(model, GaitOptions())
        >>> nlp.set_problem(dataclasses.replace(nlp.opts, speed=1.0))
        >>> nlp.opts.speed
        1.0
        >>> nlp.set_problem(dataclasses.replace(nlp.opts, clearance=0.05))
        Traceback (most recent call last):
        ...
        ValueError: these gait options need another NLP: ...
        """
        if self.structure(opts) != self._structure:
            raise ValueError("these gait options need another NLP: they differ from the built "
                             f"one in more than {', '.join(PROBLEM_FIELDS)}")
        _check_request(opts)
        opti, V, nodes, Mg = self.opti, self.V, self._nodes, self._Mg
        if guess is None:
            g = initial_guess(self.model, self._domains, nodes, opts.durations_guess, self._ID)
            durations = opts.durations_guess
        else:
            g, durations = guess.phases, guess.durations
        between = opts.between_per_phase()
        for i in (1, 2, 3):
            gi = g[i]
            for key in ("q", "qd", "qdd"):
                opti.set_initial(V[i][key], _resample(gi[key], nodes[i]).T)
            opti.set_initial(V[i]["uv"], _resample(gi["u"], nodes[i]).T / U_SCALE)
            opti.set_initial(V[i]["lv"], _resample(gi["lam"], nodes[i]).T / Mg)
            opti.set_initial(V[i]["T"], durations[i - 1])
            if "between" in V[i]:  # the quadratics through the guess's points
                fr = between_fractions(between[i - 1])
                for key, gkey, scale in (("q", "q", 1.0), ("qd", "qd", 1.0), ("qdd", "qdd", 1.0),
                                         ("uv", "u", U_SCALE), ("lv", "lam", Mg)):
                    opti.set_initial(V[i]["between"][key], _between_values(
                        _resample(gi[gkey], nodes[i]), fr) / scale)
        opti.set_initial(self._qdp, g[1]["qd"][0] @ np.asarray(self._S))
        opti.set_value(self._speed, opts.speed)
        opti.set_value(self._step_bounds, list(opts.step_length_bounds))
        self.opts = opts

    def solve(self, extra_margins: dict | None = None, progress=None,
              max_iter: int | None = None) -> GaitSolution:
        """Solve with ``extra_margins`` (default: the options'; see
        :attr:`GaitOptions.extra_margins`) from the initial guess.

        Parameters
        ----------
        extra_margins : dict, optional
            Replaces the options' extra margins for this solve.
        progress : callable, optional
            Called with (iteration, objective) at every IPOPT iteration.
        max_iter : int, optional
            Stop this solve after so many IPOPT iterations (below the options' ``max_iter``,
            which the built solver holds); :func:`walkbmi.gait.make_gait`'s margin re-solves
            use it.

        Returns
        -------
        GaitSolution
            Its ``options`` are the built options with these extra margins.

        Raises
        ------
        GaitSolveError
            If an extra margin is unknown, or IPOPT does not converge (naming its status and
            the most violated constraint group).

        Examples
        --------
        >>> from walkbmi.gait import GaitNLP, GaitOptions
        >>> GaitNLP(model, GaitOptions()).solve({"cop_margins": 0.01})
        Traceback (most recent call last):
        ...
        walkbmi.gait.nlp.GaitSolveError: unknown extra_margins ['cop_margins']
        """
        opts = (self.opts if extra_margins is None
                else dataclasses.replace(self.opts, extra_margins=dict(extra_margins)))
        lim = opts.nlp_limits(self.model)
        opti, V, groups, Mg, nodes = self.opti, self.V, self.groups, self._Mg, self._nodes
        lam12, lam31 = self._impulses
        qdp = self._qdp
        opti.set_value(self._margins, [getattr(lim, name) for name in NLP_MARGINS])
        self._progress, built = progress, self._first_iteration is not None
        self._max_iter = max_iter
        t_start = t_solve = time.perf_counter()
        try:
            with pinned_blas_threads():  # the same gait on any machine, Dask worker or not
                sol = opti.solve()
            ok = True
        except RuntimeError:
            sol, ok = opti.debug, False
        t_solve = time.perf_counter() - t_solve
        stats = dict(opti.stats())
        status = stats.get("return_status", "unknown")
        if not ok:
            worst = _worst_group(opti.debug, groups)
            if max_iter is not None and status == "User_Requested_Stop":
                status = f"stopped by the per-solve limit of {max_iter} iterations"
            raise GaitSolveError(f"IPOPT did not find a gait at {opts.speed} m/s: status "
                                 f"{status!r} after {stats.get('iter_count')} iterations; "
                                 f"largest violation in constraint group {worst[0]!r} "
                                 f"({worst[1]:.3e})")
        phases = {}
        t0 = 0.0
        for i in (1, 2, 3):
            T = float(sol.value(V[i]["T"]))
            P = nodes[i]
            phases[i] = {"t": t0 + np.linspace(0, T, P),
                         "q": np.atleast_2d(sol.value(V[i]["q"])).T,
                         "qd": np.atleast_2d(sol.value(V[i]["qd"])).T,
                         "qdd": np.atleast_2d(sol.value(V[i]["qdd"])).T,
                         "u": np.atleast_2d(sol.value(V[i]["uv"])).T * U_SCALE,
                         "lam": np.atleast_2d(sol.value(V[i]["lv"])).T.reshape(P, -1) * Mg}
            t0 += T
        it = stats.get("iterations", {})
        info = {"return_status": status, "iter_count": int(stats.get("iter_count", 0)),
                "solve_seconds": (time.perf_counter() - t_start
                                  + (0.0 if built else self.setup_seconds)),
                "t_wall_nlp_f": _t(stats, "nlp_f"), "t_wall_nlp_g": _t(stats, "nlp_g"),
                "t_wall_nlp_grad_f": _t(stats, "nlp_grad_f"),
                "t_wall_nlp_jac_g": _t(stats, "nlp_jac_g"),
                "t_wall_nlp_hess_l": _t(stats, "nlp_hess_l"),
                "ipopt_seconds": t_solve, "setup_seconds": self.setup_seconds,
                "solver_construction_seconds": (0.0 if built or self._first_iteration is None
                                                else self._first_iteration - t_start),
                "solver_reused": built,
                "history_obj": list(map(float, it.get("obj", []))),
                "history_inf_pr": list(map(float, it.get("inf_pr", []))),
                "history_inf_du": list(map(float, it.get("inf_du", []))),
                "max_constraint_violation": _max_violation(sol, groups),
                "min_inequality_slack": _inequality_slacks(sol, groups)}
        return GaitSolution(phases, np.array([phases[i]["t"][-1] - phases[i]["t"][0]
                                              for i in (1, 2, 3)]),
                            {"1->2": np.asarray(sol.value(lam12)) * Mg,
                             "3->1": np.asarray(sol.value(lam31)) * Mg},
                            np.asarray(sol.value(qdp)), info, opts)


class _IterationCap(Exception):
    """Raised in IPOPT's iteration callback to end a solve at :meth:`GaitNLP.solve`'s
    ``max_iter``."""


_BUILT = threading.local()  # per thread: a built NLP and its solver are not thread-safe

#: the built NLPs :func:`gait_nlp` keeps per thread: the plain one and the one with the points
#: between (a human-like library speed whose margins were lost inside a phase uses both, and its
#: neighbour both again; rebuilding them took 15-24 s and 32-54 s each time)
KEPT_NLPS = 2


def gait_nlp(model, opts: GaitOptions, guess=None) -> GaitNLP:
    """The gait NLP for ``opts`` and ``guess``: one this thread built when it has the same
    model and :meth:`GaitNLP.structure` (the library's next speed, the margin re-solves), a new
    one otherwise.

    :data:`KEPT_NLPS` are kept, the least recently used dropped first: a library speed whose
    margin re-solve checks the conditions between the collocation points
    (:attr:`GaitOptions.between_checks`) uses two structures, and the next speed both again.
    A built NLP holds IPOPT's solver and its expanded Hessian, 0.6 GB on the default mesh
    (:func:`release_gait_nlp` frees them). A solve on a kept NLP gives the gait a new one would
    (the same problem, the same initial guess).

    Parameters
    ----------
    model : BipedModel
        The biped.
    opts : GaitOptions
        NLP parameters.
    guess : GaitSolution, optional
        Warm start; the built-in kinematic guess otherwise.

    Returns
    -------
    GaitNLP

    Raises
    ------
    GaitSolveError
        If the request is infeasible by its bounds.

    Examples
    --------
    >>> from walkbmi.gait import GaitOptions
    >>> from walkbmi.gait.nlp import gait_nlp
    >>> a = gait_nlp(model, GaitOptions(speed=0.8))
    >>> b = gait_nlp(model, GaitOptions(speed=0.9))
    >>> a is b, b.opts.speed
    (True, 0.9)
    """
    key = (model.hash, GaitNLP.structure(opts))
    kept = _kept()
    if key in kept:
        kept.move_to_end(key)
        kept[key].set_problem(opts, guess)
        return kept[key]
    while len(kept) >= KEPT_NLPS:  # free the least recently used before building
        kept.popitem(last=False)
    kept[key] = GaitNLP(model, opts, guess=guess)
    return kept[key]


def _kept() -> OrderedDict:
    """This thread's built NLPs by (model hash, structure), least recently used first."""
    if not hasattr(_BUILT, "nlps"):
        _BUILT.nlps = OrderedDict()
    return _BUILT.nlps


def release_gait_nlp() -> None:
    """Drop this thread's kept gait NLPs (:func:`gait_nlp`) and the memory their solvers hold.

    Examples
    --------
    >>> from walkbmi.gait import GaitOptions
    >>> from walkbmi.gait.nlp import gait_nlp, release_gait_nlp
    >>> a = gait_nlp(model, GaitOptions())
    >>> release_gait_nlp()
    >>> gait_nlp(model, GaitOptions()) is a
    False
    """
    _kept().clear()


def _check_request(opts: GaitOptions) -> None:
    """Refuse requests that the bounds make infeasible before IPOPT spends minutes on them."""
    if not opts.speed > 0:
        raise GaitSolveError(f"speed must be positive, got {opts.speed}")
    opts.between_per_phase()  # a malformed between_checks names itself before the build
    if not 0 < opts.friction_ratio <= opts.mu:
        raise GaitSolveError(f"friction_ratio must be in (0, mu = {opts.mu}], got "
                             f"{opts.friction_ratio}")
    for name in ("normal_force_fraction", "cop_margin", "clearance", "toe_lift_speed",
                 "swing_knee_flexion", "toe_strike_impulse"):
        value = getattr(opts, name)
        if not (np.isfinite(value) and value >= 0):
            raise GaitSolveError(f"{name} must be finite and >= 0, got {value}")
    t_min = sum(b[0] for b in opts.duration_bounds)
    t_max = sum(b[1] for b in opts.duration_bounds)
    lo, hi = opts.step_length_bounds
    if opts.speed * t_min > hi or opts.speed * t_max < lo:
        raise GaitSolveError(
            f"infeasible request: {opts.speed} m/s needs a step of {opts.speed * t_min:.2f}-"
            f"{opts.speed * t_max:.2f} m within the step duration bounds {t_min:.2f}-"
            f"{t_max:.2f} s, but step_length_bounds are {lo}-{hi} m")


def _t(stats, name):
    return float(stats.get(f"t_wall_{name}", np.nan))


def _resample(arr, n):
    arr = np.asarray(arr)
    if arr.shape[0] == n:
        return arr
    s_old = np.linspace(0, 1, arr.shape[0])
    s_new = np.linspace(0, 1, n)
    return np.array([np.interp(s_new, s_old, arr[:, j]) for j in range(arr.shape[1])]).T


def _inequality_slacks(sol, groups) -> dict:
    """Group -> least slack of its inequalities at the solution (scaled units; >= 0 holds):
    the margins as the NLP sees them at every collocation point."""
    out = {}
    for name, exprs in groups.items():
        slacks = []
        for e in exprs:
            if not e.is_op(ca.OP_LE):
                continue
            try:
                slacks.append(np.min(np.atleast_1d(sol.value(e.dep(1) - e.dep(0)))))
            except Exception:  # noqa: BLE001 - a double bound (lo <= x <= hi) is reported
                continue       # by the bounds check, not here
        if slacks:
            out[name] = float(min(slacks))
    return out


def _max_violation(sol, groups) -> float:
    return max(_worst_group(sol, groups)[1], 0.0)


def _worst_group(sol, groups):
    """(group name, largest violation) over all constraint groups at the current iterate."""
    worst = ("none", 0.0)
    for name, exprs in groups.items():
        for e in exprs:
            try:
                g = np.atleast_1d(sol.value(e.dep(0) - e.dep(1) if e.is_op(ca.OP_EQ) else e))
            except Exception:  # noqa: BLE001 - a diagnostic must never mask the real error
                continue
            if e.is_op(ca.OP_EQ):
                viol = float(np.max(np.abs(g))) if g.size else 0.0
            else:  # a <= b stored as a - b <= 0 (OP_LE) with deps
                lhs = np.atleast_1d(sol.value(e.dep(0)))
                rhs = np.atleast_1d(sol.value(e.dep(1)))
                viol = float(np.max(np.maximum(lhs - rhs, 0))) if lhs.size else 0.0
            if viol > worst[1]:
                worst = (name, viol)
    return worst
