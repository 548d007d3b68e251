"""The basin-of-attraction study (walkbmi.robustness): valid random starts, reproducible and
resumable rows, the aggregation, bad input and the command line."""
import json

import numpy as np
import pandas as pd
import pytest

from walkbmi.cli import main
from walkbmi.coordinates import N_Q, NON_TRANSLATIONAL, TRANSLATION
from walkbmi.hybrid.admissibility import GROUND_TOL
from walkbmi.robustness import (CONTACT_MODELS, SamplingError, Study, StudyContext, StudyError,
                                basin_radius, outcome, perturbed_start, read_rows,
                                run_study, sample_rng, summarize, wilson_interval, write_rows)
from walkbmi.robustness.sampler import SWING_POINTS
from walkbmi.validation import orbit_start

FREE = list(NON_TRANSLATIONAL)
#: a small study: 2 amplitudes x 2 samples x 2 controllers = 8 walks of 2 steps
SMALL = dict(n=2, amplitudes=(0.005, 0.02), steps=2)


@pytest.fixture(scope="module")
def x_start(orbit):
    return orbit_start(orbit)


@pytest.fixture(scope="module")
def context(orbit, rollout, x_start):
    from walkbmi.control import default_xi_path, load_xi, xi0

    return StudyContext(orbit, {"xi_star": load_xi(default_xi_path(), orbit), "xi0": xi0()},
                        Study(**SMALL), x_start=x_start, rollout=rollout)


@pytest.fixture(scope="module")
def uninterrupted(context, tmp_path_factory):
    path = tmp_path_factory.mktemp("whole") / "robustness.parquet"
    rows, computed = run_study(context, path)
    assert computed == 8
    return rows


def _same_rows(a, b):
    """Equal rows, timing aside."""
    cols = [c for c in a.columns if c != "seconds"]
    pd.testing.assert_frame_equal(a[cols].reset_index(drop=True), b[cols].reset_index(drop=True))


# --- the sampler -----------------------------------------------------------------------------

@pytest.mark.parametrize("amplitude", [0.0025, 0.04])
def test_starts_are_valid_phase1_states_with_the_requested_norms(orbit, model, x_start,
                                                                 amplitude):
    hybrid = orbit.closed_loop.hybrid
    heel = model.point("st_h", x_start[:N_Q])
    for index in range(6):
        x = perturbed_start(hybrid, x_start, amplitude, sample_rng(0, amplitude, index))
        q, qd = x[:N_Q], x[N_Q:]
        hybrid.domains[1].check_state(x)  # on phase 1's manifold
        assert np.max(np.abs(model.point("st_h", q) - heel)) < 1e-12
        J, _ = hybrid.domains[1].jacobian(q)
        assert np.max(np.abs(J @ qd)) < 1e-10
        assert np.linalg.norm(q[FREE] - x_start[FREE]) == pytest.approx(amplitude, rel=1e-12)
        assert np.linalg.norm(qd[FREE] - x_start[N_Q:][FREE]) == pytest.approx(10 * amplitude,
                                                                              rel=1e-12)
        assert not np.allclose(q[list(TRANSLATION)], x_start[list(TRANSLATION)])  # re-placed
        assert min(model.point(p, q)[2] for p in SWING_POINTS) >= -GROUND_TOL
        guard = hybrid.guards[1]
        assert guard.direction * guard.value(x) < 0  # toe strike still ahead


def test_invalid_directions_are_redrawn_within_a_bound(orbit, model, x_start):
    """Some first draws put a swing toe into the ground (the nominal start has one 4 um below
    it): with one try allowed they raise; with the default they are redrawn."""
    hybrid = orbit.closed_loop.hybrid
    refused = 0
    for index in range(12):
        try:
            perturbed_start(hybrid, x_start, 0.04, sample_rng(0, 0.04, index), max_tries=1)
        except SamplingError as exc:
            refused += 1
            assert "0.04 rad" in str(exc) and "1 draws" in str(exc)
            x = perturbed_start(hybrid, x_start, 0.04, sample_rng(0, 0.04, index))
            assert min(model.point(p, x[:N_Q])[2] for p in SWING_POINTS) >= -GROUND_TOL
    assert 0 < refused < 12


def test_a_sample_depends_only_on_seed_amplitude_and_index(orbit, x_start):
    hybrid = orbit.closed_loop.hybrid

    def start(seed, a, k):
        return perturbed_start(hybrid, x_start, a, sample_rng(seed, a, k))

    assert np.array_equal(start(0, 0.01, 1), start(0, 0.01, 1))
    assert not np.array_equal(start(0, 0.01, 1), start(0, 0.01, 2))
    assert not np.array_equal(start(0, 0.01, 1), start(1, 0.01, 1))
    # the samples of a study do not depend on the ladder or n
    assert Study(n=3, amplitudes=(0.01, 0.02)).samples()[2:4] == Study(
        n=2, amplitudes=(0.01,)).samples()[2:4]


# --- rows: reproducible, resumable, keyed by the settings ------------------------------------

def test_same_seed_gives_identical_rows(context, uninterrupted, tmp_path):
    rows, _ = run_study(context, tmp_path / "robustness.parquet")
    _same_rows(rows, uninterrupted)
    assert set(rows["fingerprint"]) == {context.fingerprint}
    assert set(rows["outcome"]) <= {"success", "inadmissible", "fell", "missed guard",
                                     "not converged"}
    assert len(rows) == 8 and rows["index"].tolist() == [0, 0, 1, 1] * 2


def test_a_stopped_run_resumes_without_redoing_samples(context, uninterrupted, tmp_path):
    path = tmp_path / "robustness.parquet"
    partial, computed = run_study(context, path, max_samples=3)
    assert computed == 3 and len(read_rows(path)) == 3
    rows, computed = run_study(context, path)
    assert computed == 5
    assert not rows.duplicated(["controller", "amplitude", "index"]).any() and len(rows) == 8
    _same_rows(rows, uninterrupted)
    # the rows kept from the first call are those it wrote (not recomputed)
    kept = rows.merge(partial, on=["controller", "amplitude", "index"], suffixes=("", "_first"))
    assert len(kept) == 3 and (kept["seconds"] == kept["seconds_first"]).all()


def test_deleted_rows_are_recomputed_identically(context, uninterrupted, tmp_path):
    path = tmp_path / "robustness.parquet"
    write_rows(path, uninterrupted.drop(index=[1, 6]))
    rows, computed = run_study(context, path)
    assert computed == 2
    _same_rows(rows, uninterrupted)


def test_rows_of_other_settings_are_refused(context, uninterrupted, tmp_path):
    path = tmp_path / "robustness.parquet"
    write_rows(path, uninterrupted)
    other = StudyContext(context.orbit, context.xis, Study(**{**SMALL, "seed": 1}),
                         x_start=context.x_start, rollout=context.rollout)
    with pytest.raises(StudyError, match="another study"):
        run_study(other, path)
    other_xi = StudyContext(context.orbit, {"xi_star": context.xis["xi0"],
                                            "xi0": context.xis["xi0"]}, Study(**SMALL),
                            x_start=context.x_start, rollout=context.rollout)
    with pytest.raises(StudyError, match="another study"):
        run_study(other_xi, path)
    # a larger study with the same settings reuses every row it shares
    bigger = StudyContext(context.orbit, context.xis, Study(**{**SMALL, "n": 3}),
                          x_start=context.x_start, rollout=context.rollout)
    assert bigger.fingerprint == context.fingerprint
    rows, computed = run_study(bigger, path, max_samples=0)
    assert computed == 0 and len(rows) == 8


def test_the_contact_model_is_part_of_the_fingerprint(context, uninterrupted, tmp_path):
    """Rows of one contact model are never mixed with or reused for the other."""
    assert not context.study.bilateral  # the default: unilateral
    path = tmp_path / "robustness.parquet"
    write_rows(path, uninterrupted)
    bilateral = StudyContext(context.orbit, context.xis, Study(**SMALL, bilateral=True),
                             x_start=context.x_start, rollout=context.rollout)
    assert bilateral.fingerprint != context.fingerprint
    assert bilateral.study.contact_model == CONTACT_MODELS[True] != context.study.contact_model
    with pytest.raises(StudyError, match="contact model"):
        run_study(bilateral, path)
    # and the other way round: a bilateral rows file is refused by a unilateral study
    other = tmp_path / "bilateral.parquet"
    write_rows(other, uninterrupted.assign(fingerprint=bilateral.fingerprint))
    read_rows(other, bilateral.fingerprint)
    with pytest.raises(StudyError, match="another study"):
        run_study(context, other)
    with pytest.raises(StudyError, match="bilateral must be"):
        Study(**SMALL, bilateral="yes")


# --- classification and aggregation ----------------------------------------------------------

def test_a_fall_is_classified_with_its_cause():
    from walkbmi.hybrid import Trajectory

    walk = Trajectory(status="fell", steps_completed=2,
                      reason="step 2 phase 3: swing point sw_rt hit the ground at t = 1.2345 s")
    row = outcome(walk, [0.1, 0.05], steps=5)
    assert row["outcome"] == "fell" and row["steps_survived"] == 2
    assert row["failure"] == "fell: phase 3: swing point sw_rt hit the ground"
    assert row["end_reason"] == walk.reason
    missed = outcome(Trajectory(status="missed guard", steps_completed=0,
                                reason="step 0 phase 1: no toe strike within 2.0 s at t = "
                                       "2.0010 s"), [], steps=5)
    assert missed["outcome"] == "missed guard" and np.isnan(missed["initial_distance"])


@pytest.mark.parametrize("k, n, low, high", [(81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605),
                                             (0, 20, 0.0, 0.1611), (1, 29, 0.0061, 0.1718)])
def test_wilson_interval_matches_newcombe_1998(k, n, low, high):
    """Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (Wilson score)."""
    lo, hi = wilson_interval(k, n)
    assert (round(lo, 4), round(hi, 4)) == (low, high)


@pytest.mark.parametrize("n", [1, 7, 16, 64, 1000])
def test_wilson_interval_holds_its_fraction_exactly_at_the_ends(n):
    """0 of n and n of n: the interval ends at the fraction itself (a plot's error bar from it
    must not be negative by round-off)."""
    for k in range(n + 1):
        lo, hi = wilson_interval(k, n)
        assert 0.0 <= lo <= k / n <= hi <= 1.0
    assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0


def test_wilson_interval_refuses_impossible_counts():
    with pytest.raises(ValueError):
        wilson_interval(3, 2)
    with pytest.raises(ValueError):
        wilson_interval(0, 0)


def _table(cells):
    """Rows for ``{(controller, amplitude): [outcome, ...]}``."""
    rows = []
    for (c, a), outcomes in cells.items():
        for k, o in enumerate(outcomes):
            # under bilateral contact an inadmissible walk completes and may converge
            rows.append({"controller": c, "amplitude": a, "index": k, "outcome": o,
                         "status": "fell" if o == "fell" else "completed",
                         "failure": "" if o == "success" else f"{o}: why",
                         "steps_survived": 10 if o == "success" else 3,
                         "initial_distance": 0.1, "final_distance": 0.5 if o == "fell" else 1e-4,
                         "seconds": 2.0})
    return pd.DataFrame(rows)


def test_summary_of_a_hand_made_table():
    """A bilateral study's table (an inadmissible walk completes and may converge)."""
    S, F = "success", "fell"
    amplitudes = (0.01, 0.02, 0.04, 0.08)
    cells = {("xi_star", 0.01): [S] * 10, ("xi_star", 0.02): [S] * 9 + [F],
             ("xi_star", 0.04): [S] * 6 + [F] * 4, ("xi_star", 0.08): [S] * 9 + ["inadmissible"],
             ("xi0", 0.01): [S] * 5 + [F] * 5, ("xi0", 0.02): [S] * 4 + [F] * 6,
             ("xi0", 0.04): [S] * 10, ("xi0", 0.08): [F] * 10,
             ("xi0", 0.16): [F] * 10}                       # not in the study: ignored
    s = summarize(_table(cells), Study(n=10, amplitudes=amplitudes, steps=10, bilateral=True))
    assert s["success_xi_star"] == [1.0, 0.9, 0.6, 0.9]
    assert s["success_xi0"] == [0.5, 0.4, 1.0, 0.0]
    # r90 stops at the first amplitude below 90 % (0.04), though 0.08 is back at 90 %
    assert (s["r90_xi_star"], s["r50_xi_star"], s["r50_xi0"], s["r90_xi0"]) == (0.02, 0.08,
                                                                               0.01, None)
    assert s["wilson95_xi_star"][1] == pytest.approx([0.5958, 0.9821], abs=1e-4)
    assert s["failure_reasons"] == {"xi_star": {"fell: why": 5, "inadmissible: why": 1},
                                    "xi0": {"fell: why": 21}}
    assert s["outcomes"]["xi0"]["0.02"] == {"fell": 6, "success": 4}
    assert s["converged_bilateral_xi_star"] == [1.0, 0.9, 0.6, 1.0]  # the inadmissible one too
    assert s["complete"] and (s["contact"], s["contact_model"]) == ("bilateral",
                                                                    CONTACT_MODELS[True])
    partial = summarize(_table(cells).iloc[1:], Study(n=10, amplitudes=amplitudes, steps=10))
    assert not partial["complete"] and partial["samples_xi_star"][0] == 9
    # a unilateral walk stops at its first violation: "converged, violations ignored" would
    # only repeat the success fraction, so a unilateral summary has no such key
    assert partial["contact"] == "unilateral" and partial["contact_model"] == CONTACT_MODELS[False]
    assert not any(k.startswith("converged_bilateral") for k in partial)


def test_basin_radius_reads_the_ladder_from_below():
    assert basin_radius([0.01, 0.02], [0.95, 0.92], 0.9) == 0.02
    assert basin_radius([0.01, 0.02], [0.85, 1.0], 0.9) is None
    assert basin_radius([0.01, 0.02], [1.0, None], 0.9) == 0.01


# --- bad input -------------------------------------------------------------------------------

@pytest.mark.parametrize("settings, fragment", [
    (dict(amplitudes="0.01,0"), "amplitude 0.0 must be finite and > 0"),
    (dict(amplitudes="-0.01"), "amplitude -0.01 must be finite and > 0"),
    (dict(amplitudes="0.01,inf"), "amplitude inf"),
    (dict(amplitudes="nan"), "amplitude nan"),
    (dict(amplitudes="0.01,abc"), "'abc' is not a number"),
    (dict(amplitudes=""), "not a number"),
    (dict(amplitudes="0.01,0.01"), "repeat"),
    (dict(n=0), "n (samples per amplitude) must be an integer >= 1"),
    (dict(steps=0), "steps must be an integer >= 1"),
    (dict(seed=-1), "seed must be an integer >= 0"),
])
def test_bad_settings_are_refused(settings, fragment):
    with pytest.raises(StudyError) as info:
        Study(**settings)
    assert fragment in str(info.value)


def _fails(capsys, argv, *fragments):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for f in fragments:
        assert f in err, err


@pytest.mark.parametrize("flags, fragment", [
    (["--amplitudes", "0.01,-0.02"], "amplitude -0.02"), (["--n", "0"], "n (samples"),
    (["--steps", "0"], "steps must be"), (["--amplitudes", "0.01,nan"], "amplitude nan")])
def test_cli_bad_input_is_one_line_before_any_work(capsys, tmp_path, flags, fragment):
    out = tmp_path / "out"
    _fails(capsys, ["robustness", "--out", str(out), *flags], fragment)
    assert not out.exists()  # refused before the output folder was even made


def test_cli_refuses_a_xi_file_of_another_orbit(capsys, tmp_path):
    from walkbmi.control.xifile import default_xi_path

    with np.load(default_xi_path()) as z:
        meta = json.loads(str(z["metadata"]))
        xi = z["xi"]
    meta["orbit"] = "another-model:another-gait"
    np.savez(tmp_path / "xi.npz", xi=xi, metadata=np.array(json.dumps(meta)))
    _fails(capsys, ["robustness", "--out", str(tmp_path / "o"), "--xi", str(tmp_path / "xi.npz")],
           "another orbit")
    assert not (tmp_path / "o" / "robustness.parquet").exists()


# --- the command line ------------------------------------------------------------------------

def test_cli_json_keys_rows_and_figure(capsys, tmp_path):
    # serial: the default local Dask cluster has its own CLI test (tests/test_robustness_dask.py)
    argv = ["robustness", "--out", str(tmp_path), "--n", "1", "--amplitudes", "0.01",
            "--steps", "2", "--seed", "4", "--json", "--workers", "0"]
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("amplitudes", "success_xi_star", "success_xi0", "wilson95_xi_star",
                "wilson95_xi0", "failure_reasons", "r90_xi_star", "r50_xi_star", "r50_xi0", "n",
                "steps", "seed", "contact_model", "rows_file", "seconds"):
        assert key in s, key
    assert (s["amplitudes"], s["n"], s["steps"], s["seed"]) == ([0.01], 1, 2, 4)
    assert (s["contact"], s["contact_model"]) == ("unilateral", CONTACT_MODELS[False])
    assert s["computed_samples"] == 2
    rows = pd.read_parquet(s["rows_file"])
    assert sorted(rows["controller"]) == ["xi0", "xi_star"] and set(rows["seed"]) == {4}
    assert (tmp_path / "figures" / "robustness.png").stat().st_size > 0
    assert json.loads((tmp_path / "robustness.json").read_text())["seed"] == 4
    assert main(argv) == 0  # resumed: nothing left to compute
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert again["computed_samples"] == 0 and again["success_xi0"] == s["success_xi0"]
    # --bilateral is another study: its rows would not be comparable, so the file is refused
    _fails(capsys, [*argv, "--bilateral"], "another study", "--bilateral")
