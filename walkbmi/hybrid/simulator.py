"""The hybrid model of walking (1) as a graph of domains and guards, and its simulator.

>>> hybrid = HybridModel(BipedModel(), heel_lift_theta=0.05)
>>> traj = hybrid.simulate(x0, controller, n_steps=3)   # controller(phase, t, x) -> u (8,)

``t`` passed to the controller is the time since the current phase began (so open-loop inputs
of a gait can be replayed phase by phase); segment and event times are global.
>>> traj.status, traj.reason, traj.events, traj.violations

Integration is ``solve_ivp`` (DOP853) with the guards as terminal events, located by root
finding on the dense output; each phase's right-hand side calls the compiled constrained
dynamics of :mod:`walkbmi.hybrid.domains`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from walkbmi.coordinates import IDX, N_Q, N_U
from walkbmi.hybrid import guards as G
from walkbmi.hybrid.admissibility import check_segment, merge_extremes
from walkbmi.hybrid.domains import PhaseStateError, walking_domains
from walkbmi.hybrid.impacts import impact, relabel


class ControllerError(ValueError):
    """A feedback law returned an input of the wrong shape or a non-finite value."""


@dataclass
class Segment:
    """Samples of one phase visit: times, states (N, 28), inputs (N, 8), forces (N, k)."""

    phase: int
    step: int
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    lam: np.ndarray
    rhs_evaluations: int = 0


@dataclass
class Event:
    """A transition: guard crossing at time ``t`` with pre- and post-reset states."""

    kind: str
    source: int
    target: int
    t: float
    step: int
    x_minus: np.ndarray
    x_plus: np.ndarray
    impulse: np.ndarray | None = None
    kinetic_energy_loss: float = 0.0
    residual: float = 0.0


@dataclass
class Trajectory:
    """Result of :meth:`HybridModel.simulate`."""

    segments: list = field(default_factory=list)
    events: list = field(default_factory=list)
    violations: list = field(default_factory=list)
    extremes: dict = field(default_factory=dict)
    status: str = "running"  # "completed", "fell", "missed guard"
    reason: str = ""
    steps_completed: int = 0

    @property
    def admissible(self) -> bool:
        return not self.violations

    def final_state(self) -> np.ndarray:
        return self.segments[-1].x[-1]


class HybridModel:
    """Domains 1 -> 2 -> 3 -> 1 with their guards and resets.

    Parameters
    ----------
    model : BipedModel
    heel_lift_theta : float
        Threshold of the heel-lift guard (m of hip lead over the stance heel).
    mu : float
        Friction coefficient for the admissibility report (default 0.6).
    fall_height : float, optional
        Torso-origin height that ends a run as a fall (default 60 % of the standing hip height).
    """

    def __init__(self, model, heel_lift_theta: float = 0.05, mu: float = 0.6,
                 fall_height: float | None = None):
        self.model = model
        self.domains = walking_domains(model)
        self.mu = mu
        p = model.params
        self.fall_height = fall_height if fall_height is not None else \
            0.6 * (p["l_thigh"] + p["l_shank"] + p["ankle_height"])
        self.guards = {1: G.toe_strike(model), 2: G.heel_lift(model, heel_lift_theta),
                       3: G.swing_heel_strike(model)}

    def next_phase(self, i: int) -> int:
        """``mu(i) = mod(i, 3) + 1``."""
        return i % 3 + 1

    def reset(self, i: int, x) -> tuple[np.ndarray, object]:
        """Reset map of the transition ``i -> mu(i)``: impact (and relabel) or identity."""
        q, qd = x[:N_Q], x[N_Q:]
        if i == 1:  # toe strike: the whole stance foot stops (flat-foot rows)
            J, _ = self.domains[2].jacobian(q)
            res = impact(self.model, q, qd, J)
            return np.concatenate([q, res.qd_plus]), res
        if i == 2:
            return np.array(x, dtype=float), None
        J = self.model.point_jacobian("sw_h", q)
        res = impact(self.model, q, qd, J)
        return relabel(self.model, np.concatenate([q, res.qd_plus])), res

    def transition(self, phase: int, step: int, t: float, x_minus):
        """The reset at the end of ``phase`` as an :class:`Event` (with the impact's impulse and
        energy loss), and the :class:`ImpactResult` (None for the identity reset)."""
        x_plus, res = self.reset(phase, x_minus)
        ev = Event(self.guards[phase].name, phase, self.next_phase(phase), t, step, x_minus,
                   x_plus)
        if res is not None:
            ev.impulse, ev.kinetic_energy_loss, ev.residual = \
                res.impulse, res.kinetic_energy_loss, res.residual
        return ev, res

    def _impact_violations(self, phase, step, ev, res) -> list:
        """An impact must push (normal impulse >= 0); at the swing-heel strike the old stance
        toes must leave the ground (upward velocity), else double support was skipped."""
        from walkbmi.hybrid.admissibility import Violation

        out = []
        if res.impulse[2] < 0:
            out.append(Violation(ev.t, phase, step, f"{ev.kind} normal impulse (N s)",
                                 float(res.impulse[2]), 0.0))
        if phase == 3:
            q = ev.x_minus[:N_Q]
            for toe in ("st_rt", "st_lt"):
                vz = float(self.model.point_jacobian(toe, q)[2] @ res.qd_plus)
                if vz < 0:
                    out.append(Violation(ev.t, phase, step, f"{toe} velocity after heel strike "
                                         "(m/s, must lift)", vz, 0.0))
        return out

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
                 progress: bool = False) -> Trajectory:
        """Integrate the hybrid cycle from ``x0`` (in ``start_phase``) for ``n_steps`` steps.

        A step ends with the swing-heel strike (3 -> 1). Returns a :class:`Trajectory`; a fall
        or a missed guard (no transition within ``max_phase_time``) ends it with ``status`` and
        ``reason`` set. Raises :class:`PhaseStateError` for an ``x0`` off the phase's manifold
        and :class:`ControllerError` for a bad feedback law.
        """
        x = np.asarray(x0, dtype=float)
        self.domains[start_phase].check_state(x)
        traj = Trajectory()
        t0, phase, step = 0.0, start_phase, 0
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=n_steps, desc="simulate", unit="step")
        while step < n_steps:
            seg, hit = self._integrate_phase(phase, step, t0, x, controller, rtol, atol,
                                             max_phase_time, samples_per_phase)
            traj.segments.append(seg)
            if check_admissibility:
                viol, ext = check_segment(self.model, phase, step, seg.t, seg.x, seg.lam, self.mu)
                traj.violations += viol
                merge_extremes(traj.extremes, ext)
            if hit != "guard":
                traj.status = "missed guard" if hit == "timeout" else "fell"
                traj.reason = (f"step {step} phase {phase}: " +
                               (f"no {self.guards[phase].name} within {max_phase_time} s"
                                if hit == "timeout" else hit) + f" at t = {seg.t[-1]:.4f} s")
                break
            ev, res = self.transition(phase, step, float(seg.t[-1]), seg.x[-1])
            x_plus = ev.x_plus
            traj.events.append(ev)
            if check_admissibility and res is not None:
                traj.violations += self._impact_violations(phase, step, ev, res)
            t0, x = float(seg.t[-1]), x_plus
            if phase == 3:
                step += 1
                traj.steps_completed = step
                if bar is not None:
                    bar.update(1)
            phase = self.next_phase(phase)
        else:
            traj.status = "completed"
        if bar is not None:
            bar.close()
        return traj

    def _integrate_phase(self, phase, step, t0, x0, controller, rtol, atol, max_time, n_samples):
        dom = self.domains[phase]
        count = [0]

        def rhs(t, x):
            count[0] += 1
            q, qd = x[:N_Q], x[N_Q:]
            u = self._controller_call(controller, phase, t - t0, x)
            qdd, _ = dom.dynamics(q, qd, u)
            return np.concatenate([qd, qdd])

        guard = self.guards[phase]
        events = [G.as_solve_ivp_event(guard.value, guard.direction)]
        names = ["guard"]
        for name, fn in G.fall_events(self.model, phase, self.fall_height):
            if fn(x0) < 0:  # already through the ground at the start of the phase
                u0 = self._controller_call(controller, phase, 0.0, x0)
                lam0 = dom.dynamics(x0[:N_Q], x0[N_Q:], u0)[1]
                return Segment(phase, step, np.array([t0]), x0[None, :], u0[None, :],
                               lam0[None, :], 0), f"{name} (at the start of the phase)"
            events.append(G.as_solve_ivp_event(fn, -1))
            names.append(name)
        sol = solve_ivp(rhs, (t0, t0 + max_time), x0, method="DOP853", rtol=rtol, atol=atol,
                        events=events, dense_output=True)
        if sol.status == -1:
            raise RuntimeError(f"step {step} phase {phase}: integration failed: {sol.message}")
        hit, t_end = "timeout", sol.t[-1]
        for k, te in enumerate(sol.t_events):
            if len(te):
                hit, t_end = names[k], te[0]
                break
        ts = np.linspace(t0, t_end, n_samples)
        xs = sol.sol(ts).T
        if hit != "timeout":
            xs[-1] = sol.y_events[k][0]
        us = np.array([self._controller_call(controller, phase, t - t0, x)
                       for t, x in zip(ts, xs)])
        lams = np.array([dom.dynamics(x[:N_Q], x[N_Q:], u)[1] for x, u in zip(xs, us)])
        return Segment(phase, step, ts, xs, us, lams, count[0]), hit


class MissedGuardError(RuntimeError):
    """A flow did not reach its guard within the allowed time."""


def flow_to_guard(rhs, x0, guard=None, duration=None, rtol=1e-11, dense=False,
                  max_time=2.0, error=MissedGuardError):
    """Integrate ``x' = rhs(t, x)`` (phase time from 0) until ``guard`` is crossed in its
    direction, or for a fixed ``duration`` when ``guard`` is None.

    Returns (end state, end time, solve_ivp solution); raises ``error`` if the guard is not
    reached within ``max_time``. The stripped-down flow of the orbit and Poincare machinery,
    without the simulator's fall events and admissibility bookkeeping."""
    events = None
    if guard is not None:
        def event(_t, x):
            return guard.value(x)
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
    """A joint-space PD law ``u = -kp (q_a - q_ref) - kd qd_a`` for tests and demos."""
    q_ref = np.asarray(q_ref, dtype=float)

    def control(_phase, _t, x):
        qa, qda = x[N_Q - N_U:N_Q], x[2 * N_Q - N_U:]
        return -kp * (qa - q_ref[N_Q - N_U:]) - kd * qda
    return control


def place_on_ground(model, q, point: str = "st_h") -> np.ndarray:
    """Translate configuration ``q`` so that ``point`` is at the world origin (on the ground)."""
    q = np.array(q, dtype=float)
    p = model.point(point, q)
    q[[IDX["x"], IDX["y"], IDX["z"]]] -= p
    return q


def project_velocity(domain, q, qd) -> np.ndarray:
    """Project ``qd`` onto the null space of ``J_i(q)`` (the phase's admissible velocities)."""
    J, _ = domain.jacobian(q)
    return qd - np.linalg.pinv(J) @ (J @ qd)
