"""The compiled rollout's phase integrator: exact events (guards, breakpoints, stops), the
terrain and push hooks (``guard_offset``, ``fall_offsets``, ``t_stop``) and its samples."""
import numpy as np
import pytest

from walkbmi.control.params import xi0
from walkbmi.control.phasing import THETA_INDEX


@pytest.fixture(scope="module")
def starts(orbit):
    """The orbit's phase starts (states just after each transition) under xi0."""
    from walkbmi.poincare.map import poincare_map

    _, rec = poincare_map(orbit.closed_loop, orbit.x_star, xi0(), record=True)
    return {i: np.array(rec["start"][i]) for i in (1, 2, 3)}


@pytest.fixture(scope="module")
def fine(orbit):
    """A rollout with a short step (the same compiled functions as the default one)."""
    from walkbmi.control.rollout import Rollout

    return Rollout(orbit.closed_loop, h=2e-3)


def _swing_offsets(falls, height):
    """Fall offsets of a ground at ``height`` under the swing foot."""
    return np.array([height if name.startswith("swing point") else 0.0 for name in falls.names])


@pytest.mark.parametrize("height", [0.01, -0.01])
def test_guard_offset_is_the_heel_strike_on_other_ground(orbit, model, starts, fine, height):
    """guard_offset = w crosses where the reference simulator with the swing-heel-strike guard
    at ground height w does (the fall levels of the swing points moved with the ground)."""
    import casadi as ca

    from walkbmi.hybrid import HybridModel
    from walkbmi.hybrid.guards import FallMargins, swing_heel_strike

    cl = orbit.closed_loop
    falls = cl.hybrid.fall_margins[3]
    offsets = _swing_offsets(falls, height)
    ref_model = HybridModel(model, heel_lift_theta=cl.hybrid.guards[2].threshold)
    ref_model.guards[3] = swing_heel_strike(model, ground_height=height)
    ref_model.fall_margins[3] = FallMargins(3, falls.names, falls.expr - ca.DM(offsets), model)
    # the reference's phase integrator (the recorded start is on the toe-roll manifold to
    # the orbit's accuracy, a few um, which simulate's start check would refuse)
    ref, ref_status, _ = ref_model._integrate_phase(3, 0, 0.0, starts[3], cl.controller(xi0()),
                                                    1e-12, 1e-12, 2.0, 10)
    seg, status, _ = fine._phase(3, 0, 0.0, starts[3], xi0(), 2.0, guard_offset=height,
                                 fall_offsets=offsets)
    plain, _, _ = fine._phase(3, 0, 0.0, starts[3], xi0(), 2.0)
    assert ref_status == status == "guard"
    assert abs(cl.hybrid.guards[3].value(seg.x[-1]) - height) <= 1e-13
    assert seg.t[-1] == pytest.approx(ref.t[-1], abs=1e-8)
    assert np.abs(seg.x[-1] - ref.x[-1]).max() < 1e-7
    # higher ground is struck earlier
    assert (seg.t[-1] < plain.t[-1]) == (height > 0)


@pytest.mark.parametrize("shift", [0.01, -0.01])
def test_another_heel_lift_theta_shares_the_compiled_stepper(orbit, model, starts, shift):
    """A gait with another heel-lift threshold (every gait has its own) steps with the same
    compiled rk8 library, and its phase 2 still ends on its own guard, where the reference
    simulator with that threshold ends it: the threshold is subtracted outside the C."""
    from walkbmi.control.rollout import Rollout
    from walkbmi.control.virtual import ClosedLoop
    from walkbmi.hybrid import HybridModel

    cl = orbit.closed_loop
    theta = cl.hybrid.guards[2].threshold + shift
    other = ClosedLoop(HybridModel(model, heel_lift_theta=theta), orbit.desired, cl.gains)
    mine, theirs = Rollout(cl, h=2e-3), Rollout(other, h=2e-3)
    for i in (1, 2, 3):
        assert mine._rk8_steppers[i].library == theirs._rk8_steppers[i].library is not None
    seg, status, _ = theirs._phase(2, 0, 0.0, starts[2], xi0(), 2.0)
    plain, plain_status, _ = mine._phase(2, 0, 0.0, starts[2], xi0(), 2.0)
    assert status == plain_status == "guard"
    guard = other.hybrid.guards[2]
    assert guard.threshold == theta
    assert abs(guard.value(seg.x[-1])) <= 1e-12
    assert abs(cl.hybrid.guards[2].value(plain.x[-1])) <= 1e-12
    ref, ref_status, _ = other.hybrid._integrate_phase(2, 0, 0.0, starts[2],
                                                        other.controller(xi0()), 1e-12, 1e-12,
                                                        2.0, 10)
    assert ref_status == "guard"
    assert seg.t[-1] == pytest.approx(ref.t[-1], abs=1e-8)
    assert np.abs(seg.x[-1] - ref.x[-1]).max() < 1e-7
    # a later threshold is reached later
    assert (seg.t[-1] > plain.t[-1]) == (shift > 0)


def test_t_stop_lands_on_the_instant(orbit, rollout, fine, starts):
    from walkbmi.control.rollout import Rollout

    x2, xi = starts[2], xi0()
    plain, status, _ = rollout._phase(2, 0, 0.0, x2, xi, 2.0)
    assert status == "guard"
    t_stop = 0.4 * plain.t[-1]
    seg, status, reason = rollout._phase(2, 0, 0.0, x2, xi, 2.0, t_stop=t_stop)
    assert status == "stop" and reason == ""
    assert abs(seg.t[-1] - t_stop) <= 1e-12 and seg.t[-2] < t_stop
    stopped_fine, _, _ = fine._phase(2, 0, 0.0, x2, xi, 2.0, t_stop=t_stop)
    assert np.abs(seg.x[-1] - stopped_fine.x[-1]).max() < 1e-9
    # at step ends of an un-stopped run (every other one kept: no midpoint samples) ...
    ends, _, _ = Rollout(orbit.closed_loop, samples_every=2)._phase(2, 0, 0.0, x2, xi, 2.0)
    for j in range(1, len(ends.t) - 1, 4):
        at, _, _ = fine._phase(2, 0, 0.0, x2, xi, 2.0, t_stop=float(ends.t[j]))
        assert np.abs(at.x[-1] - ends.x[j]).max() < 1e-9
    # ... and at every sample of the default one, long steps' midpoints included
    for j in range(1, len(plain.t) - 1, 3):
        at, _, _ = fine._phase(2, 0, 0.0, x2, xi, 2.0, t_stop=float(plain.t[j]))
        assert np.abs(at.x[-1] - plain.x[j]).max() < 5e-6
    # a guard crossing before t_stop wins
    late, status, _ = rollout._phase(2, 0, 0.0, x2, xi, 2.0, t_stop=plain.t[-1] + 0.01)
    assert status == "guard" and late.t[-1] == pytest.approx(plain.t[-1], abs=1e-12)


def test_fall_offsets_raise_the_fall_levels(orbit, rollout, starts):
    """A torso fall level raised to the torso's height half way through toe-roll ends the
    phase as a fall there; the plain run crosses its guard."""
    cl = orbit.closed_loop
    falls = cl.hybrid.fall_margins[3]
    plain, status, _ = rollout._phase(3, 0, 0.0, starts[3], xi0(), 2.0)
    assert status == "guard"
    j = falls.names.index("torso below fall height")
    torso = np.array([falls.values(x)[j] for x in plain.x])
    assert np.all(np.diff(torso) < 0)  # the hips come down in toe-roll
    offsets = np.zeros(len(falls.names))
    offsets[j] = torso[len(torso) // 2]
    seg, status, reason = rollout._phase(3, 0, 0.0, starts[3], xi0(), 2.0,
                                         fall_offsets=offsets)
    assert status == "fell" and reason == falls.names[j]
    # found at the end of the step that crossed the level (not located, as before)
    assert falls.values(seg.x[-1])[j] < offsets[j] < falls.values(seg.x[0])[j]
    assert plain.t[len(torso) // 2] <= seg.t[-1] <= plain.t[len(torso) // 2] + 1.25 * rollout.h
    assert seg.t[-1] < plain.t[-1]
    at_start = falls.values(starts[3]) + 1e-3
    seg, status, reason = rollout._phase(3, 0, 0.0, starts[3], xi0(), 2.0,
                                         fall_offsets=at_start)
    assert status == "fell" and reason.endswith("(at the start of the phase)")


def test_steps_land_on_the_breakpoints_and_samples_stay_close(orbit, rollout, starts):
    """Every interior breakpoint in theta of the desired evolution is a step end (a kept
    sample), and the kept samples are at most about 5 ms apart."""
    from walkbmi.control.rollout import SAMPLE_SPACING

    cl = orbit.closed_loop
    for i in (1, 2, 3):
        seg, status, _ = rollout._phase(i, 0, 0.0, starts[i], xi0(), 2.0)
        assert status == "guard"
        theta = seg.x[:, THETA_INDEX]
        crossed = [b for b in cl.desired.q_d[i].breaks[1:-1] if theta[0] < b < theta[-1]]
        assert crossed and all(np.any(theta == b) for b in crossed)
        assert np.diff(seg.t).max() <= 1.3 * SAMPLE_SPACING
        assert np.all(np.diff(seg.t) > 0)


def test_rk4_refuses_the_new_hooks(orbit):
    from walkbmi.control.rollout import Rollout

    old = Rollout(orbit.closed_loop, method="rk4")
    assert (old.h, old.samples_every) == (1e-3, 5)
    with pytest.raises(ValueError, match="rk8"):
        old._phase(1, 0, 0.0, orbit.x_star, xi0(), 2.0, t_stop=0.1)
    with pytest.raises(ValueError, match="method"):
        Rollout(orbit.closed_loop, method="euler")


def test_a_phase_without_its_guard_is_a_missed_guard(orbit, rollout, starts):
    seg, status, reason = rollout._phase(2, 0, 0.0, starts[2], xi0(), 0.05)
    assert status == "missed guard" and reason == "no heel lift within 0.05 s"
    assert 0.05 < seg.t[-1] <= 0.05 + 1.25 * rollout.h
