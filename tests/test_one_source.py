"""One source per piece (issue 11): guards, fall margins, impact maps and the feedback gain
Gamma_x are each written once; these tests check every derived form against an independent one."""
import dataclasses

import casadi as ca
import numpy as np
import pytest

from walkbmi.control.params import N_XI, unpack, xi0
from walkbmi.coordinates import IDX, N_Q
from walkbmi.hybrid.admissibility import GROUND_TOL


@pytest.fixture(scope="module")
def pj(orbit):  # the orbit is the shared one (conftest); this checks the direct constructor
    from walkbmi.poincare.variational import PoincareJacobian

    return PoincareJacobian(orbit.closed_loop, orbit.x_star)


def _near_orbit(orbit, rng):
    return orbit.x_star + 0.05 * rng.normal(size=2 * N_Q)


def test_guards_value_gradient_and_sx_agree_with_the_point_kinematics(orbit, model, rng):
    """Value against the compiled foot points, gradient (AD) against the generated point
    Jacobians, SX form against the numeric one; the threshold is a field."""
    hybrid = orbit.closed_loop.hybrid
    g = hybrid.guards
    x_sx = orbit.closed_loop.x_sx
    for _ in range(3):
        x = _near_orbit(orbit, rng)
        q = x[:N_Q]
        z_toe = 0.5 * (model.point("st_rt", q)[2] + model.point("st_lt", q)[2])
        theta = q[IDX["y"]] - model.point("st_h", q)[1]
        expected = {1: z_toe, 2: theta - g[2].threshold, 3: model.point("sw_h", q)[2]}
        pj = {p: model.point_jacobian(p, q) for p in ("st_rt", "st_lt", "st_h", "sw_h")}
        grad = {1: 0.5 * (pj["st_rt"][2] + pj["st_lt"][2]),
                2: np.eye(N_Q)[IDX["y"]] - pj["st_h"][1], 3: pj["sw_h"][2]}
        for i in (1, 2, 3):
            assert g[i].value(x) == pytest.approx(expected[i], abs=1e-14)
            np.testing.assert_allclose(g[i].gradient(x)[:N_Q], grad[i], atol=1e-13)
            assert np.all(g[i].gradient(x)[N_Q:] == 0)
            sx = float(ca.Function("g", [x_sx], [g[i].sx(x_sx)])(x))
            assert sx == pytest.approx(g[i].value(x), abs=1e-14)
    assert g[2].threshold > 0.1 and g[1].threshold == g[3].threshold == 0.0
    x = _near_orbit(orbit, rng)
    lifted = dataclasses.replace(g[1], threshold=0.01)
    assert lifted.value(x) == pytest.approx(g[1].value(x) - 0.01, abs=1e-15)


def test_fall_margins_match_the_point_heights(orbit, model, rng):
    hybrid = orbit.closed_loop.hybrid
    for i in (1, 2, 3):
        fm = hybrid.fall_margins[i]
        x = _near_orbit(orbit, rng)
        q = x[:N_Q]
        pts = ["st_h"] if i == 3 else []
        pts += [f"sw_{k}" for k in ("h", "rt", "lt") if not (i == 3 and k == "h")]
        expected = [x[IDX["z"]] - hybrid.fall_height] + [model.point(p, q)[2] + GROUND_TOL for p in pts]
        np.testing.assert_allclose(fm.values(x), expected, atol=1e-14)
        assert len(fm.names) == len(expected)
        assert all(p in n for p, n in zip(pts, fm.names[1:]))


def test_impact_maps_satisfy_the_impact_equations_and_their_jacobian_is_the_derivative(orbit,
                                                                                          model):
    """Delta_12 at x* and Delta_31 at the orbit's heel strike: momentum balance, contact at
    rest, energy loss >= 0, and the AD Jacobian against central differences."""
    from walkbmi.poincare.map import poincare_map

    cl = orbit.closed_loop
    hybrid = cl.hybrid
    _, rec = poincare_map(cl, orbit.x_star, xi0(), record=True)
    for i, x, J in ((1, orbit.x_star, hybrid.domains[2].jacobian(orbit.x_star[:N_Q])[0]),
                    (3, rec["x_minus"][3], model.point_jacobian("sw_h", rec["x_minus"][3][:N_Q]))):
        q, qd = x[:N_Q], x[N_Q:]
        x_plus, res = hybrid.reset(i, x)
        D = model.mass_matrix(q)
        np.testing.assert_allclose(D @ (res.qd_plus - qd), J.T @ res.impulse, atol=1e-12)
        assert res.residual < 1e-13 and np.abs(J @ res.qd_plus).max() < 1e-13
        assert res.kinetic_energy_loss > 0
        dD = hybrid.impacts[i].jacobian(x)
        h = 1e-6
        fd = np.column_stack([(hybrid.reset(i, x + h * e)[0] - hybrid.reset(i, x - h * e)[0])
                              / (2 * h) for e in np.eye(2 * N_Q)])
        np.testing.assert_allclose(dD, fd, atol=1e-6 * max(1.0, np.abs(fd).max()))


def _node_states(pj, i):
    from walkbmi.poincare.variational import GAUSS_C

    h = pj.steps[i]
    t = np.concatenate([[0.0], np.cumsum(h)])[:-1]
    sol = pj.record["sol"][i]
    return [[sol.sol(tn + c * hn) for c in GAUSS_C] for tn, hn in zip(t, h)]


@pytest.mark.parametrize("which", ["xi0", "random"])
def test_gamma_x_is_the_AD_jacobian_of_the_closed_loop_feedback(orbit, pj, which):
    """closed_loop_factors (the hand algebra) against CasADi AD of ClosedLoop's SX feedback,
    d Gamma_i / dx, at orbit nodes of every phase (the orbit is invariant, so the nodes' pieces,
    taken at xi0's input, hold for every xi)."""
    from walkbmi.poincare.variational import closed_loop_factors, stack_pieces

    cl = orbit.closed_loop
    xi = xi0() if which == "xi0" else xi0() + 0.1 * np.random.default_rng(5).normal(size=N_XI)
    mats = unpack(xi)
    for i in (1, 2, 3):
        ad = ca.Function("Gx", [cl.x_sx, cl.xi_sx, cl.p_sx],
                         [ca.jacobian(cl.sx_control(i), cl.x_sx)])
        states = _node_states(pj, i)
        n = len(states)
        for k in (0, n // 2, n - 1):
            for j in (0, 2):
                Gx = closed_loop_factors(i, stack_pieces([pj.nodes[i][k][j]]), mats).Gx[0]
                ref = np.array(ad(states[k][j], xi, cl.p_value))
                # measured 1.5e-9 relative at worst (toe roll: the 5-row KKT system of phase 3
                # is the worst conditioned), otherwise 1e-11 or less
                np.testing.assert_allclose(Gx, ref, rtol=0, atol=1e-8 * np.abs(ref).max())


def test_gain_derivative_factors_are_the_xi_derivative_of_gamma_x(pj):
    """The rank-1 factors, expanded by gain_derivatives, against central differences in xi."""
    from walkbmi.control.params import phase_slices
    from walkbmi.poincare.sensitivity import gain_derivatives

    rng = np.random.default_rng(7)
    xi = xi0() + 0.1 * rng.normal(size=N_XI)
    for i, sl in phase_slices().items():
        node = pj.nodes[i][1][1]
        Gx, dG = gain_derivatives(i, node, unpack(xi))
        assert dG.shape == (sl.stop - sl.start, 8, 2 * N_Q)
        for k in rng.choice(sl.stop - sl.start, 6, replace=False):
            # h = 1e-4: |Gamma_x| reaches ~6e3 (K_P / eps^2), so h = 1e-6 left a round-off
            # of eps |Gamma_x| / h ~ 1e-6; at 1e-4 it is ~1e-8 and the truncation ~1e-9
            e = np.zeros(N_XI)
            e[sl.start + k] = 1e-4
            fd = (gain_derivatives(i, node, unpack(xi + e))[0]
                  - gain_derivatives(i, node, unpack(xi - e))[0]) / 2e-4
            np.testing.assert_allclose(dG[k], fd, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_closed_loop_jacobian_single_node_is_the_batched_one(pj):
    from walkbmi.poincare.variational import closed_loop_factors

    mats = unpack(xi0() + 0.05 * np.random.default_rng(2).normal(size=N_XI))
    for i in (1, 2, 3):
        batch = closed_loop_factors(i, pj.stacked[i], mats).A
        one = pj.lin.closed_loop_jacobian(i, pj.nodes[i][2][1], mats)
        np.testing.assert_array_equal(one.shape, (28, 28))
        np.testing.assert_allclose(batch[2 * 3 + 1], one, rtol=1e-13, atol=1e-12)


def test_both_simulators_walk_the_same_cycle_and_report_the_same(orbit):
    """One cycle loop: same events, same statuses and the same impact admissibility rules for
    the reference simulator and the rollout from one off-orbit start."""
    from walkbmi.control.rollout import Rollout
    from walkbmi.poincare.map import poincare_map
    from walkbmi.validation import perturbed_start

    cl = orbit.closed_loop
    _, rec = poincare_map(cl, orbit.x_star, xi0(), record=True)
    x0 = perturbed_start(cl.hybrid, rec["start"][1])
    ref = cl.hybrid.simulate(x0, cl.controller(xi0()), n_steps=1)
    fast = Rollout(cl).simulate(x0, xi0(), 1)
    assert ref.status == fast.status == "completed"
    assert [(e.source, e.target, e.kind) for e in ref.events] == \
        [(e.source, e.target, e.kind) for e in fast.events]
    impact_kinds = lambda t: sorted(v.quantity for v in t.violations  # noqa: E731
                                    if "impulse" in v.quantity or "after heel strike" in v.quantity)
    assert impact_kinds(ref) == impact_kinds(fast)
    np.testing.assert_allclose(fast.final_state(), ref.final_state(), atol=1e-6)
