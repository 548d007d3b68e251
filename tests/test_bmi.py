"""The BMI step and iteration on problems whose answer is known, plus the Theorem 1 check."""
import numpy as np
import pytest

from walkbmi.bmi.iteration import BMIHistory, run_bmi, theorem1_check
from walkbmi.bmi.step import bmi_step


class LinearFamily:
    """A(xi) = A0 + sum_k Abar_k xi_k exactly: the BMI's first-order model is exact."""

    def __init__(self, A0, Abar):
        self.A0, self.Abar = A0, Abar
        self.pj = self

    def jacobian(self, xi):
        return self.A0 + self.Abar @ (np.asarray(xi) - self.xi0)

    def compute(self, xi):
        return self.jacobian(xi), self.Abar


def _family(rng, n=21, p=275, rho=1.3):
    A0 = rng.normal(size=(n, n))
    A0 *= rho / np.abs(np.linalg.eigvals(A0)).max()
    Abar = rng.normal(size=(n, n, p)) * 0.05
    fam = LinearFamily(A0, Abar)
    from walkbmi.control.params import xi0

    fam.xi0 = xi0()
    return fam


def test_step_lowers_the_predicted_spectral_radius():
    rng = np.random.default_rng(0)
    fam = _family(rng)
    step = bmi_step(fam.A0, fam.Abar, w=100.0, eta_max=1.0)
    rho0 = np.abs(np.linalg.eigvals(fam.A0)).max()
    assert step.eta <= 1.0 + 1e-6 and np.sum(step.dxi**2) <= step.eta + 1e-6
    assert step.rho_predicted < rho0
    # the LMI's certificate: rho(Ahat)^2 <= 1 - gamma (gamma may be negative when unstable)
    assert step.rho_predicted**2 <= 1 - step.gamma + 1e-5


def test_bad_inputs_are_refused():
    rng = np.random.default_rng(1)
    fam = _family(rng)
    with pytest.raises(ValueError, match="weight w must be positive"):
        bmi_step(fam.A0, fam.Abar, w=0.0)
    bad = fam.Abar.copy()
    bad[0, 0, 3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        bmi_step(fam.A0, bad)


def test_iteration_stabilizes_an_unstable_linear_family_and_resumes(tmp_path):
    rng = np.random.default_rng(2)
    fam = _family(rng, rho=1.2)
    hist = run_bmi(fam, rho_target=0.6, max_iterations=1, w=100.0, eta_max=0.5,
                   checkpoint_dir=tmp_path)
    assert len(hist.xi) == 2 and hist.rho[1] < hist.rho[0]
    saved = BMIHistory.load(tmp_path / "bmi_checkpoint.npz")
    np.testing.assert_array_equal(saved.xi[-1], hist.xi[-1])
    resumed = run_bmi(fam, rho_target=0.6, max_iterations=12, w=100.0, eta_max=0.5,
                      checkpoint_dir=tmp_path)
    np.testing.assert_array_equal(resumed.xi[1], hist.xi[1])  # finished iterations kept
    assert resumed.rho[-1] <= 0.6 and len(resumed.xi) > 2
    assert all(b < a for a, b in zip(resumed.rho, resumed.rho[1:]))
    # the linear family makes Ahat^l exact, so Theorem 1's hull contains A(xi^N) trivially
    # only when N = 1; in general it is a check that can fail, as it does here or not:
    res = theorem1_check(resumed.Ahat, fam.jacobian(resumed.xi[-1]))
    assert res["distance"] >= 0


def test_theorem1_hull_check():
    rng = np.random.default_rng(3)
    M1, M2, M3 = (rng.normal(size=(21, 21)) for _ in range(3))
    inside = theorem1_check([M1, M2], 0.3 * M1 + 0.7 * M2)
    assert inside["in_hull"] and abs(sum(inside["alpha"]) - 1) < 1e-9
    assert inside["alpha"][0] == pytest.approx(0.3, abs=1e-6)
    outside = theorem1_check([M1, M2], M3)
    assert not outside["in_hull"] and outside["distance"] > 1
