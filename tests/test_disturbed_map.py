"""The ground-height input of the Poincare map: B = dP/dw and B-bar = dB/dxi against finite
differences of the simulated walk on a one-tile terrain (walkbmi.hybrid.disturbance)."""
import numpy as np
import pytest

from walkbmi.control.params import N_XI, phase_slices, xi0
from walkbmi.hybrid.disturbance import Disturbance
from walkbmi.poincare import Sensitivity, poincare_map
from walkbmi.poincare.section import COORDS


class _Reached(Exception):
    """The walk reached the next section: stop it there."""


def simulated_map(closed_loop, x, xi, w):
    """P(x, xi, w) by the reference simulator: one step on a terrain whose first tile is at w."""
    got = {}

    def on_section(step, x_minus):
        if step == 1:
            got["x"] = x_minus
            raise _Reached

    try:
        closed_loop.hybrid.simulate(x, closed_loop.controller(xi), n_steps=2, rtol=1e-12,
                                    atol=1e-12, samples_per_phase=2, check_admissibility=False,
                                    on_section=on_section, disturbance=Disturbance((w,)))
    except _Reached:
        pass
    return got["x"]


@pytest.fixture(scope="module")
def sens(poincare_jacobian):
    return Sensitivity(poincare_jacobian)


def test_B_matches_central_differences_of_the_simulated_map(orbit, poincare_jacobian):
    xi = xi0()
    B = poincare_jacobian.disturbance_jacobian(xi)
    h = 1e-5
    E = list(COORDS)
    fd = (simulated_map(orbit.closed_loop, orbit.x_star, xi, h)[E]
          - simulated_map(orbit.closed_loop, orbit.x_star, xi, -h)[E]) / (2 * h)
    assert B.shape == (21, 1)
    assert np.linalg.norm(B[:, 0] - fd) / np.linalg.norm(fd) <= 1e-5


def test_disturbed_map_is_the_simulated_one_and_flat_at_zero(orbit):
    cl, x, xi = orbit.closed_loop, orbit.x_star, xi0()
    flat = poincare_map(cl, x, xi)
    np.testing.assert_array_equal(poincare_map(cl, x, xi, w=0.0), flat)
    # the simulator with a zero tile walks the flat ground (both at the tolerance 1e-12: the
    # default 1e-11 map is 1.6e-8 from it)
    np.testing.assert_allclose(simulated_map(cl, x, xi, 0.0), poincare_map(cl, x, xi, rtol=1e-12),
                               rtol=0, atol=1e-8)
    # a 1 cm step up: the stripped-down map and the simulator (its own guard offset and shift),
    # both at the tolerance 1e-12
    up, up_sim = poincare_map(cl, x, xi, w=0.01, rtol=1e-12), simulated_map(cl, x, xi, 0.01)
    assert np.abs(up - flat).max() > 1e-3  # the step does move the section state
    np.testing.assert_allclose(up, up_sim, rtol=0, atol=1e-8)


def test_B_bar_matches_finite_differences_of_B(poincare_jacobian, sens):
    pj = poincare_jacobian
    rng = np.random.default_rng(4)
    xi = xi0() + 0.05 * rng.normal(size=N_XI)
    A, Abar, B, Bbar = sens.compute_disturbance(xi)
    np.testing.assert_allclose(B, pj.disturbance_jacobian(xi), rtol=0, atol=1e-12)
    A2, Abar2 = sens.compute(xi)
    np.testing.assert_array_equal(A, A2)
    np.testing.assert_array_equal(Abar, Abar2)
    A3, B3 = pj.jacobians(xi)
    np.testing.assert_allclose(A3, A, rtol=0, atol=1e-12)
    np.testing.assert_allclose(B3, B, rtol=0, atol=1e-12)
    h1 = phase_slices()[1]
    assert np.abs(Bbar[:, :, h1]).max() > 0
    for _ in range(4):
        v = rng.normal(size=N_XI)
        v /= np.linalg.norm(v)
        h = 1e-5
        fd = (pj.disturbance_jacobian(xi + h * v) - pj.disturbance_jacobian(xi - h * v)) / (2 * h)
        assert np.linalg.norm(Bbar @ v - fd) / np.linalg.norm(fd) <= 1e-5
    # the parameters of flat foot and toe roll do not move B (the input enters after them)
    v = np.zeros(N_XI)
    v[h1.stop:] = rng.normal(size=N_XI - h1.stop)
    v /= np.linalg.norm(v)
    moved = pj.disturbance_jacobian(xi + 1e-3 * v)
    np.testing.assert_allclose(moved, B, rtol=0, atol=1e-9 * np.abs(B).max())
