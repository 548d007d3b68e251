"""Uneven ground and pushes (walkbmi.hybrid.disturbance): physics of the push, the moved guard,
both simulators agreeing on disturbed walks, and the flat ground reproduced at height 0."""
import numpy as np
import pytest

from walkbmi.hybrid.disturbance import (Disturbance, DisturbanceError, Push, apply_push,
                                        fall_offsets)


def _momentum(model, x):
    """Linear momentum M dcom/dt by a central difference of the centre of mass along qd."""
    q, qd = x[:14], x[14:]
    eps = 1e-6
    return model.total_mass() * (model.com(q + eps * qd) - model.com(q - eps * qd)) / (2 * eps)


@pytest.mark.parametrize("phase", [1, 2])
def test_push_changes_momentum_by_the_push_and_the_contact_impulse(model, hybrid, orbit, phase):
    x = orbit.x_star
    if phase == 2:
        x = hybrid.reset(1, x)[0]
    impulse = np.array([3.0, -7.0, 1.0])
    x_plus, lam = apply_push(hybrid, phase, x, impulse)
    J, _ = hybrid.domains[phase].jacobian(x_plus[:14])
    assert np.max(np.abs(J @ x_plus[14:])) < 1e-12          # the contacts held
    assert np.array_equal(x_plus[:14], x[:14])               # no jump in configuration
    # Newton for impulses: the change of linear momentum is the sum of the external impulses
    change = _momentum(model, x_plus) - _momentum(model, x)
    np.testing.assert_allclose(change, impulse + lam[:3], atol=1e-6)


def test_push_does_no_work_against_held_contacts_and_adds_energy_for_a_small_push(hybrid, orbit,
                                                                                 model):
    x = orbit.x_star
    x_plus, _ = apply_push(hybrid, 1, x, np.zeros(3))
    np.testing.assert_allclose(x_plus, x, atol=1e-12)   # no push, no change
    # the kinetic energy change of an impulse f on a held system is P.v + |P|^2 / 2 m_eff > P.v
    p = np.array([0.0, 1e-3, 0.0])
    x_plus, _ = apply_push(hybrid, 1, x, p)
    ke = model.energy(x[:14], x[14:])[0]
    ke_plus = model.energy(x_plus[:14], x_plus[14:])[0]
    v_base = x[14:17]
    assert ke_plus - ke == pytest.approx(p @ v_base, rel=1e-2)


def test_disturbance_arithmetic_and_errors(hybrid):
    d = Disturbance(tile_heights=(0.02, -0.01, 0.0))
    assert [d.heel_strike_height(k) for k in range(4)] == pytest.approx([0.02, -0.03, 0.01, 0.0])
    assert d.swing_ground(0) == 0.0 and d.swing_ground(1) == pytest.approx(-0.03)
    assert d.swing_ground(2) == 0.0          # behind +0.03, ahead +0.01: the stance tile is lowest
    assert d.swing_ground(3) == pytest.approx(-0.01)
    assert list(fall_offsets(hybrid, 3, -0.01)) == [0.0, 0.0, -0.01, -0.01]  # stance heel not
    with pytest.raises(DisturbanceError, match="finite"):
        Disturbance(tile_heights=(np.nan,))
    with pytest.raises(DisturbanceError, match="one push per"):
        Disturbance(pushes=(Push(0, 1, 0.1, (1, 0, 0)), Push(0, 1, 0.2, (1, 0, 0))))
    with pytest.raises(DisturbanceError, match="3 finite numbers"):
        Push(0, 1, 0.1, (1, 0))
    with pytest.raises(DisturbanceError, match="time"):
        Push(0, 1, -0.1, (1, 0, 0))


@pytest.fixture(scope="module")
def walks(orbit):
    """Three-step walks of xi*: on tiles with a push (both simulators), under a zero push and
    undisturbed (the fast rollout)."""
    from walkbmi.control.rollout import Rollout
    from walkbmi.control.xifile import default_xi_path, load_xi
    from walkbmi.validation import orbit_start

    cl = orbit.closed_loop
    xi = load_xi(default_xi_path(), orbit)
    x0 = orbit_start(orbit)
    rollout = Rollout(cl)
    out = {}
    # one walk on tiles with a push in it (each reference walk costs 35 s)
    for name, d in {"disturbed": Disturbance(tile_heights=(0.002, -0.001, 0.0),
                                             pushes=(Push(1, 3, 0.03, (0.3, 0.0, 0.0)),)),
                    "push": Disturbance(pushes=(Push(1, 3, 0.03, (0.0, 0.0, 0.0)),)),
                    }.items():
        # the reference at rtol 1e-12: at its default 1e-10 it is itself 1.7e-6 from the
        # 1e-12 walk (measured), where the fast rollout is 3-4e-9 from it. The zero push is
        # compared with the undisturbed fast walk only: no reference (35 s) for it
        ref = None if name == "push" else cl.hybrid.simulate(
            x0, cl.controller(xi), n_steps=3, disturbance=d, samples_per_phase=30,
            bilateral=True, rtol=1e-12, atol=1e-12)
        fast = rollout.simulate(x0, xi, n_steps=3, disturbance=d, bilateral=True)
        out[name] = (d, ref, fast)
    out["flat"] = rollout.simulate(x0, xi, n_steps=3, bilateral=True)
    return out


def test_heel_strikes_on_the_tile_and_the_next_step_starts_on_it(walks, model):
    d, ref, fast = walks["disturbed"]
    for traj in (ref, fast):
        assert traj.status == "completed"
        strikes = [e for e in traj.events if e.kind == "swing-heel strike"]
        for k, ev in enumerate(strikes):
            # the swing heel reaches the next tile (in the stance tile's frame) ...
            assert model.point("sw_h", ev.x_minus[:14])[2] == pytest.approx(
                d.heel_strike_height(k), abs=1e-9)
            # ... and the next step starts with its stance heel at 0 (the tile's frame)
            assert abs(model.point("st_h", ev.x_plus[:14])[2]) < 1e-9


def test_both_simulators_agree_on_disturbed_walks(walks):
    _, ref, fast = walks["disturbed"]
    assert ref.status == fast.status == "completed"
    assert [s.phase for s in ref.segments] == [s.phase for s in fast.segments]
    np.testing.assert_allclose(fast.final_state(), ref.final_state(), atol=1e-7)
    assert len(ref.events) == len(fast.events) > 0
    for a, b in zip(ref.events, fast.events):
        assert a.t == pytest.approx(b.t, abs=1e-7)
    assert len(ref.pushes) == len(fast.pushes) == 1
    for traj in (ref, fast):   # the push lands on its instant, and splits its phase in two
        p = traj.pushes[0]
        phase_start = next(s.t[0] for s in traj.segments if (s.step, s.phase) == (1, 3))
        assert p.t - phase_start == pytest.approx(0.03, abs=1e-12)
        assert sum((s.step, s.phase) == (1, 3) for s in traj.segments) == 2


def test_a_zero_push_walks_like_the_undisturbed_walk(walks):
    _, _, fast = walks["push"]
    flat = walks["flat"]
    np.testing.assert_allclose(fast.final_state(), flat.final_state(), atol=1e-9)


def test_a_push_the_foot_cannot_carry_ends_the_walk_at_the_push(orbit):
    """Its contact impulse, spread over the push's 0.1 s, on top of the wrench before it: a
    sideways 20 N s on a flat foot without ankle roll tips the foot (CoP outside)."""
    from walkbmi.control.rollout import Rollout
    from walkbmi.control.xifile import default_xi_path, load_xi
    from walkbmi.validation import orbit_start

    xi = load_xi(default_xi_path(), orbit)
    rollout = Rollout(orbit.closed_loop)
    for magnitude, ends in ((20.0, True), (0.2, False)):
        d = Disturbance(pushes=(Push(0, 2, 0.1, (magnitude, 0.0, 0.0)),))
        traj = rollout.simulate(orbit_start(orbit), xi, 1, disturbance=d)
        assert traj.pushes[0].mean_wrench is not None
        pushed = [v for v in traj.violations if v.quantity.startswith("push ")]
        assert bool(pushed) == ends, (magnitude, traj.reason)
        if ends:
            assert traj.status == "inadmissible" and "push cop_margin_m" in traj.reason
            assert pushed[0].t == pytest.approx(traj.pushes[0].t)


def test_a_push_at_a_phase_start_is_checked_like_one_inside_it(orbit):
    """t = 0: applied before the phase is integrated, its mean wrench checked with the phase's
    first contact forces (20 N s sideways on a flat foot cannot be carried)."""
    from walkbmi.control.rollout import Rollout
    from walkbmi.control.xifile import default_xi_path, load_xi
    from walkbmi.validation import orbit_start

    d = Disturbance(pushes=(Push(0, 2, 0.0, (20.0, 0.0, 0.0)),))
    traj = Rollout(orbit.closed_loop).simulate(orbit_start(orbit),
                                               load_xi(default_xi_path(), orbit), 1,
                                               disturbance=d)
    assert len(traj.pushes) == 1 and traj.pushes[0].mean_wrench is not None
    assert traj.status == "inadmissible" and "push cop_margin_m" in traj.reason
