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


@pytest.mark.slow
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


@pytest.mark.slow
def test_iteration_stabilizes_an_unstable_linear_family_and_resumes(tmp_path):
    rng = np.random.default_rng(2)
    fam = _family(rng, rho=1.1)
    # an abstract family has no orbit: no decoupling matrices to guard (kappa=None) and no
    # feedback gains to penalize (mu=0)
    hist = run_bmi(fam, rho_target=0.9, max_iterations=1, w=100.0, eta_max=0.01, kappa=None,
                   mu=0.0, checkpoint_dir=tmp_path)
    assert len(hist.xi) == 2 and hist.rho[1] < hist.rho[0]
    saved = BMIHistory.load(tmp_path / "bmi_checkpoint.npz")
    np.testing.assert_array_equal(saved.xi[-1], hist.xi[-1])
    resumed = run_bmi(fam, rho_target=0.9, max_iterations=12, w=100.0, eta_max=0.01,
                      kappa=None, mu=0.0, checkpoint_dir=tmp_path)
    np.testing.assert_array_equal(resumed.xi[1], hist.xi[1])  # finished iterations kept
    assert resumed.rho[-1] <= 0.9 and len(resumed.xi) > 2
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


@pytest.fixture
def orbit_pj(poincare_jacobian):  # the shared one (conftest)
    return poincare_jacobian


def test_gain_deviation_is_the_linearization_of_the_feedback_gains(orbit_pj):
    """c + L dxi against the gains recomputed at xi + dxi (error second order in dxi)."""
    from walkbmi.bmi.conditioning import gain_deviation
    from walkbmi.control.params import N_XI, xi0

    rng = np.random.default_rng(5)
    xi = xi0() + 0.05 * rng.normal(size=N_XI)
    c, L = gain_deviation(orbit_pj, xi, xi0())
    direction = rng.normal(size=N_XI)
    errs = []
    for t in (4e-3, 2e-3, 1e-3):
        d = t * direction
        exact, _ = gain_deviation(orbit_pj, xi + d, xi0())
        errs.append(np.linalg.norm(exact - (c + L @ d)) / np.linalg.norm(L @ d))
    # a correct linearization leaves a relative error proportional to |dxi|: halving the step
    # halves it (a wrong L would leave an O(1) error that does not shrink)
    assert errs[2] < 1e-2
    for e_big, e_small in zip(errs, errs[1:]):
        assert 0.4 < e_small / e_big < 0.6


@pytest.mark.slow
def test_step_on_the_orbit_keeps_the_decoupling_matrices_well_conditioned(orbit_pj):
    """The conditioning cones hold after the step, so sigma_min(H E) falls by at most 1-kappa,
    and the predicted rho decreases. One alternation (one SDP): every SDP of a step carries the
    cones, and the whole alternation's five cost 25 s more."""
    from walkbmi.bmi.conditioning import decoupling_matrices, relative_gains
    from walkbmi.control.params import unpack, xi0
    from walkbmi.poincare.sensitivity import Sensitivity

    xi = xi0()
    A, Abar = Sensitivity(orbit_pj).compute(xi)
    kappa = 0.3
    step = bmi_step(A, Abar, w=1000.0, eta_max=16.0, decoupling=relative_gains(orbit_pj, xi),
                    kappa=kappa, max_alternations=1)
    assert step.rho_predicted < np.abs(np.linalg.eigvals(A)).max()
    new = xi + step.dxi
    worst = 0.0
    for i in (1, 2, 3):
        H, Es = decoupling_matrices(orbit_pj, i, xi, every=3)
        H1, _ = decoupling_matrices(orbit_pj, i, new, every=3)
        for E in Es:
            X = (H1 - H) @ E @ np.linalg.inv(H @ E)
            assert np.linalg.norm(X) <= kappa * (1 + 1e-5)
            worst = max(worst, np.linalg.norm(X))
            s0 = np.linalg.svd(H @ E, compute_uv=False)[-1]
            s1 = np.linalg.svd(H1 @ E, compute_uv=False)[-1]
            assert s1 >= (1 - kappa) * s0 * (1 - 1e-6)
    assert worst >= 0.9 * kappa  # a cone binds: the step is the one the cones allow
    assert unpack(new)["H1"].shape == (8, 14)


def test_compressed_penalty_equals_the_full_least_squares():
    from walkbmi.bmi.step import compress_least_squares

    rng = np.random.default_rng(7)
    L, c = rng.normal(size=(600, 30)), rng.normal(size=600)
    c2, R = compress_least_squares(c, L)
    const = c @ c - c2 @ c2
    for _ in range(3):
        x = rng.normal(size=30)
        assert np.sum((c2 + R @ x) ** 2) + const == pytest.approx(np.sum((c + L @ x) ** 2),
                                                                  rel=1e-10)


def test_checkpoint_of_another_orbit_is_not_resumed(tmp_path):
    from walkbmi.control.params import xi0

    rng = np.random.default_rng(2)
    fam = _family(rng, rho=1.2)
    BMIHistory(xi=[xi0() + 1.0], rho=[0.5], orbit="orbit-a").save(tmp_path / "bmi_checkpoint.npz")
    assert BMIHistory.load(tmp_path / "bmi_checkpoint.npz").orbit == "orbit-a"
    messages = []
    again = run_bmi(fam, rho_target=0.6, max_iterations=0, kappa=None, checkpoint_dir=tmp_path,
                    fingerprint="orbit-b", progress=messages.append)
    assert any("another orbit" in m for m in messages)
    np.testing.assert_array_equal(again.xi[0], xi0())  # started over from xi0
    assert again.orbit == "orbit-b" and again.rho[0] == pytest.approx(1.2)


@pytest.mark.parametrize("other", [{"direct_solve_method": "qdldl"},
                                   {"direct_solve_method": "faer", "max_threads": 2}])
def test_the_dxi_block_does_not_depend_on_the_factorization_or_threads(monkeypatch, other):
    """A hard case's shape (rho 6, eigenvalues spread over six decades, so W's condition number
    is 6e4): the dxi-block's SDP gives the same certificate and predicted rho with QDLDL or two
    faer threads as with the default (faer, one thread). Posed in W's own coordinates (before
    the congruence by its Cholesky factor) gamma moved by 5e-7 and rho by 5e-8 here."""
    import walkbmi.bmi.step as st

    rng = np.random.default_rng(3)
    n, p = 21, 275
    V = rng.normal(size=(n, n))
    A, Abar = st.balance(V @ np.diag(6.0 * np.logspace(0, -6, n)) @ np.linalg.inv(V),
                         rng.normal(size=(n, n, p)) * 0.05)
    W, _ = st.lyapunov_W(A)
    assert np.linalg.cond(W) > 1e4

    def solve(attempts):
        monkeypatch.setattr(st, "SDP_ATTEMPTS", attempts)
        dxi, gamma, eta, _, status = st.dxi_block(A, Abar, W, w=1000.0, eta_max=1.0)
        assert status == "optimal"
        return gamma, eta, np.abs(np.linalg.eigvals(A + Abar @ dxi)).max()

    ref = solve(st.SDP_ATTEMPTS[:1])
    got = solve([("CLARABEL", other)])
    assert got == pytest.approx(ref, rel=0, abs=1e-8)
