"""The terrain and push studies: flat ground reproduced at h = 0, common disturbances for both
controllers, the disturbance reaching the walk, survival as success, bad settings refused."""
import numpy as np
import pandas as pd
import pytest

from walkbmi.robustness import Sample, Study, StudyContext, StudyError, run_sample, summarize
from walkbmi.robustness.sampler import push_disturbance, sample_rng, terrain_disturbance
from walkbmi.validation import orbit_start


@pytest.fixture(scope="module")
def contexts(orbit, rollout):
    from walkbmi.control import default_xi_path, load_xi, xi0

    xis = {"xi_star": load_xi(default_xi_path(), orbit), "xi0": xi0()}
    x_start = orbit_start(orbit)
    return {kind: StudyContext(orbit, xis, Study(n=2, steps=4, kind=kind, amplitudes=amps),
                               x_start=x_start, rollout=rollout)
            for kind, amps in (("basin", (0.001,)), ("terrain", (0.0, 0.002)),
                               ("push", (0.0, 3.0)))}


def test_terrain_of_height_zero_is_the_flat_walk(contexts, orbit, rollout):
    from walkbmi.validation import walk_from

    row = run_sample(contexts["terrain"], Sample("xi_star", 0.0, 0, seed=0))
    traj, distances = walk_from(orbit, rollout, orbit_start(orbit),
                                contexts["terrain"].xis["xi_star"], 4)
    assert row["outcome"] == "success" and traj.status == "completed"
    assert row["final_distance"] == distances[-1] and row["disturbance"] == "flat ground"
    push_row = run_sample(contexts["push"], Sample("xi_star", 0.0, 0, seed=0))
    assert push_row["final_distance"] == distances[-1]


def test_both_controllers_meet_the_same_ground_and_the_same_push(contexts):
    for kind, amplitude in (("terrain", 0.002), ("push", 3.0)):
        ctx = contexts[kind]
        a, b = (ctx.disturbance(Sample(c, amplitude, 1, seed=0)) for c in ("xi_star", "xi0"))
        assert a == b and not a.is_flat
        assert ctx.disturbance(Sample("xi0", amplitude, 0, seed=0)) != a   # another index
        assert np.array_equal(ctx.start(Sample("xi0", amplitude, 1, 0)), ctx.x_start)


def test_the_disturbance_reaches_the_walk(contexts):
    """Terrain changes the heel strikes; the push row names its push; rows differ from flat."""
    flat = run_sample(contexts["terrain"], Sample("xi_star", 0.0, 0, seed=0))
    rough = run_sample(contexts["terrain"], Sample("xi_star", 0.002, 0, seed=0))
    assert rough["disturbance"].startswith("tiles ")
    assert rough["final_distance"] != flat["final_distance"] or rough["outcome"] != "success"
    push = run_sample(contexts["push"], Sample("xi_star", 3.0, 0, seed=0))
    assert push["disturbance"].startswith("push 3 N s") and push["push_direction"] in (
        "forward", "backward", "stance side", "swing side")


def test_survival_is_success_without_convergence_for_terrain_and_push():
    rows = pd.DataFrame({"controller": ["xi_star", "xi0"], "amplitude": [0.01, 0.01],
                         "index": [0, 0], "outcome": ["success", "success"],
                         "status": ["completed"] * 2, "failure": [""] * 2,
                         "steps_survived": [4, 4], "initial_distance": [1e-3, 1e-3],
                         "final_distance": [1e-3, 1e-3], "seconds": [1.0, 1.0],
                         "push_direction": ["forward", "forward"]})
    s = summarize(rows, Study(n=1, steps=4, kind="push", amplitudes=(0.01,)))
    assert s["study"] == "push" and s["unit"] == "N s" and "survival" in s["success_rule"]
    assert s["success_by_direction_xi_star"] == {"forward": [1.0]}
    from walkbmi.hybrid import Trajectory
    from walkbmi.robustness import outcome

    walked = Trajectory(status="completed", steps_completed=4)
    assert outcome(walked, [1e-3] * 4, 4, converge=False)["outcome"] == "success"
    assert outcome(walked, [1e-3] * 4, 4, converge=True)["outcome"] == "not converged"


def test_samplers_draw_within_their_ranges():
    for index in range(20):
        d = terrain_disturbance(0.01, 30, sample_rng(3, 0.01, index))
        assert len(d.tile_heights) == 30 and max(map(abs, d.tile_heights)) <= 0.01
        p = push_disturbance(2.0, 30, {1: 0.13, 2: 0.27, 3: 0.1},
                             sample_rng(3, 2.0, index)).pushes[0]
        assert p.magnitude == pytest.approx(2.0) and 0 <= p.step < 15
        assert 0 <= p.t <= 0.9 * {1: 0.13, 2: 0.27, 3: 0.1}[p.phase]


@pytest.mark.parametrize("settings, fragment", [
    (dict(kind="hills"), "unknown study 'hills'; the studies are basin, terrain, push"),
    (dict(kind="terrain", amplitudes="-0.01"), "must be finite and >= 0 (m)"),
    (dict(kind="push", amplitudes="1,nan"), "(N s)"),
    (dict(kind="basin", amplitudes="0"), "must be finite and > 0 (rad)"),
])
def test_bad_study_settings_name_the_problem(settings, fragment):
    with pytest.raises(StudyError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        Study(**settings)


def test_cli_study_writes_its_own_files_and_refuses_unknown_studies(capsys, tmp_path):
    import json

    from walkbmi.cli import main

    rc = main(["robustness", "--study", "terrain", "--n", "1", "--steps", "2",
               "--amplitudes", "0,0.001", "--workers", "0", "--out", str(tmp_path), "--json"])
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 0 and s["study"] == "terrain" and s["unit"] == "m"
    assert s["amplitudes"] == [0.0, 0.001] and s["success_xi_star"][0] == 1.0
    for name in ("robustness_terrain.json", "robustness_terrain.parquet",
                 "figures/robustness_terrain.png"):
        assert (tmp_path / name).exists(), name
    assert not (tmp_path / "robustness.parquet").exists()     # the basin's rows are apart
    assert main(["robustness", "--study", "hills", "--out", str(tmp_path)]) == 2
    assert "unknown study 'hills'" in capsys.readouterr().err
