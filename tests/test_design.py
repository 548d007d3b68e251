"""README's first command: `walkbmi design` end to end from nothing, once in the suite.

It recomputes everything the notebooks and other tests load from committed files (gait,
orbit), so nothing cached can go stale unseen: the fresh artifacts must reproduce them.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest


@pytest.fixture(scope="module")
def design_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("design")
    exe = Path(sys.executable).parent / "walkbmi"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "walkbmi.cli"]
    proc = subprocess.run(cmd + ["design", "--out", str(out), "--json"], capture_output=True,
                          text=True, timeout=3000)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, json.loads(proc.stdout.strip().splitlines()[-1]), cmd


@pytest.mark.slow
def test_design_summary(design_run):
    out, s, _ = design_run
    assert s["stages"] == ["model", "gait", "orbit", "poincare", "bmi", "simulate", "replay"]
    assert s["resumed"] == []
    # the first-run C compile, reported apart: within each stage's own time
    assert 0 <= s["compile_seconds"] <= s["total_seconds"]
    for name, c in s["stage_compile_seconds"].items():
        assert 0 <= c <= s["stage_seconds"][name] + 1e-6, name
    assert s["model"]["crosscheck"]["D_max_err"] < 1e-9
    g = s["gait"]
    for key in ("status", "speed_mps", "step_length_m", "durations_s", "ipopt_iterations",
                "solve_seconds", "max_constraint_violation", "resim_periodicity_error",
                "min_normal_force_N", "max_friction_ratio", "gait_file"):
        assert key in g
    assert g["status"] == "Solve_Succeeded" and g["max_constraint_violation"] <= 1e-6
    assert g["resim_periodicity_error"] <= 1e-4 and g["max_friction_ratio"] <= 0.5
    assert 1 <= g["polish_jacobians"] <= 3 and g["polish_residual"] <= 1e-6
    # the margins hold at every collocation point (the NLP's own inequalities) ...
    from walkbmi.gait.gaitfile import load_gait

    slack = load_gait(out / "gait.npz").metadata["solver"]["min_inequality_slack"]
    for group in ("contact/clearance 1", "contact/clearance 2", "contact/clearance 3",
                  "toe-strike impulse cop", "heel-strike impulse friction"):
        assert slack[group] >= -1e-8, (group, slack[group])
    # ... and in the re-simulated exact orbit
    assert g["admissible"] and g["admissibility_violations"] == []
    assert g["min_normal_force_N"] >= 0.15 * 9.81 * s["model"]["mass_kg"] * 0.999
    assert g["min_cop_margin_m"] >= 0.015 and g["max_friction_ratio"] <= 0.5
    for impact in g["impacts"].values():
        assert impact["impulse_friction_ratio"] <= 0.5 and impact["normal_impulse_Ns"] > 0
    assert g["impacts"]["toe strike"]["impulse_cop_margin_m"] >= 0.015
    o = s["orbit"]
    assert o["fixed_point_residual"] <= 1e-7 and o["invariance_error"] <= 1e-7
    p = s["poincare"]
    assert p["section_dim"] == 21 and p["fd_relative_error"] <= 1e-5
    assert len(p["eigenvalues"]) == 21
    b = s["bmi"]
    for key in ("iterations", "rho", "rho_predicted", "converged", "seconds_per_iteration",
                "sensitivity_seconds", "sdp_seconds", "theorem1_in_hull", "xi_file"):
        assert key in b
    # rho falls until the admissibility screen refuses the steps that lower it further
    assert b["iterations"] <= 8 and b["rho"][-1] < b["rho"][0]
    assert b["converged"] or b["stopped"].startswith("the screen refused")
    rates = b["admissible_rate"]
    assert len(rates) == b["iterations"] + 1
    assert all(later >= earlier for earlier, later in zip(rates, rates[1:]))
    assert len(b["rho"]) == b["iterations"] + 1 and b["rho"][0] == pytest.approx(
        p["spectral_radius"], rel=1e-9)
    # the xi* file of this run gives the recorded spectral radius on this run's orbit
    from walkbmi.poincare.orbit import load_orbit
    from walkbmi.control.xifile import load_xi
    from walkbmi.hybrid import HybridModel
    from walkbmi.model import BipedModel
    from walkbmi.poincare.variational import PoincareJacobian

    orbit = load_orbit(out / "orbit.npz", HybridModel(BipedModel()))
    A = PoincareJacobian.from_orbit(orbit).jacobian(load_xi(b["xi_file"], orbit))
    assert np.abs(np.linalg.eigvals(A)).max() == pytest.approx(b["rho"][-1], abs=1e-8)
    v = s["simulate"]
    assert v["contact"] == "unilateral" and v["admissible_xi_star"]
    assert v["status_xi_star"] == "completed" and v["steps_xi_star"] == 100
    assert v["final_distance_xi_star"] <= 1e-6
    assert v["rate_xi_star"] == pytest.approx(b["rho"][-1], abs=0.05)
    assert s["final_distance_xi_star"] == v["final_distance_xi_star"] and s["steps"] == 100
    assert s["fell_with_xi0"] == (v["status_xi0"] != "completed")
    for name in ("phase_portraits.png", "phase_portraits_xi0.png", "poincare_distance.png",
                 "bmi_rho.png", "walk.html"):
        assert (out / "figures" / name).stat().st_size > 10_000, name
    assert Path(s["replay_file"]) == out / "figures" / "walk.html"
    assert s["total_seconds"] >= sum(s["stage_seconds"].values()) * 0.99


@pytest.mark.slow
def test_design_reproduces_committed_artifacts(design_run, model, gait, orbit, poincare_jacobian):
    from walkbmi.poincare.orbit import load_orbit
    from walkbmi.gait.gaitfile import load_gait
    from walkbmi.hybrid import HybridModel

    out, s, _ = design_run
    fresh, committed = load_gait(out / "gait.npz", model), gait  # committed: the packaged one
    np.testing.assert_allclose(fresh.durations, committed.durations, atol=1e-5)
    np.testing.assert_allclose(fresh.x_start, committed.x_start, atol=1e-4)
    o_new = load_orbit(out / "orbit.npz", HybridModel(model))
    o_old = orbit  # the packaged one
    np.testing.assert_allclose(o_new.x_star, o_old.x_star, atol=1e-4)
    committed_rho = np.abs(np.linalg.eigvals(
        poincare_jacobian.jacobian(__import__("walkbmi.control.params", fromlist=["x"]).xi0()))).max()
    assert s["poincare"]["spectral_radius"] == pytest.approx(committed_rho, rel=1e-4)
    # the BMI on the fresh orbit retraces the committed run (same decisions, same radii)
    from walkbmi.control.xifile import default_xi_path, xi_metadata

    committed_bmi = xi_metadata(default_xi_path())["rho_history"]
    assert len(s["bmi"]["rho"]) == len(committed_bmi)
    np.testing.assert_allclose(s["bmi"]["rho"], committed_bmi, atol=1e-3)


@pytest.mark.slow
def test_design_resumes(design_run):
    out, _, cmd = design_run
    proc = subprocess.run(cmd + ["design", "--out", str(out), "--json"], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = json.loads(proc.stdout.strip().splitlines()[-1])
    assert s["resumed"] == ["gait", "orbit", "poincare", "bmi", "simulate", "replay"]
