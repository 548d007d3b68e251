"""The unilateral toe strike: a landing whose flat impulse would pull at a toe goes heel and
first toe, then flat (walkbmi.hybrid.landing); the orbit's own landing stays flat."""
import numpy as np
import pytest

from walkbmi.coordinates import IDX, N_Q
from walkbmi.hybrid.impulses import decompose_on_points, impulsive_wrench
from walkbmi.hybrid.landing import SequentialLanding, sequential_toe_strike
from walkbmi.hybrid.simulator import project_velocity


@pytest.fixture(scope="module")
def rolling_landing(orbit):
    """The orbit's toe-strike state with the torso rolling: the flat impulse needs a couple
    about the forward axis that only a pulling toe could give."""
    hyb = orbit.closed_loop.hybrid
    x = orbit.x_star.copy()
    for rate in np.geomspace(0.05, 5.0, 30):
        qd = x[N_Q:].copy()
        qd[IDX["roll"]] += rate
        qd = project_velocity(hyb.domains[1], x[:N_Q], qd)
        xr = np.concatenate([x[:N_Q], qd])
        if impulsive_wrench(hyb.model, hyb.impacts[1], xr).cop_margin < -0.01:
            return xr
    pytest.fail("no roll rate up to 5 rad/s moved the flat impulse's CoP off the foot")


def test_the_orbit_lands_flat(orbit):
    hyb = orbit.closed_loop.hybrid
    flat = hyb.impacts[1](orbit.x_star)[1]
    assert sequential_toe_strike(hyb, orbit.x_star, flat) is None
    ev, res = hyb.transition(1, 0, 0.0, orbit.x_star, unilateral=True)
    assert not isinstance(res, SequentialLanding)


def test_a_rolling_landing_goes_heel_and_toe_first(orbit, model, rolling_landing):
    hyb = orbit.closed_loop.hybrid
    x = rolling_landing
    q = x[:N_Q]
    flat = hyb.impacts[1](x)[1]
    pts = model.points(q)
    normals = decompose_on_points([pts[n] for n in ("st_h", "st_rt", "st_lt")], flat.impulse[:3],
                                  flat.impulse[3:])[:, 2]
    seq = sequential_toe_strike(hyb, x, flat)
    assert isinstance(seq, SequentialLanding)
    # the first toe is the one the flat impulse pushes on; the line impulse pushes at both
    assert seq.first_toe == ("st_rt", "st_lt")[int(np.argmax(normals[1:]))]
    assert min(normals) < 0 and seq.line_impulses[:, 2].min() >= 0
    # after the line impact the heel and the first toe are at rest
    D = model.mass_matrix(q)
    qd1 = x[N_Q:] + np.linalg.solve(D, np.vstack([model.point_jacobian("st_h", q),
                                                   model.point_jacobian(seq.first_toe, q)]).T
                                    @ np.concatenate(seq.line_impulses))
    for p in ("st_h", seq.first_toe):
        np.testing.assert_allclose(model.point_jacobian(p, q) @ qd1, 0, atol=1e-9)
    # after the second impact the whole foot is at rest, and energy was lost
    J2 = hyb.domains[2].jacobian(q)[0]
    np.testing.assert_allclose(J2 @ seq.qd_plus, 0, atol=1e-9)
    assert seq.kinetic_energy_loss > 0
    # the simulator's unilateral transition uses it, its bilateral one stays flat
    _, uni = hyb.transition(1, 0, 0.0, x, unilateral=True)
    _, bil = hyb.transition(1, 0, 0.0, x)
    assert isinstance(uni, SequentialLanding) and not isinstance(bil, SequentialLanding)
    np.testing.assert_allclose(uni.qd_plus, seq.qd_plus)
