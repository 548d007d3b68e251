"""The robust BMI objectives (H-infinity, H2 of the ground-height input): the LMI certificates
against the norms computed independently, the iteration on an exact linear family and on the
packaged orbit, checkpoints, and bad input."""
import numpy as np
import pytest

from walkbmi.bmi.iteration import BMIHistory, run_bmi
from walkbmi.bmi.norms import h2_norm, hinf_norm
from walkbmi.bmi.robust import (certified_bound, h2_certificate, hinf_certificate,
                                performance_matrix, robust_step)
from walkbmi.control.params import N_XI, xi0


def _stable(rng, n=6, rho=0.9):
    A = rng.normal(size=(n, n))
    A *= rho / np.abs(np.linalg.eigvals(A)).max()
    return A, rng.normal(size=(n, 1)), np.diag(rng.uniform(0.5, 2.0, size=n))


def test_norms_against_brute_force():
    """The sweep's H-infinity norm against a dense grid, the H2 norm against the impulse
    response's energy (neither uses the code under test)."""
    rng = np.random.default_rng(0)
    A, B, C = _stable(rng, rho=0.95)
    theta = np.linspace(0, np.pi, 200001)
    dense = max(np.linalg.norm(C @ np.linalg.solve(np.exp(1j * t) * np.eye(6) - A, B))
                for t in theta[::50])
    assert hinf_norm(A, B, C) >= dense * (1 - 1e-12)
    assert hinf_norm(A, B, C) <= dense * 1.01
    energy, x = 0.0, B[:, 0]
    for _ in range(3000):
        energy += float((C @ x) @ (C @ x))
        x = A @ x
    assert h2_norm(A, B, C) == pytest.approx(np.sqrt(energy), rel=1e-9)
    A[0, 0] += 2.0  # unstable
    assert hinf_norm(A, B, C) == np.inf and h2_norm(A, B, C) == np.inf


def test_bounded_real_certificate_bounds_the_norm_and_is_tight():
    rng = np.random.default_rng(1)
    for _ in range(3):
        A, B, C = _stable(rng)
        true = hinf_norm(A, B, C)
        P, gamma, _, _ = hinf_certificate(A, B, C)
        bound = certified_bound("hinf", P, A, B, C)
        assert bound >= true * (1 - 1e-12)  # a P proves an upper bound
        assert bound <= true * 1.001 and gamma <= true * 1.001  # and at the optimum, a tight one
        # P certifies nothing for a system with twice the gain
        assert certified_bound("hinf", P, A, 2 * B, C) >= 2 * true * (1 - 1e-12)


def test_h2_certificate_bounds_the_norm():
    rng = np.random.default_rng(2)
    A, B, C = _stable(rng)
    true = h2_norm(A, B, C)
    P0, b0 = h2_certificate(A, B, C, slack=0.0)
    assert b0 == pytest.approx(true, rel=1e-9)
    P, b = h2_certificate(A, B, C)
    assert b >= true and certified_bound("h2", P, A, B, C) == pytest.approx(b)
    Q = P - C.T @ C - A.T @ P @ A
    assert np.linalg.eigvalsh(Q).min() > 0  # room for the dxi-block


class RobustFamily:
    """A(xi), B(xi) affine in xi: the first-order model is exact."""

    def __init__(self, A0, Abar, B0, Bbar):
        self.A0, self.Abar, self.B0, self.Bbar = A0, Abar, B0, Bbar
        self.pj = self

    def jacobians(self, xi):
        d = np.asarray(xi) - xi0()
        return self.A0 + self.Abar @ d, self.B0 + self.Bbar @ d

    def jacobian(self, xi):
        return self.jacobians(xi)[0]

    def compute(self, xi):
        return self.jacobian(xi), self.Abar

    def compute_disturbance(self, xi):
        A, B = self.jacobians(xi)
        return A, self.Abar, B, self.Bbar


def _family(rng, n=6, p=N_XI):
    A0, B0, _ = _stable(rng, n, rho=0.9)
    return RobustFamily(A0, rng.normal(size=(n, n, p)) * 0.01, B0,
                        rng.normal(size=(n, 1, p)) * 0.01)


@pytest.mark.parametrize("objective", ["hinf", "h2"])
def test_robust_iteration_lowers_the_norm_and_round_trips_the_checkpoint(objective, tmp_path):
    fam = _family(np.random.default_rng(3))
    rho0 = np.abs(np.linalg.eigvals(fam.A0)).max()
    hist = run_bmi(fam, objective=objective, max_iterations=1, eta_max=0.05, kappa=None,
                   mu=0.0, rho_target=0.8, checkpoint_dir=tmp_path, performance_weight=2.0)
    assert len(hist.xi) == 2 and hist.norm_true[1] < hist.norm_true[0]
    assert hist.rho[1] <= max(0.8, rho0)
    # the model is exact: its norm is the true one, and the certificate bounds it
    assert hist.norm_predicted[0] == pytest.approx(hist.norm_true[1], rel=1e-9)
    assert hist.norm_certified[0] >= hist.norm_true[1] * (1 - 1e-9)
    saved = BMIHistory.load(tmp_path / "bmi_checkpoint.npz")
    assert saved.objective == objective and saved.performance_weight == 2.0
    assert saved.norm_true == hist.norm_true and saved.norm_certified == hist.norm_certified
    with pytest.raises(ValueError, match=f"checkpoint of the '{objective}' objective"):
        run_bmi(fam, objective="rho", kappa=None, mu=0.0, checkpoint_dir=tmp_path)
    with pytest.raises(ValueError, match="performance weight"):
        run_bmi(fam, objective=objective, kappa=None, mu=0.0, checkpoint_dir=tmp_path)
    resumed = run_bmi(fam, objective=objective, max_iterations=2, eta_max=0.05, kappa=None,
                      mu=0.0, rho_target=0.8, checkpoint_dir=tmp_path, performance_weight=2.0)
    np.testing.assert_array_equal(resumed.xi[1], hist.xi[1])
    assert len(resumed.xi) == 3 and resumed.norm_true[2] < resumed.norm_true[1]


def test_a_rho_checkpoint_is_not_resumed_by_a_robust_objective(tmp_path):
    BMIHistory(xi=[xi0()], rho=[0.9]).save(tmp_path / "bmi_checkpoint.npz")
    fam = _family(np.random.default_rng(4))
    with pytest.raises(ValueError, match="checkpoint of the 'rho' objective"):
        run_bmi(fam, objective="hinf", kappa=None, mu=0.0, checkpoint_dir=tmp_path)


def test_bad_objectives_and_weights_are_refused(tmp_path, capsys):
    fam = _family(np.random.default_rng(5))
    with pytest.raises(ValueError, match="unknown BMI objective 'hoo'; valid: rho, hinf, h2"):
        run_bmi(fam, objective="hoo", kappa=None, mu=0.0)
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="performance weight must be finite and > 0"):
            run_bmi(fam, objective="hinf", performance_weight=bad, kappa=None, mu=0.0)
    with pytest.raises(ValueError, match="performance weight must be finite and > 0"):
        performance_matrix(np.r_[np.ones(20), 0.0])
    with pytest.raises(ValueError, match="hinf or h2"):
        robust_step(fam.A0, fam.Abar, fam.B0, fam.Bbar, objective="rho")
    unstable = RobustFamily(np.diag([1.1, 0.5]), np.zeros((2, 2, N_XI)), np.ones((2, 1)),
                            np.zeros((2, 1, N_XI)))
    with pytest.raises(ValueError, match="needs a stable start"):
        run_bmi(unstable, objective="hinf", kappa=None, mu=0.0)
    from walkbmi.cli import main

    assert main(["bmi", "--objective", "hoo", "--out", str(tmp_path)]) == 2
    assert "valid: rho, hinf, h2" in capsys.readouterr().err
    assert main(["bmi", "--objective", "hinf", "--performance-weight", "-1",
                 "--out", str(tmp_path)]) == 2
    assert "performance weight" in capsys.readouterr().err


@pytest.mark.slow
def test_one_hinf_iteration_on_the_packaged_orbit(poincare_jacobian, xi_star):
    """One H-infinity iteration from the packaged rho design (stable, whatever the output gains
    make of xi0): the true norm (A, B recomputed at the new xi) falls, rho keeps its bound, and
    the certificate bounds the first-order model's norm."""
    from walkbmi.poincare import Sensitivity

    hist = run_bmi(Sensitivity(poincare_jacobian), xi_start=xi_star, objective="hinf",
                   max_iterations=1, rho_target=0.8)
    assert len(hist.xi) == 2, hist.rejected
    assert hist.norm_true[1] < hist.norm_true[0]
    assert hist.rho[1] <= max(0.8, hist.rho[0])
    assert hist.norm_certified[0] >= hist.norm_predicted[0] * (1 - 1e-9)
    A, B = poincare_jacobian.jacobians(hist.xi[1])
    assert hinf_norm(A, B, np.eye(21)) == pytest.approx(hist.norm_true[1], rel=1e-9)


def test_a_robust_run_stops_where_no_step_lowers_the_true_norm():
    """A model whose sensitivity points the wrong way (the true family moves with -Abar): every
    step raises the true norm, and after NORM_MISSES of them the run stops, saying why."""
    from walkbmi.bmi.iteration import NORM_MISSES

    fam = _family(np.random.default_rng(6))
    wrong = RobustFamily(fam.A0, -fam.Abar, fam.B0, -fam.Bbar)
    wrong.compute_disturbance = fam.compute_disturbance  # the model of the other family
    hist = run_bmi(wrong, objective="hinf", max_iterations=3, eta_max=0.05, kappa=None, mu=0.0)
    assert len(hist.xi) == 1 and len(hist.rejected) == NORM_MISSES
    assert "did not lower the hinf norm" in hist.stopped


def test_packaged_hinf_design_is_what_its_history_says(orbit, poincare_jacobian):
    """The packaged H-infinity design (notebook 10): its last iterate is the packaged xi, the
    true norm and rho recomputed from A, B at that xi are the history's, rho keeps the bound of
    the run, and each step lowered the true norm."""
    from walkbmi.control import default_bmi_history_path, default_xi_path, load_xi

    hist = BMIHistory.load(default_bmi_history_path("hinf"))
    xi = load_xi(default_xi_path("hinf"), orbit)  # refuses a file made for another orbit
    assert hist.objective == "hinf" and np.array_equal(np.asarray(hist.xi[-1]), xi)
    A, B = poincare_jacobian.jacobians(xi)
    assert hinf_norm(A, B, np.eye(21)) == pytest.approx(hist.norm_true[-1], rel=1e-6)
    rho = np.abs(np.linalg.eigvals(A)).max()
    assert rho == pytest.approx(hist.rho[-1], abs=1e-8) and rho <= 0.8
    assert all(b < a for a, b in zip(hist.norm_true, hist.norm_true[1:]))
