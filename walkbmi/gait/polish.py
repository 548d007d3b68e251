"""Polish a collocation gait into an exact periodic solution of the hybrid model.

The collocation solution satisfies the dynamics only up to its discretization error, and an
open-loop walking gait is unstable, so replaying its inputs drifts away. Here the inputs are
kept exactly as the collocation defines them (quadratic in phase time through node, midpoint,
node: :func:`walkbmi.gait.verify.input_interpolant`) and the phase-start states are corrected by
Newton's method on the multiple-shooting conditions

    x2 = Delta_12(phi_1(x1)),   x3 = phi_2(T2, x2),   x1 = Delta_31(phi_3(x3)),

where ``phi_1`` and ``phi_3`` end on their guards (toe strike, swing-heel strike) and phase 2
lasts its optimized duration. The Jacobian is the block-cyclic matrix of the phase maps' state
Jacobians: the variational equation along each flow (the constrained dynamics' open-loop
linearization, :class:`walkbmi.hybrid.linearization.OpenLoopLinearization`), the saltation
projection where a flow ends on its guard and the impact's Jacobian. At convergence the step is
periodic to the integrator's precision, and the heel-lift threshold of the guard ``S_{2->3}`` is
read off the end of phase 2.
"""
from __future__ import annotations

from functools import partial

import numpy as np
from scipy.integrate import solve_ivp

from walkbmi.coordinates import N_Q
from walkbmi.gait.verify import input_interpolant
from walkbmi.hybrid.linearization import OpenLoopLinearization, saltation
from walkbmi.hybrid.simulator import flow_to_guard


#: an accepted iterate that lowered the residual by less than this factor ends the iteration:
#: Newton with the exact Jacobian converges quadratically until the integrator's floor (the
#: human-like 0.9 m/s gait on whole phases: 6.5e-4, 1.0e-7, then 8.0e-8, 7.8e-8, 3.8e-8,
#: 2.0e-8 at 8 s an iteration)
FLOOR_RATIO = 0.1

#: a step with the kept (chord) Jacobian that lowered the residual by less than
#: :data:`FLOOR_RATIO`, or not at all, ends the polish when the residual is below this; above
#: it, the exact Jacobian takes the next step. The floors measured: 1e-8 to 1.6e-7 on the plain
#: and human-like gaits
CHORD_ACCEPT = 1e-7


class PolishError(RuntimeError):
    """Newton's method on the periodicity conditions did not converge."""


def phase_flow(hybrid, i, x0, u_of_t, duration=None, rtol=1e-11, dense=False,
               max_time: float = 3.0):
    """Integrate phase ``i`` from ``x0`` under open-loop inputs until its guard (phases 1, 3)
    or for ``duration`` (phase 2); a guard not reached within ``max_time`` is a
    :class:`PolishError`. Returns (end state, end time, solution)."""
    dom = hybrid.domains[i]

    def rhs(t, x):
        qdd, _ = dom.dynamics(x[:N_Q], x[N_Q:], u_of_t(t))
        return np.concatenate([x[N_Q:], qdd])

    guard = None if duration is not None else hybrid.guards[i]
    return flow_to_guard(rhs, x0, guard, duration, rtol=rtol, dense=dense, max_time=max_time,
                         error=lambda msg: PolishError(f"phase {i}: {msg}"))


def _leg_flow(hybrid, i, starts, k, u_of_t, T2, time_limit, x, rtol=1e-11, dense=False):
    """The flow of leg ``k`` of phase ``i`` (its legs start at the phase times ``starts``) from
    ``x``: to where the next leg starts, to ``T2`` for phase 2's last leg, or onto the guard
    within ``time_limit`` for the last leg of phases 1 and 3. Returns :func:`phase_flow`'s."""
    t0 = starts[k]
    u = _shifted(u_of_t, t0)
    if k + 1 < len(starts):
        return phase_flow(hybrid, i, x, u, duration=starts[k + 1] - t0, rtol=rtol, dense=dense)
    if i == 2:
        return phase_flow(hybrid, 2, x, u, duration=T2 - t0, rtol=rtol, dense=dense)
    return phase_flow(hybrid, i, x, u, rtol=rtol, dense=dense, max_time=time_limit)


class _Leg:
    """One shooting leg of the step: its flow (:func:`_leg_flow`) from a start state, then the
    impact for the last legs of phases 1 and 3, as a map and as that map's Jacobian."""

    def __init__(self, hybrid, lin, i, starts, k, u_of_t, T2, time_limit):
        self.hybrid, self.lin, self.i = hybrid, lin, i
        self.t0 = starts[k]
        self.u = _shifted(u_of_t, self.t0)
        self.flow = partial(_leg_flow, hybrid, i, starts, k, u_of_t, T2, time_limit)
        self.guarded = k + 1 == len(starts) and i != 2  # ends on its guard, then the impact

    def __call__(self, x) -> np.ndarray:
        """The leg's end state (after the impact)."""
        xe = self.flow(x)[0]
        return self.hybrid.reset(self.i, xe)[0] if self.guarded else xe

    def jacobian(self, x, rtol: float = 1e-9) -> np.ndarray:
        """``d end / d x`` (28x28): the variational equation ``Phi' = A(t) Phi`` along the
        leg's dense flow (``A`` of :meth:`OpenLoopLinearization.state_matrix`), and for a leg
        that ends on its guard the saltation projection ``I - f grad g^T / (grad g . f)`` (the
        crossing time moves with ``x``) and the impact's Jacobian."""
        xe, te, sol = self.flow(x, dense=True)
        i, lin, u = self.i, self.lin, self.u
        n = 2 * N_Q

        def rhs(t, phi):
            return (lin.state_matrix(i, sol.sol(t), u(t)) @ phi.reshape(n, n)).ravel()

        phi = solve_ivp(rhs, (0.0, te), np.eye(n).ravel(), method="DOP853", rtol=rtol,
                        atol=rtol).y[:, -1].reshape(n, n)
        if not self.guarded:
            return phi
        qdd, _ = self.hybrid.domains[i].dynamics(xe[:N_Q], xe[N_Q:], u(te))
        f = np.concatenate([xe[N_Q:], qdd])
        salt = saltation(f, self.hybrid.guards[i].gradient(xe))
        return self.hybrid.impacts[i].jacobian(xe) @ salt @ phi


def guard_time(duration: float | None, t0: float = 0.0) -> float:
    """How long a leg that starts at phase time ``t0`` may take to reach its phase's guard:
    twice the rest of the phase's (collocation) ``duration``, plus 0.05 s; 3 s minus ``t0``
    when the duration is not known. An open-loop flow that misses its guard diverges, and
    integrating it at rtol 1e-11 for seconds took minutes per Newton step.

    Parameters
    ----------
    duration : float or None
        The phase's duration (s).
    t0 : float
        Where the leg starts (phase time, s).

    Returns
    -------
    float

    Examples
    --------
    >>> from walkbmi.gait.polish import guard_time
    >>> round(guard_time(0.1), 3), round(guard_time(0.1, 0.08), 3), guard_time(None)
    (0.25, 0.09, 3.0)
    """
    return 3.0 - t0 if duration is None else 2.0 * (duration - t0) + 0.05


def _legs(hybrid, gait_inputs, cuts, T2, durations=None):
    """One :class:`_Leg` per shooting leg, in the order of the step."""
    lin = OpenLoopLinearization(hybrid)
    legs = []
    for i in (1, 2, 3):
        starts = list(cuts[i])
        T = None if durations is None else durations[i - 1]
        legs += [_Leg(hybrid, lin, i, starts, k, gait_inputs[i], T2, guard_time(T, t0))
                 for k, t0 in enumerate(starts)]
    return legs


def _shifted(u_of_t, t0):
    return u_of_t if t0 == 0.0 else (lambda t: u_of_t(t0 + t))


def leg_flows(hybrid, i, cuts, u_of_t, T2, rtol=1e-11, duration: float | None = None) -> list:
    """Integrate phase ``i`` leg by leg from the legs' own start states (dense output).

    Parameters
    ----------
    hybrid : HybridModel
    i : int
        The phase.
    cuts : list of (float, ndarray)
        Its legs' start times (phase time, the first 0) and start states.
    u_of_t : callable
        The phase's open-loop input ``u(t)`` of phase time.
    T2 : float
        Duration of phase 2 (its last leg ends there; those of phases 1 and 3 on the guard).
    rtol : float
        Integration tolerance.
    duration : float, optional
        The phase's duration, which bounds the last leg's time to the guard
        (:func:`guard_time`).

    Returns
    -------
    list of (float, float, OdeSolution, ndarray)
        Per leg: start and end (phase time), dense solution (of time since the leg's start)
        and end state.
    """
    starts = [t for t, _ in cuts]
    out = []
    for k, (t0, x0) in enumerate(cuts):
        xe, te, sol = _leg_flow(hybrid, i, starts, k, u_of_t, T2, guard_time(duration, t0),
                                x0, rtol=rtol, dense=True)
        out.append((t0, t0 + te, sol, xe))
    return out


def segment_cuts(solution, intervals_per_leg: int) -> dict:
    """Shooting legs at the collocation's nodes, every ``intervals_per_leg`` intervals.

    Parameters
    ----------
    solution : walkbmi.gait.GaitSolution
        The collocation solution (its node times and states start the legs).
    intervals_per_leg : int
        Collocation intervals per leg (>= 1).

    Returns
    -------
    dict
        Phase -> list of ``(phase time, 28-state)``, the phase's start first.
    """
    out = {}
    for i in (1, 2, 3):
        ph = solution.phases[i]
        t = ph["t"] - ph["t"][0]
        points = range(0, len(t) - 1, 2 * intervals_per_leg)  # nodes are the even points
        out[i] = [(float(t[p]), np.concatenate([ph["q"][p], ph["qd"][p]])) for p in points]
    return out


def polish_periodic(hybrid, starts, inputs, T2, tol=1e-6, target=1e-9, max_iter=20,
                    progress=None, durations=None, cuts=None, chord=True):
    """Newton on the multiple-shooting periodicity conditions.

    By default each phase is one shooting leg. A long open-loop phase amplifies the
    collocation's error so much that Newton on whole phases does not converge (measured on a
    0.62 s step with 0.37 s of flat foot: the flow from the collocation's start ended 2.4-5.2
    rad/s away, whatever the number of intervals); ``cuts`` splits the phases into shorter legs
    (:func:`segment_cuts`), with the continuity of the state between legs as further conditions.

    The Jacobian is exact: per leg the variational equation along its flow, with the saltation
    projection and the impact's Jacobian where it ends on a guard (:meth:`_Leg.jacobian`).
    Central differences agree with it to 1e-5 of its largest entry; the forward differences
    used before (29 integrations of every leg at rtol 1e-11, step 1e-7) were 6-7 times slower
    and off by 3-6 % (``bench/bench_polish.py``). With ``chord`` (the default) it is kept
    from step to step (the chord method) while each step lowers the residual at least tenfold
    (:data:`FLOOR_RATIO`), and formed again at the current iterate when one does not: a
    Jacobian costs about five residuals, and from starts 1e-5 off the plain and the human-like
    0.8 m/s orbits one Jacobian served the whole polish where Newton's method (``chord=False``)
    formed three, in 0.39-0.61 of its time, the polished starts within 1.4e-7 of Newton's
    (``bench/bench_polish.py``). A step that does not lower the residual, or whose leg misses
    its guard, is halved (twice). When no halving lowers it, or an accepted residual (below
    ``tol``) fell by less than :data:`FLOOR_RATIO`, the iteration has reached the integrator's
    floor and stops, if the Jacobian was exact or the residual is below
    :data:`CHORD_ACCEPT`; otherwise the exact Jacobian takes the next step. A leg gets
    :func:`guard_time` to reach its guard. The attainable residual is set by the integrator
    (rtol 1e-11) and the instability of the open-loop gait, about 1e-8 for the default gait:
    iterations go on towards ``target`` until they stall, and the result is accepted if it is
    below ``tol``.

    Parameters
    ----------
    starts : dict
        phase -> 28-vector start state (from the collocation).
    inputs : dict
        phase -> callable ``u(t)`` of phase time.
    T2 : float
        Duration of the flat-foot phase.
    durations : sequence of 3 float, optional
        The collocation's phase durations (s), which bound the time to each guard
        (:func:`guard_time`).
    cuts : dict, optional
        Phase -> list of ``(phase time, 28-state)`` where its legs start, the phase's start
        first (:func:`segment_cuts`); default one leg per phase, from ``starts``.
    chord : bool
        Keep the Jacobian while the residual falls fast (above); False forms it every step.

    Returns
    -------
    dict
        ``starts`` (polished, per phase), ``residual`` (max abs), ``iterations``, ``history``,
        ``jacobians`` (how many were formed), ``legs`` (how many shooting legs),
        ``leg_starts`` (phase -> list of ``(phase time, polished state)``).
    """
    if cuts is None:
        cuts = {i: [(0.0, starts[i])] for i in (1, 2, 3)}
    maps = _legs(hybrid, inputs, {i: [t for t, _ in cuts[i]] for i in (1, 2, 3)}, T2,
                 durations)
    first = np.cumsum([0] + [len(cuts[i]) for i in (1, 2)])  # each phase's first leg
    L = len(maps)
    n = 2 * N_Q
    z = np.concatenate([x for i in (1, 2, 3) for _, x in cuts[i]])

    def residual(z):
        return np.concatenate([maps[k](z[k * n:(k + 1) * n])
                               - z[((k + 1) % L) * n:((k + 1) % L + 1) * n] for k in range(L)])

    def jacobian(z):
        J = np.zeros((L * n, L * n))
        for k in range(L):
            J[k * n:(k + 1) * n, k * n:(k + 1) * n] = maps[k].jacobian(z[k * n:(k + 1) * n])
            nxt = (k + 1) % L
            J[k * n:(k + 1) * n, nxt * n:(nxt + 1) * n] -= np.eye(n)
        return J

    r = residual(z)
    history = [float(np.max(np.abs(r)))]
    best = (history[-1], z.copy())
    it = jacobians = 0
    J = None
    while best[0] > target and it < max_iter:
        it += 1
        fresh = J is None
        if fresh:
            J, jacobians = jacobian(z), jacobians + 1
        dz = np.linalg.lstsq(J, -r, rcond=None)[0]
        for halving in range(3):  # the full step, then halves
            if halving:
                dz = dz / 2
            try:
                r_new = residual(z + dz)
            except PolishError:  # a leg missed its guard: too long a step
                r_new = None
            if r_new is not None and np.max(np.abs(r_new)) < best[0]:
                break
        else:  # no step lowers the residual
            if not fresh and best[0] > CHORD_ACCEPT:  # a stale kept Jacobian: the exact one
                J = None
                continue
            # with the exact Jacobian, or a kept one near it: the integrator's floor
            history.append(float("inf") if r_new is None else float(np.max(np.abs(r_new))))
            break
        z, r = z + dz, r_new
        history.append(float(np.max(np.abs(r))))
        best = (history[-1], z.copy())
        if progress is not None:
            progress(it, history[-1])
        if history[-1] > FLOOR_RATIO * history[-2]:  # no longer converging fast
            if history[-1] < tol and (fresh or history[-1] <= CHORD_ACCEPT):
                break  # accepted, at the floor
            J = None  # a stale Jacobian: the next step takes the exact one
        elif not chord:
            J = None
    if best[0] > tol:
        raise PolishError(f"periodicity residual {best[0]:.2e} after {it} Newton "
                          f"iterations (tolerance {tol:.0e}); history {history}")
    z = best[1]
    legs, k = {}, 0
    for i in (1, 2, 3):
        legs[i] = [(t, z[(k + j) * n:(k + j + 1) * n]) for j, (t, _) in enumerate(cuts[i])]
        k += len(cuts[i])
    return {"starts": {i: z[f * n:(f + 1) * n] for i, f in zip((1, 2, 3), first)},
            "residual": best[0], "iterations": it, "history": history, "legs": L,
            "leg_starts": legs, "jacobians": jacobians}


def nlp_inputs(solution) -> dict:
    """Phase -> ``u(t)`` of phase time from a collocation solution's node inputs."""
    out = {}
    for i in (1, 2, 3):
        ph = solution.phases[i]
        t = ph["t"] - ph["t"][0]
        out[i] = input_interpolant(t, ph["u"])
    return out
