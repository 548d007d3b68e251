"""The gait library: speeds, settings, and one speed end to end, serially and on Dask, resumed.

The end-to-end speed starts from the packaged gait copied into its folder (the gait task then
resumes it; solving it again is the design test's job) and runs the rest for real: orbit,
rho(A(xi0)), one BMI iteration, a small basin, the row, the table and the figure.
"""
import json
import shutil

import numpy as np
import pandas as pd
import pytest

from walkbmi.library import (LIBRARY_ROWS, ROW_KEYS, LibraryError, LibrarySettings,
                             continuation_chains, library_stage, parse_speeds, speed_folder)


@pytest.mark.parametrize("text, speeds", [
    ("0.5:1.4:0.1", (0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4)),
    ("0.8:0.8:0.1", (0.8,)),
    ("1.0, 0.6", (0.6, 1.0)),
    ([0.7], (0.7,)),
])
def test_speeds_parse(text, speeds):
    assert parse_speeds(text) == speeds


@pytest.mark.parametrize("text, fragment", [
    ("0.5:1.4", "START:STOP:STEP"), ("a:b:c", "START:STOP:STEP"), ("0.5:1.4:0", "step"),
    ("1.4:0.5:0.1", "below START"), ("0.5,-1", "finite and > 0"), ("0.6,0.6", "repeat"),
    ("", "no speeds"), ("nan", "finite"),
])
def test_malformed_speeds_are_refused(text, fragment):
    with pytest.raises(LibraryError, match=fragment):
        parse_speeds(text)


def test_the_continuation_runs_both_ways_from_the_anchor():
    up, down = continuation_chains(parse_speeds("0.5:1.4:0.1"), 0.8)
    assert up == (0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4) and down == (0.7, 0.6, 0.5)
    assert continuation_chains((1.0, 1.2), 0.8) == ((1.0, 1.2), ())


@pytest.mark.parametrize("kwargs", [{"rho_target": 0.0}, {"basin_n": 0}, {"screen_n": -1},
                                    {"basin_amplitude": 0.0}, {"eps": 0.0},
                                    {"eps": float("nan")}, {"eps": "0.05"}])
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(LibraryError):
        LibrarySettings(**kwargs)


SETTINGS = dict(max_iterations=1, screen_n=0, basin_n=2, basin_steps=3, rho_target=0.8,
                human_like=False)


@pytest.fixture(scope="module")
def library(tmp_path_factory, gait):
    """One speed (the packaged gait's), serially; its summary and folder."""
    from walkbmi.gait import default_gait_path
    from walkbmi.stages import gait_summary

    out = tmp_path_factory.mktemp("library")
    folder = speed_folder(out, 0.8)
    folder.mkdir(parents=True)
    shutil.copy(default_gait_path(), folder / "gait.npz")
    (folder / "gait.json").write_text(json.dumps(gait_summary(gait, folder / "gait.npz"),
                                                 default=float))
    summary = library_stage(out, speeds="0.8", workers=0, progress=False, **SETTINGS)
    return out, summary


@pytest.mark.slow
def test_a_speed_gets_its_row_with_every_key(library, orbit):
    out, summary = library
    (row,) = summary["rows"]
    assert set(ROW_KEYS) <= set(row)
    assert row["status"] == "ok" and row["error"] is None
    # the packaged gait's orbit: the same rho(A(xi0)) as the packaged design's start
    assert row["rho_xi0"] == pytest.approx(1.0005, abs=5e-4)
    assert row["bmi_iterations"] == 1 and row["rho_xi_star"] < row["rho_xi0"]
    assert row["stabilized"] == (row["rho_xi_star"] <= 0.8)
    assert row["admissible"] is True
    assert 0 <= row["basin_success"] <= 1 and row["basin_n"] == 2
    assert row["step_length_m"] == pytest.approx(0.4, abs=1e-3)
    assert row["period_s"] == pytest.approx(sum(orbit.durations[i] for i in (1, 2, 3)),
                                            rel=1e-6)
    assert "swing_knee" in row["human_targets_missed"]
    assert summary["made"] == 1 and summary["least_stable_speed_mps"] == 0.8
    table = pd.read_parquet(out / LIBRARY_ROWS)
    assert list(table["speed_mps"]) == [0.8]
    assert (out / "figures" / "library.png").stat().st_size > 10_000


@pytest.mark.slow
def test_a_rerun_on_dask_resumes_every_stage_and_gives_the_same_row(library):
    out, summary = library
    before = {p.name: p.stat().st_mtime_ns for p in speed_folder(out, 0.8).iterdir()
              if p.suffix in (".npz", ".npy")}
    again = library_stage(out, speeds="0.8", workers=1, progress=False, **SETTINGS)
    assert again["executor"]["kind"] == "local"
    after = {p.name: p.stat().st_mtime_ns for p in speed_folder(out, 0.8).iterdir()
             if p.suffix in (".npz", ".npy")}
    assert after == before  # gait, orbit, A, xi*: none recomputed
    (a,), (b,) = summary["rows"], again["rows"]
    for key in ("rho_xi0", "rho_xi_star", "basin_success", "basin_success_xi0",
                "step_length_m", "peak_swing_knee_deg"):
        assert a[key] == b[key], key
    # a resumed stage keeps the seconds it took, and the design's time counts them
    for key in ("gait_seconds", "orbit_seconds", "poincare_seconds", "bmi_seconds",
                "basin_seconds", "seconds"):
        assert a[key] == b[key], key
    assert b["design_seconds"] >= a["orbit_seconds"] + a["bmi_seconds"] + a["basin_seconds"]


@pytest.mark.slow
def test_a_folder_of_other_settings_is_refused(library):
    out, _ = library
    with pytest.raises(LibraryError, match="other settings"):
        library_stage(out, speeds="0.8", workers=0, progress=False,
                      **{**SETTINGS, "basin_n": 3})


def test_a_speed_without_a_gait_gets_a_row_saying_why(tmp_path):
    """A speed whose request the NLP's bounds cannot meet: the row names the error, and the
    library is still written."""
    summary = library_stage(tmp_path, speeds="3.0", workers=0, progress=False, **SETTINGS)
    (row,) = summary["rows"]
    assert row["status"] == "gait failed"
    assert "GaitSolveError" in row["error"] and "3.0 m/s" in row["error"]
    assert summary["made"] == 0 and (tmp_path / "figures" / "library.png").exists()


def test_a_normative_file_with_a_missing_field_fails_before_any_work(tmp_path):
    from walkbmi.gait import NormativeDataError, default_normative_path

    data = json.loads(default_normative_path().read_text())
    del data["step_length"]["walk_ratio_m_s"]
    bad = tmp_path / "norm.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(NormativeDataError, match="walk_ratio_m_s"):
        library_stage(tmp_path / "lib", speeds="0.8", normative=bad, progress=False)
    assert not (tmp_path / "lib").exists()


def test_the_command_line_names_a_malformed_range(tmp_path, capsys):
    from walkbmi.cli import main

    assert main(["library", "--speeds", "0.5:1.4", "--out", str(tmp_path)]) == 2
    assert "START:STOP:STEP" in capsys.readouterr().err


def test_the_time_constant_defaults_by_the_kind_of_gait():
    from walkbmi.control.virtual import GainSettings
    from walkbmi.library import HUMAN_LIKE_EPS

    assert LibrarySettings().eps == GainSettings().eps == 0.2
    assert LibrarySettings(human_like=True).eps == HUMAN_LIKE_EPS == 0.05
    assert LibrarySettings(human_like=True, eps=0.2).eps == 0.2  # as the first human-like one


def test_a_human_like_folder_from_before_eps_resumes_only_at_its_0_2_s(tmp_path):
    """A settings file written before eps was a setting (human-like, made at 0.2 s): the new
    human-like default (0.05 s) is refused, naming eps, and --eps 0.2 resumes it."""
    import dataclasses

    from walkbmi.library.build import SETTINGS_FILE, _check_settings

    old = dataclasses.asdict(LibrarySettings(human_like=True))
    del old["eps"]
    (tmp_path / SETTINGS_FILE).write_text(json.dumps(old))
    with pytest.raises(LibraryError, match=r"\(eps differ\)"):
        _check_settings(tmp_path, LibrarySettings(human_like=True))
    _check_settings(tmp_path, LibrarySettings(human_like=True, eps=0.2))


def test_the_command_line_names_a_bad_time_constant(tmp_path, capsys):
    from walkbmi.cli import main

    assert main(["library", "--eps", "-0.05", "--out", str(tmp_path / "lib")]) == 2
    assert "eps (the outputs' time constant)" in capsys.readouterr().err
    assert not (tmp_path / "lib").exists()


def _with_the_gait_of(library, other):
    """A new library folder ``other`` whose 0.8 m/s speed has the fixture library's gait
    (gait.npz and its gait.json: the gait stage resumes)."""
    out, _ = library
    folder = speed_folder(other, 0.8)
    folder.mkdir(parents=True)
    for name in ("gait.npz", "gait.json"):
        shutil.copy(speed_folder(out, 0.8) / name, folder / name)
    return other


@pytest.mark.slow
def test_the_time_constant_reaches_each_orbit_and_its_row(library, monkeypatch, tmp_path):
    """--eps is each speed's orbit stage's eps (the output dynamics of its controllers), the
    row records it, and a folder made with another eps is refused."""
    import walkbmi.stages
    from walkbmi.control.virtual import GainSettings
    from walkbmi.poincare.orbit import OrbitError

    other = _with_the_gait_of(library, tmp_path / "lib")
    seen = []

    def records(folder, data=None, eps=None):
        seen.append(eps)
        raise OrbitError("stopped by the test after the orbit stage's arguments")

    monkeypatch.setattr(walkbmi.stages, "orbit_stage", records)
    summary = library_stage(other, speeds="0.8", workers=0, progress=False,
                            **{**SETTINGS, "eps": 0.05})
    (row,) = summary["rows"]
    assert seen == [0.05] and row["eps_s"] == 0.05 and summary["settings"]["eps"] == 0.05
    assert row["status"] == "orbit failed"
    assert library[1]["rows"][0]["eps_s"] == GainSettings().eps == 0.2  # the default
    with pytest.raises(LibraryError, match="eps"):
        library_stage(other, speeds="0.8", workers=0, progress=False, **SETTINGS)


@pytest.mark.slow
def test_a_stage_that_fails_ends_only_its_speeds_row(library, monkeypatch, tmp_path):
    """An orbit error (as the plain 0.7 m/s gait's, whose fixed point stalls at 1.2e-7) gives
    a row with the failed stage and the error; the library is still written."""
    import walkbmi.stages
    from walkbmi.poincare.orbit import OrbitError

    other = _with_the_gait_of(library, tmp_path / "lib")

    def fails(*args, **kwargs):
        raise OrbitError("closed-loop fixed point residual 1.24e-07 (test)")

    monkeypatch.setattr(walkbmi.stages, "orbit_stage", fails)
    summary = library_stage(other, speeds="0.8", workers=0, progress=False, **SETTINGS)
    (row,) = summary["rows"]
    assert row["status"] == "orbit failed" and "OrbitError" in row["error"]
    assert row["admissible"] is True and row["peak_swing_knee_deg"] > 0  # the gait's figures
    assert summary["made"] == 0 and (other / "library.parquet").exists()
