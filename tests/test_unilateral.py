"""Unilateral contacts (the default) against bilateral ones: a contact that would pull ends the
walk with the condition, its value and time; ``bilateral=True`` carries on; every result says
which contact model it used.

Nothing here depends on whether the committed gait is admissible: the violating starts are made
by hand (a pendulum about the stance heel too fast for a ground that can only push), or the
violation by a ground that must carry 1 MN (limits that every walk breaks at once, leaving the
dynamics as they are).
"""
import dataclasses
import json

import numpy as np
import pytest

from walkbmi.control.params import xi0
from walkbmi.coordinates import N_Q
from walkbmi.jsonable import jsonable

#: velocity scales tried for the pulling start, smallest first
FACTORS = (2.0, 3.0, 4.0, 6.0, 8.0, 12.0)


def _pulling_start(simulate, x_start):
    """``x_start`` with its velocities scaled by the least factor of :data:`FACTORS` whose
    walk needs a negative normal force at its very first sample.

    Scaling the velocities keeps a phase-1 state (``J_1 qd = 0`` is linear in ``qd``) and
    makes the robot swing about the stance heel faster: the centripetal force the ground must
    supply grows with the square of the factor until only a ground that pulls could keep the
    heel on it. The normal force must be negative at the first sample: were it only later, the
    friction ratio (``|F_xy| / F_z``, unbounded as ``F_z`` falls to 0) would break first.

    Returns
    -------
    x, factor, violation
        The start, its factor, and the bilateral walk's phase-1 normal-force violation.
    """
    for factor in FACTORS:
        x = np.array(x_start, dtype=float)
        x[N_Q:] *= factor
        traj = simulate(x, bilateral=True)
        t0 = traj.segments[0].t[0]
        pulls = [v for v in traj.violations if (v.step, v.phase, v.quantity) ==
                 (0, 1, "min_normal_force_N") and v.t_first == t0]
        if pulls:
            return x, factor, pulls[0]
    pytest.fail(f"no velocity scale in {FACTORS} makes the phase-1 contact pull at once")


def _check_pull_ends_the_walk(uni, bil, pull):
    """The unilateral walk ends at the pull, with it as its reason; the bilateral one goes on."""
    assert pull.value < pull.limit == 0.0  # the ground's own limit: it can only push
    assert uni.status == "inadmissible" and uni.steps_completed == 0 and not uni.events
    assert uni.reason.startswith("step 0 phase 1: min_normal_force_N = ")
    assert uni.reason.endswith("unilateral contact")
    assert f"= {pull.value:.4g} (limit 0)" in uni.reason
    first = min(uni.violations, key=lambda v: v.t_first)
    assert (first.quantity, first.value, first.t_first) == (pull.quantity, pull.value,
                                                            pull.t_first)
    # the walk stops where the ground would have had to pull: at the first sample
    assert len(uni.segments) == 1 and uni.segments[0].t.tolist() == [pull.t_first]
    # bilateral: the same violation is recorded, and the phase is integrated past it
    assert bil.status != "inadmissible"
    assert bil.segments[0].t[-1] > pull.t_first and len(bil.segments[0].t) > 1
    np.testing.assert_array_equal(bil.segments[0].x[0], uni.segments[0].x[0])


def test_a_pulling_contact_ends_the_reference_simulation(hybrid, gait):
    """HybridModel.simulate (DOP853) under the gait's open-loop inputs."""
    def simulate(x, bilateral=False):
        return hybrid.simulate(x, gait.open_loop_controller(), n_steps=1, bilateral=bilateral)

    x, factor, pull = _pulling_start(simulate, gait.x_start)
    hybrid.domains[1].check_state(x)  # a valid phase-1 state: only the ground cannot hold it
    _check_pull_ends_the_walk(simulate(x), simulate(x, bilateral=True), pull)


def test_a_pulling_contact_ends_the_compiled_rollout(orbit, rollout):
    """The compiled rollout under the closed loop, through the validation's walk_from."""
    from walkbmi.validation import orbit_start, walk_from

    def simulate(x, bilateral=False):
        return walk_from(orbit, rollout, x, xi0(), 1, bilateral=bilateral)[0]

    x, factor, pull = _pulling_start(simulate, orbit_start(orbit))
    uni, distances = walk_from(orbit, rollout, x, xi0(), 1)
    assert distances == []  # it ended before the section
    _check_pull_ends_the_walk(uni, simulate(x, bilateral=True), pull)


@pytest.fixture
def one_meganewton(orbit, monkeypatch):
    """The orbit's hybrid model asks the ground for at least 1 MN: every walk breaks it at its
    first sample, and nothing else changes (the limits only judge the walk)."""
    hybrid = orbit.closed_loop.hybrid
    monkeypatch.setattr(hybrid, "limits", dataclasses.replace(hybrid.limits,
                                                              normal_force_N=1e6))
    return hybrid.limits


def test_validation_says_its_contact_model_and_where_it_ended(orbit, rollout, one_meganewton,
                                                              tmp_path):
    from walkbmi.validation import load_trajectory, save_trajectory, validate

    uni = validate(orbit, xi0(), n_steps=2, rollout=rollout)
    bil = validate(orbit, xi0(), n_steps=2, rollout=rollout, bilateral=True)
    assert (uni.contact, bil.contact) == ("unilateral", "bilateral")
    assert uni.status == "inadmissible" and uni.steps == 0
    assert uni.reason.startswith("step 0 phase 1: min_normal_force_N = ")
    assert "(limit 1e+06)" in uni.reason and uni.reason.endswith("unilateral contact")
    # it ended before its first section crossing: no distance, no rate
    assert uni.distances == [] and uni.final_distance is None and uni.rate is None
    # the bilateral validation walks both steps past the same violations
    assert bil.status == "completed" and bil.steps == 2 > uni.steps and len(bil.distances) == 2
    assert {v.step for v in bil.violations} == {0, 1}
    s = json.loads(json.dumps(jsonable({**uni.summary("_u"), **bil.summary("_b")})))
    assert (s["contact_u"], s["contact_b"]) == ("unilateral", "bilateral")
    assert s["status_u"] == "inadmissible" and s["reason_u"] == uni.reason
    assert s["violating_steps_u"] == [0] and s["violating_steps_b"] == [0, 1]
    # the walk saved for the replay is as inadmissible as the one simulated
    save_trajectory(tmp_path / "walk.npz", uni.trajectory)
    again = load_trajectory(tmp_path / "walk.npz")
    assert (again.status, again.reason, again.steps_completed) == (uni.status, uni.reason, 0)
    assert again.violations == uni.trajectory.violations and not again.admissible
    np.testing.assert_array_equal(again.segments[-1].t, uni.trajectory.segments[-1].t)


def test_admissibility_notes_name_the_contact_model(orbit, rollout, one_meganewton):
    from walkbmi.validation import validate
    from walkbmi.viz import admissibility_note

    uni = validate(orbit, xi0(), n_steps=1, rollout=rollout)
    bil = validate(orbit, xi0(), n_steps=1, rollout=rollout, bilateral=True)
    note = admissibility_note(uni.violations, contact=uni.contact)
    assert note.startswith("unilateral contacts: ended inadmissible in step 0 (phase 1: "
                           "min normal force ")
    assert admissibility_note(bil.violations, contact=bil.contact).startswith(
        "bilateral contacts, NOT admissible in steps 0 (worst: ")
    assert admissibility_note([], contact="bilateral") == ("bilateral contacts, every step "
                                                           "admissible")
    with pytest.raises(ValueError, match="contact must be"):
        admissibility_note([], contact="sticky")


def test_a_unilateral_sample_is_classified_by_the_violation_that_ended_it(orbit, rollout,
                                                                          one_meganewton):
    from walkbmi.robustness import Sample, Study, StudyContext, run_sample
    from walkbmi.validation import orbit_start

    x_start = orbit_start(orbit)
    rows = {}
    for bilateral in (False, True):
        context = StudyContext(orbit, {"xi_star": xi0(), "xi0": xi0()},
                               Study(n=1, amplitudes=(0.005,), steps=2, bilateral=bilateral),
                               x_start=x_start, rollout=rollout)
        rows[bilateral] = run_sample(context, Sample("xi0", 0.005, 0, seed=0))
    uni, bil = rows[False], rows[True]
    assert uni["outcome"] == bil["outcome"] == "inadmissible"
    assert uni["failure"] == bil["failure"] == "inadmissible: min_normal_force_N"
    assert (uni["failure_step"], uni["steps_survived"], uni["failure_limit"]) == (0, 0, 1e6)
    assert uni["status"] == "inadmissible" and uni["steps_completed"] == 0
    assert uni["end_reason"].endswith("unilateral contact")
    assert bil["status"] == "completed" and bil["steps_completed"] == 2
