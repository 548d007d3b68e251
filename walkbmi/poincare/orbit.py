"""The invariant periodic orbit O of the closed-loop hybrid system (Assumptions 1 and 3).

1. Sample the gait's exact open-loop orbit densely on Chebyshev points of every collocation
   interval and fit q_d,i(theta), theta_dot*(theta) and u_A*(theta) (:mod:`desired`).
2. Polish: Newton on the fixed point of the closed-loop Poincare map P(., xi0) in section
   coordinates; the orbit found differs from the gait by the gait's own periodicity error
   (~1e-5) in the unactuated coordinates.
3. Re-sample that closed-loop orbit and re-fit the desired evolution, so that q = q_d(theta)
   holds on it in all 14 coordinates; polish again. Then the orbit is an integral curve of
   f_cl(., xi) for every xi (Assumption 3), which :func:`invariance_error` measures.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from walkbmi.control.desired import DesiredEvolution, fit_desired
from walkbmi.control.params import ANKLE_INPUT, xi0
from walkbmi.control.phasing import THETA_INDEX
from walkbmi.control.virtual import ClosedLoop, GainSettings
from walkbmi.coordinates import N_Q
from walkbmi.gait.polish import FLOOR_RATIO
from walkbmi.hybrid.simulator import MissedGuardError
from walkbmi.io import write_npz
from walkbmi.poincare import section
from walkbmi.poincare.map import poincare_map

SAMPLES_PER_INTERVAL = 24


class OrbitError(RuntimeError):
    """The closed-loop fixed point could not be found, or an orbit file cannot be used.

    Examples
    --------
    >>> from walkbmi.control import default_xi_path
    >>> from walkbmi.hybrid import HybridModel
    >>> from walkbmi.poincare import OrbitError, load_orbit
    >>> try:
    ...     load_orbit(default_xi_path(), HybridModel(model))
    ... except OrbitError as exc:
    ...     print(exc)
    /.../xi_star_default.npz is not a walkbmi orbit file
    """


@dataclass
class Orbit:
    """The invariant orbit: fixed point, phase durations, desired evolution and closed loop.

    Parameters
    ----------
    x_star : ndarray, shape (28,)
        The fixed point of the closed-loop Poincare map: the state just before toe strike,
        on the section S_{1->2}.
    durations : dict
        Phase (1, 2, 3) -> its duration on the orbit, in s.
    desired : walkbmi.control.DesiredEvolution
        The desired evolution fitted on the orbit (``q = q_d(theta)`` holds on it).
    closed_loop : walkbmi.control.virtual.ClosedLoop
        The closed loop built on ``desired``, for any xi.
    info : dict, optional
        Provenance (Newton histories, seconds, ...).

    Examples
    --------
    >>> from walkbmi.hybrid import HybridModel
    >>> from walkbmi.poincare import default_orbit_path, load_orbit
    >>> orbit = load_orbit(default_orbit_path(), HybridModel(model))
    >>> orbit.x_star.shape, {i: round(T, 3) for i, T in sorted(orbit.durations.items())}
    ((28,), {1: 0.129, 2: 0.271, 3: 0.1})
    """

    x_star: np.ndarray
    durations: dict
    desired: DesiredEvolution
    closed_loop: ClosedLoop
    info: dict = field(default_factory=dict)


def _chebyshev_times(t_nodes, n=SAMPLES_PER_INTERVAL):
    out = []
    k = np.arange(n)
    for a, b in zip(t_nodes[:-1], t_nodes[1:]):
        out.append((a + b) / 2 - (b - a) / 2 * np.cos(np.pi * (k + 0.5) / n))
    return np.concatenate(out)


def sample_orbit(sols, t_nodes, inputs) -> tuple[dict, dict]:
    """Samples (theta, q, theta_rate, u) per phase and the theta breakpoints, from dense
    solutions ``sols[i]`` and the interval boundaries ``t_nodes[i]`` (phase time).
    ``inputs[i](t, x)`` gives the input along the orbit."""
    samples, breaks = {}, {}
    for i in (1, 2, 3):
        ts = _chebyshev_times(t_nodes[i])
        X = sols[i].sol(ts).T
        samples[i] = {"theta": X[:, THETA_INDEX], "q": X[:, :N_Q],
                      "theta_rate": X[:, N_Q + THETA_INDEX],
                      "u": np.array([inputs[i](t, x) for t, x in zip(ts, X)])}
        breaks[i] = sols[i].sol(t_nodes[i])[THETA_INDEX]
    return samples, breaks


def desired_from_gait(hybrid, gait) -> tuple[DesiredEvolution, dict]:
    """Fit the desired evolution on the gait's exact open-loop orbit."""
    from walkbmi.gait.polish import phase_flow

    fns = gait.input_functions()
    sols, t_nodes = {}, {}
    for i in (1, 2, 3):
        x0 = np.concatenate([gait.phases[i]["q"][0], gait.phases[i]["qd"][0]])
        T = gait.durations[i - 1]
        _, te, sol = phase_flow(hybrid, i, x0, fns[i], duration=T, dense=True)
        tn = gait.inputs[i]["t"][0::2].copy()
        tn[-1] = te
        sols[i], t_nodes[i] = sol, tn
    samples, breaks = sample_orbit(sols, t_nodes, {i: (lambda t, x, f=fns[i]: f(t))
                                                   for i in (1, 2, 3)})
    return fit_desired(samples, breaks, ANKLE_INPUT), t_nodes


def fd_section_jacobian(cl, x, xi, h=1e-4, rtol=1e-12, directions=None, step_map=None):
    """Central finite differences of P in section coordinates: the Jacobian's reference.

    The variational Jacobian (:mod:`walkbmi.poincare.variational`) is tested against it, and
    :func:`fixed_point` falls back to it.

    Parameters
    ----------
    cl : walkbmi.control.virtual.ClosedLoop
        The closed loop.
    x : ndarray, shape (28,)
        A state on the section S_{1->2}.
    xi : ndarray, shape (275,)
        Controller parameters.
    h : float
        Step along each direction (in section coordinates).
    rtol : float
        Relative tolerance of the integrations of the map.
    directions : ndarray, shape (21, k), optional
        Differentiate along these columns only: ``dP/dz @ directions`` (two evaluations of
        the map per column). Default: the 21 coordinates, the whole Jacobian.
    step_map : callable, optional
        ``step_map(x) -> P(x, xi)`` (28-state to 28-state) in place of
        DOP853's at ``rtol`` (:func:`section_step_map`, which gives the rollout's too).

    Returns
    -------
    ndarray, shape (21, 21) or (21, k)
        ``dP/dz`` in section coordinates (:mod:`walkbmi.poincare.section`), or its product
        with ``directions``.

    Raises
    ------
    ValueError
        If ``directions`` is not a (21, k) array.

    Examples
    --------
    42 evaluations of the map (about 30 s):

    >>> from walkbmi.control import xi0
    >>> A = fd_section_jacobian(orbit.closed_loop, orbit.x_star, xi0())   # doctest: +SKIP
    >>> round(float(np.abs(np.linalg.eigvals(A)).max()), 4)                # doctest: +SKIP
    1.0005

    Along one direction, two evaluations:

    >>> from walkbmi.poincare import fd_section_jacobian
    >>> v = np.ones((21, 1)) / np.sqrt(21)
    >>> Av = fd_section_jacobian(orbit.closed_loop, orbit.x_star, xi0(), directions=v)
    >>> Av.shape
    (21, 1)
    """
    z = section.to_coordinates(x)
    ankle = x[section.ELIMINATED]
    V = np.eye(section.DIM) if directions is None else np.asarray(directions, dtype=float)
    if V.ndim != 2 or V.shape[0] != section.DIM:
        raise ValueError(f"directions must be a ({section.DIM}, k) array, got shape {V.shape}")
    if step_map is None:
        step_map = section_step_map(cl, xi, "dop853", rtol)
    cols = []
    for e in V.T * h:
        xp = section.from_coordinates(cl.model, z + e, ankle)
        xm = section.from_coordinates(cl.model, z - e, ankle)
        cols.append((section.to_coordinates(step_map(xp))
                     - section.to_coordinates(step_map(xm))) / (2 * h))
    return np.array(cols).T


#: step of :func:`fd_check`'s Richardson-extrapolated central differences
FD_CHECK_STEP = 1e-3


def richardson_section_jacobian(cl, x, xi, h=FD_CHECK_STEP, rtol=1e-12, directions=None,
                                step_map=None):
    """``(4 D(h) - D(2h)) / 3`` of the central differences ``D`` of
    :func:`fd_section_jacobian`: the ``h^2`` term removed, so ``h`` can be large next to the
    map's integration noise (twice the map evaluations).

    Parameters
    ----------
    cl : walkbmi.control.virtual.ClosedLoop
        The closed loop.
    x : ndarray, shape (28,)
        A state on the section.
    xi : ndarray, shape (275,)
        Controller parameters.
    h : float
        The smaller of the two steps.
    rtol : float
        Tolerance of the map's integration.
    directions : ndarray, shape (21, k), optional
        Directions in section coordinates (default: the 21 coordinates).
    step_map : callable, optional
        The map ``x -> P(x, xi)`` (:func:`fd_section_jacobian`).

    Returns
    -------
    ndarray, shape (21, k)

    Examples
    --------
    >>> from walkbmi.control import xi0
    >>> from walkbmi.poincare import richardson_section_jacobian
    >>> v = np.ones((21, 1)) / np.sqrt(21)
    >>> richardson_section_jacobian(orbit.closed_loop, orbit.x_star, xi0(), directions=v).shape
    (21, 1)
    """
    kw = {"rtol": rtol, "directions": directions, "step_map": step_map}
    return (4 * fd_section_jacobian(cl, x, xi, h=h, **kw)
            - fd_section_jacobian(cl, x, xi, h=2 * h, **kw)) / 3


def fd_check(cl, x, xi, A, directions: int = 4, seed: int = 0) -> dict:
    """Check a Jacobian of P against finite differences along random directions.

    ``A v`` against the finite difference along ``v`` for ``directions`` random unit vectors
    (seeded): an error in any entry of ``A`` shows in almost every direction, at four
    evaluations of the map per direction instead of 84 for the whole matrix.

    The reference is Richardson-extrapolated (:func:`richardson_section_jacobian` at
    ``h`` = :data:`FD_CHECK_STEP`): the ``h^2`` term goes, so ``h`` can be large next to the
    map's integration noise. The plain central difference at ``h = 1e-4`` is at
    that noise: on a design's fresh 0.8 m/s orbit one map at rtol 1e-12 moved by 7e-8 when
    integrated at 1e-13, and its direction disagreed with ``A`` by 8.5e-5 where ``h`` = 0.9e-4
    and 1.1e-4 gave 3e-6 and 4e-6. The extrapolated difference at 1e-3 agreed to 1.8e-6-2.5e-6
    on that orbit and on the one before it (two seeds each).

    The map is the compiled rollout's (:func:`rollout_step`), an integrator independent of the
    variational equations: on the packaged orbit at four directions it agreed with ``A`` to
    1.3e-6 in 1.0 s where DOP853 at rtol 1e-12 agreed to 1.5e-6 in 7.5 s. The rollout checks
    falls, the plain map does not: when a perturbed walk falls (an unstable orbit, ``2 h``
    off), the check takes DOP853's map instead and says so (``integrator``).

    Parameters
    ----------
    cl : walkbmi.control.virtual.ClosedLoop
        The closed loop.
    x : ndarray, shape (28,)
        The state on the section where ``A`` was taken.
    xi : ndarray, shape (275,)
        Controller parameters.
    A : ndarray, shape (21, 21)
        The Jacobian to check (section coordinates).
    directions : int
        Random directions; 0: the 21 coordinates (the whole matrix).
    seed : int
        Seed of the directions.

    Returns
    -------
    dict
        ``relative_error`` (``||A V - FD|| / ||FD||``, Frobenius), ``directions`` (21 for the
        whole matrix), ``seed``, ``seconds`` and ``integrator`` (``"rollout"``, or
        ``"dop853"`` with the rollout's walk that ended in ``fallback``).

    Raises
    ------
    ValueError
        If ``directions`` is negative or ``A`` is not 21 x 21.

    Examples
    --------
    >>> from walkbmi.control import xi0
    >>> from walkbmi.poincare import PoincareJacobian, fd_check
    >>> A = PoincareJacobian.from_orbit(orbit).jacobian(xi0())
    >>> check = fd_check(orbit.closed_loop, orbit.x_star, xi0(), A, directions=1)
    >>> check["relative_error"] < 1e-5, check["directions"]
    (True, 1)
    """
    A = np.asarray(A, dtype=float)
    if A.shape != (section.DIM, section.DIM):
        raise ValueError(f"A must be {section.DIM} x {section.DIM}, got shape {A.shape}")
    if int(directions) != directions or directions < 0:
        raise ValueError(f"directions must be an integer >= 0, got {directions!r}")
    t0 = time.perf_counter()
    if directions == 0:
        V = np.eye(section.DIM)
    else:
        V = np.random.default_rng(seed).normal(size=(section.DIM, int(directions)))
        V /= np.linalg.norm(V, axis=0)
    out = {"integrator": "rollout"}
    try:
        fd = richardson_section_jacobian(cl, x, xi, directions=V,
                                         step_map=section_step_map(cl, xi))
    except OrbitError as exc:  # a perturbed walk fell: the map that does not check falls
        fd = richardson_section_jacobian(cl, x, xi, directions=V)
        out = {"integrator": "dop853", "fallback": str(exc)}
    return {"relative_error": float(np.linalg.norm(A @ V - fd) / np.linalg.norm(fd)),
            "directions": int(V.shape[1]), "seed": int(seed),
            "seconds": time.perf_counter() - t0, **out}


#: halvings of a Newton step of :func:`fixed_point` that does not lower the residual
HALVINGS = 2


def fixed_point(cl, x_guess, xi, jacobian=None, tol=1e-7, target=1e-10, max_iter=6,
                log=None, keep_closed_guess: bool = False, chord: bool = True,
                integrator: str = "rollout"):
    """Newton on P(x, xi) = x in section coordinates.

    Iterates towards ``target`` until the residual stops decreasing and accepts the best
    iterate if it is below ``tol``. The map is the compiled rollout's (:func:`rollout_step`, a
    fixed-step method: the same map at every evaluation, no adaptive step selection's noise),
    or DOP853's at rtol 1e-11 (``integrator="dop853"``, before), whose noise of about 1e-9-1e-8
    the unstable orbits amplify. On the ten human-like library gaits at the outputs' 0.05 s the
    rollout's fixed points lie within 1.0e-8 of periodic by DOP853 at rtol 1e-13, against 1.4e-7
    with DOP853's Newton (0.5 m/s); at 0.2 s it finds the 0.5 and 0.6 m/s orbits, where DOP853's
    Newton stopped at 1.4e-7 and 1.2e-7, above ``tol``. A step that does not lower the
    residual is halved, up to :data:`HALVINGS` times, before the iteration stops: on the
    human-like gaits, whose orbits are far less stable (rho up to 6), full steps from 2-3e-7
    raised DOP853's residual and the iteration stopped above ``tol``. A walk that falls or
    misses a guard from a Newton iterate counts as a residual that did not fall.

    The Jacobian (about 1.1 s on the design orbit, 10 rollout maps' worth) is kept from step to step
    (the chord method, as in :func:`walkbmi.gait.polish.polish_periodic`), and formed again at
    the current iterate only while the residual is above ``tol`` and a step lowered it by less
    than :data:`walkbmi.gait.polish.FLOOR_RATIO`, or no halving lowered it. Below ``tol`` the
    steps move x by the integrator's floor (1e-9-1e-8), and the Jacobian there by as little.

    Parameters
    ----------
    cl : walkbmi.control.virtual.ClosedLoop
        The closed loop.
    x_guess : ndarray, shape (28,)
        Initial guess (projected onto the section first).
    xi : ndarray, shape (275,)
        Controller parameters.
    jacobian : callable, optional
        ``jacobian(x, xi) -> (21, 21)`` section Jacobian of P; default
        :func:`fd_section_jacobian`.
    tol : float
        Largest accepted residual ``max |z(P(x)) - z(x)|``.
    target : float
        Residual at which Newton stops early.
    max_iter : int
        Most Newton steps.
    log : callable, optional
        Receives a line per iterate.
    keep_closed_guess : bool
        Return the guess itself, without Newton steps, when its residual is within ``tol``
        already (Newton steps on the integrator's noise move x along the map's slow
        directions, which the residual does not see; :func:`build_orbit`'s second round).
    chord : bool
        Keep the Jacobian as above; False forms it at every step (Newton's method).
    integrator : {"rollout", "dop853"}
        The map's integrator (above).

    Returns
    -------
    x : ndarray, shape (28,)
        The best iterate.
    history : list of float
        The residual of every evaluation of the map (halved steps included).

    Raises
    ------
    OrbitError
        If the best residual is above ``tol``, or the walk from the guess itself ends.
    ValueError
        For an unknown ``integrator``.

    Examples
    --------
    The packaged orbit's fixed point is one already (one map evaluation, no Newton step):

    >>> from walkbmi.control import xi0
    >>> from walkbmi.poincare import fixed_point
    >>> x, history = fixed_point(orbit.closed_loop, orbit.x_star, xi0(), max_iter=0)
    >>> len(history), history[0] < 1e-7
    (1, True)
    """
    model = cl.model

    def moved(x, dz):
        return section.from_coordinates(model, section.to_coordinates(x) + dz,
                                        x[section.ELIMINATED])

    step_map = section_step_map(cl, xi, integrator)

    def residual(x):
        return section.to_coordinates(step_map(x)) - section.to_coordinates(x)

    def trial(x):  # a Newton iterate whose walk ends: no lower residual
        try:
            return residual(x)
        except (OrbitError, MissedGuardError):
            return np.full(section.DIM, np.inf)

    x = moved(x_guess, 0.0)
    r = residual(x)
    history = [float(np.max(np.abs(r)))]
    best = (history[0], x)
    if log:
        log(f"fixed point 0: residual {history[0]:.2e}")
    if keep_closed_guess and history[0] <= tol:
        max_iter = 0
    A = None
    for it in range(1, max_iter + 1):
        if best[0] <= target:
            break
        fresh = A is None
        if fresh:
            A = jacobian(x, xi) if jacobian is not None else fd_section_jacobian(cl, x, xi)
        dz = np.linalg.solve(A - np.eye(section.DIM), -r)
        for halving in range(HALVINGS + 1):  # the full step, then halves
            x_new = moved(x, dz / 2**halving)
            r_new = trial(x_new)
            history.append(float(np.max(np.abs(r_new))))
            if log:
                log(f"fixed point {it}: residual {history[-1]:.2e}"
                    + (f" (step / {2**halving})" if halving else ""))
            if history[-1] < best[0]:
                break
        else:  # no halving lowers it
            if not fresh and best[0] > tol:  # a kept Jacobian, far out: the exact one here
                A = None
                continue
            break  # the integrator's floor
        x, r, previous = x_new, r_new, best[0]
        best = (history[-1], x)
        if not chord or (best[0] > tol and best[0] > FLOOR_RATIO * previous):
            A = None  # converging slowly, above tol: the exact Jacobian at the new iterate
    if best[0] > tol:
        raise OrbitError(f"closed-loop fixed point residual {best[0]:.2e} (tolerance "
                         f"{tol:.0e}) after {len(history)} evaluations of the map; history "
                         f"{history}")
    return best[1], history


def build_orbit(hybrid, gait, gains: GainSettings = GainSettings(), jacobian=None,
                log=None) -> Orbit:
    """Build the invariant orbit of the closed loop from a gait (steps 1-3 of the module).

    Parameters
    ----------
    hybrid : walkbmi.hybrid.HybridModel
        The hybrid model (its heel-lift guard must be the gait's).
    gait : walkbmi.gait.Gait
        An exact periodic gait.
    gains : walkbmi.control.virtual.GainSettings
        Output gains of the closed loop.
    jacobian : callable, optional
        ``jacobian(cl, x, xi) -> (21, 21)`` for Newton; default finite differences.
    log : callable, optional
        Receives a line per Newton iterate.

    Returns
    -------
    Orbit
        The orbit, with ``info`` holding both rounds' Newton histories and the seconds taken.

    Raises
    ------
    OrbitError
        If a closed-loop fixed point is not found (from :func:`fixed_point`).

    Examples
    --------
    Newton with finite-difference Jacobians, twice (minutes; ``walkbmi orbit`` runs it):

    >>> from walkbmi.poincare import build_orbit
    >>> built = build_orbit(hybrid, gait)                                  # doctest: +SKIP
    >>> bool(np.allclose(built.x_star, orbit.x_star, atol=1e-6))           # doctest: +SKIP
    True
    """
    t0 = time.perf_counter()
    desired, t_nodes = desired_from_gait(hybrid, gait)
    x_guess = np.concatenate([gait.phases[1]["q"][-1], gait.phases[1]["qd"][-1]])
    info = {}
    for rnd in (1, 2):
        cl = ClosedLoop(hybrid, desired, gains)
        jac = (lambda x, xi, cl=cl: jacobian(cl, x, xi)) if jacobian else None
        # Round 2's fit is made on the orbit from round 1's x*, so that x* is already on it
        # (to round 1's residual): Newton steps at the integrator's floor would only move it
        # along the map's slow direction (rho(A(xi0)) = 1.0005 on the packaged gait), which
        # the residual cannot see. Measured: twelve such steps left x* 1.5e-6 off that orbit,
        # P(x*, xi) - x* read 1.2e-7 at other xi and the xi* walk stalled at 2.5e-6; without
        # them 1.6e-8, and xi*'s fixed point lies 1.8e-8 from x*.
        x_star, hist = fixed_point(cl, x_guess, xi0(), jacobian=jac, log=log,
                                   keep_closed_guess=rnd == 2)
        info[f"newton_history_{rnd}"] = hist
        _, rec = poincare_map(cl, x_star, xi0(), record=True)
        if rnd == 2:
            break
        # re-fit on the closed-loop orbit, cut at the same theta breakpoints
        tn = {}
        for i in (1, 2, 3):
            sol = rec["sol"][i]
            ths = desired.q_d[i].breaks
            tt = np.linspace(0, rec["duration"][i], 4001)
            th = sol.sol(tt)[THETA_INDEX]
            tn[i] = np.interp(ths, th, tt)
            tn[i][0], tn[i][-1] = 0.0, rec["duration"][i]
        ctl = {i: (lambda t, x, i=i, c=cl: c.control(i, x, xi0())) for i in (1, 2, 3)}
        samples, breaks = sample_orbit(rec["sol"], tn, ctl)
        desired = fit_desired(samples, breaks, ANKLE_INPUT)
        x_guess = x_star
    info["seconds"] = time.perf_counter() - t0
    return Orbit(x_star, dict(rec["duration"]), desired, cl, info)


#: the rollout's step (s) of :func:`rollout_step` (:func:`invariance_error`, :func:`fd_check`):
#: its error below the invariance it checks
#: (10 ms, the rollout's default, is 3.4e-5 from DOP853 on the 0.5 m/s human-like orbit, 5 ms
#: 1.5e-7, 2.5 ms 1.1e-8, 1.25 ms 8.4e-9)
INVARIANCE_STEP = 2.5e-3


def invariance_error(orbit: Orbit, xi) -> dict:
    """How far the orbit moves when xi changes (Assumption 3).

    One step from ``x*`` under ``xi`` by the compiled 8th-order rollout
    (:class:`walkbmi.control.rollout.Rollout`) at the step :data:`INVARIANCE_STEP`: on the
    human-like 0.5 m/s orbit (outputs' time constant 0.05 s) it lands within 1.1e-8 of the
    section state that DOP853 at ``rtol = 1e-13`` reaches, where DOP853 at ``1e-12`` (the
    check's former integrator) is 8.9e-8 from it, in 0.18 s instead of 1.8-3.3 s.

    Parameters
    ----------
    orbit : Orbit
        The orbit.
    xi : ndarray, shape (275,)
        Controller parameters.

    Returns
    -------
    dict
        ``fixed_point_error`` = max |P(x*, xi) - x*| and ``control_error`` = max over 15
        samples per phase of the orbit of |Gamma_i(x, xi) - Gamma_i(x, xi0)| (N m).

    Raises
    ------
    OrbitError
        If the walk from ``x*`` under ``xi`` ends (falls, misses a guard) before the next
        section: the orbit is then not invariant at all.

    Examples
    --------
    >>> from walkbmi.control import default_xi_path, load_xi
    >>> from walkbmi.poincare import invariance_error
    >>> err = invariance_error(orbit, load_xi(default_xi_path(), orbit))
    >>> err["fixed_point_error"] < 1e-7, err["control_error"] < 1e-4
    (True, True)
    """
    cl = orbit.closed_loop
    x_next, traj = rollout_step(cl, orbit.x_star, xi)
    err_u, nominal = 0.0, xi0()
    for i in (1, 2, 3):
        seg = next(s for s in traj.segments if s.phase == i and len(s.t) > 1)
        for k in np.linspace(0, len(seg.t) - 1, 15).round().astype(int):
            du = cl.control(i, seg.x[k], xi) - cl.control(i, seg.x[k], nominal)
            err_u = max(err_u, float(np.max(np.abs(du))))
    return {"fixed_point_error": float(np.max(np.abs(x_next - orbit.x_star))),
            "control_error": err_u}


def rollout_step(cl, x, xi, h=INVARIANCE_STEP, rollout=None):
    """P(x, xi) by the compiled 8th-order rollout: one closed-loop step from the section state.

    Parameters
    ----------
    cl : walkbmi.control.virtual.ClosedLoop
        The closed loop.
    x : ndarray, shape (28,)
        A state on the section S_{1->2} (heel roll, just before the toe strike).
    xi : ndarray, shape (275,)
        Controller parameters.
    h : float
        The rollout's step (s), :data:`INVARIANCE_STEP` by default.
    rollout : walkbmi.control.rollout.Rollout, optional
        A rollout of ``cl`` to reuse (its steppers are built once); ``h`` is then its own.

    Returns
    -------
    x_next : ndarray, shape (28,)
        The next section state.
    trajectory : walkbmi.hybrid.Trajectory
        The walk (its segments: the flat foot and toe roll of the step from ``x``, then the
        next heel roll; more after it, which the walk counts as its second step).

    Raises
    ------
    OrbitError
        If the walk ends (falls, misses a guard) before the next section.

    Examples
    --------
    >>> from walkbmi.control import xi0
    >>> from walkbmi.poincare.orbit import rollout_step
    >>> x_next, _ = rollout_step(orbit.closed_loop, orbit.x_star, xi0())
    >>> bool(np.max(np.abs(x_next - orbit.x_star)) < 1e-7)
    True
    """
    from walkbmi.control.rollout import Rollout

    rollout = Rollout(cl, h=h) if rollout is None else rollout
    sections = []
    # two steps: the walk counts steps from heel strike to heel strike, so the section state
    # after x (the toe strike at its start) ends the second one's heel roll
    traj = rollout.simulate(x, xi, 2, check_admissibility=False,
                            on_section=lambda _step, y: sections.append(y))
    if len(sections) < 2:
        raise OrbitError(f"the walk from this section state under this xi ended before the next "
                         f"section: {traj.status} ({traj.reason})")
    return sections[1], traj


def section_step_map(cl, xi, integrator: str = "rollout", rtol: float = 1e-11):
    """``x -> P(x, xi)`` on the section S_{1->2}: the map that :func:`fixed_point`,
    :func:`fd_check` and :func:`fd_section_jacobian` evaluate.

    Parameters
    ----------
    cl : walkbmi.control.virtual.ClosedLoop
        The closed loop.
    xi : ndarray, shape (275,)
        Controller parameters.
    integrator : {"rollout", "dop853"}
        The compiled rollout at :data:`INVARIANCE_STEP` (:func:`rollout_step`, its steppers
        built once for every call of the map), or :func:`walkbmi.poincare.poincare_map`.
    rtol : float
        DOP853's tolerance.

    Returns
    -------
    callable
        28-state to 28-state; the rollout's raises :class:`OrbitError` when its walk ends.

    Raises
    ------
    ValueError
        For an unknown ``integrator``.

    Examples
    --------
    >>> from walkbmi.control import xi0
    >>> from walkbmi.poincare.orbit import section_step_map
    >>> P = section_step_map(orbit.closed_loop, xi0())
    >>> bool(np.max(np.abs(P(orbit.x_star) - orbit.x_star)) < 1e-7)
    True
    """
    if integrator == "dop853":
        return lambda x: poincare_map(cl, x, xi, rtol)
    if integrator != "rollout":
        raise ValueError(f"integrator must be 'rollout' or 'dop853', got {integrator!r}")
    from walkbmi.control.rollout import Rollout

    rollout = Rollout(cl, h=INVARIANCE_STEP)
    return lambda x: rollout_step(cl, x, xi, rollout=rollout)[0]


ORBIT_FORMAT = "walkbmi-orbit/1"


def save_orbit(orbit: Orbit, path, model_hash: str, gait_meta: dict) -> None:
    """Write ``orbit.npz`` atomically: fixed point, durations, desired evolution, gains, provenance.

    Parameters
    ----------
    orbit : Orbit
        The orbit.
    path : str or Path
        The ``.npz`` file to write.
    model_hash : str
        :attr:`walkbmi.model.BipedModel.hash` of the model it was built for.
    gait_meta : dict
        The gait's metadata (``heel_lift_theta`` and ``durations_s`` are recorded).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.hybrid import HybridModel
    >>> from walkbmi.poincare import load_orbit, save_orbit
    >>> path = Path(tempfile.mkdtemp()) / "orbit.npz"
    >>> save_orbit(orbit, path, model.hash, gait.metadata)
    >>> bool(np.array_equal(load_orbit(path, HybridModel(model)).x_star, orbit.x_star))
    True
    """
    import json

    meta = {"format": ORBIT_FORMAT, "model_hash": model_hash,
            "gait_durations_s": gait_meta.get("durations_s"),
            "heel_lift_theta": float(gait_meta["heel_lift_theta"]),
            "durations_s": {str(k): v for k, v in orbit.durations.items()},
            "gains": {"eps": orbit.closed_loop.gains.eps, "kp": orbit.closed_loop.gains.kp,
                      "kd": orbit.closed_loop.gains.kd},
            "info": orbit.info}
    write_npz(path, compressed=True, metadata=np.array(json.dumps(meta)), x_star=orbit.x_star,
              **orbit.desired.to_arrays())


def load_orbit(path, hybrid) -> Orbit:
    """Read an orbit file made for ``hybrid.model`` (refuses another model's).

    Sets ``hybrid.guards[2]`` to the orbit's heel-lift guard.

    Parameters
    ----------
    path : str or Path
        A file from :func:`save_orbit` (:func:`default_orbit_path` for the packaged one).
    hybrid : walkbmi.hybrid.HybridModel
        The hybrid model the closed loop is built on.

    Returns
    -------
    Orbit
        The orbit, with its closed loop.

    Raises
    ------
    OrbitError
        If the file is not an orbit file or was made for another model.

    Examples
    --------
    >>> from walkbmi.hybrid import HybridModel
    >>> from walkbmi.poincare import default_orbit_path, load_orbit
    >>> orbit = load_orbit(default_orbit_path(), HybridModel(model))
    >>> orbit.closed_loop.model.hash == model.hash
    True
    """
    import json

    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["metadata"]))
        arr = {k: z[k] for k in z.files}
    if meta.get("format") != ORBIT_FORMAT:
        raise OrbitError(f"{path} is not a walkbmi orbit file")
    if meta["model_hash"] != hybrid.model.hash:
        raise OrbitError(f"{path} was made for model {meta['model_hash']}, the current model is "
                         f"{hybrid.model.hash}; rebuild it with `walkbmi orbit`")
    from walkbmi.hybrid import guards as G

    hybrid.guards[2] = G.heel_lift(hybrid.model, meta["heel_lift_theta"])
    desired = DesiredEvolution.from_arrays(arr)
    cl = ClosedLoop(hybrid, desired, GainSettings(**meta["gains"]))
    durations = {int(k): v for k, v in meta["durations_s"].items()}
    return Orbit(arr["x_star"], durations, desired, cl, meta.get("info", {}))


def default_orbit_path():
    """The packaged orbit (built by ``walkbmi orbit`` on the packaged gait).

    Returns
    -------
    Path
        ``walkbmi/control/data/orbit_default.npz``.

    Examples
    --------
    >>> from walkbmi.poincare import default_orbit_path
    >>> default_orbit_path().name
    'orbit_default.npz'
    """
    from importlib import resources
    from pathlib import Path

    return Path(str(resources.files("walkbmi.control") / "data" / "orbit_default.npz"))
