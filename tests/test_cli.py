"""Bad input on the command line: one clear line on stderr, exit status 2, no traceback."""
import inspect
import json

import numpy as np
import pytest

from walkbmi.cli import main


def _fails(capsys, argv, *fragments):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for f in fragments:
        assert f in err, err
    return err


def test_nonpositive_weight_is_refused(capsys, tmp_path):
    _fails(capsys, ["bmi", "--out", str(tmp_path), "--weight", "0"], "weight w must be positive")


def test_unwritable_output_folder_is_named(capsys, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    _fails(capsys, ["simulate", "--out", str(blocker / "out")], "not writable", str(blocker))


def test_xi_file_of_another_orbit_is_refused(capsys, tmp_path):
    from walkbmi.control.xifile import default_xi_path

    with np.load(default_xi_path()) as z:
        meta = json.loads(str(z["metadata"]))
        xi = z["xi"]
    meta["orbit"] = "another-model:another-gait"
    np.savez(tmp_path / "xi.npz", xi=xi, metadata=np.array(json.dumps(meta)))
    _fails(capsys, ["simulate", "--out", str(tmp_path / "o"), "--xi", str(tmp_path / "xi.npz")],
           "another orbit", "walkbmi bmi")


def test_xi_of_the_wrong_shape_is_refused(capsys, tmp_path):
    np.save(tmp_path / "xi.npy", np.zeros(12))
    _fails(capsys, ["poincare", "--out", str(tmp_path), "--xi", str(tmp_path / "xi.npy"),
                    "--no-fd"], "275")


def test_replay_without_a_simulation_says_what_to_run(capsys, tmp_path):
    _fails(capsys, ["replay", "--out", str(tmp_path)], "walkbmi simulate")


@pytest.mark.slow
def test_a_fall_is_reported_not_raised(capsys, tmp_path):
    """A push too large for the controller: the run ends as a reported fall (exit 0)."""
    argv = ["simulate", "--out", str(tmp_path), "--steps", "5", "--yaw", "8", "--pitch", "3",
            "--bilateral", "--json"]  # bilateral: the walk goes on to the fall itself
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["contact"] == "bilateral"
    assert s["status_xi_star"] == "fell" and s["fell_with_xi0"]
    assert "step" in s["reason_xi_star"] and s["steps_xi_star"] < 5
    assert (tmp_path / "figures" / "phase_portraits.png").exists()


def test_bilateral_reaches_the_rollout_and_the_json_says_so(monkeypatch, capsys, tmp_path):
    """``--bilateral`` walks past violations, ``simulate`` without it stops at the first, and
    the JSON and the figures say which. The ground is asked for 1 MN (limits every walk breaks
    at once, the dynamics unchanged), so this holds whichever gait is committed."""
    from walkbmi.hybrid.admissibility import Limits

    strict = Limits(normal_force_N=1e6)
    monkeypatch.setattr(Limits, "physical", classmethod(lambda cls, mu: strict))
    runs = {}
    for flags in ([], ["--bilateral"]):
        out = tmp_path / ("bilateral" if flags else "unilateral")
        assert main(["simulate", "--out", str(out), "--steps", "2", "--no-xi0", "--json",
                     *flags]) == 0
        runs[bool(flags)] = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert (out / "figures" / "phase_portraits.png").stat().st_size > 0
        assert json.loads((out / "simulate.json").read_text())["contact"] == \
            runs[bool(flags)]["contact"]
    uni, bil = runs[False], runs[True]
    assert (uni["contact"], uni["contact_xi_star"]) == ("unilateral", "unilateral")
    assert (bil["contact"], bil["contact_xi_star"]) == ("bilateral", "bilateral")
    assert uni["status_xi_star"] == "inadmissible" and uni["steps_xi_star"] == 0
    assert "min_normal_force_N" in uni["reason_xi_star"]
    assert bil["status_xi_star"] == "completed" and bil["steps_xi_star"] == 2
    assert bil["violating_steps_xi_star"] == [0, 1]


def test_every_registered_stage_has_its_subcommand_and_options():
    """The parser is built from the registry: each stage's options with the stage function's
    defaults, ``--out`` with the stage's default folder, ``--data`` where the stage takes it."""
    from walkbmi.cli import build_parser
    from walkbmi.stages import STAGES

    parser = build_parser()
    for name, stage in STAGES.items():
        args = parser.parse_args([name])
        assert args.stage == name and args.out == stage.default_out and args.json is False
        assert hasattr(args, "data") == stage.uses_data
        for o in stage.options:
            assert getattr(args, o.dest) == o.default_for(stage.run), (name, o.flag)
            if o.action in ("store_true", "store_false"):
                given = parser.parse_args([name, o.flag])
                assert getattr(given, o.dest) is (o.action == "store_true"), (name, o.flag)
            else:
                given = parser.parse_args([name, o.flag, "3"])
                assert getattr(given, o.dest) == o.type("3"), (name, o.flag)
        # every keyword the stage function receives is one it accepts
        accepted = inspect.signature(stage.run).parameters
        assert all(k in accepted for k in stage.keywords(vars(args))), name
    assert STAGES["figures"].default_out.name == "figures"


def test_bmi_defaults_are_the_settings():
    from walkbmi.bmi.settings import BMI_DEFAULTS
    from walkbmi.cli import build_parser

    args = build_parser().parse_args(["bmi"])
    assert (args.rho_target, args.max_iterations, args.w, args.mu) == (
        BMI_DEFAULTS.rho_target, BMI_DEFAULTS.max_iterations, BMI_DEFAULTS.w, BMI_DEFAULTS.mu)


def test_design_runs_the_registry_order_and_resumes(monkeypatch, tmp_path, capsys):
    """``design`` runs the registry's stages in order; on a second run the finished ones are
    reused, and a stage that must be recomputed forces every later one."""
    from walkbmi import cli, stages
    from walkbmi.io import write_json
    from walkbmi.registry import Stage, design_order

    assert cli.DESIGN_STAGES == stages.DESIGN_ORDER == (
        "model", "gait", "orbit", "poincare", "bmi", "simulate", "replay")
    assert "figures" in stages.STAGES and "figures" not in stages.DESIGN_ORDER

    calls = []
    figures = {"simulate": {"final_distance_xi_star": 1e-9, "steps": 3, "status_xi_star": "ok",
                            "reason_xi_star": None},
               "bmi": {"rho": [1.2, 0.7], "iterations": 1},
               "replay": {"replay_file": str(tmp_path / "figures" / "walk.html")}}

    def fake(name):
        def run(out, data=None):
            calls.append(name)
            (out / f"{name}.done").write_text("")
            write_json(out / f"{name}.json", figures.get(name, {}))
            return figures.get(name, {})
        return Stage(name, name, run, done=None if name == "model" else f"{name}.done")

    fakes = {name: fake(name) for name in stages.DESIGN_ORDER}
    monkeypatch.setattr(cli, "STAGES", fakes)
    monkeypatch.setattr(cli, "DESIGN_ORDER", design_order(fakes))
    assert cli.main(["design", "--out", str(tmp_path), "--json"]) == 0
    assert calls == list(stages.DESIGN_ORDER)
    calls.clear()
    assert cli.main(["design", "--out", str(tmp_path), "--json"]) == 0
    assert calls == ["model"]  # the model is always checked, the rest resumed
    (tmp_path / "poincare.done").unlink()
    calls.clear()
    assert cli.main(["design", "--out", str(tmp_path), "--json"]) == 0
    assert calls == ["model", "poincare", "bmi", "simulate", "replay"]
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["resumed"] == ["gait", "orbit"] and s["rho_xi_star"] == 0.7


def test_orbit_eps_reaches_the_closed_loop_and_bad_eps_is_refused(capsys, tmp_path, monkeypatch):
    """--eps sets the output gains the orbit is built with (build_orbit stopped there: Newton
    with new gains would compile their functions); 0 or a negative eps is one line, exit 2."""
    from walkbmi.cli import main
    from walkbmi.poincare import orbit as orbit_module

    seen = {}

    class Stop(Exception):
        pass

    def fake_build_orbit(hybrid, gait, gains, **_):
        seen["gains"] = gains
        raise Stop

    monkeypatch.setattr(orbit_module, "build_orbit", fake_build_orbit)
    with pytest.raises(Stop):
        main(["orbit", "--eps", "0.1", "--out", str(tmp_path)])
    assert seen["gains"].eps == 0.1 and seen["gains"].kp == 1.0
    for bad in ("0", "-0.1", "nan"):
        assert main(["orbit", "--eps", bad, "--out", str(tmp_path)]) == 2
        assert "eps (the outputs' time constant) must be finite and > 0 s" in \
            capsys.readouterr().err
