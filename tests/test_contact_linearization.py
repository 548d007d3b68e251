"""First-order admissibility along one step (walkbmi.poincare.contact) against independent
computations: a re-simulated perturbed step, the impulsive wrench of the impacts, the rule's own
checks on the orbit, and finite differences in xi.

Every check works on whatever orbit is packaged (the values' signs are not asserted: an
inadmissible orbit has negative slacks, and its rows must still be right)."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from walkbmi.control.params import N_XI, phase_slices, xi0
from walkbmi.coordinates import N_Q
from walkbmi.hybrid.admissibility import Limits, check_segment, wrench_terms
from walkbmi.hybrid.impulses import impulsive_wrench
from walkbmi.poincare import ContactLinearization, closed_loop_flow
from walkbmi.poincare.contact import EDGES, LANDING_TOES, SWING_POINTS
from walkbmi.poincare.section import ELIMINATED, from_coordinates, to_coordinates

#: section step (rad, rad/s) of the central differences of the re-simulated step
H_SECTION = 1e-3
#: section step of the impulse's differences (no simulation: O(eps^2) ~ 1e-9 of the gradient)
EPS = 1e-4
#: DOP853 tolerance of the re-simulation
RTOL = 1e-12


@pytest.fixture(scope="module")
def contact(poincare_jacobian):
    return ContactLinearization(poincare_jacobian)


@pytest.fixture(scope="module")
def xi_generic():
    """A generic xi (every output matrix and the ankle gain K2 away from xi0's zeros and ones)."""
    return xi0() + 0.05 * np.random.default_rng(7).standard_normal(N_XI)


def _wrench_values(support, lam, xy, normal, ratio, margin) -> dict:
    """The rows' quantities from the rule's wrench terms at one instant (name -> value)."""
    fz, (fx, fy), fz_d = wrench_terms(support, [float(v) for v in lam], xy)
    out = {"normal": fz - normal, "friction": ratio * fz - np.hypot(fx, fy)}
    out.update({f"cop {e}": d / fz - margin for e, d in zip(EDGES[support], fz_d)})
    return out


def _stance_xy(model, q):
    return {k: tuple(model.point(f"st_{k}", q)[:2]) for k in ("h", "rt", "lt")}


def _impulse_values(model, w, limits) -> dict:
    """The impulse rows from an :class:`ImpulsiveWrench` (its CoP margin, net impulse and
    released velocities)."""
    n, r = limits.normal_impulse_Ns, limits.impulse_friction_ratio
    out = {"normal": w.normal_impulse - n, "friction": r * w.normal_impulse - w.tangential_impulse}
    if w.cop_margin is not None:
        xy = {k: tuple(p[:2]) for k, p in zip(("h", "rt", "lt"), w.support_positions)}
        out.update({k: v for k, v in _wrench_values("foot", w.impulse, xy, n, r,
                                                     limits.impulse_cop_margin_m).items()
                    if k.startswith("cop")})
        assert min(v for k, v in out.items() if k.startswith("cop")) == pytest.approx(
            w.cop_margin - limits.impulse_cop_margin_m, abs=1e-12)
    out.update({f"separation {p}": v - limits.separation_mps
                for p, v in w.released_velocity_z.items()})
    return out


def _guard_crossing(cl, i, x0, xi):
    """Phase i's guard crossing from x0: the simulator's event (located on DOP853's dense
    output, ~1e-10 accurate), refined by Newton steps in the end time, each a fresh integration
    whose end point carries the integrator's own 1e-12 accuracy."""
    guard, f = cl.hybrid.guards[i], cl.rhs(i)
    _, T, _ = closed_loop_flow(cl, i, x0, xi, rtol=1e-12)
    for _ in range(2):
        x = solve_ivp(lambda _t, s: f(s, xi)[0], (0.0, T), x0, method="DOP853", rtol=RTOL,
                      atol=RTOL).y[:, -1]
        T -= guard.value(x) / (guard.gradient(x) @ f(x, xi)[0])
    return x


def _simulated_step(contact, rows, x0, xi) -> dict:
    """One closed-loop step from the section state x0, sampled where the rows are:
    (where, phase time, name) -> value. Interior instants at the same time since the phase
    began (the closed-loop ODE integrated to fixed times, guards ignored), phase ends and
    impacts at the simulated guard crossings."""
    cl = contact.pj.cl
    hybrid, model, lim = cl.hybrid, cl.model, contact.limits
    out = {}

    def put(where, t, values):
        out.update({(where, round(float(t), 9), k): v for k, v in values.items()})

    T1 = contact.duration[1]
    put("toe strike", T1, _impulse_values(model, impulsive_wrench(model, hybrid.impacts[1], x0),
                                          lim))
    tol = lim.ground_tolerance_m
    for p in LANDING_TOES:
        z = model.point(p, x0[:N_Q])[2]
        put("toe strike", T1, {f"landing height {p} above": z + tol,
                               f"landing height {p} below": tol - z})
    x = hybrid.reset(1, x0)[0]
    t_mid = rows.phase_time[rows.select("mid swing")][0]
    for i in (2, 3, 1):
        where = f"phase {i}"
        times = np.unique(rows.phase_time[rows.select(where)])
        inner = np.unique(np.append(times[:-1], t_mid)) if i == 2 else times[:-1]
        f = cl.rhs(i)
        fixed = solve_ivp(lambda _t, s, f=f: f(s, xi)[0], (0.0, inner[-1]), x, method="DOP853",
                          rtol=RTOL, atol=RTOL, t_eval=inner).y.T
        x_end = _guard_crossing(cl, i, x, xi)
        for t, s in zip(list(inner) + [times[-1]], list(fixed) + [x_end]):
            if i == 2 and t == t_mid:
                put("mid swing", t, {f"clearance {p}": model.point(p, s[:N_Q])[2]
                                     - contact.clearance_m for p in SWING_POINTS})
            if t not in times:
                continue
            u = cl.control(i, s, xi)
            _, lam = hybrid.domains[i].dynamics(s[:N_Q], s[N_Q:], u)
            support = {1: "point", 2: "foot", 3: "toe line"}[i]
            put(where, t, _wrench_values(support, lam, _stance_xy(model, s[:N_Q]),
                                         lim.normal_force_N, lim.friction_ratio, lim.cop_margin_m))
        if i == 3:
            w = impulsive_wrench(model, hybrid.impacts[3], x_end)
            put("swing-heel strike", contact.duration[3], _impulse_values(model, w, lim))
        x = x_end if i == 1 else hybrid.reset(i, x_end)[0]
    return out


def _keys(rows):
    return [(w, round(float(t), 9), n) for w, t, n in zip(rows.where, rows.phase_time, rows.name)]


def test_rows_are_labelled_and_counted(contact, xi_generic, poincare_jacobian):
    rows = contact.rows(xi_generic)
    pj = poincare_jacobian
    n_samples = {i: len(pj.steps[i]) + 1 - (len(pj._break_times(i)) - 2) for i in (1, 2, 3)}
    per_sample = {1: 2, 2: 5, 3: 4}  # point: normal, friction; foot: + 3 edges; toe line: + 2
    expected = (5 + 2 * len(LANDING_TOES) + sum(n_samples[i] * per_sample[i] for i in (1, 2, 3))
                + 2 + 2 + len(SWING_POINTS))
    assert len(rows) == expected == rows.gradient.shape[0] == len(set(_keys(rows)))
    assert rows.gradient.shape == (expected, 21) and np.all(np.isfinite(rows.gradient))
    order = [w for k, w in enumerate(rows.where) if k == 0 or rows.where[k - 1] != w]
    assert order == ["toe strike", "phase 2", "phase 3", "swing-heel strike", "phase 1",
                     "mid swing"]
    # the step's clock: phase 3 begins where phase 2 ended, phase 1 after the heel strike
    T = contact.duration
    for i, start in ((2, 0.0), (3, T[2]), (1, T[2] + T[3])):
        sel = rows.select(f"phase {i}")
        np.testing.assert_allclose(rows.time[sel], start + rows.phase_time[sel], atol=1e-15)
        assert rows.phase_time[sel].max() == pytest.approx(T[i], abs=1e-12)
    assert {u for u, w in zip(rows.unit, rows.where) if w == "swing-heel strike"} == {"N s",
                                                                                      "m/s"}


def test_nominal_values_agree_with_the_admissibility_checks(contact, xi_generic, model,
                                                             poincare_jacobian):
    """(d) On the orbit: each phase's rows against check_segment's quantities at the same
    states, each impact's against its impulsive wrench; other limits shift the values only."""
    pj, hybrid = poincare_jacobian, poincare_jacobian.cl.hybrid
    rows, lim = contact.rows(xi_generic), contact.limits
    for i in (1, 2, 3):
        sel = rows.select(f"phase {i}")
        times = np.unique(rows.phase_time[sel])
        xs = [pj.record["sol"][i].sol(t) for t in times[:-1]] + [pj.record["x_minus"][i]]
        for t, x in zip(times, xs):
            # the orbit's input (xi0's; the same for every xi up to the orbit's invariance
            # residual, which the feedback gains amplify: 2e-10 m of CoP for xi_generic)
            u = pj.cl.control(i, x, xi0())
            _, lam = hybrid.domains[i].dynamics(x[:N_Q], x[N_Q:], u)
            _, ext = check_segment(model, i, 0, [t], [x], [lam], lim)
            at = {rows.name[j]: rows.value[j] for j in sel if rows.phase_time[j] == t}
            fz = ext["min_normal_force_N"]
            assert at["normal"] == pytest.approx(fz - lim.normal_force_N, rel=1e-12)
            assert at["friction"] == pytest.approx(fz * (lim.friction_ratio
                                                         - ext["friction_ratio"]), rel=1e-10)
            cops = [v for k, v in at.items() if k.startswith("cop")]
            assert len(cops) == len(EDGES[{1: "point", 2: "foot", 3: "toe line"}[i]])
            if cops:
                assert min(cops) == pytest.approx(ext["cop_margin_m"] - lim.cop_margin_m,
                                                  abs=1e-12)
    for where, i, x in (("toe strike", 1, pj.x_star),
                        ("swing-heel strike", 3, pj.record["x_minus"][3])):
        w = impulsive_wrench(model, hybrid.impacts[i], x)
        at = {rows.name[j]: rows.value[j] for j in rows.select(where)}
        expected = _impulse_values(model, w, lim)
        assert set(at) - {k for k in at if k.startswith("landing")} == set(expected)
        for k, v in expected.items():
            assert at[k] == pytest.approx(v, rel=1e-10, abs=1e-12), (where, k)
    design = Limits.design(model)
    moved = ContactLinearization(pj, design, clearance_m=0.02).rows(xi_generic)
    normal = [j for j, n in enumerate(rows.name) if n == "normal" and rows.where[j][:5] == "phase"]
    np.testing.assert_allclose(rows.value[normal] - moved.value[normal], design.normal_force_N,
                               rtol=1e-12)
    mid = rows.select("mid swing")
    np.testing.assert_allclose(rows.value[mid] - moved.value[mid], 0.02, rtol=1e-12)
    np.testing.assert_array_equal(rows.gradient[normal], moved.gradient[normal])


@pytest.mark.parametrize("seed", [0, 1])
def test_gradients_match_a_resimulated_step(contact, xi_generic, model, poincare_jacobian, seed):
    """(a), (b) Central differences of a perturbed closed-loop step, re-simulated from the
    section states ``from_coordinates(z* +- h d)``, against ``gradient @ d`` for every row
    (the heel strike's impulse from :func:`impulsive_wrench` at the perturbed crossing).

    Richardson's ``(4 D(h) - D(2h)) / 3`` of the central differences ``D`` with h = 1e-3
    cancels their O(h^2) error (6e-6 of the flat-foot forces' largest gradient at h = 1e-3
    alone); what remains is round-off: the toe-roll contact forces carry ~1e-4 N of it (the
    compiled phase-3 dynamics), 3e-6 of their gradients after dividing by 2h. Measured (seeds 0,
    1): at most 3.5e-6 of each row group's largest gradient entry (phase 3's CoP), 6e-7
    elsewhere."""
    pj = poincare_jacobian
    rows = contact.rows(xi_generic)
    rng = np.random.default_rng(seed)
    d = rng.standard_normal(21)
    d /= np.linalg.norm(d)
    z_star, ankle = to_coordinates(pj.x_star), pj.x_star[ELIMINATED]
    keys = _keys(rows)

    def central(h):
        sims = [_simulated_step(contact, rows, from_coordinates(model, z_star + s * h * d, ankle),
                                xi_generic) for s in (1.0, -1.0)]
        return np.array([(sims[0][k] - sims[1][k]) / (2 * h) for k in keys])

    fd = (4 * central(H_SECTION) - central(2 * H_SECTION)) / 3
    predicted = rows.gradient @ d
    for where in ("toe strike", "phase 2", "phase 3", "swing-heel strike", "phase 1",
                  "mid swing"):
        for unit in set(rows.unit):
            sel = [j for j in rows.select(where) if rows.unit[j] == unit]
            if not sel:
                continue
            scale = np.abs(rows.gradient[sel]).max()
            err = np.abs(fd[sel] - predicted[sel]).max()
            assert err <= 2e-5 * scale, (where, unit, err, scale)


def test_toe_strike_rows_are_the_derivative_of_the_impulsive_wrench(contact, xi_generic, model,
                                                                   poincare_jacobian):
    """(b) The toe strike's rows against central differences of impulsive_wrench along each
    section coordinate (the impulse is exact AD of the impact; O(eps^2) ~ 1e-9 relative)."""
    pj = poincare_jacobian
    rows, lim = contact.rows(xi_generic), contact.limits
    sel = rows.select("toe strike")
    names = [rows.name[j] for j in sel]
    z_star, ankle = to_coordinates(pj.x_star), pj.x_star[ELIMINATED]
    impact = pj.cl.hybrid.impacts[1]
    tol = lim.ground_tolerance_m
    for k in range(21):
        vals = []
        for s in (1.0, -1.0):
            e = np.zeros(21)
            e[k] = s * EPS
            x = from_coordinates(model, z_star + e, ankle)
            v = _impulse_values(model, impulsive_wrench(model, impact, x), lim)
            for p in LANDING_TOES:
                z = model.point(p, x[:N_Q])[2]
                v.update({f"landing height {p} above": z + tol,
                          f"landing height {p} below": tol - z})
            vals.append(np.array([v[n] for n in names]))
        fd = (vals[0] - vals[1]) / (2 * EPS)
        np.testing.assert_allclose(fd, rows.gradient[sel, k], rtol=1e-6,
                                   atol=1e-7 * np.abs(rows.gradient[sel]).max())


def test_gbar_matches_central_differences_in_xi(contact, xi_generic):
    """(c) Gbar against central differences of rows(xi).gradient along a random direction of
    each phase's parameters (h = 1e-4: truncation ~ h^2 and round-off ~ 1e-16 |G| / h both
    near 1e-8 of the largest entry; measured 5e-9 to 5e-8)."""
    G, Gbar = contact.rows_jacobian(xi_generic)
    np.testing.assert_array_equal(G, contact.rows(xi_generic).gradient)
    rows = contact.rows(xi_generic)
    rng = np.random.default_rng(3)
    h = 1e-4
    for i, sl in phase_slices().items():
        d = np.zeros(N_XI)
        d[sl] = rng.standard_normal(sl.stop - sl.start)
        d /= np.linalg.norm(d)
        fd = (contact.rows(xi_generic + h * d).gradient
              - contact.rows(xi_generic - h * d).gradient) / (2 * h)
        predicted = Gbar @ d
        assert np.abs(predicted).max() > 0
        np.testing.assert_allclose(predicted, fd, rtol=0, atol=1e-6 * np.abs(predicted).max())
        # causality: a phase's parameters move its own rows and those after it in the step
        before = {1: ("toe strike", "phase 2", "phase 3", "swing-heel strike", "mid swing"),
                  2: ("toe strike",), 3: ("toe strike", "phase 2", "mid swing")}[i]
        for where in before:
            assert np.all(Gbar[rows.select(where)][:, :, sl] == 0), (i, where)
        assert np.abs(Gbar[rows.select(f"phase {i}")][:, :, sl]).max() > 0
