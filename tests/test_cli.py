"""Bad input on the command line: one clear line on stderr, exit status 2, no traceback."""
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
            "--json"]
    assert main(argv) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["status_xi_star"] == "fell" and s["fell_with_xi0"]
    assert "step" in s["reason_xi_star"] and s["steps_xi_star"] < 5
    assert (tmp_path / "figures" / "phase_portraits.png").exists()
