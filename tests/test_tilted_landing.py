"""A foot that lands with a small roll (there is no ankle roll joint to level it) is a contact
through the sole's compliance, not a fall; a roll the sole cannot take is an inadmissible
landing, reported with its value (walkbmi.hybrid.admissibility, GROUND_TOL)."""
import numpy as np
import pytest

from walkbmi.coordinates import N_Q
from walkbmi.hybrid.admissibility import GROUND_TOL
from walkbmi.hybrid.simulator import project_velocity
from walkbmi.model.kinematics import rotation
from walkbmi.validation import rotate_about_stance_heel


def tilted_section_state(orbit, roll_deg):
    """The orbit's toe-strike state with the whole robot rolled about the stance heel's forward
    axis: the toe midpoint stays on the toe-strike guard and the toes land ``w/2 sin(roll)``
    below and above the ground."""
    cl = orbit.closed_loop
    x = orbit.x_star.copy()
    q = rotate_about_stance_heel(cl.model, x[:N_Q], rotation("y", np.deg2rad(roll_deg)))
    qd = project_velocity(cl.hybrid.domains[1], q, x[N_Q:])
    return np.concatenate([q, qd])


def toe_heights(model, x):
    pts = model.points(x[:N_Q])
    return pts["st_rt"][2], pts["st_lt"][2]


def test_a_tenth_of_a_degree_landing_roll_walks_on(orbit, rollout, xi_star, model):
    x0 = tilted_section_state(orbit, 0.1)
    low, high = sorted(toe_heights(model, x0))
    assert low < -5e-5 and high > 5e-5  # one toe below the plane, as in the basin's falls
    traj = rollout.simulate(x0, xi_star, n_steps=3)
    assert traj.status == "completed", traj.reason
    assert traj.violations == []
    tilt = [ev for ev in traj.events if ev.kind == "toe strike"][0]
    assert max(abs(z) for z in toe_heights(model, tilt.x_minus)) < GROUND_TOL


def test_a_landing_roll_the_sole_cannot_take_ends_the_walk(orbit, rollout, xi_star, model):
    x0 = tilted_section_state(orbit, 2.0)
    depth = max(abs(z) for z in toe_heights(model, x0))
    assert depth > GROUND_TOL
    traj = rollout.simulate(x0, xi_star, n_steps=1)
    assert traj.status == "inadmissible"
    assert "landing_tilt_m" in traj.reason
    v = [v for v in traj.violations if v.quantity == "toe strike landing_tilt_m"][0]
    assert v.limit == GROUND_TOL
    # the tilt at the toe strike the walk reached (the rolled start is a little off the guard)
    landing = traj.events[-1]
    assert landing.kind == "toe strike"
    assert v.value == pytest.approx(max(abs(z) for z in toe_heights(model, landing.x_minus)),
                                    rel=1e-9)
    bilateral = rollout.simulate(x0, xi_star, n_steps=1, bilateral=True)
    assert bilateral.status != "inadmissible" and bilateral.violations
