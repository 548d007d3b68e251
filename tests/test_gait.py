"""The gait: the committed default re-simulates as a periodic, admissible orbit of the hybrid
model; files from other models are refused; bad requests fail clearly; the full optimization
(run once here, through the CLI) reproduces the committed gait."""
import shutil

import numpy as np
import pytest

from walkbmi.gait.gaitfile import GaitFileError, default_gait_path, load_gait, save_gait
from walkbmi.gait.generate import gait_options, verify_exact
from walkbmi.hybrid.admissibility import check_segment
from walkbmi.gait.nlp import GaitOptions, GaitSolveError, solve_gait
from walkbmi.gait.verify import input_interpolant


@pytest.fixture(scope="module")
def verification(model, gait):
    return verify_exact(model, gait)


def test_default_gait_is_periodic_under_resimulation(verification):
    assert verification["status"] == "completed", verification["reason"]
    assert verification["periodicity_error"] <= 1e-4
    assert max(verification["impact_residuals"]) <= 1e-10
    assert min(verification["impact_energy_loss_J"]) >= 0


def test_default_gait_keeps_its_margins_in_resimulation(verification, gait, model):
    """Every design margin holds on the exact orbit, re-simulated with the hybrid simulator's
    own guards and resets: contact wrench, both impulses, released toes."""
    lim = gait_options(gait).limits(model)
    assert verification["admissible"] and verification["physically_admissible"]
    assert verification["violations"] == []
    assert verification["min_normal_force_N"] >= lim.normal_force_N
    assert verification["max_friction_ratio"] <= lim.friction_ratio
    assert verification["min_cop_margin_m"] >= lim.cop_margin_m
    impacts = verification["impacts"]
    assert set(impacts) == {"toe strike", "swing-heel strike"}
    for imp in impacts.values():
        assert imp["normal_impulse_Ns"] >= lim.normal_impulse_Ns
        assert imp["impulse_friction_ratio"] <= lim.impulse_friction_ratio
    assert impacts["toe strike"]["impulse_cop_margin_m"] >= lim.impulse_cop_margin_m
    assert impacts["toe strike"]["landing_tilt_m"] <= lim.ground_tolerance_m
    for toe in ("st_rt", "st_lt"):
        assert impacts["swing-heel strike"][f"{toe}_separation_velocity_mps"] \
            >= lim.separation_mps


def test_default_gait_margins_are_independent_of_the_check(gait, model):
    """The same margins from the samples stored in the gait file (forces recomputed there by
    the dynamics), checked sample by sample with check_segment: no sample breaks a limit."""
    lim = gait_options(gait).limits(model)
    for i in (1, 2, 3):
        ph = gait.phases[i]
        xs = np.hstack([ph["q"], ph["qd"]])
        viol, ext = check_segment(model, i, 0, ph["t"], xs, ph["lam"], lim)
        assert viol == [], [str(v) for v in viol]
        assert ext["min_normal_force_N"] >= lim.normal_force_N


def test_verification_names_the_phases_that_break_a_margin(gait, model):
    """``violation_phases``: with the CoP margin and the friction ratio asked halfway between
    two phases' extremes on the gait file's samples (check_segment), the re-simulation names
    exactly the phases below them (make_gait's re-solves check between the points there)."""
    import dataclasses

    lim = gait_options(gait).limits(model)
    ext = {}
    for i in (1, 2, 3):
        ph = gait.phases[i]
        ext[i] = check_segment(model, i, 0, ph["t"], np.hstack([ph["q"], ph["qd"]]), ph["lam"],
                               lim)[1]
    cop = sorted(ext[i]["cop_margin_m"] for i in (2, 3))
    fr = sorted(ext[i]["friction_ratio"] for i in (1, 2, 3))
    tight = dataclasses.replace(lim, cop_margin_m=float(np.mean(cop)),
                                friction_ratio=float(np.mean(fr[:2])))
    named = verify_exact(model, gait, limits=tight)["violation_phases"]
    assert named["cop_margin_m"] == [i for i in (2, 3)
                                     if ext[i]["cop_margin_m"] < tight.cop_margin_m]
    assert named["friction_ratio"] == sorted(i for i in (1, 2, 3)
                                             if ext[i]["friction_ratio"] > tight.friction_ratio)
    assert len(named["cop_margin_m"]) == 1 and len(named["friction_ratio"]) == 2
    assert verify_exact(model, gait)["violation_phases"] == {}


def test_default_gait_walks_at_the_requested_speed(gait, model):
    md = gait.metadata
    assert md["speed_mps"] == 0.8
    assert md["achieved_speed_mps"] == pytest.approx(0.8, rel=1e-3)
    for T, (lo, hi) in zip(md["durations_s"], md["options"]["duration_bounds"]):
        assert lo - 1e-3 <= T <= hi + 1e-3
    # the exact (polished) orbit differs from the collocation by its discretization error
    lo, hi = md["options"]["step_length_bounds"]
    assert lo - 1e-4 <= md["step_length_m"] <= hi + 1e-4
    # the orbit's samples satisfy each phase's contact constraints
    from walkbmi.hybrid.domains import walking_domains

    doms = walking_domains(model)
    for i in (1, 2, 3):
        ph = gait.phases[i]
        for q, qd in zip(ph["q"], ph["qd"]):
            J, _ = doms[i].jacobian(q)
            assert np.max(np.abs(J @ qd)) <= 1e-6


def test_gait_from_another_model_is_refused(tmp_path, gait, model):
    other = load_gait(default_gait_path())
    other.metadata = dict(other.metadata, model_hash="0123456789abcdef")
    path = save_gait(other, tmp_path / "other.npz")
    with pytest.raises(GaitFileError, match="made for model 0123456789abcdef.*walkbmi gait"):
        load_gait(path, model)


def test_unreadable_gait_file_is_refused(tmp_path, model):
    bad = tmp_path / "bad.npz"
    bad.write_text("not a gait")
    with pytest.raises(GaitFileError, match="not a walkbmi gait file"):
        load_gait(bad, model)
    with pytest.raises(GaitFileError, match="not found"):
        load_gait(tmp_path / "missing.npz", model)


def test_infeasible_speed_fails_clearly(model):
    with pytest.raises(GaitSolveError, match="infeasible request: 3.0 m/s"):
        solve_gait(model, GaitOptions(speed=3.0))


def test_malformed_between_checks_fail_before_the_build(model):
    from walkbmi.gait.nlp import GaitNLP

    for bad in ((1, 2), (0, -1, 1), 1.5, -1):
        with pytest.raises(ValueError, match="between_checks must be an int >= 0 or three"):
            GaitNLP(model, GaitOptions(between_checks=bad))


def test_built_nlp_resolved_at_other_margins_and_speed_matches_a_fresh_build(model):
    """The margins, the speed and the step bounds are parameters of the built NLP: re-solves
    with more margin (make_gait's) and at the library's next speed build nothing, move the
    gait, and find exactly the gait of an NLP built for them (coarse collocation: seconds)."""
    import dataclasses

    from walkbmi.gait.nlp import GaitNLP, gait_nlp

    opts = GaitOptions(intervals=(2, 4, 2))
    extra = {"cop_margin_m": 0.004, "impulse_cop_margin_m": 0.003}
    faster = dataclasses.replace(opts, speed=0.85)
    nlp = gait_nlp(model, opts)
    first = nlp.solve()
    again = nlp.solve(extra)
    assert gait_nlp(model, faster) is nlp
    other_speed = nlp.solve()
    assert not first.stats["solver_reused"]
    assert again.stats["solver_reused"] and other_speed.stats["solver_reused"]
    assert again.stats["solver_construction_seconds"] == 0.0
    assert again.options.extra_margins == extra and other_speed.options.speed == 0.85
    for solved, options in ((again, dataclasses.replace(opts, extra_margins=extra)),
                            (other_speed, faster)):
        assert np.max(np.abs(solved.durations - first.durations)) > 1e-3  # they bind
        fresh = GaitNLP(model, options).solve()
        for i in (1, 2, 3):
            for key in ("q", "qd", "u", "lam"):
                np.testing.assert_allclose(solved.phases[i][key], fresh.phases[i][key],
                                           rtol=0, atol=1e-9)
    with pytest.raises(GaitSolveError, match="unknown extra_margins"):
        nlp.solve({"cop_margins": 0.01})
    with pytest.raises(ValueError, match="need another NLP"):
        nlp.set_problem(dataclasses.replace(opts, clearance=0.05))
    assert gait_nlp(model, dataclasses.replace(opts, clearance=0.05)) is not nlp


def test_a_thread_keeps_its_plain_and_its_between_points_nlp(model):
    """A library speed's margin re-solve with the points between and its neighbour's first
    solve alternate two structures: both stay built, the least recently used goes first when a
    third comes, and release frees them all (coarse collocation: seconds)."""
    import dataclasses

    from walkbmi.gait.nlp import KEPT_NLPS, gait_nlp, release_gait_nlp

    assert KEPT_NLPS == 2
    release_gait_nlp()
    plain = GaitOptions(intervals=(2, 4, 2))
    between = dataclasses.replace(plain, between_checks=1)
    other = dataclasses.replace(plain, clearance=0.05)
    a, b = gait_nlp(model, plain), gait_nlp(model, between)
    assert a is not b
    assert gait_nlp(model, dataclasses.replace(plain, speed=0.85)) is a
    assert a.opts.speed == 0.85
    assert gait_nlp(model, between) is b
    c = gait_nlp(model, other)  # a was used least recently: dropped
    assert gait_nlp(model, between) is b and gait_nlp(model, other) is c
    assert gait_nlp(model, plain) is not a
    release_gait_nlp()
    assert gait_nlp(model, other) is not c
    release_gait_nlp()


def test_toe_strike_impulse_floor_binds_in_the_nlp(model):
    """``toe_strike_impulse`` bounds the toe strike's normal impulse from below (computed here
    from the solution's impulse by the admissibility module's own rule), and it costs torque
    when it binds (coarse collocation: seconds)."""
    import dataclasses

    from walkbmi.gait.nlp import GaitNLP
    from walkbmi.hybrid.admissibility import stance_points_xy, wrench_terms

    def toe_strike_impulse(sol):
        pts = stance_points_xy(model, sol.phases[1]["q"][-1])
        return float(wrench_terms("foot", sol.impulses["1->2"], pts)[0])

    opts = GaitOptions(intervals=(2, 4, 2))
    free = GaitNLP(model, opts).solve()
    floor = toe_strike_impulse(free) + 2.0
    bound = GaitNLP(model, dataclasses.replace(opts, toe_strike_impulse=floor)).solve()
    assert bound.stats["return_status"] == "Solve_Succeeded"
    Mg = model.params.mass_kg * model.params["g"]  # the NLP's impulses are scaled by it
    assert toe_strike_impulse(bound) == pytest.approx(floor, abs=10 * opts.tol * Mg)
    assert bound.stats["history_obj"][-1] > free.stats["history_obj"][-1]
    with pytest.raises(GaitSolveError, match="toe_strike_impulse must be finite and >= 0"):
        GaitNLP(model, dataclasses.replace(opts, toe_strike_impulse=-1.0))


def test_a_solve_stops_at_its_own_iteration_limit_and_the_built_solver_goes_on(model):
    """``GaitNLP.solve(max_iter=...)`` (make_gait's re-solves) ends IPOPT there, naming the
    limit, and the same built NLP then solves to the same gait as before."""
    from walkbmi.gait.nlp import GaitNLP

    nlp = GaitNLP(model, GaitOptions(intervals=(2, 4, 2)))
    with pytest.raises(GaitSolveError, match="per-solve limit of 3 iterations.* after 3 it"):
        nlp.solve(max_iter=3)
    capped_first = nlp.solve()
    assert capped_first.stats["solver_reused"]
    fresh = GaitNLP(model, GaitOptions(intervals=(2, 4, 2))).solve()
    np.testing.assert_allclose(capped_first.durations, fresh.durations, rtol=0, atol=1e-9)
    assert capped_first.stats["iter_count"] == fresh.stats["iter_count"] > 3


def test_failed_run_keeps_the_good_gait_file(tmp_path, capsys):
    from walkbmi.cli import main

    good = tmp_path / "gait.npz"
    shutil.copy(default_gait_path(), good)
    before = good.read_bytes()
    assert main(["gait", "--speed", "3", "--out", str(tmp_path)]) == 2
    assert "infeasible request" in capsys.readouterr().err
    assert good.read_bytes() == before


def test_input_interpolant_is_the_collocation_quadratic():
    t = np.linspace(0, 1, 5)  # two intervals: node, mid, node, mid, node
    f = lambda s: 3 * s**2 - s + 2  # noqa: E731 - a quadratic per interval is reproduced
    u = input_interpolant(t[:3] * 2 / 2, f(t[:3])[:, None])
    for s in np.linspace(0, 0.5, 7):
        assert u(s)[0] == pytest.approx(f(s))


def test_between_points_follow_the_collocation_polynomials():
    """The states and inputs at ``between_checks``' points are Hermite-Simpson's own
    polynomials: exact for a cubic q (quadratic qd), a linear qdd and a quadratic input, on
    every interval of a phase."""
    import casadi as ca

    from walkbmi.gait.nlp import _between, between_fractions

    N, T = 3, 0.6
    h, t = T / N, np.linspace(0, T, 2 * N + 1)
    rng = np.random.default_rng(4)
    c = rng.normal(size=(4, 2))  # two coordinates, cubic positions
    q = lambda s: c[0] + c[1] * s + c[2] * s**2 + c[3] * s**3  # noqa: E731
    qd = lambda s: c[1] + 2 * c[2] * s + 3 * c[3] * s**2  # noqa: E731
    qdd = lambda s: 2 * c[2] + 6 * c[3] * s  # noqa: E731
    u = lambda s: np.array([1.0 - s + 4 * s**2])  # noqa: E731
    v = {key: ca.DM(np.array([f(s) for s in t]).T)
         for key, f in (("q", q), ("qd", qd), ("qdd", qdd), ("uv", u))}
    fr = between_fractions(2)
    np.testing.assert_allclose(fr, [1 / 6, 1 / 3, 2 / 3, 5 / 6])
    got = [np.asarray(x) for x in _between(v, h, fr)]
    s_at = np.concatenate([k * h + f * h + np.zeros(1) for f in fr for k in range(N)])
    for value, f in zip(got, (q, qd, u)):
        np.testing.assert_allclose(value, np.array([f(s) for s in s_at]).T, rtol=0,
                                   atol=1e-12)


def _between_extremes(model, sol, per_half=1):
    """The least admissible force conditions, per phase, at ``between_checks``' points of a
    solution, with the forces of the constrained dynamics (4) at the collocation polynomials'
    state and the replayed input (not the NLP's own force variables)."""
    from walkbmi.gait.nlp import _quadratic_basis, between_fractions
    from walkbmi.hybrid.domains import walking_domains

    domains = walking_domains(model)
    out = {}
    for i in (1, 2, 3):
        ph = sol.phases[i]
        t, q, qd, qdd = ph["t"] - ph["t"][0], ph["q"], ph["qd"], ph["qdd"]
        n_int = (len(t) - 1) // 2
        h, u = t[-1] / n_int, input_interpolant(t, ph["u"])
        ts, xs, lams = [], [], []
        for k in range(n_int):
            for s in between_fractions(per_half):
                integral = _quadratic_basis(s)[1]
                qs = q[2 * k] + h * sum(b * qd[2 * k + j] for j, b in enumerate(integral))
                qds = qd[2 * k] + h * sum(b * qdd[2 * k + j] for j, b in enumerate(integral))
                ts.append(t[2 * k] + s * h)
                xs.append(np.concatenate([qs, qds]))
                lams.append(domains[i].dynamics(qs, qds, u(ts[-1]))[1])
        out[i] = check_segment(model, i, 0, np.array(ts), np.array(xs), np.array(lams),
                               sol.options.nlp_limits(model))[1]
    return out


def test_between_checks_keep_the_conditions_between_the_collocation_points(model):
    """``between_checks``: the forces of the dynamics between the collocation points keep the
    NLP's limits there too, where without the checks they break them (coarse collocation:
    the CoP margin in the flat-foot and toe roll phases)."""
    import dataclasses

    from walkbmi.gait.nlp import GaitNLP

    opts = GaitOptions(intervals=(2, 4, 2))
    lim = opts.nlp_limits(model)
    plain = _between_extremes(model, GaitNLP(model, opts).solve())
    assert min(plain[i]["cop_margin_m"] for i in (2, 3)) < lim.cop_margin_m - 5e-5
    checked_sol = GaitNLP(model, dataclasses.replace(opts, between_checks=1)).solve()
    checked = _between_extremes(model, checked_sol)
    for i in (1, 2, 3):
        ext = checked[i]
        assert ext["min_normal_force_N"] >= lim.normal_force_N - 1e-6
        assert ext["friction_ratio"] <= lim.friction_ratio + 1e-7
        if i > 1:  # phase 1 rests on a point (no CoP)
            assert ext["cop_margin_m"] >= lim.cop_margin_m - 1e-7
    assert checked_sol.options.between_checks == 1


def test_leg_jacobians_are_the_finite_difference_ones(gait, model):
    """The polish's exact leg Jacobians (variational equation, saltation at the guard, impact)
    against central differences of the legs themselves, on the last legs of phases 1 and 3
    (guard and impact) and a flat-foot leg; differences of the rtol-1e-11 flows are good to
    about 1e-5 of the largest entry (measured on whole phases: 1.0e-5, 4.6e-5, 1.4e-5)."""
    from walkbmi.gait.polish import _legs, segment_cuts
    from walkbmi.hybrid import HybridModel

    cuts = segment_cuts(gait, 10)
    hybrid = HybridModel(model, heel_lift_theta=gait.heel_lift_theta)
    legs = _legs(hybrid, gait.input_functions(), {i: [t for t, _ in cuts[i]] for i in (1, 2, 3)},
                 gait.durations[1], gait.durations)
    starts = [x for i in (1, 2, 3) for _, x in cuts[i]]
    columns = np.random.default_rng(0).choice(28, 6, replace=False)
    h = 1e-5
    for k in (2, 4, 8):  # phase 1's last leg, a phase-2 leg, phase 3's last leg
        leg, x = legs[k], starts[k]
        assert leg.guarded == (k in (2, 8))
        J = leg.jacobian(x)
        fd = np.column_stack([(leg(x + h * e) - leg(x - h * e)) / (2 * h)
                              for e in np.eye(28)[columns]])
        assert np.abs(J[:, columns] - fd).max() < 1e-4 * np.abs(J).max(), k


@pytest.fixture(scope="module")
def leg_polish(gait, model):
    """The packaged gait's exact orbit found again from perturbed starts of nine shooting
    legs (three per phase), as the polish does for a gait too unstable for whole phases; by
    the chord method (True, the default) and by Newton's (False)."""
    from walkbmi.gait.polish import polish_periodic, segment_cuts
    from walkbmi.hybrid import HybridModel

    cuts = segment_cuts(gait, 10)  # a leg every 20 of the 61 samples
    rng = np.random.default_rng(3)
    perturbed = {i: [(t, x + 1e-5 * rng.standard_normal(x.size)) for t, x in cuts[i]]
                 for i in (1, 2, 3)}
    hybrid = HybridModel(model, heel_lift_theta=gait.heel_lift_theta)
    return {chord: polish_periodic(hybrid, {i: c[0][1] for i, c in perturbed.items()},
                                   gait.input_functions(), gait.durations[1],
                                   durations=gait.durations, cuts=perturbed, chord=chord)
            for chord in (True, False)}


@pytest.mark.slow
def test_chord_polish_finds_newtons_orbit_with_fewer_jacobians(leg_polish):
    """The kept (chord) Jacobian against one formed every step (Newton's method), from the
    same perturbed starts: the same orbit, within the polish's own accuracy."""
    chord, newton = leg_polish[True], leg_polish[False]
    assert chord["residual"] < 1e-7 and newton["residual"] < 1e-7
    assert newton["jacobians"] == newton["iterations"] >= 2
    assert chord["jacobians"] < newton["jacobians"]
    for i in (1, 2, 3):
        for (t, a), (s, b) in zip(chord["leg_starts"][i], newton["leg_starts"][i]):
            assert t == s and np.abs(a - b).max() < 1e-6


@pytest.mark.slow
def test_polish_on_shorter_legs_finds_the_same_orbit(leg_polish, gait):
    leg_polish = leg_polish[True]
    assert leg_polish["legs"] == 9 and leg_polish["residual"] < 1e-7
    assert np.abs(leg_polish["starts"][1] - gait.x_start).max() < 1e-6
    for i in (1, 2, 3):  # every leg's start lies on the gait's own samples
        t = gait.phases[i]["t"] - gait.phases[i]["t"][0]
        for tk, xk in leg_polish["leg_starts"][i]:
            j = int(np.argmin(np.abs(t - tk)))
            assert abs(t[j] - tk) < 1e-12
            on = np.concatenate([gait.phases[i]["q"][j], gait.phases[i]["qd"][j]])
            assert np.abs(xk - on).max() < 1e-5


@pytest.mark.slow
def test_leg_by_leg_verification_agrees_with_the_one_step_one(leg_polish, gait, model):
    """verify_legs on the packaged gait's legs against verify_exact's single re-simulation of
    the same orbit: the same durations, impulses and margins."""
    import copy

    from walkbmi.gait import Gait, verify_exact
    from walkbmi.gait.generate import verify_legs

    leg_polish = leg_polish[True]
    meta = copy.deepcopy(gait.metadata)
    meta["polish"]["leg_starts"] = {str(i): [[t, *x] for t, x in leg_polish["leg_starts"][i]]
                                    for i in (1, 2, 3)}
    legged = Gait(gait.phases, gait.inputs, leg_polish["starts"][1], meta)
    one, legs = verify_exact(model, gait), verify_exact(model, legged)
    assert legs["method"] == "legs" and one["method"] == "one step" and legs["legs"] == 9
    assert legs["periodicity_error"] < 1e-6 and legs["admissible"] == one["admissible"]
    np.testing.assert_allclose(legs["durations_s"], one["durations_s"], atol=1e-6)
    for key in ("min_normal_force_N", "max_friction_ratio", "min_cop_margin_m"):
        assert legs[key] == pytest.approx(one[key], rel=2e-2), key
    for kind, w in one["impacts"].items():
        assert legs["impacts"][kind]["normal_impulse_Ns"] == pytest.approx(
            w["normal_impulse_Ns"], rel=1e-4), kind
    with pytest.raises(ValueError, match="whole phases"):
        verify_legs(model, gait, None)


def test_warm_start_polishes_first_on_the_legs_that_worked_for_it(gait, model, monkeypatch):
    """make_gait's polish variant order: from a warm start polished on legs of k intervals it
    starts with k (no minute spent on whole phases first); a re-solve for lost margins starts
    with the variant that worked on the first solve."""
    import copy

    import walkbmi.gait.generate as generate
    from walkbmi.gait import Gait

    legged = Gait(gait.phases, gait.inputs, gait.x_start, copy.deepcopy(gait.metadata))
    legged.metadata["polish"]["leg_intervals"] = 2
    starts, shortfalls = [], iter([{"cop_margin_m": 1e-3}, {}])

    def fake(model, opts, progress, log, guess=None, start=None, only_start=False,
             max_iter=None):
        starts.append(start)
        made = Gait(gait.phases, gait.inputs, gait.x_start, copy.deepcopy(gait.metadata))
        made.metadata["polish"]["leg_intervals"] = 1 if len(starts) == 1 else start
        return made

    monkeypatch.setattr(generate, "_solve_and_polish", fake)
    monkeypatch.setattr(generate, "margin_shortfall", lambda report, limits: next(shortfalls))
    generate.make_gait(model, GaitOptions(), log=lambda line: None, guess=legged)
    assert starts == [2, 1]
    starts.clear()
    shortfalls = iter([{}])
    generate.make_gait(model, GaitOptions(), log=lambda line: None, guess=gait)
    assert starts == [None]  # the packaged gait was polished on whole phases


def test_margin_reserve_comes_from_the_warm_start_and_grows_by_at_least_the_floor(
        gait, model, monkeypatch):
    """make_gait's margin asks: the first solve asks at least the warm start's last extra
    margins (for each margin, the larger of the options' and the neighbour's); a re-solve adds
    1.5 times a shortfall, and at least MARGIN_STEP_FLOOR of that margin, and, after a force
    margin inside a phase was lost, checks the conditions between the collocation points too
    (RESOLVE_BETWEEN_CHECKS), in the phases the verification names (all when it names none),
    on an NLP built for that."""
    import copy

    import walkbmi.gait.generate as generate
    from walkbmi.gait import Gait

    neighbour = Gait(gait.phases, gait.inputs, gait.x_start, copy.deepcopy(gait.metadata))
    assert neighbour.metadata["options"]["intervals"] == list(GaitOptions().intervals)
    neighbour.metadata["margin_attempts"] = [
        {"extra_margins": {"cop_margin_m": 0.001}, "shortfall": {"cop_margin_m": 0.004}},
        {"extra_margins": {"cop_margin_m": 0.007, "separation_mps": 2e-5}, "shortfall": {}}]
    asked, shortfalls = [], iter([{"separation_mps": 1e-5, "cop_margin_m": 0.002}, {}])
    named = {}  # the verification's violation_phases (none: the packaged gait keeps them all)

    def fake(model, nlp, opts, progress, log, start=None, only_start=False, max_iter=None):
        asked.append(dict(opts.extra_margins))
        assert nlp == opts.between_checks  # solved on the NLP built for its options
        made = Gait(gait.phases, gait.inputs, gait.x_start, copy.deepcopy(gait.metadata))
        made.metadata["polish"]["leg_intervals"] = None
        if named:
            made.metadata["verification"]["violation_phases"] = dict(named)
        return made

    monkeypatch.setattr(generate, "_solve_and_polish", fake)
    monkeypatch.setattr(generate, "gait_nlp", lambda model, opts, guess=None:
                        opts.between_checks)
    monkeypatch.setattr(generate, "margin_shortfall", lambda report, limits: next(shortfalls))
    made = generate.make_gait(model, GaitOptions(), log=lambda line: None, guess=neighbour)
    floor = generate.MARGIN_STEP_FLOOR
    assert asked[0] == {"cop_margin_m": 0.007, "impulse_cop_margin_m": 0.001,
                        "separation_mps": 2e-5}
    assert asked[1] == pytest.approx({"cop_margin_m": 0.007 + 1.5 * 0.002,
                                      "impulse_cop_margin_m": 0.001,
                                      "separation_mps": 2e-5 + floor["separation_mps"]})
    assert [a["extra_margins"] for a in made.metadata["margin_attempts"]] == asked
    on = generate.RESOLVE_BETWEEN_CHECKS
    assert [a["between_checks"] for a in made.metadata["margin_attempts"]] == [
        [0, 0, 0], [on, on, on]]  # the report named no phase: all of them
    # the toe roll's CoP and the heel roll's friction: the points between in those phases only
    named.update(cop_margin_m=[3], friction_ratio=[1], min_normal_force_N=[2])
    asked.clear()
    shortfalls = iter([{"cop_margin_m": 0.002, "friction_ratio": 0.01}, {}])
    made = generate.make_gait(model, GaitOptions(), log=lambda line: None, guess=neighbour)
    assert [a["between_checks"] for a in made.metadata["margin_attempts"]] == [
        [0, 0, 0], [on, 0, on]]
    # the first loss between the points: 1.5 times, as any
    assert asked[1] == pytest.approx({**asked[0], "cop_margin_m": 0.007 + 1.5 * 0.002,
                                      "friction_ratio": 1.5 * 0.01})
    # lost where a solve that checks some phases did not look, and the re-solve does: the floor
    named.clear()
    named.update(cop_margin_m=[3])
    asked.clear()
    shortfalls = iter([{"cop_margin_m": 0.002}, {"friction_ratio": 0.2}, {}])
    first = iter([None, {"friction_ratio": [1]}])
    real_fake = generate._solve_and_polish

    def second_names_the_heel(*args, **kwargs):
        made = real_fake(*args, **kwargs)
        later = next(first, None)
        if later:
            made.metadata["verification"]["violation_phases"] = later
        return made

    monkeypatch.setattr(generate, "_solve_and_polish", second_names_the_heel)
    made = generate.make_gait(model, GaitOptions(), log=lambda line: None, guess=neighbour)
    assert [a["between_checks"] for a in made.metadata["margin_attempts"]] == [
        [0, 0, 0], [0, 0, on], [on, 0, on]]
    assert asked[2]["friction_ratio"] == pytest.approx(floor["friction_ratio"])
    assert asked[2]["cop_margin_m"] == pytest.approx(asked[1]["cop_margin_m"])
    monkeypatch.setattr(generate, "_solve_and_polish", real_fake)
    named.clear()
    # a neighbour on another mesh lends nothing
    asked.clear()
    shortfalls = iter([{}])
    generate.make_gait(model, GaitOptions(intervals=(9, 10, 6)), log=lambda line: None,
                       guess=neighbour)
    assert asked == [GaitOptions().extra_margins]
    # only a force margin inside a phase asks for the points between
    shortfalls = iter([{"separation_mps": 1e-5, "impulse_cop_margin_m": 1e-3}, {}])
    made = generate.make_gait(model, GaitOptions(), log=lambda line: None, guess=neighbour)
    assert [a["between_checks"] for a in made.metadata["margin_attempts"]] == [[0, 0, 0]] * 2
    assert set(generate.PHASE_MARGINS) <= set(floor)
    # every margin a shortfall can name has a floor
    assert set(floor) >= {"normal_force_N", "friction_ratio", "cop_margin_m",
                          "impulse_friction_ratio", "impulse_cop_margin_m", "separation_mps"}


def test_a_polish_that_fails_falls_back_to_the_own_margins_or_the_previous_gait(
        gait, model, monkeypatch):
    """make_gait on a failed polish: with the warm start's lent reserve, the same solve again
    with the options' own margins; on a margin re-solve (polish or IPOPT), the previous solve's
    gait is kept (the failure recorded); with the own margins on the first solve, the error
    stands."""
    import copy

    import walkbmi.gait.generate as generate
    from walkbmi.gait import Gait
    from walkbmi.gait.polish import PolishError

    neighbour = Gait(gait.phases, gait.inputs, gait.x_start, copy.deepcopy(gait.metadata))
    neighbour.metadata["margin_attempts"] = [
        {"extra_margins": {"cop_margin_m": 0.009}, "shortfall": {}}]
    asked, outcomes = [], []

    def fake(model, nlp, opts, progress, log, start=None, only_start=False, max_iter=None):
        asked.append(dict(opts.extra_margins))
        outcome = outcomes.pop(0)
        if outcome == "fail":
            raise PolishError("phase 1: toe strike not reached")
        if outcome == "ipopt":
            raise GaitSolveError("IPOPT did not find a gait")
        made = Gait(gait.phases, gait.inputs, gait.x_start, copy.deepcopy(gait.metadata))
        made.metadata["polish"]["leg_intervals"] = None
        made.metadata["tag"] = len(asked)
        if outcome == "diverges":
            made.metadata["verification"].update(status="failed", reason="fell")
        if outcome == "breaks":  # past the ground's own limits (friction beyond mu, say)
            made.metadata["verification"].update(physically_admissible=False)
        return made

    monkeypatch.setattr(generate, "_solve_and_polish", fake)
    monkeypatch.setattr(generate, "gait_nlp", lambda model, opts, guess=None: None)
    shortfalls = iter([{"separation_mps": 1e-5}, {}])
    monkeypatch.setattr(generate, "margin_shortfall", lambda report, limits: next(shortfalls))
    own = GaitOptions().extra_margins
    outcomes[:] = ["fail", "ok", "ok"]
    made = generate.make_gait(model, GaitOptions(), log=lambda line: None, guess=neighbour)
    assert asked[0]["cop_margin_m"] == 0.009 and asked[1] == own
    assert made.metadata["tag"] == 3
    assert [a["shortfall"] for a in made.metadata["margin_attempts"]] == [
        None, {"separation_mps": 1e-5}, {}]
    assert "toe strike" in made.metadata["margin_attempts"][0]["error"]
    assert all(a["seconds"] >= 0 for a in made.metadata["margin_attempts"])

    asked.clear()
    shortfalls = iter([{"separation_mps": 1e-5}])
    outcomes[:] = ["ok", "fail"]
    starts, caps = [], []

    def recording(*args, start=None, only_start=False, max_iter=None):
        starts.append(only_start)
        caps.append(max_iter)
        return fake(*args, start=start)

    monkeypatch.setattr(generate, "_solve_and_polish", recording)
    made = generate.make_gait(model, GaitOptions(), log=lambda line: None, guess=gait)
    assert made.metadata["tag"] == 1 and len(asked) == 2
    assert made.metadata["margin_attempts"][-1]["shortfall"] is None
    assert starts == [False, True]  # the re-solve polished only as the first solve was
    assert caps == [None, generate.MARGIN_RESOLVE_MAX_ITER]  # only a re-solve is capped
    monkeypatch.setattr(generate, "_solve_and_polish", fake)

    asked.clear()
    outcomes[:] = ["fail"]
    with pytest.raises(PolishError, match="toe strike"):
        generate.make_gait(model, GaitOptions(), log=lambda line: None, guess=gait)
    # IPOPT failing on a re-solve keeps the previous gait too
    asked.clear()
    shortfalls = iter([{"separation_mps": 1e-5}])
    outcomes[:] = ["ok", "ipopt"]
    made = generate.make_gait(model, GaitOptions(), log=lambda line: None, guess=gait)
    assert made.metadata["tag"] == 1
    assert made.metadata["margin_attempts"][-1]["error"].startswith("GaitSolveError")
    # four solves (MARGIN_ATTEMPTS) that each lack a margin: the one that lacks least,
    # relative to the margin
    assert generate.MARGIN_ATTEMPTS == 4
    asked.clear()
    shortfalls = iter([{"cop_margin_m": 0.002}, {"friction_ratio": 0.25},
                       {"cop_margin_m": 0.001}, {"cop_margin_m": 0.0015}])
    outcomes[:] = ["ok"] * 4
    lines = []
    made = generate.make_gait(model, GaitOptions(), log=lines.append, guess=gait)
    assert made.metadata["tag"] == 3 and made.metadata["margin_attempt_kept"] == 2
    assert len(made.metadata["margin_attempts"]) == 4
    # the log says the fourth solve was the last, and announces no fifth
    assert "last of 4 solves" in lines[-1] and not any("attempt 5" in x for x in lines)
    # a solve past the ground's own limits ranks after one within them, even when it lacks
    # less of its margins (the human-like 0.5 m/s gait: 0.25 of its friction ratio's margin,
    # relatively, against 0.54 of the impulse's CoP margin)
    asked.clear()
    shortfalls = iter([{"impulse_cop_margin_m": 0.008}, {"friction_ratio": 0.1}])
    outcomes[:] = ["ok", "breaks", "ipopt"]
    made = generate.make_gait(model, GaitOptions(), log=lambda line: None, guess=gait)
    assert made.metadata["tag"] == 1 and made.metadata["margin_attempt_kept"] == 0
    # a re-simulation that fails: on a re-solve the best gait stays, on the first it is an error
    asked.clear()
    shortfalls = iter([{"cop_margin_m": 0.002}])
    outcomes[:] = ["ok", "diverges"]
    made = generate.make_gait(model, GaitOptions(), log=lambda line: None, guess=gait)
    assert made.metadata["tag"] == 1
    assert "GaitVerificationError" in made.metadata["margin_attempts"][-1]["error"]
    outcomes[:] = ["diverges"]
    with pytest.raises(generate.GaitVerificationError, match="fell"):
        generate.make_gait(model, GaitOptions(), log=lambda line: None, guess=gait)
