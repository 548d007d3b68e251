"""The committed libraries (``figures/library/``, plain NLP; ``figures/library/human_like/``,
made at the outputs' 0.2 s; ``figures/library/human_like_eps0.05/``, at 0.05 s, the human-like
default since) and their packaged speeds, recomputed.

The rows were written by ``walkbmi library``; here the packaged gaits, orbits and designs of some
speeds must give the same rho(A(xi0)), rho(A(xi*)) and kinematics as their rows, independently
of the run that wrote them.
"""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from walkbmi.library import ROW_KEYS, example_paths, example_speeds, parse_speeds

ROOT = Path(__file__).resolve().parents[1]
LIBRARIES = {False: ROOT / "figures" / "library", True: ROOT / "figures" / "library" / "human_like"}
#: the human-like library at the outputs' 0.05 s (the same gaits; no speed of it is packaged)
STIFF = ROOT / "figures" / "library" / "human_like_eps0.05"


@pytest.fixture(scope="module", params=[False, True, "stiff"],
                ids=["plain", "human_like", "human_like_eps0.05"])
def library(request):
    """(human_like, folder, summary) of one committed library."""
    folder = STIFF if request.param == "stiff" else LIBRARIES[request.param]
    human_like = request.param is not False
    return human_like, folder, json.loads((folder / "library.json").read_text())


def test_the_committed_library_has_a_row_per_speed(library):
    human_like, LIBRARY, summary = library
    assert summary["settings"]["human_like"] == human_like
    rows = summary["rows"]
    assert [r["speed_mps"] for r in rows] == summary["speeds"] == sorted(summary["speeds"])
    assert set(summary["speeds"]) <= set(parse_speeds("0.5:1.4:0.1"))
    for r in rows:
        assert set(ROW_KEYS) <= set(r), r["speed_mps"]
        assert (r["status"] == "ok") == (r["error"] is None), r["speed_mps"]
        if r["status"] == "ok":
            assert r["rho_xi_star"] is not None and 0 <= r["basin_success"] <= 1
            assert r["stabilized"] == (r["rho_xi_star"] <= summary["settings"]["rho_target"])
    table = pd.read_parquet(LIBRARY / "library.parquet")
    assert list(table["speed_mps"]) == [r["speed_mps"] for r in rows]
    assert summary["made"] == sum(r["status"] == "ok" for r in rows)
    assert (LIBRARY / "library.png").stat().st_size > 10_000


@pytest.mark.parametrize("human_like", [False, True], ids=["plain", "human_like"])
def test_the_least_stable_gait_and_the_paper_speed_are_packaged(human_like):
    """The libraries with packaged speeds package their 0.8 m/s and least stable gaits (none of
    the 0.05 s library is packaged: its gaits are the 0.2 s one's)."""
    summary = json.loads((LIBRARIES[human_like] / "library.json").read_text())
    assert 0.8 in example_speeds(human_like)
    assert summary["least_stable_speed_mps"] in example_speeds(human_like)
    ok = [r for r in summary["rows"] if r["status"] == "ok"]
    assert summary["least_stable_speed_mps"] == max(ok, key=lambda r: r["rho_xi0"])["speed_mps"]


@pytest.mark.parametrize("human_like, speed", [(h, v) for h in (False, True)
                                               for v in example_speeds(h)])
def test_a_packaged_speed_reproduces_its_row(human_like, speed, model):
    from walkbmi.gait import gait_kinematics, load_gait

    paths = example_paths(speed, human_like)
    row = json.loads(paths["row"].read_text())
    summary = json.loads((LIBRARIES[human_like] / "library.json").read_text())
    committed = {r["speed_mps"]: r for r in summary["rows"]}[speed]
    for key in ("rho_xi0", "rho_xi_star", "basin_success", "peak_swing_knee_deg"):
        assert row[key] == committed[key], key
    kin = gait_kinematics(load_gait(paths["gait"], model))
    for key in ("peak_swing_knee_deg", "trunk_roll_range_deg", "trunk_pitch_deg",
                "step_length_m", "period_s"):
        assert kin["step_time_s" if key == "period_s" else key] == pytest.approx(row[key]), key
    assert kin["speed_mps"] == pytest.approx(speed, rel=1e-2)


# rho recomputed for every packaged speed, on its orbit's own output gains (the row's eps_s);
# the human-like orbits share the default orbit's compiled closed loop (ClosedLoop.piece_hash),
# so each costs its variational setup only
@pytest.mark.slow
@pytest.mark.parametrize("human_like, speed", [(h, v) for h in (False, True)
                                               for v in example_speeds(h)])
def test_a_packaged_speed_reproduces_its_spectral_radii(human_like, speed, model):
    from walkbmi.control import load_xi, xi0
    from walkbmi.hybrid import HybridModel
    from walkbmi.poincare import PoincareJacobian
    from walkbmi.poincare.orbit import load_orbit

    paths = example_paths(speed, human_like)
    row = json.loads(paths["row"].read_text())
    orbit = load_orbit(paths["orbit"], HybridModel(model))
    assert orbit.closed_loop.gains.eps == row["eps_s"]
    pj = PoincareJacobian.from_orbit(orbit)
    rho = {name: float(np.abs(np.linalg.eigvals(pj.jacobian(xi))).max())
           for name, xi in (("xi0", xi0()), ("xi_star", load_xi(paths["xi"], orbit)))}
    assert rho["xi0"] == pytest.approx(row["rho_xi0"], abs=1e-6)
    assert rho["xi_star"] == pytest.approx(row["rho_xi_star"], abs=1e-6)


def test_the_stiffer_outputs_library_has_the_same_gaits_and_records_its_eps():
    """The 0.2 s library walks the 0.05 s library's gaits (the orbit does not depend on eps):
    it resumed the gaits of an earlier run of the same continuation from nothing, so the
    kinematics agree to the NLP's tolerance (steps and periods to 1e-8); each row's eps is the
    settings'."""
    stiff = json.loads((STIFF / "library.json").read_text())
    soft = json.loads((LIBRARIES[True] / "library.json").read_text())
    assert stiff["settings"]["eps"] == 0.05 and soft["settings"]["eps"] == 0.2
    assert {k: v for k, v in stiff["settings"].items() if k != "eps"} == \
        {k: v for k, v in soft["settings"].items() if k != "eps"}
    soft_rows = {r["speed_mps"]: r for r in soft["rows"]}
    for r in stiff["rows"]:
        assert r["eps_s"] == 0.05 and r["status"] == "ok", r["speed_mps"]
        other = soft_rows[r["speed_mps"]]
        for key, tol in (("peak_swing_knee_deg", 1e-3), ("trunk_roll_range_deg", 1e-3),
                         ("trunk_pitch_deg", 1e-3), ("step_length_m", 1e-8), ("period_s", 1e-8)):
            assert r[key] == pytest.approx(other[key], abs=tol), (r["speed_mps"], key)
        assert r["physically_admissible"] and not r["human_targets_missed"], r["speed_mps"]
