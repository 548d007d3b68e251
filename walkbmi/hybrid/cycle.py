"""The walk-cycle loop shared by both simulators, and the records it returns.

:meth:`walkbmi.hybrid.simulator.HybridModel.simulate` (adaptive DOP853, Python feedback) and
:meth:`walkbmi.control.rollout.Rollout.simulate` (compiled 8th-order Runge-Kutta) differ only in how one phase is
integrated. Everything else is here, once: step and phase bookkeeping, the transitions
(:meth:`HybridModel.transition`), the admissibility checks of every phase and every impact, the
``on_section`` callback on S_{1->2}, the progress bar, the status and reason of a run that ends
early, and the :class:`Trajectory`.

A phase integrator is a callable ``integrate(phase, step, t0, x) -> (segment, status, reason)``
with ``status`` one of ``"guard"`` (the segment ends on the phase's guard), ``"fell"`` or
``"missed guard"``, and ``reason`` the cause (no step/phase prefix, no time).

A walk with a :class:`walkbmi.hybrid.disturbance.Disturbance` (uneven ground, pushes) also
passes the keywords ``guard_offset`` (the phase's guard is crossed where ``guard.value(x) -
guard_offset`` changes sign: the heel strike on a tile at another height), ``fall_offsets``
(subtracted from the phase's fall margins: a swing foot over a lower tile) and ``t_stop`` (the
phase-local time of a push: the integrator stops there with status ``"stop"``); on flat ground
without pushes it passes none of them, so a plain four-argument integrator still walks.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from walkbmi.hybrid.admissibility import check_segment, merge_extremes
from walkbmi.hybrid.disturbance import PushEvent, apply_push, fall_offsets, push_violations


@dataclass
class Segment:
    """Samples of one phase visit: times, states (N, 28), inputs (N, 8), forces (N, k).

    Parameters
    ----------
    phase : int
    step : int
    t : numpy.ndarray (N,)
        Global times (s); the last sample is the guard crossing.
    x : numpy.ndarray (N, 28)
        States, in the relabeled coordinates of the step.
    u : numpy.ndarray (N, 8) or None
        Inputs (None until an integrator that does not record them fills them in).
    lam : numpy.ndarray (N, k) or None
        Constraint forces of equation (4).
    rhs_evaluations : int
        Right-hand-side evaluations the integrator spent.

    Examples
    --------
    >>> from walkbmi.hybrid import Segment
    >>> seg = Segment(1, 0, np.array([0.0, 0.06]), np.zeros((2, 28)), None, None)
    >>> seg.phase, seg.x.shape, seg.rhs_evaluations
    (1, (2, 28), 0)
    """

    phase: int
    step: int
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    lam: np.ndarray
    rhs_evaluations: int = 0


@dataclass
class Event:
    """A transition: guard crossing at time ``t`` with pre- and post-reset states.

    Parameters
    ----------
    kind : str
        The guard's name (``"toe strike"``, ``"heel lift"``, ``"swing-heel strike"``).
    source, target : int
        The phases before and after.
    t : float
        Global time (s).
    step : int
    x_minus, x_plus : numpy.ndarray (28,)
        The states before and after the reset.
    impulse : numpy.ndarray, optional
        The impact's contact impulse (N s); None for the identity reset.
    kinetic_energy_loss : float
        Energy (J) the impact dissipates.
    residual : float
        ``max |J qd+|`` after the impact.

    Examples
    --------
    >>> ev, _ = hybrid.transition(1, 0, 0.06, orbit.x_star)
    >>> ev.kind, ev.t, ev.impulse.shape
    ('toe strike', 0.06, (6,))
    """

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
    """Result of a simulation (:meth:`HybridModel.simulate`, :meth:`Rollout.simulate`).

    Parameters
    ----------
    segments : list of Segment
        The phase visits, in order.
    events : list of Event
        The transitions between them.
    violations : list of walkbmi.hybrid.admissibility.Violation
        The admissibility violations found (empty if none, or if not checked).
    extremes : dict
        The least admissible value of each checked quantity over the run.
    status : str
        ``"running"``, then ``"completed"``, ``"fell"``, ``"missed guard"`` or
        ``"inadmissible"`` (a unilateral run that broke a contact condition).
    reason : str
        Why a run ended early (step, phase, cause and time).
    steps_completed : int
        Swing-heel strikes reached.
    pushes : list of walkbmi.hybrid.disturbance.PushEvent
        The pushes applied (not transitions: the phase goes on after a push).

    Examples
    --------
    >>> from walkbmi.hybrid import Segment, Trajectory
    >>> traj = Trajectory([Segment(1, 0, np.zeros(1), np.ones((1, 28)), None, None)])
    >>> traj.status, traj.admissible, float(traj.final_state()[0])
    ('running', True, 1.0)
    """

    segments: list = field(default_factory=list)
    events: list = field(default_factory=list)
    violations: list = field(default_factory=list)
    extremes: dict = field(default_factory=dict)
    status: str = "running"  # "completed", "fell", "missed guard", "inadmissible"
    reason: str = ""
    steps_completed: int = 0
    pushes: list = field(default_factory=list)

    @property
    def admissible(self) -> bool:
        """Whether no admissibility violation was found."""
        return not self.violations

    def final_state(self) -> np.ndarray:
        """The last state of the last segment.

        Returns
        -------
        numpy.ndarray (28,)
            On the guard that ended the last phase (before its reset), or where a run that
            ended early stopped.

        Examples
        --------
        >>> from walkbmi.hybrid import Segment, Trajectory
        >>> x = np.arange(56.0).reshape(2, 28)
        >>> Trajectory([Segment(2, 0, np.zeros(2), x, None, None)]).final_state()[:3]
        array([28., 29., 30.])
        """
        return self.segments[-1].x[-1]


def walk(hybrid, x0, integrate, n_steps: int, start_phase: int = 1, on_section=None,
         check_admissibility: bool = True, forces=None, progress: bool = False,
         bilateral: bool = False, disturbance=None) -> Trajectory:
    """Walk ``n_steps`` steps of the hybrid cycle from ``x0`` (a state of ``start_phase``).

    Parameters
    ----------
    hybrid : HybridModel
        Domains, guards, resets and the admissibility rules.
    x0 : array_like (28,)
    integrate : callable
        ``integrate(phase, step, t0, x) -> (Segment, status, reason)`` (see the module doc).
    n_steps : int
        A step ends with the swing-heel strike (3 -> 1).
    start_phase : int
    on_section : callable, optional
        ``on_section(step, x)`` with each pre-toe-strike state (the Poincare section S_{1->2}).
    check_admissibility : bool
        Check every segment (forces, friction, CoP, clearance) and every impact (impulse,
        its CoP and friction, released contacts separating, landing tilt) against
        ``hybrid.limits``.
    forces : callable, optional
        ``forces(segment)`` fills ``segment.u`` and ``segment.lam`` before the check, for
        integrators that do not record them.
    progress : bool
        Show a tqdm bar of the steps.
    bilateral : bool
        Carry on past violations (recorded in ``violations``): contacts that may pull.
        Otherwise (unilateral, the default) the first violation ends the run with status
        ``"inadmissible"``, the segment cut at the first violating sample.
    disturbance : walkbmi.hybrid.disturbance.Disturbance, optional
        Tile heights and pushes (see the module doc for what ``integrate`` must then accept).
        A phase that a push splits is two segments of the same phase.

    Returns
    -------
    Trajectory
        A fall, a missed guard or a violation ends it with ``status`` and ``reason`` set (a
        result, not an exception).

    Raises
    ------
    walkbmi.hybrid.domains.PhaseStateError
        If ``x0`` is not on the manifold of ``start_phase``.

    Examples
    --------
    A phase integrator that ends every phase at once, on its guard (a stand-in for a real
    one): one step visits the three phases and crosses their three guards.

    >>> from walkbmi.hybrid import Segment, walk
    >>> def integrate(phase, step, t0, x):
    ...     return Segment(phase, step, np.array([t0]), x[None, :], None, None), "guard", ""
    >>> traj = walk(hybrid, orbit.x_star, integrate, n_steps=1, check_admissibility=False)
    >>> traj.status, traj.steps_completed, [e.kind for e in traj.events]
    ('completed', 1, ['toe strike', 'heel lift', 'swing-heel strike'])
    """
    x = np.asarray(x0, dtype=float).copy()
    hybrid.domains[start_phase].check_state(x)
    traj = Trajectory()
    t0, phase, step = 0.0, start_phase, 0
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n_steps, desc="simulate", unit="step")
    pending = None  # a push whose phase ended before its time: applied at the next start
    pushed = set()
    while step < n_steps:
        at_start = [] if pending is None else [pending]  # pushes at this phase's start
        pending = None
        push, options, swing_ground = None, {}, 0.0
        if disturbance is not None and not disturbance.is_flat:
            push = disturbance.push(step, phase)
            if push is not None and (step, phase) in pushed:
                push = None
            if push is not None and push.t <= 0:  # at the phase's start: no integration to it
                pushed.add((step, phase))
                at_start, push = at_start + [push], None
            swing_ground = disturbance.swing_ground(step)
            options = {"guard_offset": disturbance.heel_strike_height(step) if phase == 3
                       else 0.0,
                       "fall_offsets": fall_offsets(hybrid, phase, swing_ground),
                       "t_stop": None if push is None else push.t}
        for p in at_start:
            x = _push(hybrid, traj, p, step, phase, t0, x)
        seg, status, reason = integrate(phase, step, t0, x, **options)
        traj.segments.append(seg)
        if check_admissibility:
            if forces is not None:
                forces(seg)
            # the pushes at the segment's start come first in time: checked with its first forces
            if at_start and _record(traj, [
                    v for ev in traj.pushes[-len(at_start):]
                    for v in push_violations(hybrid, ev, seg.lam[0], swing_ground)], bilateral):
                break
            viol, ext = check_segment(hybrid.model, phase, step, seg.t, seg.x, seg.lam,
                                      hybrid.limits, swing_ground)
            traj.violations += viol
            merge_extremes(traj.extremes, ext)
            if viol and not bilateral:
                first = min(viol, key=lambda v: v.t_first)
                _cut(seg, first.t_first)
                traj.status = "inadmissible"
                traj.reason = _reason(first)
                break
        if status == "stop":  # the push's instant: the same phase goes on from the pushed state
            pushed.add((step, phase))
            t0 = float(seg.t[-1])
            x = _push(hybrid, traj, push, step, phase, t0, seg.x[-1])
            if check_admissibility and _record(traj, push_violations(
                    hybrid, traj.pushes[-1], seg.lam[-1], swing_ground), bilateral):
                break
            continue
        if status != "guard":
            traj.status = status
            traj.reason = f"step {step} phase {phase}: {reason} at t = {seg.t[-1]:.4f} s"
            break
        if push is not None and (step, phase) not in pushed:
            pushed.add((step, phase))
            pending = push
        x_minus = seg.x[-1]
        if phase == 1 and on_section is not None:
            on_section(step, x_minus)
        ev, res = hybrid.transition(phase, step, float(seg.t[-1]), x_minus,
                                    unilateral=check_admissibility and not bilateral)
        if phase == 3 and disturbance is not None and disturbance.heel_strike_height(step):
            ev.x_plus = disturbance.shift_after_heel_strike(step, ev.x_plus)
        traj.events.append(ev)
        if check_admissibility and res is not None and _record(
                traj, hybrid.impact_violations(phase, step, ev, res), bilateral):
            break
        t0, x = float(seg.t[-1]), ev.x_plus
        if phase == 3:
            step += 1
            traj.steps_completed = step
            if bar is not None:
                bar.update(1)
        phase = hybrid.next_phase(phase)
    else:
        traj.status = "completed"
    if bar is not None:
        bar.close()
    return traj


def _push(hybrid, traj, push, step, phase, t, x) -> np.ndarray:
    """Apply ``push`` at the state ``x`` of (step, phase), record it, return the new state."""
    x_plus, lam = apply_push(hybrid, phase, x, push.impulse)
    traj.pushes.append(PushEvent(push, step, phase, t, np.array(x), x_plus, lam))
    return x_plus


def _record(traj, violations, bilateral) -> bool:
    """Add ``violations`` to ``traj``; True (and the run ends inadmissible) if they end it."""
    traj.violations += violations
    if violations and not bilateral:
        traj.status, traj.reason = "inadmissible", _reason(violations[0])
        return True
    return False


def _reason(v) -> str:
    """A unilateral run's end: the first violated condition, its value and limit."""
    return (f"step {v.step} phase {v.phase}: {v.quantity} = {v.value:.4g} (limit "
            f"{v.limit:.4g}) at t = {v.t_first:.4f} s, unilateral contact")


def _cut(seg: Segment, t_end: float) -> None:
    """Keep the samples of ``seg`` up to ``t_end`` (the run ends there)."""
    keep = max(int(np.searchsorted(seg.t, t_end, side="right")), 1)
    for name in ("t", "x", "u", "lam"):
        value = getattr(seg, name)
        if value is not None:
            setattr(seg, name, value[:keep])
