"""The hybrid model of walking (1) as a graph of domains and guards, and its simulator::

    hybrid = HybridModel(BipedModel(), heel_lift_theta=0.05)
    traj = hybrid.simulate(x0, controller, n_steps=3)   # controller(phase, t, x) -> u (8,)
    traj.status, traj.reason, traj.events, traj.violations

``t`` passed to the controller is the time since the current phase began (so open-loop inputs
of a gait can be replayed phase by phase); segment and event times are global.

Integration is ``solve_ivp`` (DOP853) with the guards as terminal events, located by root
finding on the dense output; each phase's right-hand side calls the compiled constrained
dynamics of :mod:`walkbmi.hybrid.domains`. The walk-cycle loop itself (transitions,
admissibility, callbacks, the trajectory) is :func:`walkbmi.hybrid.cycle.walk`, shared with the
fast rollout; ``Segment``, ``Event`` and ``Trajectory`` live there and are re-exported here.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from walkbmi.coordinates import IDX, N_Q, N_U
from walkbmi.hybrid import guards as G
from walkbmi.hybrid.admissibility import Limits
from walkbmi.hybrid.cycle import Event, Segment, Trajectory, walk
from walkbmi.hybrid.domains import PhaseStateError, walking_domains
from walkbmi.hybrid.impacts import heel_strike_impact, toe_strike_impact

__all__ = ["ControllerError", "Event", "HybridModel", "MissedGuardError", "PhaseStateError",
           "Segment", "Trajectory", "flow_to_guard", "pd_controller", "place_on_ground",
           "project_velocity"]


class ControllerError(ValueError):
    """A feedback law returned an input of the wrong shape or a non-finite value.

    Examples
    --------
    >>> from walkbmi.hybrid import ControllerError
    >>> try:
    ...     hybrid.simulate(orbit.x_star, lambda phase, t, x: np.zeros(7))
    ... except ControllerError as err:
    ...     print(err)
    phase 1: controller returned shape (7,), expected (8,)
    """


class HybridModel:
    """Domains 1 -> 2 -> 3 -> 1 with their guards and resets.

    Parameters
    ----------
    model : BipedModel
    heel_lift_theta : float
        Threshold of the heel-lift guard (m of hip lead over the stance heel).
    mu : float
        Friction coefficient (default 0.6).
    fall_height : float, optional
        Torso-origin height that ends a run as a fall (default 60 % of the standing hip height).
    limits : walkbmi.hybrid.admissibility.Limits, optional
        What a run must keep to stay admissible; default ``Limits.physical(mu)``, the ground's
        own limits (a designed gait keeps :meth:`Limits.design`'s margins on top).

    Examples
    --------
    >>> from walkbmi.hybrid import HybridModel
    >>> h = HybridModel(model, heel_lift_theta=0.1)
    >>> sorted(h.domains), sorted(h.guards), sorted(h.impacts)
    ([1, 2, 3], [1, 2, 3], [1, 3])
    >>> h.guards[2].threshold, round(h.fall_height, 4)
    (0.1, 0.5565)
    """

    def __init__(self, model, heel_lift_theta: float = 0.05, mu: float = 0.6,
                 fall_height: float | None = None, limits: Limits | None = None):
        self.model = model
        self.domains = walking_domains(model)
        self.mu = mu
        self.limits = limits if limits is not None else Limits.physical(mu)
        p = model.params
        self.fall_height = fall_height if fall_height is not None else \
            0.6 * (p["l_thigh"] + p["l_shank"] + p["ankle_height"])
        self.guards = {1: G.toe_strike(model), 2: G.heel_lift(model, heel_lift_theta),
                       3: G.swing_heel_strike(model)}
        self.impacts = {1: toe_strike_impact(model, self.domains), 3: heel_strike_impact(model)}
        self.fall_margins = {i: G.fall_margins(model, i, self.fall_height,
                                               self.limits.ground_tolerance_m)
                             for i in (1, 2, 3)}

    def next_phase(self, i: int) -> int:
        """``mu(i) = mod(i, 3) + 1``.

        Parameters
        ----------
        i : int
            A phase, 1, 2 or 3.

        Returns
        -------
        int

        Examples
        --------
        >>> [hybrid.next_phase(i) for i in (1, 2, 3)]
        [2, 3, 1]
        """
        return i % 3 + 1

    def reset(self, i: int, x) -> tuple[np.ndarray, object]:
        """Reset map of the transition ``i -> mu(i)``: impact (and relabel) or identity.

        Parameters
        ----------
        i : int
            The phase that ends.
        x : array_like (28,)
            The state on its guard.

        Returns
        -------
        x_plus : numpy.ndarray (28,)
            The post-reset state.
        result : walkbmi.hybrid.impacts.ImpactResult or None
            None for the identity reset ``2 -> 3``.

        Examples
        --------
        >>> x_plus, res = hybrid.reset(1, orbit.x_star)     # toe strike: the foot stops
        >>> hybrid.domains[2].check_state(x_plus)            # a flat-foot state
        >>> hybrid.reset(2, x_plus)[1] is None
        True
        """
        if i == 2:
            return np.array(x, dtype=float), None
        return self.impacts[i](x)

    def transition(self, phase: int, step: int, t: float, x_minus, unilateral: bool = False):
        """The reset at the end of ``phase`` as an :class:`Event` (with the impact's impulse and
        energy loss), and the :class:`ImpactResult` (None for the identity reset).

        Parameters
        ----------
        phase : int
            The phase that ends.
        step : int
            The step it belongs to.
        t : float
            Time of the guard crossing (s).
        x_minus : array_like (28,)
            The state on the guard.
        unilateral : bool
            Resolve a toe strike whose flat impulse would pull at a toe as heel-and-toe, then
            flat (:mod:`walkbmi.hybrid.landing`); the flat impact otherwise.

        Returns
        -------
        event : Event
        result : walkbmi.hybrid.impacts.ImpactResult or None
            A :class:`walkbmi.hybrid.landing.SequentialLanding` for a sequential toe strike.

        Examples
        --------
        >>> ev, res = hybrid.transition(1, 0, 0.06, orbit.x_star)
        >>> ev.kind, (ev.source, ev.target), round(ev.kinetic_energy_loss, 3)
        ('toe strike', (1, 2), 1.132)
        """
        x_plus, res = self.reset(phase, x_minus)
        if unilateral and phase == 1:
            from walkbmi.hybrid.landing import sequential_toe_strike

            seq = sequential_toe_strike(self, x_minus, res)
            if seq is not None:
                res = seq
                x_plus = np.concatenate([np.asarray(x_minus)[:N_Q], seq.qd_plus])
        ev = Event(self.guards[phase].name, phase, self.next_phase(phase), t, step, x_minus,
                   x_plus)
        if res is not None:
            ev.impulse, ev.kinetic_energy_loss, ev.residual = \
                res.impulse, res.kinetic_energy_loss, res.residual
        return ev, res

    def impact_violations(self, phase, step, ev, res) -> list:
        """The impact conditions of :attr:`limits` the impact ``ev`` breaks.

        The impulse read as a wrench on the post-impact support
        (:func:`walkbmi.hybrid.impulses.impulsive_wrench`): normal impulse, its CoP inside the
        foot (toe strike), its friction ratio; the contacts it releases separating (the old
        stance toes at heel strike); both toes on the ground within the sole's compliance at
        toe strike.

        Parameters
        ----------
        phase : int
            The phase the impact ends (1 or 3).
        step : int
        ev : Event
            The transition (:meth:`transition`).
        res : walkbmi.hybrid.impacts.ImpactResult
            Its impact.

        Returns
        -------
        list of walkbmi.hybrid.admissibility.Violation
            Empty when the impact is admissible.

        Examples
        --------
        >>> x = np.concatenate([gait.phases[3]["q"][-1], gait.phases[3]["qd"][-1]])
        >>> ev, res = hybrid.transition(3, 0, 0.44, x)          # the gait's heel strike
        >>> hybrid.impact_violations(3, 0, ev, res)
        []
        """
        from walkbmi.hybrid.impulses import impulsive_wrench
        from walkbmi.hybrid.landing import SequentialLanding

        if isinstance(res, SequentialLanding):  # its impulses, and the landing's tilt
            flat = impulsive_wrench(self.model, self.impacts[phase], ev.x_minus, t=ev.t,
                                    step=step)
            tilt = [v for v in flat.violations(self.limits)
                    if v.quantity.endswith("landing_tilt_m")]
            return res.violations(self.limits, ev.t, step) + tilt
        w = impulsive_wrench(self.model, self.impacts[phase], ev.x_minus, res, ev.t, step)
        return w.violations(self.limits)

    def _controller_call(self, controller, phase, t, x):
        u = np.asarray(controller(phase, t, x), dtype=float)
        if u.shape != (N_U,):
            raise ControllerError(f"phase {phase}: controller returned shape {u.shape}, "
                                  f"expected ({N_U},)")
        if not np.all(np.isfinite(u)):
            raise ControllerError(f"phase {phase}: controller returned non-finite input {u}")
        return u

    def simulate(self, x0, controller, n_steps: int = 1, start_phase: int = 1,
                 rtol: float = 1e-10, atol: float = 1e-10, max_phase_time: float = 2.0,
                 samples_per_phase: int = 40, check_admissibility: bool = True,
                 progress: bool = False, on_section=None, bilateral: bool = False,
                 disturbance=None) -> Trajectory:
        """Integrate the hybrid cycle from ``x0`` (in ``start_phase``) for ``n_steps`` steps.

        Parameters
        ----------
        x0 : array_like (28,)
        controller : callable
            ``controller(phase, t, x) -> u`` (8,), ``t`` the time since the phase began.
        n_steps : int
            A step ends with the swing-heel strike (3 -> 1).
        start_phase : int
        rtol, atol : float
            DOP853 tolerances.
        max_phase_time : float
            A phase without its guard crossing within this time is a missed guard.
        samples_per_phase : int
            Samples kept per segment (the guard crossing is the last).
        check_admissibility : bool
            Check every phase and impact against :attr:`limits`.
        progress : bool
        on_section : callable, optional
            ``on_section(step, x)`` with each pre-toe-strike state.
        bilateral : bool
            Carry on past a violation (contacts that pull, slip or tip), recording it: a
            bilateral-contact run, for linear studies. By default the contacts are unilateral
            and the first violation ends the run as ``"inadmissible"``.
        disturbance : walkbmi.hybrid.disturbance.Disturbance, optional
            Uneven ground (a tile height per step) and pushes.

        Returns
        -------
        Trajectory
            A fall, a missed guard or (unilateral) a violation ends it with ``status`` and
            ``reason`` set.

        Raises
        ------
        PhaseStateError
            For an ``x0`` off the phase's manifold.
        ControllerError
            For a bad feedback law.

        Examples
        --------
        One step of the orbit's closed loop from its section state. That state is on the
        toe-strike guard already, so the first heel-roll segment has zero length; the step ends
        with the swing-heel strike 0.371 s later.

        >>> from walkbmi.control.params import xi0
        >>> cl = orbit.closed_loop
        >>> traj = cl.hybrid.simulate(orbit.x_star, cl.controller(xi0()), n_steps=1,
        ...                           samples_per_phase=10)
        >>> traj.status, [s.phase for s in traj.segments], traj.admissible
        ('completed', [1, 2, 3], True)
        >>> [e.kind for e in traj.events], round(traj.events[-1].t, 3)
        (['toe strike', 'heel lift', 'swing-heel strike'], 0.371)
        """
        def integrate(phase, step, t0, x, **offsets):
            return self._integrate_phase(phase, step, t0, x, controller, rtol, atol,
                                         max_phase_time, samples_per_phase, **offsets)
        return walk(self, x0, integrate, n_steps, start_phase, on_section=on_section,
                    check_admissibility=check_admissibility, progress=progress,
                    bilateral=bilateral, disturbance=disturbance)

    def _integrate_phase(self, phase, step, t0, x0, controller, rtol, atol, max_time, n_samples,
                         guard_offset=0.0, fall_offsets=None, t_stop=None):
        """One phase with DOP853 (the guard and fall margins as terminal events; see
        :mod:`walkbmi.hybrid.cycle` for the offsets and ``t_stop``)."""
        dom = self.domains[phase]
        count = [0]

        def rhs(t, x):
            count[0] += 1
            q, qd = x[:N_Q], x[N_Q:]
            u = self._controller_call(controller, phase, t - t0, x)
            qdd, _ = dom.dynamics(q, qd, u)
            return np.concatenate([qd, qdd])

        guard, falls = self.guards[phase], self.fall_margins[phase]
        off = np.zeros(len(falls.names)) if fall_offsets is None else np.asarray(fall_offsets)

        def guard_value(x):
            return guard.value(x) - guard_offset

        def fall_values(x):
            return falls.values(x) - off

        low = np.flatnonzero(fall_values(x0) < 0)
        fallen = falls.names[low[0]] if low.size else None
        if fallen is not None:  # already through the ground at the start of the phase
            u0 = self._controller_call(controller, phase, 0.0, x0)
            lam0 = dom.dynamics(x0[:N_Q], x0[N_Q:], u0)[1]
            return (Segment(phase, step, np.array([t0]), x0[None, :], u0[None, :],
                            lam0[None, :], 0), "fell", f"{fallen} (at the start of the phase)")
        if abs(guard_value(x0)) <= G.ON_GUARD_TOL:  # starts on its guard (the section state x*)
            u0 = self._controller_call(controller, phase, 0.0, x0)
            lam0 = dom.dynamics(x0[:N_Q], x0[N_Q:], u0)[1]
            return (Segment(phase, step, np.array([t0]), x0[None, :], u0[None, :],
                            lam0[None, :], 0), "guard", "")
        events = [G.as_solve_ivp_event(guard_value, guard.direction)]
        events += [G.as_solve_ivp_event(lambda x, k=k: fall_values(x)[k], -1)
                   for k in range(len(falls.names))]
        names = ["guard", *falls.names]
        t_final = t0 + (max_time if t_stop is None else min(max_time, t_stop))
        sol = solve_ivp(rhs, (t0, t_final), x0, method="DOP853", rtol=rtol, atol=atol,
                        events=events, dense_output=True)
        if sol.status == -1:
            raise RuntimeError(f"step {step} phase {phase}: integration failed: {sol.message}")
        hit = "timeout" if t_stop is None or t_stop > max_time else "stop"
        t_end = sol.t[-1]
        for k, te in enumerate(sol.t_events):
            if len(te):
                hit, t_end = names[k], te[0]
                break
        ts = np.linspace(t0, t_end, n_samples)
        xs = sol.sol(ts).T
        if hit not in ("timeout", "stop"):
            xs[-1] = sol.y_events[k][0]
        elif hit == "stop":
            xs[-1] = sol.y[:, -1]
        us = np.array([self._controller_call(controller, phase, t - t0, x)
                       for t, x in zip(ts, xs)])
        lams = np.array([dom.dynamics(x[:N_Q], x[N_Q:], u)[1] for x, u in zip(xs, us)])
        seg = Segment(phase, step, ts, xs, us, lams, count[0])
        if hit in ("guard", "stop"):
            return seg, hit, ""
        if hit == "timeout":
            return seg, "missed guard", f"no {guard.name} within {max_time} s"
        return seg, "fell", hit


class MissedGuardError(RuntimeError):
    """A flow did not reach its guard within the allowed time.

    Examples
    --------
    >>> from walkbmi.hybrid import MissedGuardError, flow_to_guard
    >>> try:
    ...     flow_to_guard(lambda t, x: np.zeros(28), orbit.x_star, hybrid.guards[2],
    ...                   max_time=0.1)
    ... except MissedGuardError as err:
    ...     print(str(err)[:35])
    heel lift not reached within 0.1 s
    """


def flow_to_guard(rhs, x0, guard=None, duration=None, rtol=1e-11, dense=False,
                  max_time=2.0, error=MissedGuardError, guard_offset=0.0):
    """Integrate ``x' = rhs(t, x)`` (phase time from 0) until ``guard`` is crossed in its
    direction, or for a fixed ``duration`` when ``guard`` is None.

    The stripped-down flow of the orbit and Poincare machinery (DOP853), without the
    simulator's fall events and admissibility bookkeeping.

    Parameters
    ----------
    rhs : callable
        ``rhs(t, x) -> xdot`` (28,).
    x0 : array_like (28,)
    guard : walkbmi.hybrid.guards.Guard, optional
        The guard that ends the flow (its ``value`` as a terminal event in its ``direction``).
    duration : float, optional
        The flow's length (s) when ``guard`` is None.
    rtol : float
        Relative and absolute tolerance of DOP853.
    dense : bool
        Keep the dense output (``sol.sol``).
    max_time : float
        The guard must be crossed within this time (s).
    error : callable
        ``error(message)`` makes the exception raised for a missed guard.
    guard_offset : float
        The guard is crossed where ``guard.value(x) = guard_offset`` (a swing-heel strike on
        ground ``guard_offset`` m high, as in :mod:`walkbmi.hybrid.cycle`); 0 is flat ground.

    Returns
    -------
    x_end : numpy.ndarray (28,)
        The state on the guard (or at ``duration``).
    t_end : float
    sol : scipy.integrate.OdeResult
        The solve_ivp solution.

    Raises
    ------
    error
        ``error(message)``, a :class:`MissedGuardError` by default, if the guard is not
        reached within ``max_time``.

    Examples
    --------
    The whole robot sinking at 1 m/s: the swing heel, 6.43 cm up, strikes after 0.0643 s.

    >>> from walkbmi.hybrid import flow_to_guard
    >>> xdot = np.zeros(28)
    >>> xdot[2] = -1.0                                  # base height z
    >>> x_end, t_end, _ = flow_to_guard(lambda t, x: xdot, orbit.x_star, hybrid.guards[3])
    >>> round(t_end, 4), abs(hybrid.guards[3].value(x_end)) < 1e-12
    (0.0698, True)
    """
    events = None
    if guard is not None:
        def event(_t, x):
            return guard.value(x) - guard_offset
        event.terminal, event.direction = True, guard.direction
        events = [event]
    t_end = duration if guard is None else max_time
    sol = solve_ivp(rhs, (0.0, t_end), x0, method="DOP853", rtol=rtol, atol=rtol,
                    events=events, dense_output=dense)
    if guard is None:
        return sol.y[:, -1], float(sol.t[-1]), sol
    if not len(sol.t_events[0]):
        raise error(f"{guard.name} not reached within {max_time} s ({sol.message})")
    return sol.y_events[0][0], float(sol.t_events[0][0]), sol


def pd_controller(q_ref, kp: float = 400.0, kd: float = 40.0):
    """A joint-space PD law ``u = -kp (q_a - q_ref) - kd qd_a`` for tests and demos.

    Parameters
    ----------
    q_ref : array_like (14,)
        Reference configuration; only its 8 actuated joints (the last 8) are used.
    kp, kd : float
        Proportional (N m / rad) and derivative (N m s / rad) gains.

    Returns
    -------
    callable
        ``controller(phase, t, x) -> u`` (8,) for :meth:`HybridModel.simulate`.

    Examples
    --------
    >>> from walkbmi.hybrid import pd_controller
    >>> ctl = pd_controller(np.zeros(14), kp=100.0, kd=0.0)
    >>> x = np.zeros(28)
    >>> x[13] = 0.1                                     # the last joint 0.1 rad off
    >>> u = ctl(1, 0.0, x)
    >>> u.shape, float(u[-1])
    ((8,), -10.0)
    """
    q_ref = np.asarray(q_ref, dtype=float)

    def control(_phase, _t, x):
        qa, qda = x[N_Q - N_U:N_Q], x[2 * N_Q - N_U:]
        return -kp * (qa - q_ref[N_Q - N_U:]) - kd * qda
    return control


def place_on_ground(model, q, point: str = "st_h") -> np.ndarray:
    """Translate configuration ``q`` so that ``point`` is at the world origin (on the ground).

    Parameters
    ----------
    model : BipedModel
    q : array_like (14,)
    point : str
        A contact point of the model (``st_h``, ``st_rt``, ...).

    Returns
    -------
    numpy.ndarray (14,)
        ``q`` with the base position (x, y, z) shifted.

    Examples
    --------
    >>> from walkbmi.hybrid import place_on_ground
    >>> q = place_on_ground(model, np.zeros(14), "st_rt")
    >>> bool(np.allclose(model.point("st_rt", q), 0.0))
    True
    """
    q = np.array(q, dtype=float)
    p = model.point(point, q)
    q[[IDX["x"], IDX["y"], IDX["z"]]] -= p
    return q


def project_velocity(domain, q, qd) -> np.ndarray:
    """Project ``qd`` onto the null space of ``J_i(q)`` (the phase's admissible velocities).

    Parameters
    ----------
    domain : walkbmi.hybrid.domains.Domain
    q, qd : array_like (14,)

    Returns
    -------
    numpy.ndarray (14,)
        The velocity closest to ``qd`` with ``J_i(q) qd = 0``.

    Examples
    --------
    >>> from walkbmi.hybrid import project_velocity
    >>> q = orbit.x_star[:14]
    >>> qd = project_velocity(hybrid.domains[2], q, np.ones(14))
    >>> J, _ = hybrid.domains[2].jacobian(q)
    >>> bool(np.max(np.abs(J @ qd)) < 1e-12)
    True
    """
    J, _ = domain.jacobian(q)
    return qd - np.linalg.pinv(J) @ (J @ qd)
