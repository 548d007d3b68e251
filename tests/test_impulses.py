"""The impulsive wrench of each impact (walkbmi.hybrid.impulses) against Pinocchio, momentum
balance, and its violations.

Pinocchio loads walkbmi's exported URDF (walkbmi.model.crosscheck.PinocchioReference): its CRBA
mass matrix and its frame Jacobians of the contact rows give the impact's impulse
``Lam = -(J M^-1 J^T)^-1 J qd-`` without walkbmi's generated code or CasADi, and its centroidal
momentum the momentum balance. The states are the committed orbit's pre-impact states.
"""
import numpy as np
import pytest

from walkbmi.coordinates import N_Q
from walkbmi.hybrid.admissibility import Limits
from walkbmi.hybrid.impulses import (decompose_on_points, impulse_cop,
                                     impulsive_wrench)

pytest.importorskip("pinocchio")

TIGHT = 1e-9  # relative: walkbmi's generated model agrees with Pinocchio to ~1e-13


@pytest.fixture(scope="module")
def hyb(orbit):
    return orbit.closed_loop.hybrid


@pytest.fixture(scope="module")
def pre_impact(orbit):
    """Pre-impact states of the committed orbit: toe strike (x*) and swing-heel strike."""
    from walkbmi.control.params import xi0
    from walkbmi.poincare.map import poincare_map

    _, rec = poincare_map(orbit.closed_loop, orbit.x_star, xi0(), record=True)
    return {1: np.array(orbit.x_star), 3: np.array(rec["x_minus"][3])}


@pytest.fixture(scope="module")
def ref(model):
    from walkbmi.model.crosscheck import PinocchioReference

    return PinocchioReference(model)


def _pin_impact(ref, phase, x):
    """(Lam, qd+, evaluated quantities) from Pinocchio alone."""
    q, qd = x[:N_Q], x[N_Q:]
    r = ref.evaluate(q, qd)
    J = np.vstack([r["J_st_h"], r["Jw_st_foot"]]) if phase == 1 else r["J_sw_h"]
    Minv_JT = np.linalg.solve(r["D"], J.T)
    lam = -np.linalg.solve(J @ Minv_JT, J @ qd)
    return lam, qd + Minv_JT @ lam, r


def _close(a, b, tol=TIGHT):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert np.max(np.abs(a - b)) <= tol * max(1.0, np.max(np.abs(b))), (a, b)


def _triangle_margin(p, a, b, c):
    """Signed distance of p inside triangle abc: the least distance to an edge line, negative
    when p is on the far side of an edge from the opposite vertex (written independently of
    admissibility.in_triangle, with 2D cross products)."""
    def cross(u, v):
        return u[0] * v[1] - u[1] * v[0]
    out = []
    for u, v, w in ((a, b, c), (b, c, a), (c, a, b)):
        e = v - u
        side = np.sign(cross(e, w - u))
        out.append(side * cross(e, p - u) / np.linalg.norm(e))
    return min(out)


@pytest.mark.parametrize("phase", [1, 3])
def test_impulse_and_wrench_match_pinocchio(model, hyb, pre_impact, ref, phase):
    x = pre_impact[phase]
    w = impulsive_wrench(model, hyb.impacts[phase], x)
    lam, qd_plus, r = _pin_impact(ref, phase, x)
    _close(w.impulse, lam)
    _close(w.net_impulse, lam[:3])
    assert np.isclose(w.normal_impulse, lam[2], rtol=TIGHT)
    assert np.isclose(w.friction_ratio, np.hypot(lam[0], lam[1]) / lam[2], rtol=TIGHT)
    if phase == 3:
        _close(w.landing_velocity, r["J_sw_h"] @ x[N_Q:])
        for toe in ("st_rt", "st_lt"):
            assert np.isclose(w.released_velocity_z[toe], r[f"J_{toe}"][2] @ qd_plus,
                              rtol=1e-7, atol=1e-12)
        assert w.cop is None and w.cop_margin is None
        return
    # toe strike: the CoP is where (F at the heel, couple M) has no horizontal moment
    heel, rt, lt = (r[f"p_{n}"] for n in ("st_h", "st_rt", "st_lt"))
    F, M = lam[:3], lam[3:]
    A = np.array([[0.0, F[2]], [-F[2], 0.0]])  # (heel - p) x F, horizontal = A (heel - p)
    cop = heel[:2] - np.linalg.solve(A, -M[:2])  # ... = -M_xy
    _close(w.cop, cop)
    assert np.isclose(w.cop_margin, _triangle_margin(cop, heel[:2], rt[:2], lt[:2]),
                      rtol=1e-9, atol=1e-12)
    # the normal split is F_z times the barycentric coordinates of the CoP
    bary = np.linalg.solve(np.vstack([np.ones(3), np.column_stack([heel, rt, lt])[:2]]),
                           np.r_[1.0, cop])
    # exact for coplanar points only: the foot points are a few micrometres off the plane, and
    # the tangential impulse's moment over that height moves the split by ~|F_xy| dz / (F_z h)
    dz = max(abs(p[2]) for p in (heel, rt, lt))
    e1, e2 = rt[:2] - heel[:2], lt[:2] - heel[:2]
    h = abs(e1[0] * e2[1] - e1[1] * e2[0]) / max(
        np.linalg.norm(rt[:2] - heel[:2]), np.linalg.norm(lt[:2] - rt[:2]),
        np.linalg.norm(heel[:2] - lt[:2]))  # the triangle's least height
    _close(w.point_impulses[:, 2], F[2] * bary,
           tol=10 * np.hypot(F[0], F[1]) * dz / (F[2] * h) + 1e-9)
    # and the whole split carries exactly Pinocchio's wrench
    f = w.point_impulses
    _close(f.sum(axis=0), F)
    _close(sum(np.cross(p - heel, fi) for p, fi in zip((heel, rt, lt), f)), M)
    _close(w.landing_velocity, 0.5 * (r["J_st_rt"] + r["J_st_lt"]) @ x[N_Q:])


@pytest.mark.parametrize("phase", [1, 3])
def test_momentum_balance(model, hyb, pre_impact, ref, phase):
    """The impulse changes the total linear momentum by the net impulse and the angular
    momentum about the held point by the impulsive couple (zero for the heel point)."""
    pin = ref.pin
    x = pre_impact[phase]
    q = x[:N_Q]
    w = impulsive_wrench(model, hyb.impacts[phase], x)
    _, res = hyb.impacts[phase](x)

    def momentum(qd):
        h = pin.computeCentroidalMomentum(ref.model, ref.data, ref.to_pin(q), ref.to_pin(qd))
        c = ref.data.com[0]
        return h.linear.copy(), h.angular + np.cross(c - w.support_positions[0], h.linear)

    p0, L0 = momentum(x[N_Q:])
    p1, L1 = momentum(res.qd_plus)
    scale = np.max(np.abs(w.impulse))
    assert np.max(np.abs((p1 - p0) - w.net_impulse)) < 1e-9 * scale
    assert np.max(np.abs((L1 - L0) - w.moment)) < 1e-9 * scale
    if phase == 3:
        assert np.max(np.abs(L1 - L0)) < 1e-9 * np.max(np.abs(L0))  # conserved about the heel


def test_cop_inside_iff_every_point_pushes(model, hyb, pre_impact):
    """For random landings of the same foot configuration (phase-1 velocities, perturbations
    from 1 mm/s to 1 m/s), the CoP margin and the least per-point normal impulse have the same
    sign; both signs occur."""
    from walkbmi.hybrid.simulator import project_velocity

    rng = np.random.default_rng(7)
    x = pre_impact[1]
    q = x[:N_Q]
    signs = []
    for scale in np.geomspace(1e-3, 1.0, 12):  # small changes keep the CoP in, large ones don't
        qd = project_velocity(hyb.domains[1], q, x[N_Q:] + rng.normal(scale=scale, size=N_Q))
        w = impulsive_wrench(model, hyb.impacts[1], np.r_[q, qd])
        if w.normal_impulse <= 0:
            assert w.cop_margin == -np.inf
            continue
        inside, pushes = w.cop_margin > 0, np.min(w.point_impulses[:, 2]) > 0
        assert inside == pushes, (w.cop_margin, w.point_impulses[:, 2])
        signs.append(inside)
    assert True in signs and False in signs


def test_reversed_landing_pulls_and_the_toes_sink(model, hyb, pre_impact):
    """A hand-made heel strike: the nominal state with every velocity reversed (the heel
    leaves the ground). The impact is linear in qd-, so the impulse and the released toes'
    velocities change sign, and each named condition reports that value and its limit."""
    x = pre_impact[3]
    nominal = impulsive_wrench(model, hyb.impacts[3], x, t=1.5, step=4)
    assert nominal.normal_impulse > 0
    assert all(v > 0 for v in nominal.released_velocity_z.values())
    back = impulsive_wrench(model, hyb.impacts[3], np.r_[x[:N_Q], -x[N_Q:]], t=1.5, step=4)
    got = {v.quantity: v for v in back.violations(Limits())}
    kind = "swing-heel strike"
    assert set(got) == {f"{kind} normal_impulse_Ns", f"{kind} impulse_friction_ratio",
                        f"{kind} st_rt_separation_velocity_mps",
                        f"{kind} st_lt_separation_velocity_mps"}
    v = got[f"{kind} normal_impulse_Ns"]
    assert (v.t, v.phase, v.step, v.limit) == (1.5, 3, 4, 0.0)
    assert np.isclose(v.value, -nominal.normal_impulse, rtol=1e-9)
    assert got[f"{kind} impulse_friction_ratio"].value == np.inf
    for toe in ("st_rt", "st_lt"):
        v = got[f"{kind} {toe}_separation_velocity_mps"]
        assert np.isclose(v.value, -nominal.released_velocity_z[toe], rtol=1e-6)
        assert v.limit == 0.0


@pytest.mark.parametrize("phase, field, quantity, sense", [
    (1, "impulse_cop_margin_m", "impulse_cop_margin_m", +1),
    (1, "normal_impulse_Ns", "normal_impulse_Ns", +1),
    (3, "impulse_friction_ratio", "impulse_friction_ratio", -1),
    (3, "separation_mps", "st_rt_separation_velocity_mps", +1),
])
def test_a_stricter_margin_turns_a_pass_into_a_violation(model, hyb, pre_impact, phase, field,
                                                         quantity, sense):
    w = impulsive_wrench(model, hyb.impacts[phase], pre_impact[phase])
    summary = w.summary()
    value = summary[quantity]
    name = f"{w.kind} {quantity}"
    step = 0.01 * max(abs(value), 1e-3)
    # the nominal gait's impacts break other conditions; only this one's record is compared
    loose = Limits(**{field: max(value - sense * step, 0.0)})
    strict = Limits(**{field: value + sense * step})
    assert name not in {v.quantity for v in w.violations(loose)}
    hit = [v for v in w.violations(strict) if v.quantity == name]
    assert len(hit) == 1
    assert hit[0].value == pytest.approx(value) and hit[0].limit == getattr(strict, field)


def test_decomposition_of_a_known_wrench():
    """Vertical impulse at a point of a foot triangle: the normals are F_z times its
    barycentric coordinates; a tangential impulse at the centroid splits evenly (minimum
    norm); collinear points cannot carry a moment about their line."""
    p = np.array([[0.0, 0.0, 0.0], [0.05, 0.25, 0.0], [-0.05, 0.25, 0.0]])
    target = np.array([0.01, 0.1])
    bary = np.linalg.solve(np.vstack([np.ones(3), p[:, :2].T]), np.r_[1.0, target])
    F = np.array([0.0, 0.0, 20.0])
    M = np.cross(np.r_[target, 0.0], F)
    f = decompose_on_points(p, F, M)
    np.testing.assert_allclose(f[:, 2], 20.0 * bary, rtol=1e-12)
    np.testing.assert_allclose(impulse_cop(p[0], F, M), target, rtol=1e-12)
    c = p.mean(axis=0)
    f = decompose_on_points(p, [3.0, 0.0, 0.0], np.cross(c, [3.0, 0.0, 0.0]))
    np.testing.assert_allclose(f[:, 0], 1.0, rtol=1e-12)
    line = np.array([[0.0, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.2, 0.0]])
    with pytest.raises(ValueError, match="cannot carry"):
        decompose_on_points(line, [0.0, 0.0, 1.0], [0.0, 0.1, 0.0])  # about the line (y)
    f = decompose_on_points(line, [0.0, 0.0, 1.0], [0.1, 0.0, 0.0])  # about x: carried
    np.testing.assert_allclose(f[:, 2].sum(), 1.0, rtol=1e-12)


def test_bad_input(model, hyb, pre_impact):
    class NotAnImpact:
        name, source, target = "heel lift", 2, 3

    with pytest.raises(ValueError, match="heel lift"):
        impulsive_wrench(model, NotAnImpact(), pre_impact[1])
    _, res = hyb.impacts[3](pre_impact[3])
    with pytest.raises(ValueError, match="shape"):
        impulsive_wrench(model, hyb.impacts[1], pre_impact[1], result=res)
