"""Controllers, invariant orbit and Poincare Jacobian against independent checks."""
import numpy as np
import pytest

from walkbmi.control.desired import fit_piecewise
from walkbmi.control.params import N_XI, XiError, check_xi, pack, unpack, xi0
from walkbmi.poincare import section


@pytest.fixture
def jac(poincare_jacobian):  # the shared one (conftest)
    return poincare_jacobian


def test_xi_packing_roundtrip_and_xi0():
    assert N_XI == 275 == 23 * 11 + 22
    rng = np.random.default_rng(0)
    xi = rng.normal(size=N_XI)
    mats = unpack(xi)
    assert mats["H1"].shape == (8, 14) and mats["H2"].shape == (7, 14)
    assert mats["K2"].shape == (1, 28) and mats["H3"].shape == (8, 14)
    assert np.all(mats["H1"][:, :3] == 0) and np.all(mats["K2"][0, [0, 1, 2, 14, 15, 16]] == 0)
    np.testing.assert_array_equal(pack(**mats), xi)
    m0 = unpack(xi0())
    np.testing.assert_array_equal(m0["H1"][:, 6:], np.eye(8))
    assert np.all(m0["K2"] == 0) and m0["H2"][:, 9].sum() == 0  # no stance-ankle output


def test_bad_xi_is_named():
    with pytest.raises(XiError, match=r"shape \(275,\)"):
        check_xi(np.zeros(274))
    bad = xi0()
    bad[7] = np.nan
    with pytest.raises(XiError, match="non-finite entries at \\[7\\]"):
        check_xi(bad)


def test_piecewise_chebyshev_derivatives_match_finite_differences():
    t = np.linspace(0, 1, 300)
    f = np.c_[np.sin(3 * t), np.exp(t)]
    p = fit_piecewise(t, f, np.array([0.0, 0.3, 1.0]))
    for x in (0.1, 0.6):
        for order in (1, 2):
            fd = (p(x + 1e-5, order - 1) - p(x - 1e-5, order - 1)) / 2e-5
            np.testing.assert_allclose(p(x, order), fd, rtol=1e-6)


def test_orbit_is_invariant_for_random_xi(orbit):
    """Assumption 3: the fixed point does not move with xi, and Gamma_i = u* on the orbit."""
    from walkbmi.poincare.orbit import invariance_error

    e0 = invariance_error(orbit, xi0())
    assert e0["fixed_point_error"] <= 1e-7
    rng = np.random.default_rng(1)
    for _ in range(3):
        e = invariance_error(orbit, xi0() + 0.1 * rng.normal(size=N_XI))
        assert e["fixed_point_error"] <= 1e-7
        assert e["control_error"] <= 1e-3  # N m, against torques of tens of N m


def test_invariance_error_agrees_with_the_reference_integrator(orbit):
    """The check's rollout step (walkbmi.poincare.orbit.INVARIANCE_STEP) against DOP853: one
    closed-loop step from x* under a random xi lands on the same section state."""
    from walkbmi.control.rollout import Rollout
    from walkbmi.poincare.map import poincare_map
    from walkbmi.poincare.orbit import INVARIANCE_STEP

    xi = xi0() + 0.1 * np.random.default_rng(7).normal(size=N_XI)
    sections = []
    Rollout(orbit.closed_loop, h=INVARIANCE_STEP).simulate(
        orbit.x_star, xi, 2, check_admissibility=False,
        on_section=lambda _k, x: sections.append(x))
    reference = poincare_map(orbit.closed_loop, orbit.x_star, xi, rtol=1e-13)
    assert np.max(np.abs(sections[1] - reference)) <= 2e-8


def test_invariance_error_names_a_walk_that_ends(orbit, monkeypatch):
    from walkbmi.control.rollout import Rollout
    from walkbmi.hybrid import Trajectory
    from walkbmi.poincare.orbit import OrbitError, invariance_error

    def fell(self, x0, xi, n_steps, **options):
        traj = Trajectory()
        traj.status, traj.reason = "fell", "step 0 phase 2: torso below its limit"
        return traj

    monkeypatch.setattr(Rollout, "simulate", fell)
    with pytest.raises(OrbitError, match="ended before the next section: fell"):
        invariance_error(orbit, xi0())


def test_the_fd_check_takes_dop853_when_a_perturbed_walk_falls(orbit, jac, monkeypatch):
    """A rollout walk that ends (here: made to) does not end the check: DOP853's map, which does
    not check falls, takes its place, and the result says so."""
    import walkbmi.poincare.orbit as orbit_module
    from walkbmi.poincare import OrbitError, fd_check

    def falls(*args, **kw):
        raise OrbitError("the walk ended before the next section: fell (step 1 phase 1)")

    monkeypatch.setattr(orbit_module, "rollout_step", falls)
    check = fd_check(orbit.closed_loop, orbit.x_star, xi0(), jac.jacobian(xi0()), directions=1)
    assert check["integrator"] == "dop853" and "fell" in check["fallback"]
    assert check["relative_error"] < 1e-5


def test_orbit_lies_on_the_section(orbit, model):
    section.check_on_section(model, orbit.x_star)
    z = section.to_coordinates(orbit.x_star)
    x = section.from_coordinates(model, z, orbit.x_star[section.ELIMINATED])
    np.testing.assert_allclose(x, orbit.x_star, atol=1e-10)


def test_the_fd_check_finds_one_wrong_entry(orbit, jac, monkeypatch):
    """walkbmi.poincare.fd_check along two random directions (the poincare stage's check):
    A(xi0) passes at its Richardson-extrapolated central-difference accuracy, and one entry of A
    changed by 1 % of A's largest entry (two random entries, one at a time) raises the error a
    hundredfold.

    The three checks share their directions (one seed), so their finite differences are the
    same maps: they are simulated once (a memo of ``richardson_section_jacobian``, which
    fd_check calls) and each check compares its own A with them."""
    import walkbmi.poincare.orbit as orbit_module
    from walkbmi.poincare import fd_check

    simulated = {}
    richardson = orbit_module.richardson_section_jacobian

    def once(cl, x, xi, directions, **kw):
        key = (id(cl), np.asarray(x).tobytes(), np.asarray(xi).tobytes(), directions.tobytes())
        if key not in simulated:
            simulated[key] = richardson(cl, x, xi, directions=directions, **kw)
        return simulated[key].copy()

    monkeypatch.setattr(orbit_module, "richardson_section_jacobian", once)
    A = jac.jacobian(xi0())
    good = fd_check(orbit.closed_loop, orbit.x_star, xi0(), A, directions=2, seed=3)
    assert good["relative_error"] < 1e-5 and good["directions"] == 2
    assert good["integrator"] == "rollout"
    rng = np.random.default_rng(4)
    for _ in range(2):
        bad = A.copy()
        bad[tuple(rng.integers(0, 21, size=2))] += 0.01 * np.abs(A).max()
        wrong = fd_check(orbit.closed_loop, orbit.x_star, xi0(), bad, directions=2, seed=3)
        assert wrong["relative_error"] > 100 * good["relative_error"]
    assert len(simulated) == 1
    with pytest.raises(ValueError, match="directions"):
        fd_check(orbit.closed_loop, orbit.x_star, xi0(), A, directions=-1)


@pytest.mark.slow
def test_jacobian_matches_finite_differences(orbit, jac):
    """At a random xi off xi0, A v against Richardson-extrapolated central differences of the
    map along random directions v (A(xi0) is checked against the full finite-difference matrix
    by notebook 04, and along random directions by the poincare stage of the design test,
    tests/test_design.py, and by test_the_fd_check_finds_one_wrong_entry).

    Why directions and Richardson: with the default output gains (eps = 0.2 s) the plain central
    difference at h = 1e-4 has a truncation error of about 5e-6 of |A| at this xi (measured:
    9x larger at 3e-4) and the map's integration noise (about 1e-8 at rtol 1e-12) divided by
    2h adds as much; (4 D(h) - D(2h)) / 3 removes the h^2 term, so h can be 1e-3, where the
    noise is 10x smaller. Four directions cost 16 maps, against 42 for the matrix."""
    from walkbmi.poincare.orbit import richardson_section_jacobian

    rng = np.random.default_rng(2)
    xi = xi0() + 0.1 * rng.normal(size=N_XI)
    A = jac.jacobian(xi)
    assert A.shape == (21, 21)
    V = rng.normal(size=(4, section.DIM)).T  # four directions, drawn one after the other
    V /= np.linalg.norm(V, axis=0)
    D = richardson_section_jacobian(orbit.closed_loop, orbit.x_star, xi, h=1e-3, directions=V)
    for v, d in zip(V.T, D.T):
        assert np.linalg.norm(A @ v - d) / np.linalg.norm(A @ v) <= 1e-5


def test_monodromy_eigenvalues_are_those_of_A(jac):
    """M (28x28) maps into the 21-dim tangent space of the section: its spectrum is A's plus
    seven zeros."""
    xi = xi0()
    M = jac.monodromy(xi)
    A = jac.jacobian(xi)
    ev_M = np.linalg.eigvals(M)
    ev_A = np.linalg.eigvals(A)
    mags_M = np.sort(np.abs(ev_M))[::-1]
    mags_A = np.sort(np.abs(ev_A))[::-1]
    # eigenvalues near zero (M's seven structural zeros among them) are ill-conditioned: a
    # rounding error eps moves a k-fold zero by about eps^(1/k) (measured up to 1.3e-7 on one
    # machine, 6e-9 on another); the spectrum is compared above that floor
    big = mags_A > 1e-6
    np.testing.assert_allclose(mags_M[:big.sum()], mags_A[big], rtol=1e-5, atol=1e-7)
    assert np.all(mags_M[big.sum():] < 1e-6) and big.sum() >= 15
    assert np.all(mags_M[21:] <= 1e-7)


def test_off_section_state_is_refused(orbit, model):
    x = orbit.x_star.copy()
    x[2] += 0.01
    with pytest.raises(section.SectionError, match="heel"):
        section.check_on_section(model, x)
    with pytest.raises(section.SectionError, match="shape"):
        section.from_coordinates(model, np.zeros(20))
    from walkbmi.poincare.map import poincare_map

    with pytest.raises(section.SectionError, match="heel"):
        poincare_map(orbit.closed_loop, x, xi0())
    with pytest.raises(XiError, match="shape"):
        poincare_map(orbit.closed_loop, orbit.x_star, np.zeros(3))


def test_singular_decoupling_is_reported(orbit):
    from walkbmi.control.virtual import SingularDecouplingError

    xi = xi0()
    mats = unpack(xi)
    mats["H1"][1] = mats["H1"][0]  # two identical outputs
    x = orbit.x_star
    with pytest.raises(SingularDecouplingError, match="phase 1"):
        orbit.closed_loop.control(1, x, pack(**mats))


def test_sensitivity_matches_finite_differences_of_A(jac):
    """A-bar (21x21x275) against central differences of A along 10 random unit directions."""
    from walkbmi.poincare.sensitivity import Sensitivity

    rng = np.random.default_rng(3)
    xi = xi0() + 0.05 * rng.normal(size=N_XI)
    A, Abar = Sensitivity(jac).compute(xi)
    assert Abar.shape == (21, 21, N_XI)
    np.testing.assert_allclose(A, jac.jacobian(xi), atol=1e-10)
    for _ in range(10):
        v = rng.normal(size=N_XI)
        v /= np.linalg.norm(v)
        h = 1e-5
        fd = (jac.jacobian(xi + h * v) - jac.jacobian(xi - h * v)) / (2 * h)
        assert np.linalg.norm(Abar @ v - fd) / np.linalg.norm(fd) <= 1e-4


def _linear_map_patch(orbit, monkeypatch, integrator, falls_beyond=None):
    """P(z) = z* + (z - z*) / 2 in place of the integrator fixed_point uses; with
    ``falls_beyond`` a walk from farther than that from z* falls (OrbitError)."""
    import walkbmi.poincare.orbit as orbit_module

    z_star = section.to_coordinates(orbit.x_star)

    def linear_map(cl, x, xi, *args, **kw):
        z = section.to_coordinates(x)
        if falls_beyond is not None and np.abs(z - z_star).max() > falls_beyond:
            raise orbit_module.OrbitError("the walk ended before the next section: fell")
        x_next = section.from_coordinates(cl.model, z_star + 0.5 * (z - z_star),
                                          x[section.ELIMINATED])
        return x_next if integrator == "dop853" else (x_next, None)

    monkeypatch.setattr(orbit_module, "poincare_map" if integrator == "dop853" else "rollout_step",
                        linear_map)
    return z_star


@pytest.mark.parametrize("integrator", ["rollout", "dop853"])
def test_fixed_point_halves_a_newton_step_that_overshoots(orbit, monkeypatch, integrator):
    """On a contracting linear map P(z) = z* + (z - z*) / 2, a Jacobian that makes every full
    Newton step three times too long (overshoot: the residual doubles) still converges, by the
    halved steps, to the fixed point."""
    import walkbmi.poincare.orbit as orbit_module

    z_star = _linear_map_patch(orbit, monkeypatch, integrator)
    formed = []

    def wrong(x, xi):
        formed.append(x)
        return np.eye(section.DIM) - 0.5 / 3 * np.eye(section.DIM)

    start = section.from_coordinates(orbit.closed_loop.model, z_star + 2e-6,
                                     orbit.x_star[section.ELIMINATED])
    x, history = orbit_module.fixed_point(orbit.closed_loop, start, xi0(), jacobian=wrong,
                                          integrator=integrator)
    assert history[0] == pytest.approx(1e-6, rel=1e-6) and history[1] > 1.9e-6  # overshoot
    assert history[-1] < 1e-7 and len(history) == 1 + 2 * 6  # each step: full, then halved
    assert np.abs(section.to_coordinates(x) - z_star).max() < 1e-7
    # each halved step halves the residual (slowly): the Jacobian is formed again while the
    # residual is above tol (1e-6, 5e-7, 2.5e-7, 1.25e-7), and kept below it (6.25e-8, ...):
    # four of the six steps' Jacobians
    assert len(formed) == 4


def test_fixed_point_halves_a_newton_step_whose_walk_falls(orbit, monkeypatch):
    """The overshooting full step lands where the walk falls: that trial counts as no lower
    residual (inf) and the halved step goes on; a guess whose own walk falls is an error."""
    import walkbmi.poincare.orbit as orbit_module

    z_star = _linear_map_patch(orbit, monkeypatch, "rollout", falls_beyond=3e-6)

    def wrong(x, xi):
        return np.eye(section.DIM) - 0.5 / 3 * np.eye(section.DIM)

    def start(e):
        return section.from_coordinates(orbit.closed_loop.model, z_star + e,
                                        orbit.x_star[section.ELIMINATED])

    x, history = orbit_module.fixed_point(orbit.closed_loop, start(2e-6), xi0(), jacobian=wrong)
    assert history[1] == np.inf and history[2] == pytest.approx(5e-7, rel=1e-6)
    assert history[-1] < 1e-7 and np.abs(section.to_coordinates(x) - z_star).max() < 1e-7
    with pytest.raises(orbit_module.OrbitError, match="fell"):
        orbit_module.fixed_point(orbit.closed_loop, start(5e-6), xi0(), jacobian=wrong)
    with pytest.raises(ValueError, match="integrator"):
        orbit_module.fixed_point(orbit.closed_loop, start(2e-6), xi0(), integrator="rk4")
