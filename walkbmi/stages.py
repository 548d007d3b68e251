"""The pipeline's stages as functions: each reads its inputs from the output folder, writes its
artifacts there, and returns a dict of figures (the ``--json`` summary of the command line).

:data:`STAGES` declares them (inputs, outputs, options, resume check) for the command line and
``walkbmi design`` (:mod:`walkbmi.registry`).
"""
from __future__ import annotations

import time
from pathlib import Path

from walkbmi.bmi.settings import BMI_DEFAULTS
from walkbmi.coordinates import N_Q, N_U
from walkbmi.io import write_json, write_npy
from walkbmi.registry import Option, Stage, design_order, summary_file

# the artifacts one stage hands to another (file names inside the output folder)
GAIT_FILE = "gait.npz"
ORBIT_FILE = "orbit.npz"
JACOBIAN_FILE = "A.npy"
XI_FILE = "xi_star.npz"
BMI_CHECKPOINT_FILE = "bmi_checkpoint.npz"
TRAJECTORY_FILE = "closed_loop.npz"
REPLAY_FILE = "figures/walk.html"


def pipeline_errors() -> tuple:
    """The errors by which a stage says its input cannot be made into its output: the command
    line prints them as one line, the gait library records them in the speed's row.

    Returns
    -------
    tuple of type

    Examples
    --------
    >>> from walkbmi.stages import pipeline_errors
    >>> sorted(e.__name__ for e in pipeline_errors())[:3]
    ['BMIError', 'GaitFileError', 'GaitSolveError']
    """
    from walkbmi.bmi.step import BMIError
    from walkbmi.control.params import XiError
    from walkbmi.gait.gaitfile import GaitFileError
    from walkbmi.gait.generate import GaitVerificationError
    from walkbmi.gait.nlp import GaitSolveError
    from walkbmi.gait.polish import PolishError
    from walkbmi.model.anthropometry import ModelDataError
    from walkbmi.model.numeric import StaleModelError
    from walkbmi.poincare.orbit import OrbitError
    from walkbmi.robustness.study import StudyError

    return (ModelDataError, StaleModelError, GaitSolveError, GaitVerificationError, PolishError,
            GaitFileError, OrbitError, XiError, BMIError, StudyError)


def check_writable(out: Path) -> Path:
    """Create the output folder and make sure it is writable, with a clear error if not.

    Parameters
    ----------
    out : Path
        The output folder (parents are created).

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    OSError
        If the folder cannot be created or written to.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.stages import check_writable
    >>> check_writable(Path(tempfile.mkdtemp()) / "out" / "deeper").is_dir()
    True
    """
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
    ``out``.

    Parameters
    ----------
    out : Path
        The output folder.
    data : str or Path, optional
        The model data file (default: the packaged one).
    regenerate : bool
        Derive and generate the model code again (minutes) instead of loading it.
    urdf : str or Path, optional
        Where to write the URDF (default ``out/walkbmi_biped.urdf``).
    n_states : int
        Random states of the Pinocchio cross-check.
    seed : int, optional
        Seed of those states.
    progress : optional
        Accepted for the command line; unused.

    Returns
    -------
    dict
        ``n_q``, ``m``, ``mass_kg``, ``height_m``, ``total_mass_kg``, ``generated_hash``,
        ``urdf``, ``load_seconds``, ``crosscheck`` (or None without Pinocchio, with a
        ``crosscheck_note``), and the derivation's seconds when it regenerated.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.stages import model_stage
    >>> out = Path(tempfile.mkdtemp())
    >>> summary = model_stage(out, n_states=2, seed=0)
    >>> summary["generated_hash"] == model.hash, summary["mass_kg"]
    (True, 75.0)
    >>> sorted(p.name for p in out.iterdir())
    ['figures', 'model.json', 'walkbmi_biped.urdf']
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
    from walkbmi.viz.figures import model_figure

    model_figure(params, figures / "model.png")
    summary = {"n_q": N_Q, "m": N_U, "mass_kg": params.mass_kg, "height_m": params.height_m,
               "total_mass_kg": model.total_mass(), "generated_hash": model.hash,
               "urdf": str(urdf_path), **summary}
    write_json(out / summary_file("model"), summary)
    return summary


def gait_summary(gait, path) -> dict:
    """The ``walkbmi gait --json`` figures of a gait.

    Parameters
    ----------
    gait : walkbmi.gait.Gait
        A gait made by :func:`walkbmi.gait.make_gait` (its metadata has the solver's and the
        verification's records).
    path : str or Path
        Where the gait file is (recorded as ``gait_file``).

    Returns
    -------
    dict
        IPOPT's status, iterations and time split, the speed, step length and durations, the
        periodicity errors and the admissibility figures of the verification:
        ``min_normal_force_N``, ``min_cop_margin_m``, ``max_friction_ratio``, ``impacts`` (per
        impact ``normal_impulse_Ns``, ``impulse_cop_margin_m``, ``impulse_friction_ratio``),
        ``admissible`` (every margin of ``margins`` kept in the re-simulation),
        ``physically_admissible`` (the ground's own limits kept), ``verification_method``
        (``"one step"`` or ``"legs"``, :func:`walkbmi.gait.verify_exact`), ``polish_legs``,
        ``polish_jacobians`` (formed by the polish; None for a gait made before they were
        counted), ``margin_attempts`` (NLP solves it took to keep them through the polish),
        ``between_checks`` (the kept solve's :attr:`GaitOptions.between_checks
        <walkbmi.gait.GaitOptions>`: 0 but for a margin re-solve, which sets one count per
        phase).

    Examples
    --------
    >>> from walkbmi.stages import gait_summary
    >>> summary = gait_summary(gait, "gait.npz")
    >>> summary["status"], summary["speed_mps"], round(summary["step_length_m"], 3)
    ('Solve_Succeeded', 0.8, 0.4)
    """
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
            # gaits polished before the chord method have no count
            "polish_jacobians": md["polish"].get("jacobians"),
            "resim_periodicity_error": v["periodicity_error"],
            "min_normal_force_N": v["min_normal_force_N"],
            "max_friction_ratio": v["max_friction_ratio"],
            "min_cop_margin_m": v["min_cop_margin_m"],
            "min_swing_clearance_m": v["min_swing_clearance_m"],
            "impacts": {kind: {k: imp[k] for k in ("normal_impulse_Ns", "impulse_cop_margin_m",
                                                   "impulse_friction_ratio")}
                        for kind, imp in v.get("impacts", {}).items()},
            "admissible": bool(v.get("admissible", False)),
            "physically_admissible": bool(v.get("physically_admissible", False)),
            "verification_method": v.get("method", "one step"),
            "polish_legs": md["polish"].get("legs", 3),
            "margins": v.get("limits"),
            "margin_attempts": len(md.get("margin_attempts", [])),
            "between_checks": md.get("options", {}).get("between_checks", 0),
            "admissibility_violations": v["violations"],
            "total_seconds": md.get("total_seconds"), "gait_file": str(path)}


def gait_stage(out: Path, speed: float | None = None, data=None, progress: bool = True,
               options=None, guess=None) -> dict:
    """Optimize, polish and verify a gait; write ``gait.npz`` and ``gait.json`` to ``out``.

    Nothing is written unless the gait passed its verification, so a failed or interrupted run
    never replaces a good gait file.

    Parameters
    ----------
    out : Path
        The output folder.
    speed : float, optional
        Walking speed in m/s (default that of :class:`walkbmi.gait.GaitOptions`).
    data : str or Path, optional
        The model data file (default: the packaged one).
    progress : bool
        Show IPOPT's iterations as a progress bar.
    options : walkbmi.gait.GaitOptions, optional
        All the NLP's options (instead of ``speed``), e.g. :func:`walkbmi.gait.human_like_options`.
    guess : walkbmi.gait.Gait, optional
        Warm start (a gait of a nearby speed); the built-in guess otherwise.

    Returns
    -------
    dict
        :func:`gait_summary` of the new gait.

    Raises
    ------
    ValueError
        If ``speed`` and ``options.speed`` are both given and differ.

    Examples
    --------
    The NLP takes minutes (``walkbmi gait``):

    >>> from pathlib import Path
    >>> from walkbmi.stages import STAGES, gait_stage
    >>> summary = gait_stage(Path("out"))                                 # doctest: +SKIP
    >>> STAGES["gait"].outputs
    ('gait.json', 'gait.npz')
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
        if options is None:
            options = GaitOptions() if speed is None else GaitOptions(speed=speed)
        elif speed is not None and speed != options.speed:
            raise ValueError(f"speed {speed} and options.speed {options.speed} differ")
        gait = make_gait(model, options, progress=on_iter, log=log, guess=guess)
    finally:
        if bar is not None:
            bar.close()
    path = save_gait(gait, out / GAIT_FILE)
    summary = gait_summary(gait, path)
    write_json(out / summary_file("gait"), summary)
    return summary


def _load_gait_for(model, out: Path):
    """The gait in the output folder if there is one, else the packaged default."""
    from walkbmi.gait.gaitfile import default_gait_path, load_gait

    path = out / GAIT_FILE
    return load_gait(path if path.exists() else default_gait_path(), model), path


def orbit_stage(out: Path, data=None, log=None, eps: float | None = None) -> dict:
    """Build the invariant closed-loop orbit from the gait; write ``orbit.npz``, ``orbit.json``.

    The gait is ``out/gait.npz`` if there is one, else the packaged gait.

    Parameters
    ----------
    out : Path
        The output folder.
    data : str or Path, optional
        The model data file (default: the packaged one).
    log : callable, optional
        Receives a line per Newton iterate.
    eps : float, optional
        Time constant (s) of the output dynamics ``ydd + 2/eps ydot + y/eps^2 = 0``
        (default: :class:`walkbmi.control.virtual.GainSettings`'s), recorded in the orbit file. The orbit
        is the same for every ``eps``; the walk's response to an error is not: a softer ``eps``
        keeps perturbed walks admissible longer but returns more slowly (README, Robustness).

    Raises
    ------
    ValueError
        If ``eps`` is not finite and > 0.

    Returns
    -------
    dict
        ``fixed_point_residual`` (at the saved x*), ``newton_history``, ``invariance_error``
        (largest fixed-point displacement over three random xi near xi0),
        ``control_invariance_error``, ``periods_s``, ``gains``, ``seconds``, ``orbit_file``.

    Examples
    --------
    Newton on the closed-loop map takes minutes (``walkbmi orbit``):

    >>> from pathlib import Path
    >>> from walkbmi.stages import STAGES, orbit_stage
    >>> summary = orbit_stage(Path("out"))                                # doctest: +SKIP
    >>> STAGES["orbit"].outputs
    ('orbit.json', 'orbit.npz')
    """
    import numpy as np

    from walkbmi.poincare.orbit import build_orbit, invariance_error, save_orbit
    from walkbmi.control.params import xi0
    from walkbmi.control.virtual import GainSettings
    from walkbmi.hybrid import HybridModel
    from walkbmi.model.numeric import BipedModel
    from walkbmi.poincare.variational import PoincareJacobian

    gains = GainSettings() if eps is None else GainSettings.with_eps(eps)
    out = check_writable(out)
    model = BipedModel(data)
    gait, _ = _load_gait_for(model, out)
    hybrid = HybridModel(model, heel_lift_theta=gait.heel_lift_theta)
    t0 = time.perf_counter()

    def jacobian(cl, x, xi):  # exact A for Newton (orbit-local: built at the current guess)
        return PoincareJacobian(cl, x).jacobian(xi)

    orbit = build_orbit(hybrid, gait, gains=gains, jacobian=jacobian, log=log)
    rng = np.random.default_rng(0)
    inv = [invariance_error(orbit, xi0() + 0.1 * rng.normal(size=xi0().size)) for _ in range(3)]
    save_orbit(orbit, out / ORBIT_FILE, model.hash, gait.metadata)
    summary = {"fixed_point_residual": min(orbit.info["newton_history_2"]),
               "newton_history": [orbit.info["newton_history_1"], orbit.info["newton_history_2"]],
               "invariance_error": max(e["fixed_point_error"] for e in inv),
               "control_invariance_error": max(e["control_error"] for e in inv),
               "periods_s": [orbit.durations[i] for i in (1, 2, 3)],
               "gains": {"eps": gains.eps, "kp": gains.kp, "kd": gains.kd},
               "seconds": time.perf_counter() - t0, "orbit_file": str(out / ORBIT_FILE)}
    write_json(out / summary_file("orbit"), summary)
    return summary


def _load_orbit_for(model, out: Path):
    from walkbmi.poincare.orbit import default_orbit_path, load_orbit
    from walkbmi.hybrid import HybridModel

    path = out / ORBIT_FILE
    return load_orbit(path if path.exists() else default_orbit_path(), HybridModel(model))


def poincare_stage(out: Path, data=None, xi_file=None, finite_differences: bool = True,
                   fd_directions: int = 4) -> dict:
    """A(xi) (xi0 unless ``xi_file``) by variational equations, checked by finite differences.

    The orbit is ``out/orbit.npz`` if there is one, else the packaged orbit. Writes ``A.npy``
    and ``poincare.json``.

    Parameters
    ----------
    out : Path
        The output folder.
    data : str or Path, optional
        The model data file (default: the packaged one).
    xi_file : str or Path, optional
        A xi file (:func:`walkbmi.control.load_xi`); default xi0.
    finite_differences : bool
        Check A against Richardson-extrapolated central finite differences of the map and
        report the relative error (:func:`walkbmi.poincare.fd_check`).
    fd_directions : int
        Random directions of that check (four map evaluations each, about 0.3 s on the
        rollout); 0: the whole matrix, all 21 coordinates (84 evaluations, about 5 s).

    Returns
    -------
    dict
        ``section_dim``, ``spectral_radius``, ``eigenvalues`` ([re, im] pairs, largest modulus
        first), ``jacobian_seconds`` (including the once-per-orbit setup),
        ``jacobian_seconds_per_xi``; with finite differences also ``fd_relative_error``,
        ``fd_directions``, ``fd_seed``, ``fd_integrator`` (``"rollout"``, or ``"dop853"``
        when a perturbed rollout walk fell, :func:`walkbmi.poincare.fd_check`) and
        ``finite_difference_seconds``.

    Raises
    ------
    ValueError
        If ``fd_directions`` is negative.

    Examples
    --------
    >>> from pathlib import Path
    >>> from walkbmi.stages import STAGES, poincare_stage
    >>> summary = poincare_stage(Path("out"))                             # doctest: +SKIP
    >>> round(summary["spectral_radius"], 4)                               # doctest: +SKIP
    1.0005
    >>> STAGES["poincare"].outputs
    ('poincare.json', 'A.npy')
    """
    import numpy as np

    from walkbmi.poincare.orbit import fd_check
    from walkbmi.control.params import xi0
    from walkbmi.control.xifile import load_xi
    from walkbmi.model.numeric import BipedModel
    from walkbmi.poincare.section import DIM
    from walkbmi.poincare.variational import PoincareJacobian

    if int(fd_directions) != fd_directions or fd_directions < 0:
        raise ValueError(f"fd_directions must be an integer >= 0, got {fd_directions!r}")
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
        check = fd_check(orbit.closed_loop, orbit.x_star, xi, A, directions=fd_directions)
        summary.update(fd_relative_error=check["relative_error"],
                       fd_directions=check["directions"], fd_seed=check["seed"],
                       fd_integrator=check["integrator"],
                       finite_difference_seconds=check["seconds"])
    write_npy(out / JACOBIAN_FILE, A)
    write_json(out / summary_file("poincare"), summary)
    return summary


def bmi_stage(out: Path, data=None, rho_target: float = BMI_DEFAULTS.rho_target,
              max_iterations: int = BMI_DEFAULTS.max_iterations, w: float = BMI_DEFAULTS.w,
              mu: float = BMI_DEFAULTS.mu, screen_n: int = 16, admissibility: bool = False,
              objective: str = BMI_DEFAULTS.objective,
              performance_weight: float = BMI_DEFAULTS.performance_weight, xi_file=None,
              log=None) -> dict:
    """The iterative BMI from xi0 (or ``xi_file``) on the orbit in ``out`` (or the packaged one).

    It resumes from ``out/bmi_checkpoint.npz``. The defaults are
    :data:`walkbmi.bmi.BMI_DEFAULTS` (the other settings of :func:`walkbmi.bmi.run_bmi` keep
    theirs). Writes ``xi_star.npz`` (:mod:`walkbmi.control.xifile`), ``bmi.json`` and
    ``figures/bmi_rho.png``.

    Parameters
    ----------
    out : Path
        The output folder.
    data : str or Path, optional
        The model data file (default: the packaged one).
    rho_target : float
        Stop when the true spectral radius is at most this.
    max_iterations : int
        Most accepted BMI iterations.
    w : float
        Weight of -gamma against the step size in the cost (19); must be positive.
    mu : float
        Weight of the feedback-gain penalty.
    screen_n : int
        Random perturbed starts of the admissibility screen
        (:class:`walkbmi.robustness.AdmissibilityScreen`, unilateral walks): an iterate that
        lowers their admissible success rate is rejected. 0 turns the screen off (rho alone).
    admissibility : bool
        Keep the first-order admissibility rows along a step
        (:class:`walkbmi.poincare.ContactLinearization`, the ground's own limits) within their
        margins for the screen's first section errors (needs the screen). Off by default:
        measured on the packaged orbit, its steps raised the first-order admissible scale of
        those errors (to 0.85 in the first step) but not the screen's success, at 2.5 times
        the time per iteration (see the closing note of issue 12). Objective ``"rho"`` only.
    objective : {"rho", "hinf", "h2"}
        ``"rho"``: the paper's spectral radius down to ``rho_target``. ``"hinf"``, ``"h2"``:
        the H-infinity or H2 norm from the ground heights of the heel strikes to the section
        error (:mod:`walkbmi.bmi.robust`), with ``rho_target`` the bound rho must keep (or,
        while above it, not grow); at most ``max_iterations`` iterations. They need a stable
        start (``xi_file``: a rho design when rho(A(xi0)) >= 1). Keep the screen on: lowering
        the norm raises the feedback gains, and on the packaged orbit eight unscreened H-infinity
        iterations from xi0 gave a design whose default perturbed walk broke the CoP margin in
        its first flat-foot phase.
    performance_weight : float
        ``c`` of the robust objectives' performance output ``y = c z`` (> 0).
    xi_file : str or Path, optional
        The start (a xi file, :func:`walkbmi.control.load_xi`, e.g. a rho design to make
        robust); default xi0.
    log : callable, optional
        Receives a line per iteration.

    Returns
    -------
    dict
        ``objective``, ``iterations``, ``rho`` (one per iterate, the start first), ``rho_predicted``,
        ``converged``, ``rho_target``, ``gamma``, ``eta``, ``seconds_per_iteration``,
        ``sensitivity_seconds``, ``sdp_seconds``, ``bmi_seconds``, ``theorem1_in_hull``,
        ``theorem1_distance``, ``theorem1_relative_distance``, ``rejected_steps``,
        ``gain_deviation_Nm`` (rms feedback-gain change from xi0 along the orbit, per iterate),
        ``decoupling_conditioning`` (smallest sigma_min/sigma_max of H_i E_i per phase at xi*),
        ``orbit_drift`` (max |P(x*, xi*) - x*|: the orbit's invariance, Assumption 3),
        ``orbit_control_error_Nm`` (largest |Gamma(x, xi*) - Gamma(x, xi0)| along the orbit),
        ``admissible_rate`` (the screen's rate per iterate; empty without a screen),
        ``stopped`` (why the iteration ended before ``rho_target``, or empty),
        ``screen`` (its settings, or None) and ``xi_file``; for a robust objective also
        ``performance_weight``, ``<objective>_true`` (the norm on the true linearization,
        per iterate), ``<objective>_certified`` (the bound each step's LMIs certify for its
        first-order model) and ``<objective>_predicted`` (that model's true norm), e.g.
        ``hinf_true``.

    Raises
    ------
    ValueError
        If ``w`` is not positive, the objective unknown or the performance weight not positive
        (and see :func:`walkbmi.bmi.run_bmi`).

    Examples
    --------
    The packaged design (``walkbmi bmi``; about a minute):

    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.stages import bmi_stage
    >>> summary = bmi_stage(Path("out"))                                  # doctest: +SKIP
    >>> [round(r, 4) for r in summary["rho"]]                              # doctest: +SKIP
    [1.0005, 0.9463, 0.8809, 0.8509, 0.8158, 0.8023, 0.7789, 0.7549, 0.7323]
    >>> try:
    ...     bmi_stage(Path(tempfile.mkdtemp()), w=0.0)
    ... except ValueError as exc:
    ...     print(exc)
    weight w must be positive, got 0.0
    """
    import numpy as np

    from walkbmi.bmi.conditioning import conditioning, gain_deviation
    from walkbmi.bmi.iteration import run_bmi, theorem1_check
    from walkbmi.poincare.orbit import invariance_error
    from walkbmi.control.xifile import orbit_fingerprint, save_xi
    from walkbmi.model.numeric import BipedModel
    from walkbmi.poincare.sensitivity import Sensitivity
    from walkbmi.poincare.variational import PoincareJacobian

    from walkbmi.bmi.robust import check_objective, performance_matrix

    if not w > 0:
        raise ValueError(f"weight w must be positive, got {w}")
    objective = check_objective(objective)
    performance_matrix(performance_weight)
    if admissibility and objective != "rho":
        raise ValueError(f"--admissibility works with objective 'rho' only, not {objective!r}")
    if screen_n < 0:
        raise ValueError(f"screen_n must be >= 0 (0: no screen), got {screen_n}")
    out = check_writable(out)
    model = BipedModel(data)
    orbit = _load_orbit_for(model, out)
    pj = PoincareJacobian.from_orbit(orbit)
    xi_start = None
    if xi_file is not None:
        from walkbmi.control.xifile import load_xi

        xi_start = load_xi(xi_file, orbit)
    t0 = time.perf_counter()
    screen = None
    if screen_n:
        from walkbmi.robustness.screen import AdmissibilityScreen

        screen = AdmissibilityScreen(orbit, n=screen_n)
    contact = design_errors = None
    if admissibility and screen is not None:
        from walkbmi.poincare.contact import ContactLinearization

        contact = ContactLinearization(pj)
        design_errors = screen.section_errors
    hist = run_bmi(Sensitivity(pj), rho_target=rho_target, max_iterations=max_iterations, w=w,
                   mu=mu, checkpoint_dir=out, progress=log, fingerprint=orbit_fingerprint(orbit),
                   screen=screen, contact=contact, design_errors=design_errors,
                   objective=objective, performance_weight=performance_weight,
                   xi_start=xi_start)
    xi_star = np.asarray(hist.xi[-1])
    th = theorem1_check(hist.Ahat, pj.jacobian(xi_star))
    gains = [float(np.linalg.norm(gain_deviation(pj, x, hist.xi[0])[0])) for x in hist.xi]
    # Assumption 3 says the orbit does not move with xi; measure it at xi* (no re-polish is
    # needed while this stays at the fixed point's own accuracy)
    drift = invariance_error(orbit, xi_star)
    summary = {"objective": objective, "iterations": len(hist.xi) - 1, "rho": hist.rho,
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
               "admissible_rate": hist.admissible_rate, "stopped": hist.stopped,
               "admissible_radius": hist.admissible_radius,
               "screen": screen.settings() if screen is not None else None,
               "xi_file": str(out / XI_FILE)}
    robust = {}
    if objective != "rho":
        robust = {"performance_weight": performance_weight,
                  f"{objective}_true": [float(v) for v in hist.norm_true],
                  f"{objective}_certified": [float(v) for v in hist.norm_certified],
                  f"{objective}_predicted": [float(v) for v in hist.norm_predicted]}
        summary.update(robust, start_xi_file=str(xi_file) if xi_file is not None else None)
    save_xi(out / XI_FILE, xi_star, orbit, rho=hist.rho[-1], rho_xi0=hist.rho[0],
            iterations=summary["iterations"], rho_history=hist.rho, weight=w, gain_penalty=mu,
            made_by="walkbmi bmi", seconds=time.perf_counter() - t0,
            **({"objective": objective, **robust} if robust else {}))
    from walkbmi.viz.figures import bmi_history_figure

    bmi_history_figure(hist, out / "figures" / "bmi_rho.png")
    write_json(out / summary_file("bmi"), summary)
    return summary


def _load_xi_for(orbit, out: Path, xi_file=None):
    """xi* from ``xi_file``, else ``out/xi_star.npz``, else the packaged default design."""
    from walkbmi.control.xifile import default_xi_path, load_xi

    if xi_file is None:
        xi_file = out / XI_FILE
        if not xi_file.exists():
            xi_file = default_xi_path()
    return load_xi(xi_file, orbit), Path(xi_file)


def simulate_stage(out: Path, data=None, xi_file=None, n_steps: int = 100,
                   perturbation=None, compare_xi0: bool = True, progress: bool = True,
                   bilateral: bool = False) -> dict:
    """The closed-loop validation of :mod:`walkbmi.validation` with xi* (and xi0) from one start.

    Contacts are unilateral unless ``bilateral``: a walk that breaks an admissibility
    condition ends there as ``"inadmissible"``, with the reason. xi* is ``xi_file``, else
    ``out/xi_star.npz``, else the packaged design. Writes
    ``simulate.json``, ``closed_loop.npz`` (the xi* walk, for ``walkbmi replay``),
    ``figures/phase_portraits.png`` (the paper's Fig. 2), ``figures/phase_portraits_xi0.png``
    and ``figures/poincare_distance.png``.

    Parameters
    ----------
    out : Path
        The output folder.
    data : str or Path, optional
        The model data file (default: the packaged one).
    xi_file : str or Path, optional
        The xi* to validate.
    n_steps : int
        Steps of each walk.
    perturbation : walkbmi.validation.Perturbation, optional
        The off-orbit start (default ``Perturbation()``).
    compare_xi0 : bool
        Also walk with xi0.
    progress : bool
        Show progress bars.
    bilateral : bool
        Hold the contacts and carry on past violations (recorded, not enforced), for linear
        studies near the orbit.

    Returns
    -------
    dict
        ``steps``, ``contact`` (``"unilateral"`` or ``"bilateral"``), ``perturbation``,
        ``xi_file``, the :meth:`ValidationResult.summary
        <walkbmi.validation.ValidationResult.summary>` of each run with the suffix ``_xi_star``
        (and ``_xi0``), ``rho_xi_star`` (and ``rho_xi0``), ``simulate_seconds`` (the xi* run)
        and, with xi0, ``fell_with_xi0``.

    Examples
    --------
    Two 100-step walks (``walkbmi simulate``; about two minutes):

    >>> from pathlib import Path
    >>> from walkbmi.stages import STAGES, simulate_stage
    >>> summary = simulate_stage(Path("out"))                             # doctest: +SKIP
    >>> STAGES["simulate"].outputs[:2]
    ('simulate.json', 'closed_loop.npz')
    """
    import numpy as np

    from walkbmi.control.params import xi0
    from walkbmi.model.numeric import BipedModel
    from walkbmi.poincare.variational import PoincareJacobian
    from walkbmi.control.rollout import Rollout
    from walkbmi.validation import Perturbation, contact_model, save_trajectory, validate
    from walkbmi.viz.reference import walk_figures

    out = check_writable(out)
    perturbation = perturbation or Perturbation()
    model = BipedModel(data)
    orbit = _load_orbit_for(model, out)
    xi_star, xi_path = _load_xi_for(orbit, out, xi_file)
    pj = PoincareJacobian.from_orbit(orbit)
    rollout = Rollout(orbit.closed_loop)  # compiled once, walked by both controllers
    runs = {"xi_star": (xi_star, validate(orbit, xi_star, n_steps, perturbation,
                                          rollout=rollout, progress=progress,
                                          bilateral=bilateral))}
    if compare_xi0:
        runs["xi0"] = (xi0(), validate(orbit, xi0(), n_steps, perturbation, rollout=rollout,
                                       progress=progress, bilateral=bilateral))
    summary = {"steps": n_steps, "contact": contact_model(bilateral),
               "perturbation": perturbation.__dict__, "xi_file": str(xi_path)}
    for tag, (xi, res) in runs.items():
        summary.update(res.summary(suffix=f"_{tag}"))
        summary[f"rho_{tag}"] = float(np.abs(np.linalg.eigvals(pj.jacobian(xi))).max())
    res_star = runs["xi_star"][1]
    summary["simulate_seconds"] = res_star.seconds
    if compare_xi0:
        summary["fell_with_xi0"] = runs["xi0"][1].status != "completed"
    save_trajectory(out / TRAJECTORY_FILE, res_star.trajectory)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    walk_figures({tag: (res, summary[f"rho_{tag}"]) for tag, (_, res) in runs.items()},
                 {"xi_star": fig_dir / "phase_portraits.png",
                  "xi0": fig_dir / "phase_portraits_xi0.png"}, fig_dir / "poincare_distance.png")
    write_json(out / summary_file("simulate"), summary)
    return summary


def robustness_files(study: str = "basin") -> tuple:
    """The summary, rows and figure files of a robustness study in the output folder.

    Parameters
    ----------
    study : str
        ``"basin"``, ``"terrain"`` or ``"push"``.

    Returns
    -------
    tuple of str
        ``(summary, rows, figure)``, relative to the output folder.

    Examples
    --------
    >>> from walkbmi.stages import robustness_files
    >>> robustness_files("basin"), robustness_files("push")[1]
    (('robustness.json', 'robustness.parquet', 'figures/robustness.png'), 'robustness_push.parquet')
    """
    stem = "robustness" if study == "basin" else f"robustness_{study}"
    return summary_file(stem), f"{stem}.parquet", f"figures/{stem}.png"


def robustness_stage(out: Path, data=None, n: int = 32, amplitudes=None,
                     seed: int = 0, n_steps: int = 100, xi_file=None, progress: bool = True,
                     max_samples: int | None = None, bilateral: bool = False,
                     workers: int | None = None, scheduler: str | None = None,
                     study: str = "basin") -> dict:
    """Robustness of xi* and xi0 (:mod:`walkbmi.robustness`): basin, uneven ground or pushes.

    ``n`` random disturbances per amplitude (the same for both controllers), each walked
    ``n_steps`` steps with the compiled rollout. The ``basin`` study perturbs the start (rad);
    a success completes every step with every step admissible and ends at most 1 % of its
    initial section distance. The ``terrain`` study lands each heel strike on a tile of random
    height in U(-h, h) (m), the ``push`` study pushes the torso once (N s); their success is
    survival: every step completed and admissible. Contacts are
    unilateral (the first violation ends the walk) unless ``bilateral`` (violations recorded,
    not enforced; the summary then adds ``converged_bilateral_*``). The rows stream
    to ``robustness.parquet`` (``robustness_<study>.parquet`` for terrain and push,
    :func:`robustness_files`; a rerun resumes: finished samples are skipped; rows of other
    settings are refused). xi* is ``xi_file``, else ``out/xi_star.npz``, else the packaged
    design. The samples run as Dask tasks on a local cluster (one single-threaded worker
    process per core, or ``workers``), on an existing cluster (``scheduler``, else the
    environment's ``DASK_SCHEDULER_ADDRESS``), or one after the other in this process
    (``workers=0``); the rows are the same (:func:`walkbmi.robustness.choose_executor`).
    Writes ``robustness.json``, ``robustness.parquet`` and ``figures/robustness.png``.

    Parameters
    ----------
    out : Path
        The output folder.
    data : str or Path, optional
        The model data file (default: the packaged one).
    n : int
        Samples per amplitude and controller, >= 1.
    amplitudes : str or sequence of float, optional
        The amplitude ladder in the study's unit, e.g. ``"0.005,0.01"``; each finite and > 0
        (>= 0 for terrain and push). Default: the study's own.
    seed : int
        Seed of the random starts, >= 0.
    n_steps : int
        Steps of each walk, >= 1.
    xi_file : str or Path, optional
        The xi* to study.
    progress : bool
        Show a progress bar over the samples.
    max_samples : int, optional
        Run at most this many new samples (the summary then covers the rows there are).
    bilateral : bool
        Hold the contacts and carry on past violations (part of the study's fingerprint: rows
        of the other contact model are refused).
    workers : int, optional
        Worker processes of the local cluster (default: one per core); 0 = serial, in this
        process (for debugging).
    scheduler : str, optional
        Address of an existing Dask scheduler (``dask scheduler``), e.g.
        ``"tcp://127.0.0.1:8786"``; its workers must have walkbmi and the study's files.
    study : str
        ``"basin"``, ``"terrain"`` or ``"push"`` (:data:`walkbmi.robustness.KINDS`).

    Returns
    -------
    dict
        :func:`walkbmi.robustness.summarize`'s figures (with ``contact`` and
        ``contact_model``) and ``xi_file``, ``rows_file``,
        ``figure``, ``computed_samples`` (run by this call), ``reused_samples`` (found in the
        rows file), ``executor`` (``kind``: ``"serial"``, ``"local"`` or ``"scheduler"``,
        ``workers``, ``address``), ``seconds``.

    Raises
    ------
    walkbmi.robustness.StudyError
        For settings that cannot be run (before any work), a rows file of another study, or a
        scheduler address where none answers.

    Examples
    --------
    The default study walks 320 x 100 steps (about half an hour on one core):

    >>> from pathlib import Path
    >>> from walkbmi.stages import robustness_stage
    >>> summary = robustness_stage(Path("out"))                           # doctest: +SKIP
    >>> try:
    ...     robustness_stage(Path("out"), amplitudes="0.01,0")
    ... except ValueError as exc:
    ...     print(exc)
    amplitude 0.0 must be finite and > 0 (rad)
    """
    from walkbmi.control.xifile import default_xi_path
    from walkbmi.robustness import (ContextSpec, DaskMap, Study, choose_executor, run_study,
                                    serial_map, summarize)
    from walkbmi.viz.robustness import robustness_figure

    study = Study(n=n, amplitudes=amplitudes, seed=seed, steps=n_steps, bilateral=bilateral,
                  kind=study)
    summary_name, rows_name, figure_name = robustness_files(study.kind)
    executor = choose_executor(workers, scheduler)
    out = check_writable(out)
    t0 = time.perf_counter()
    # the files of _load_orbit_for and _load_xi_for; the workers build the same context
    orbit_path, xi_path = out / ORBIT_FILE, Path(xi_file) if xi_file else out / XI_FILE
    xi_path = xi_path if xi_file or xi_path.exists() else Path(default_xi_path())
    spec = ContextSpec.describe(study, orbit_path if orbit_path.exists() else None, xi_path,
                                data)
    context = spec.build()
    if executor.kind == "serial":
        rows, computed = run_study(context, out / rows_name, progress=progress,
                                   max_samples=max_samples, mapper=serial_map)
        used = executor.summary()
    else:
        with DaskMap(spec, executor) as dask_map:
            rows, computed = run_study(context, out / rows_name, progress=progress,
                                       max_samples=max_samples, mapper=dask_map)
            used = dask_map.summary()
    summary = summarize(rows, study)
    figure = robustness_figure(summary, out / figure_name)
    summary.update(xi_file=str(xi_path), rows_file=str(out / rows_name),
                   figure=str(figure), computed_samples=computed,
                   reused_samples=sum(summary["samples_xi_star"]) + sum(summary["samples_xi0"])
                   - computed, executor=used, seconds=time.perf_counter() - t0)
    write_json(out / summary_name, summary)
    return summary


def replay_stage(out: Path, data=None, fps: float = 30.0) -> dict:
    """Meshcat replay of the walk in ``out/closed_loop.npz`` as the page ``figures/walk.html``.

    The page plays offline (:func:`walkbmi.viz.write_html`).

    Parameters
    ----------
    out : Path
        The output folder (``walkbmi simulate`` writes the walk there).
    data : str or Path, optional
        The model data file (default: the packaged one).
    fps : float
        Frame rate of the replay.

    Returns
    -------
    dict
        ``replay_file``, ``frames``, ``bytes``.

    Raises
    ------
    FileNotFoundError
        If ``out`` has no ``closed_loop.npz``.

    Examples
    --------
    One open-loop step of the gait, saved as ``simulate_stage`` would:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.stages import replay_stage
    >>> from walkbmi.validation import save_trajectory
    >>> out = Path(tempfile.mkdtemp())
    >>> traj = hybrid.simulate(gait.x_start, gait.open_loop_controller(), n_steps=1,
    ...                        bilateral=True)  # open loop, guard thresholds not the gait's
    >>> save_trajectory(out / "closed_loop.npz", traj)
    >>> summary = replay_stage(out, fps=15.0)
    >>> Path(summary["replay_file"]).name, summary["frames"] > 5
    ('walk.html', True)
    """
    from walkbmi.model.numeric import BipedModel
    from walkbmi.validation import load_trajectory
    from walkbmi.viz.replay import world_configurations, write_html

    out = check_writable(out)
    path = out / TRAJECTORY_FILE
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: run `walkbmi simulate --out {out}` first")
    model = BipedModel(data)
    times, q_world = world_configurations(load_trajectory(path), fps=fps, model=model)
    html = write_html(out / REPLAY_FILE, model.params, times, q_world)
    summary = {"replay_file": str(html), "frames": len(times), "bytes": html.stat().st_size}
    write_json(out / summary_file("replay"), summary)
    return summary


def figures_stage(out: Path = Path("figures"), replay_steps: int = 10, progress=None) -> dict:
    """The reference figures of README and a short replay page, into ``out``.

    From the packaged artifacts (:func:`walkbmi.viz.write_reference_figures`).

    Parameters
    ----------
    out : Path
        The output folder (the repository's copy is ``figures/``).
    replay_steps : int
        Steps of the xi* walk in the replay page.
    progress : None, bool or callable
        True prints a line per figure; a callable receives each line.

    Returns
    -------
    dict
        The summary of :func:`walkbmi.viz.write_reference_figures`.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.stages import figures_stage
    >>> summary = figures_stage(Path("figures"))                          # doctest: +SKIP
    >>> try:
    ...     figures_stage(Path(tempfile.mkdtemp()), replay_steps=0)
    ... except ValueError as exc:
    ...     print(exc)
    replay_steps must be in 1..100, got 0
    """
    from walkbmi.viz.reference import write_reference_figures

    out = check_writable(out)
    return write_reference_figures(out, replay_steps=replay_steps, progress=progress)


# ---- the registry: resume checks and the declaration of every stage ----

def _check_gait(out: Path, data) -> None:
    """A finished gait stage's gait file must load for the current model."""
    from walkbmi.gait.gaitfile import load_gait
    from walkbmi.model.numeric import BipedModel

    load_gait(out / GAIT_FILE, BipedModel(data))


def _check_orbit(out: Path, data):
    """A finished orbit stage's orbit file must load for the current model."""
    from walkbmi.hybrid import HybridModel
    from walkbmi.model.numeric import BipedModel
    from walkbmi.poincare.orbit import load_orbit

    return load_orbit(out / ORBIT_FILE, HybridModel(BipedModel(data)))


def _check_xi(out: Path, data) -> None:
    """A finished BMI stage's xi* must belong to the orbit in ``out``."""
    from walkbmi.control.xifile import load_xi

    load_xi(out / XI_FILE, _check_orbit(out, data))


def _check_model(out: Path, data) -> None:
    """The model data must load (a stage without its own artifact check)."""
    from walkbmi.model.numeric import BipedModel

    BipedModel(data)


def _perturbation(values: dict) -> dict:
    """The simulate stage's keywords: the five perturbation options -> ``perturbation``."""
    from dataclasses import fields

    from walkbmi.validation import Perturbation

    names = tuple(f.name for f in fields(Perturbation))
    given = {k: values.pop(k) for k in names}
    values["perturbation"] = Perturbation(**{k: v for k, v in given.items() if v is not None})
    return values


def _xi_option(default_text: str) -> Option:
    return Option("--xi", "xi_file", f"xi file (.npz from `walkbmi bmi`, or .npy; default: "
                                     f"{default_text})", type=Path)


def _bilateral_option() -> Option:
    return Option("--bilateral", "bilateral",
                  "hold the contacts whatever the ground would have to carry and report the "
                  "violations (default: unilateral, the first violation ends the walk)",
                  action="store_true")


_SIMULATE_FIGURES = ("figures/phase_portraits.png", "figures/phase_portraits_xi0.png",
                     "figures/poincare_distance.png")

#: every stage, in the order of ``walkbmi design`` (``figures`` is not part of it)
STAGES = {s.name: s for s in (
    Stage("model", "build/check the biped model, export URDF", model_stage,
          outputs=(summary_file("model"), "walkbmi_biped.urdf", "figures/model.png"),
          options=(Option("--regenerate", "regenerate",
                          "re-derive the dynamics and rewrite the generated code",
                          action="store_true"),
                   Option("--urdf", "urdf", "where to write the URDF", type=Path),
                   Option("--states", "n_states", "random states for the Pinocchio cross-check "
                                                  "(default %(default)s)", type=int),
                   Option("--seed", "seed", "seed of the cross-check states", type=int))),
    Stage("gait", "optimize a periodic gait (collocation + IPOPT), verify it", gait_stage,
          outputs=(summary_file("gait"), GAIT_FILE), done=GAIT_FILE, check=_check_gait,
          options=(Option("--speed", "speed", "average speed, m/s (default: "
                                              "walkbmi.gait.nlp.GaitOptions.speed)", type=float),)),
    Stage("orbit", "invariant closed-loop orbit from the gait (Newton)", orbit_stage,
          inputs=(GAIT_FILE,), outputs=(summary_file("orbit"), ORBIT_FILE), done=ORBIT_FILE,
          check=_check_orbit, log="log",
          options=(Option("--eps", "eps", "time constant of the output dynamics, s (default "
                          "0.2, GainSettings; softer: more admissible, slower to return)",
                          type=float),)),
    Stage("poincare", "Poincare Jacobian A(xi) by variational equations", poincare_stage,
          inputs=(ORBIT_FILE,), outputs=(summary_file("poincare"), JACOBIAN_FILE),
          done=JACOBIAN_FILE, check=_check_model,
          options=(_xi_option("xi0"),
                   Option("--no-fd", "finite_differences", "skip the finite-difference check",
                          action="store_false"),
                   Option("--fd-directions", "fd_directions", "random directions of the "
                          "finite-difference check (default %(default)s; 0: all 21 "
                          "coordinates, about 5 s)", type=int))),
    Stage("bmi", "iterative BMI: from xi0 to rho(A(xi)) <= --rho-target", bmi_stage,
          inputs=(ORBIT_FILE, BMI_CHECKPOINT_FILE),
          outputs=(summary_file("bmi"), XI_FILE, BMI_CHECKPOINT_FILE, "figures/bmi_rho.png"),
          done=XI_FILE, check=_check_xi, log="log",
          options=(Option("--rho-target", "rho_target", "stop at this spectral radius "
                                                        "(default %(default)s)", type=float),
                   Option("--max-iterations", "max_iterations",
                          "most BMI iterations (default %(default)s)", type=int),
                   Option("--weight", "w", "w of the cost (19), > 0 (default %(default)s)",
                          type=float),
                   Option("--gain-penalty", "mu", "mu of the feedback-gain penalty "
                                                  "(default %(default)s; 0 = the paper's cost)",
                          type=float),
                   Option("--screen", "screen_n", "perturbed unilateral walks an iterate must "
                                                  "not make less admissible (default "
                                                  "%(default)s; 0 = the objective alone)", type=int),
                   Option("--admissibility", "admissibility", "keep first-order admissibility "
                          "rows within their margins for the screen's section errors (objective "
                          "rho only)", action="store_true"),
                   Option("--objective", "objective", "rho (the spectral radius down to "
                          "--rho-target), hinf or h2 (the norm from the heel strikes' ground "
                          "heights to the section error; rho kept within --rho-target, or not "
                          "growing above it) (default %(default)s)", type=str),
                   Option("--performance-weight", "performance_weight", "c of the robust "
                          "objectives' output y = c z, > 0 (default %(default)s)", type=float),
                   _xi_option("xi0; the start, e.g. a rho design to make robust"))),
    Stage("simulate", "closed-loop walk from a perturbed start, xi* vs xi0", simulate_stage,
          inputs=(ORBIT_FILE, XI_FILE),
          outputs=(summary_file("simulate"), TRAJECTORY_FILE, *_SIMULATE_FIGURES),
          done=TRAJECTORY_FILE, check=_check_model, adapt=_perturbation,
          options=(_xi_option("OUT/xi_star.npz, else the packaged design"),
                   Option("--steps", "n_steps", "steps to walk (default %(default)s)", type=int),
                   *(Option(f"--{flag}", dest, f"perturbation of the start: {flag} ({unit}; "
                                               "default: walkbmi.validation.Perturbation)",
                            type=float, default=None)
                     for flag, dest, unit in (("yaw", "yaw_deg", "deg"),
                                              ("roll", "roll_deg", "deg"),
                                              ("pitch", "pitch_deg", "deg"),
                                              ("torso-rate", "torso_rate", "rad/s"),
                                              ("joint-rate", "joint_rate", "rad/s"))),
                   Option("--no-xi0", "compare_xi0", "skip the comparison run with xi0",
                          action="store_false"),
                   _bilateral_option())),
    Stage("replay", "Meshcat replay of the simulated walk -> figures/walk.html", replay_stage,
          inputs=(TRAJECTORY_FILE,), outputs=(summary_file("replay"), REPLAY_FILE),
          done=REPLAY_FILE, check=_check_model,
          options=(Option("--fps", "fps", "frames per second (default %(default)s)",
                          type=float),)),
    Stage("robustness", "robustness of xi* vs xi0: basin, uneven ground or pushes (resumable)",
          robustness_stage, inputs=(ORBIT_FILE, XI_FILE),
          outputs=robustness_files("basin"),
          in_design=False,
          options=(Option("--n", "n", "random starts per amplitude (default %(default)s)",
                          type=int),
                   Option("--study", "study", "basin (random starts, rad), terrain (tile "
                          "heights U(-h, h), m) or push (one push on the torso, N s) (default "
                          "%(default)s)", type=str),
                   Option("--amplitudes", "amplitudes", "amplitude ladder a1,a2,... in the "
                          "study's unit (default: the study's own, walkbmi.robustness.KINDS)",
                          type=str),
                   Option("--seed", "seed", "seed of the random starts (default %(default)s)",
                          type=int),
                   Option("--steps", "n_steps", "steps of each walk (default %(default)s)",
                          type=int),
                   _xi_option("OUT/xi_star.npz, else the packaged design"),
                   _bilateral_option(),
                   Option("--workers", "workers", "worker processes of the local Dask cluster "
                          "(default: one per core; 0 = serial, in this process)", type=int),
                   Option("--scheduler", "scheduler", "address of an existing Dask scheduler, "
                          "e.g. tcp://127.0.0.1:8786 (default: $DASK_SCHEDULER_ADDRESS, else "
                          "a local cluster)", type=str))),
    Stage("figures", "the reference figures of README from the packaged artifacts",
          figures_stage, uses_data=False, default_out=Path("figures"), in_design=False,
          log="progress",
          options=(Option("--replay-steps", "replay_steps",
                          "steps of the committed replay page (default %(default)s)", type=int),)),
)}

#: the stages of ``walkbmi design``, in order
DESIGN_ORDER = design_order(STAGES)
