"""The pipeline's stages as functions: each reads its inputs from the output folder, writes its
artifacts there, and returns a dict of figures (the ``--json`` summary of the command line).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

from walkbmi.coordinates import N_Q, N_U

#: weight mu of the feedback-gain penalty in the BMI step (see walkbmi.bmi.conditioning)
BMI_GAIN_PENALTY = 1e-4


def _write_json(path: Path, obj) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(obj, indent=2))
    tmp.replace(path)


def _file_pyplot():
    """pyplot for stages that only write figure files (Agg, unless a backend is already set
    up, e.g. inside a notebook)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def check_writable(out: Path) -> Path:
    """Create the output folder and make sure it is writable, with a clear error if not."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".walkbmi_write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise OSError(f"output folder {out} is not writable: {exc.strerror or exc}") from None
    return out


def model_stage(out: Path, data=None, regenerate: bool = False, urdf=None,
                n_states: int = 20, seed=None, progress=None) -> dict:
    """Build (or regenerate) the model, export the URDF, cross-check against Pinocchio.

    Writes ``model.json`` (this summary), ``walkbmi_biped.urdf`` and ``figures/model.png`` to
    ``out``. Returns the summary: ``n_q``, ``m``, ``mass_kg``, ``height_m``, ``generated_hash``,
    ``crosscheck`` (or None without Pinocchio), ``derive_seconds`` when it derived.
    """
    from walkbmi.model.anthropometry import load_parameters
    from walkbmi.model.codegen import write_module
    from walkbmi.model.numeric import BipedModel, generated_module_path
    from walkbmi.model.urdf import write_urdf

    out = check_writable(out)
    summary = {}
    params = load_parameters(data)
    if regenerate:
        info = write_module(params, generated_module_path(params, data))
        summary.update(derive_seconds=info["derive_seconds"], cse_seconds=info["cse_seconds"],
                       codegen_seconds=info["codegen_seconds"],
                       n_subexpressions=info["n_subexpressions"], generated_module=info["path"])
    t0 = time.perf_counter()
    model = BipedModel(data)
    summary["load_seconds"] = time.perf_counter() - t0
    urdf_path = write_urdf(params, urdf if urdf else out / "walkbmi_biped.urdf")
    try:
        from walkbmi.model.crosscheck import crosscheck

        summary["crosscheck"] = crosscheck(model, n_states=n_states, seed=seed)
    except ImportError:
        summary["crosscheck"] = None
        summary["crosscheck_note"] = "Pinocchio not installed (pip install pin)"
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    _model_figure(params, figures / "model.png")
    summary = {"n_q": N_Q, "m": N_U, "mass_kg": params.mass_kg, "height_m": params.height_m,
               "total_mass_kg": model.total_mass(), "generated_hash": model.hash,
               "urdf": str(urdf_path), **summary}
    _write_json(out / "model.json", summary)
    return summary


def _model_figure(params, path: Path) -> None:
    plt = _file_pyplot()

    from walkbmi.coordinates import IDX
    from walkbmi.viz.stick import draw, standing_configuration

    q = standing_configuration(params)
    q[IDX["st_hip_pitch"]], q[IDX["sw_hip_pitch"]] = -0.25, 0.35
    q[IDX["sw_knee"]], q[IDX["st_ankle"]] = -0.6, 0.25
    ax = draw(params, q)
    ax.set_title("walkbmi biped (stance leg red)")
    ax.figure.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(ax.figure)


def gait_summary(gait, path) -> dict:
    """The ``walkbmi gait --json`` figures of a gait."""
    md = gait.metadata
    s, v = md["solver"], md["verification"]
    evaluations = sum(s[k] for k in ("t_wall_nlp_f", "t_wall_nlp_g", "t_wall_nlp_grad_f",
                                     "t_wall_nlp_jac_g", "t_wall_nlp_hess_l"))
    return {"status": s["return_status"], "speed_mps": md["speed_mps"],
            "achieved_speed_mps": md["achieved_speed_mps"],
            "step_length_m": md["step_length_m"], "durations_s": md["durations_s"],
            "heel_lift_theta": md["heel_lift_theta"],
            "ipopt_iterations": s["iter_count"], "solve_seconds": s["solve_seconds"],
            "ipopt_seconds": s["ipopt_seconds"], "nlp_setup_seconds": s["setup_seconds"],
            "solver_construction_seconds": s.get("solver_construction_seconds", 0.0),
            "function_evaluation_seconds": evaluations,
            # IPOPT's own work besides evaluating functions and building the solver: mostly
            # MUMPS factorizations
            "linear_solver_seconds": s["ipopt_seconds"] - evaluations
            - s.get("solver_construction_seconds", 0.0),
            "max_constraint_violation": s["max_constraint_violation"],
            "collocation_periodicity_error": md["collocation_resimulation"]["periodicity_error"],
            "polish_residual": md["polish"]["residual"],
            "polish_seconds": md["polish"]["seconds"],
            "resim_periodicity_error": v["periodicity_error"],
            "min_normal_force_N": v["min_normal_force_N"],
            "max_friction_ratio": v["max_friction_ratio"],
            "min_cop_margin_m": v["min_cop_margin_m"],
            "min_swing_clearance_m": v["min_swing_clearance_m"],
            "admissibility_violations": v["violations"],
            "total_seconds": md.get("total_seconds"), "gait_file": str(path)}


def gait_stage(out: Path, speed: float = 0.8, data=None, progress: bool = True) -> dict:
    """Optimize, polish and verify a gait; write ``gait.npz`` and ``gait.json`` to ``out``.

    Nothing is written unless the gait passed its verification, so a failed or interrupted run
    never replaces a good gait file.
    """
    from walkbmi.gait.generate import make_gait
    from walkbmi.gait.gaitfile import save_gait
    from walkbmi.gait.nlp import GaitOptions
    from walkbmi.model.numeric import BipedModel

    out = check_writable(out)
    model = BipedModel(data)
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(desc="gait: IPOPT", unit="it", file=sys.stderr, mininterval=1.0)

    def on_iter(it, obj):
        if bar is not None:
            bar.update(1)
            bar.set_postfix(cost=f"{obj:.4g}")

    def log(msg):
        if bar is not None:
            bar.write(msg)

    try:
        gait = make_gait(model, GaitOptions(speed=speed), progress=on_iter, log=log)
    finally:
        if bar is not None:
            bar.close()
    path = save_gait(gait, out / "gait.npz")
    summary = gait_summary(gait, path)
    _write_json(out / "gait.json", summary)
    return summary


def _load_gait_for(model, out: Path):
    """The gait in the output folder if there is one, else the packaged default."""
    from walkbmi.gait.gaitfile import default_gait_path, load_gait

    path = out / "gait.npz"
    return load_gait(path if path.exists() else default_gait_path(), model), path


def orbit_stage(out: Path, data=None, log=None) -> dict:
    """Build the invariant closed-loop orbit from the gait; write ``orbit.npz``, ``orbit.json``.

    Keys: ``fixed_point_residual``, ``invariance_error`` (largest fixed-point displacement over
    three random xi near xi0), ``control_invariance_error``, ``periods_s``, ``seconds``.
    """
    import numpy as np

    from walkbmi.control.orbit import build_orbit, invariance_error, save_orbit
    from walkbmi.control.params import xi0
    from walkbmi.hybrid import HybridModel
    from walkbmi.model.numeric import BipedModel
    from walkbmi.poincare.variational import PoincareJacobian

    out = check_writable(out)
    model = BipedModel(data)
    gait, _ = _load_gait_for(model, out)
    hybrid = HybridModel(model, heel_lift_theta=gait.heel_lift_theta)
    t0 = time.perf_counter()

    def jacobian(cl, x, xi):  # exact A for Newton (orbit-local: built at the current guess)
        return PoincareJacobian(cl, x).jacobian(xi)

    orbit = build_orbit(hybrid, gait, jacobian=jacobian, log=log)
    rng = np.random.default_rng(0)
    inv = [invariance_error(orbit, xi0() + 0.1 * rng.normal(size=xi0().size)) for _ in range(3)]
    save_orbit(orbit, out / "orbit.npz", model.hash, gait.metadata)
    summary = {"fixed_point_residual": min(orbit.info["newton_history_2"]),
               "newton_history": [orbit.info["newton_history_1"], orbit.info["newton_history_2"]],
               "invariance_error": max(e["fixed_point_error"] for e in inv),
               "control_invariance_error": max(e["control_error"] for e in inv),
               "periods_s": [orbit.durations[i] for i in (1, 2, 3)],
               "seconds": time.perf_counter() - t0, "orbit_file": str(out / "orbit.npz")}
    _write_json(out / "orbit.json", summary)
    return summary


def _load_orbit_for(model, out: Path):
    from walkbmi.control.orbit import default_orbit_path, load_orbit
    from walkbmi.hybrid import HybridModel

    path = out / "orbit.npz"
    return load_orbit(path if path.exists() else default_orbit_path(), HybridModel(model))


def poincare_stage(out: Path, data=None, xi_file=None, finite_differences: bool = True) -> dict:
    """A(xi) (xi0 unless ``xi_file``) by variational equations, checked by finite differences.

    Keys: ``section_dim``, ``spectral_radius``, ``eigenvalues`` ([re, im] pairs),
    ``fd_relative_error``, ``jacobian_seconds`` (including the once-per-orbit setup),
    ``jacobian_seconds_per_xi``, ``finite_difference_seconds``.
    """
    import numpy as np

    from walkbmi.control.orbit import fd_section_jacobian
    from walkbmi.control.params import xi0
    from walkbmi.control.xifile import load_xi
    from walkbmi.model.numeric import BipedModel
    from walkbmi.poincare.section import DIM
    from walkbmi.poincare.variational import PoincareJacobian

    out = check_writable(out)
    model = BipedModel(data)
    orbit = _load_orbit_for(model, out)
    xi = xi0() if xi_file is None else load_xi(xi_file, orbit)
    t0 = time.perf_counter()
    pj = PoincareJacobian.from_orbit(orbit)
    A = pj.jacobian(xi)
    t_jac = time.perf_counter() - t0
    ev = np.linalg.eigvals(A)
    summary = {"section_dim": DIM, "spectral_radius": float(np.abs(ev).max()),
               "eigenvalues": [[float(e.real), float(e.imag)] for e in
                               sorted(ev, key=lambda e: -abs(e))],
               "jacobian_seconds": t_jac, "jacobian_seconds_per_xi": pj.seconds}
    if finite_differences:
        t1 = time.perf_counter()
        Afd = fd_section_jacobian(orbit.closed_loop, orbit.x_star, xi)
        summary["finite_difference_seconds"] = time.perf_counter() - t1
        summary["fd_relative_error"] = float(np.linalg.norm(A - Afd) / np.linalg.norm(Afd))
        summary["speedup_vs_finite_differences"] = summary["finite_difference_seconds"] / t_jac
    np.save(out / "A.npy", A)
    _write_json(out / "poincare.json", summary)
    return summary


def bmi_stage(out: Path, data=None, rho_target: float = 0.75, max_iterations: int = 8,
              w: float = 1000.0, mu: float = BMI_GAIN_PENALTY, log=None) -> dict:
    """The iterative BMI from xi0 on the orbit in ``out`` (or the packaged one); resumes from
    ``out/bmi_checkpoint.npz``. Writes ``xi_star.npz`` (:mod:`walkbmi.control.xifile`),
    ``bmi.json`` and ``figures/bmi_rho.png``.

    Keys: ``iterations``, ``rho`` (one per iterate, xi0 first), ``rho_predicted``,
    ``converged``, ``seconds_per_iteration``, ``sensitivity_seconds``, ``sdp_seconds``,
    ``theorem1_in_hull``, ``theorem1_distance``, ``rejected_steps``, ``xi_file``,
    ``gain_deviation_Nm`` (rms feedback-gain change from xi0 along the orbit, per iterate),
    ``decoupling_conditioning`` (smallest sigma_min/sigma_max of H_i E_i per phase at xi*),
    ``orbit_drift`` (max |P(x*, xi*) - x*|: the orbit's invariance, Assumption 3) and
    ``orbit_control_error_Nm`` (largest |Gamma(x, xi*) - Gamma(x, xi0)| along the orbit).
    """
    import numpy as np

    from walkbmi.bmi.conditioning import conditioning, gain_deviation
    from walkbmi.bmi.iteration import run_bmi, theorem1_check
    from walkbmi.control.orbit import invariance_error
    from walkbmi.control.xifile import orbit_fingerprint, save_xi
    from walkbmi.model.numeric import BipedModel
    from walkbmi.poincare.sensitivity import Sensitivity
    from walkbmi.poincare.variational import PoincareJacobian

    if not w > 0:
        raise ValueError(f"weight w must be positive, got {w}")
    out = check_writable(out)
    model = BipedModel(data)
    orbit = _load_orbit_for(model, out)
    pj = PoincareJacobian.from_orbit(orbit)
    t0 = time.perf_counter()
    hist = run_bmi(Sensitivity(pj), rho_target=rho_target, max_iterations=max_iterations, w=w,
                   mu=mu, checkpoint_dir=out, progress=log, fingerprint=orbit_fingerprint(orbit))
    xi_star = np.asarray(hist.xi[-1])
    th = theorem1_check(hist.Ahat, pj.jacobian(xi_star))
    gains = [float(np.linalg.norm(gain_deviation(pj, x, hist.xi[0])[0])) for x in hist.xi]
    # Assumption 3 says the orbit does not move with xi; measure it at xi* (no re-polish is
    # needed while this stays at the fixed point's own accuracy)
    drift = invariance_error(orbit, xi_star)
    summary = {"iterations": len(hist.xi) - 1, "rho": hist.rho,
               "rho_predicted": hist.rho_predicted, "converged": hist.rho[-1] <= rho_target,
               "rho_target": rho_target, "gamma": hist.gamma, "eta": hist.eta,
               "seconds_per_iteration": hist.seconds,
               "sensitivity_seconds": hist.sensitivity_seconds, "sdp_seconds": hist.sdp_seconds,
               "bmi_seconds": sum(hist.seconds), "theorem1_in_hull": th["in_hull"],
               "theorem1_distance": th["distance"],
               "theorem1_relative_distance": th["relative_distance"],
               "rejected_steps": hist.rejected, "gain_deviation_Nm": gains,
               "decoupling_conditioning": conditioning(pj, xi_star),
               "orbit_drift": drift["fixed_point_error"],
               "orbit_control_error_Nm": drift["control_error"],
               "xi_file": str(out / "xi_star.npz")}
    save_xi(out / "xi_star.npz", xi_star, orbit, rho=hist.rho[-1], rho_xi0=hist.rho[0],
            iterations=summary["iterations"], rho_history=hist.rho, weight=w, gain_penalty=mu,
            made_by="walkbmi bmi", seconds=time.perf_counter() - t0)
    _bmi_figure(hist, out / "figures" / "bmi_rho.png")
    _write_json(out / "bmi.json", summary)
    return summary


def _load_xi_for(orbit, out: Path, xi_file=None):
    """xi* from ``xi_file``, else ``out/xi_star.npz``, else the packaged default design."""
    from walkbmi.control.xifile import default_xi_path, load_xi

    if xi_file is None:
        xi_file = out / "xi_star.npz"
        if not xi_file.exists():
            xi_file = default_xi_path()
    return load_xi(xi_file, orbit), Path(xi_file)


def simulate_stage(out: Path, data=None, xi_file=None, n_steps: int = 100,
                   perturbation=None, compare_xi0: bool = True, progress: bool = True) -> dict:
    """The closed-loop validation of :mod:`walkbmi.validation` with xi* (and xi0 for
    comparison) from the same perturbed start. Writes ``simulate.json``, ``closed_loop.npz``
    (the xi* walk, for ``walkbmi replay``), ``figures/phase_portraits.png`` (the paper's Fig. 2),
    ``figures/phase_portraits_xi0.png`` and ``figures/poincare_distance.png``.

    Keys: ``steps``, ``status_xi_star``, ``reason_xi_star``, ``final_distance_xi_star``,
    ``rate_xi_star``, ``rho_xi_star``, ``admissible_xi_star``, ``violations_xi_star``,
    ``extremes_xi_star``, ``fell_with_xi0``, ``status_xi0``, ``reason_xi0``, ``steps_xi0``,
    ``final_distance_xi0``, ``rate_xi0``, ``rho_xi0``, ``perturbation``, ``simulate_seconds``
    (the xi* run), ``xi_file``.
    """
    import numpy as np

    from walkbmi.control.params import xi0
    from walkbmi.model.numeric import BipedModel
    from walkbmi.poincare.variational import PoincareJacobian
    from walkbmi.validation import Perturbation, save_trajectory, validate
    from walkbmi.viz.portraits import decay_plot, phase_portraits

    out = check_writable(out)
    perturbation = perturbation or Perturbation()
    model = BipedModel(data)
    orbit = _load_orbit_for(model, out)
    xi_star, xi_path = _load_xi_for(orbit, out, xi_file)
    pj = PoincareJacobian.from_orbit(orbit)
    runs = {"xi_star": (xi_star, validate(orbit, xi_star, n_steps, perturbation,
                                          progress=progress))}
    if compare_xi0:
        runs["xi0"] = (xi0(), validate(orbit, xi0(), n_steps, perturbation, progress=progress))
    summary = {"steps": n_steps, "perturbation": perturbation.__dict__, "xi_file": str(xi_path)}
    for tag, (xi, res) in runs.items():
        summary.update(res.summary(suffix=f"_{tag}"))
        summary[f"rho_{tag}"] = float(np.abs(np.linalg.eigvals(pj.jacobian(xi))).max())
    res_star = runs["xi_star"][1]
    summary["simulate_seconds"] = res_star.seconds
    if compare_xi0:
        summary["fell_with_xi0"] = runs["xi0"][1].status != "completed"
    save_trajectory(out / "closed_loop.npz", res_star.trajectory)
    plt = _file_pyplot()
    fig_dir = out / "figures"
    phase_portraits(res_star.trajectory, fig_dir / "phase_portraits.png",
                    title=f"xi*: {res_star.steps} steps from a perturbed start "
                          f"(rho(A) = {summary['rho_xi_star']:.3f})")
    if compare_xi0:
        r0 = runs["xi0"][1]
        phase_portraits(r0.trajectory, fig_dir / "phase_portraits_xi0.png",
                        title=f"xi0: {r0.status} after {r0.steps} steps "
                              f"(rho(A) = {summary['rho_xi0']:.3f})")
    decay_plot({f"{tag} (rho {summary[f'rho_{tag}']:.3f})": (r.distances, summary[f"rho_{tag}"])
                for tag, (_, r) in runs.items()}, fig_dir / "poincare_distance.png")
    plt.close("all")
    _write_json(out / "simulate.json", summary)
    return summary


def replay_stage(out: Path, data=None, fps: float = 30.0) -> dict:
    """Meshcat replay of the walk in ``out/closed_loop.npz`` (from ``walkbmi simulate``) as the
    offline page ``figures/walk.html``. Keys: ``replay_file``, ``frames``, ``bytes``."""
    from walkbmi.model.numeric import BipedModel
    from walkbmi.validation import load_trajectory
    from walkbmi.viz.replay import world_configurations, write_html

    out = check_writable(out)
    path = out / "closed_loop.npz"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: run `walkbmi simulate --out {out}` first")
    model = BipedModel(data)
    times, q_world = world_configurations(load_trajectory(path), fps=fps, model=model)
    html = write_html(out / "figures" / "walk.html", model.params, times, q_world)
    summary = {"replay_file": str(html), "frames": len(times), "bytes": html.stat().st_size}
    _write_json(out / "replay.json", summary)
    return summary


def _bmi_figure(hist, path: Path) -> None:
    plt = _file_pyplot()

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(range(len(hist.rho)), hist.rho, "o-", label="true rho(A(xi^l))")
    ax.plot(range(1, len(hist.rho)), hist.rho_predicted, "s--", label="predicted rho(Ahat)")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("BMI iteration l")
    ax.set_ylabel("spectral radius")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
