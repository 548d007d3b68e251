"""The fast closed-loop rollout, the perturbed start, the xi files and the validation stage."""
import json

import numpy as np
import pytest

from walkbmi.control.params import N_XI, XiError, xi0


def test_guard_expressions_match_the_hybrid_model(orbit, model, rng):
    import casadi as ca

    cl = orbit.closed_loop
    for i in (1, 2, 3):  # the expression the rollout's stepper embeds
        fn = ca.Function("g", [cl.x_sx], [cl.hybrid.guards[i].sx(cl.x_sx)])
        for _ in range(3):
            x = orbit.x_star + 0.05 * rng.normal(size=28)
            assert float(fn(x)) == pytest.approx(float(cl.hybrid.guards[i].value(x)), abs=1e-12)


def test_rollout_reproduces_the_orbit(orbit, rollout):
    """One step from the fixed point returns to it: the rollout's own error, << 1e-6."""
    xi = xi0()
    cl = orbit.closed_loop
    x_plus, _ = cl.hybrid.reset(1, orbit.x_star)
    hits = []
    traj = rollout.simulate(x_plus, xi, 3, start_phase=2, on_section=lambda k, x: hits.append(x))
    assert traj.status == "completed" and len(hits) == 2
    for x in hits:
        assert np.abs(x - orbit.x_star).max() < 1e-7


def test_rollout_agrees_with_the_reference_simulator(orbit, rollout):
    """Off the orbit, against HybridModel.simulate (adaptive DOP853, Python feedback)."""
    from walkbmi.validation import Perturbation, perturbed_start
    from walkbmi.poincare.map import poincare_map

    cl = orbit.closed_loop
    _, rec = poincare_map(cl, orbit.x_star, xi0(), record=True)
    x0 = perturbed_start(cl.hybrid, rec["start"][1],
                         Perturbation(yaw_deg=0.3, roll_deg=0.1, pitch_deg=0.1, torso_rate=0.01,
                                      joint_rate=0.01))
    fast = rollout.simulate(x0, xi0(), 1, check_admissibility=False)
    ref = cl.hybrid.simulate(x0, cl.controller(xi0()), n_steps=1, check_admissibility=False)
    assert fast.status == ref.status == "completed"
    for ef, er in zip(fast.events, ref.events):
        assert ef.t == pytest.approx(er.t, abs=1e-8)
        assert np.abs(ef.x_plus - er.x_plus).max() < 1e-6


def test_perturbed_start_is_a_phase1_state(orbit, model):
    from walkbmi.poincare.map import poincare_map
    from walkbmi.validation import Perturbation, perturbed_start

    cl = orbit.closed_loop
    _, rec = poincare_map(cl, orbit.x_star, xi0(), record=True)
    x_nom = rec["start"][1]
    x0 = perturbed_start(cl.hybrid, x_nom, Perturbation())
    cl.hybrid.domains[1].check_state(x0)  # heel on its point, J qdot = 0
    np.testing.assert_allclose(model.point("st_h", x0[:14]), model.point("st_h", x_nom[:14]),
                               atol=1e-12)
    p = Perturbation()
    assert np.degrees(x0[3] - x_nom[3]) == pytest.approx(p.yaw_deg, abs=0.2)
    for k in ("h", "rt", "lt"):  # the swing foot, lifting off at this instant, is moved up
        assert model.point(f"sw_{k}", x0[:14])[2] >= model.point(f"sw_{k}", x_nom[:14])[2] - 1e-9


def test_decay_rate_of_a_geometric_sequence():
    from walkbmi.validation import decay_rate

    d = 0.3 * 0.8 ** np.arange(60)
    d[40:] = 3e-9  # the integration floor is excluded
    assert decay_rate(d) == pytest.approx(0.8, rel=1e-9)


def test_xi_file_roundtrip_and_refusals(orbit, tmp_path):
    from walkbmi.control.xifile import load_xi, save_xi, xi_metadata

    xi = xi0() + 0.01
    path = save_xi(tmp_path / "xi.npz", xi, orbit, rho=0.5)
    np.testing.assert_array_equal(load_xi(path, orbit), xi)
    assert xi_metadata(path)["rho"] == 0.5
    # a file made for another orbit (other fingerprint) is refused, naming the remedy
    with np.load(path) as z:
        meta = json.loads(str(z["metadata"]))
    meta["orbit"] = "0000:1111"
    np.savez(tmp_path / "other.npz", xi=xi, metadata=np.array(json.dumps(meta)))
    with pytest.raises(XiError, match="another orbit"):
        load_xi(tmp_path / "other.npz", orbit)
    np.save(tmp_path / "short.npy", np.zeros(N_XI - 1))
    with pytest.raises(XiError):
        load_xi(tmp_path / "short.npy")
    with pytest.raises(XiError, match="does not exist"):
        load_xi(tmp_path / "missing.npz")


@pytest.mark.slow
def test_packaged_design_is_stable_and_walks(orbit, rollout, poincare_jacobian):
    """The committed xi* (documented in its metadata) has the recorded rho(A) < 1 and below
    rho(A(xi0)) (which may exceed 1: shape-only outputs need not stabilize), and a 100-step unilateral run from the documented perturbed start keeps every step
    admissible and converges to <= 1e-6 at the rate rho."""
    from walkbmi.control.params import xi0
    from walkbmi.control.xifile import default_xi_path, load_xi, xi_metadata
    from walkbmi.validation import validate

    xi = load_xi(default_xi_path(), orbit)
    rho = np.abs(np.linalg.eigvals(poincare_jacobian.jacobian(xi))).max()
    assert rho < 1 and rho < np.abs(np.linalg.eigvals(poincare_jacobian.jacobian(xi0()))).max()
    assert rho == pytest.approx(xi_metadata(default_xi_path())["rho"], abs=1e-6)
    res = validate(orbit, xi, n_steps=100, rollout=rollout)
    assert res.contact == "unilateral"
    assert res.status == "completed" and res.steps == 100, res.reason
    assert res.admissible and res.violations == []
    assert res.final_distance <= 1e-6
    assert res.rate == pytest.approx(rho, abs=0.05)


def test_a_fall_is_a_result_not_a_crash(orbit, rollout):
    """A push too large for the controller: with bilateral contacts (held whatever the ground
    would have to carry) the walk goes on until the robot falls; with unilateral contacts it
    ends no later, at its first violated condition."""
    from walkbmi.validation import Perturbation, validate

    push = Perturbation(yaw_deg=10, roll_deg=5, pitch_deg=5, torso_rate=1.0, joint_rate=1.0)
    res = validate(orbit, xi0(), n_steps=5, rollout=rollout, perturbation=push, bilateral=True)
    assert res.contact == "bilateral"
    assert res.status == "fell" and res.steps < 5
    assert "step" in res.reason and ("ground" in res.reason or "torso" in res.reason
                                     or "non-finite" in res.reason)
    uni = validate(orbit, xi0(), n_steps=5, rollout=rollout, perturbation=push)
    assert uni.contact == "unilateral" and uni.status in ("inadmissible", "fell")
    assert uni.steps <= res.steps and uni.trajectory.segments[-1].t[-1] <= \
        res.trajectory.segments[-1].t[-1]
    if uni.status == "inadmissible":
        assert uni.reason.endswith("unilateral contact") and uni.violations
