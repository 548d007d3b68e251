"""The reference figures of the repository (top-level ``figures/``), from the packaged artifacts.

:func:`write_reference_figures` reads only what the package ships: the model data, the default
gait, orbit, xi* and the BMI history of the run that made xi*. It writes the model, the gait,
the paper's Fig. 2 phase portraits for xi* and xi0 (100 steps from the documented perturbed
start of :mod:`walkbmi.validation`), the decay of the Poincare-section distance for both
controllers, rho per BMI iteration and a short offline replay page.

The walks have unilateral contacts (the default of :func:`walkbmi.validation.validate`): the
first violation of an admissibility condition of :mod:`walkbmi.hybrid.admissibility` ends a walk
as ``"inadmissible"``. With ``bilateral=True`` the contacts are held whatever the ground would
have to carry and the walks carry on past violations. Either way every figure of a simulated
walk says which contact model it used and where the walk was not admissible
(:func:`admissibility_note`)::

    summary = write_reference_figures(Path("figures"))     # about 40 s on 2 cores
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

#: files written, relative to the output folder
FILES = {
    "model": "model.png",
    "gait": "gait.png",
    "portraits_xi_star": "phase_portraits_xi_star.png",
    "portraits_xi0": "phase_portraits_xi0.png",
    "distance": "poincare_distance.png",
    "bmi": "bmi_rho.png",
    "replay": "walk.html",
}
#: frame rate of the replay page: meshcat interpolates between keyframes, and 15 per second
#: keep 10 steps under 1 MB (the inlined viewer is 0.85 MB of it)
REPLAY_FPS = 15.0
N_STEPS = 100
#: the portraits are wide (three panels): this keeps their lines sharp and the files small
PORTRAIT_DPI = 90

#: how each admissibility quantity is written in a figure: label, scale, unit
_QUANTITIES = {"min_normal_force_N": ("min normal force", 1.0, "N"),
               "friction_ratio": ("friction ratio", 1.0, ""),
               "cop_margin_m": ("CoP margin", 1e3, "mm"),
               "swing_clearance_m": ("swing clearance", 1e3, "mm"),
               "stance_heel_clearance_m": ("stance heel clearance", 1e3, "mm"),
               "normal_impulse_Ns": ("normal impulse", 1.0, "N s"),
               "impulse_cop_margin_m": ("impulse CoP margin", 1e3, "mm"),
               "impulse_friction_ratio": ("impulse friction ratio", 1.0, ""),
               "_separation_velocity_mps": (" separation velocity", 1.0, "m/s"),
               "landing_tilt_m": ("landing tilt", 1e3, "mm")}


def _describe(v) -> str:
    """A violation's quantity and value in figure units, e.g. ``"toe strike impulse CoP margin
    -183 mm"`` (an impact's quantities carry its name in front)."""
    for key in sorted(_QUANTITIES, key=len, reverse=True):  # the longest suffix that matches
        if v.quantity.endswith(key):
            label, scale, unit = _QUANTITIES[key]
            name = v.quantity[:-len(key)] + label
            return f"{name} {scale * v.value:.3g} {unit}".rstrip()
    return f"{v.quantity} {v.value:.3g}"


def _step_ranges(steps) -> str:
    """``[0, 1, 2, 5]`` -> ``"0-2, 5"``."""
    out, steps = [], sorted(set(steps))
    for s in steps:
        if out and s == out[-1][1] + 1:
            out[-1][1] = s
        else:
            out.append([s, s])
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in out)


def admissibility_note(violations, steps_limit: int | None = None,
                       contact: str = "unilateral") -> str:
    """One line on the admissibility of a simulated walk, naming its contact model.

    Parameters
    ----------
    violations : list of walkbmi.hybrid.admissibility.Violation
        The walk's violations (``ValidationResult.violations``).
    steps_limit : int, optional
        Only violations in steps below this count.
    contact : str
        The walk's contact model, ``"unilateral"`` or ``"bilateral"``
        (``ValidationResult.contact``): a unilateral walk ended at its first violation, a
        bilateral one carried on.

    Returns
    -------
    str
        ``"<contact> contacts, every step admissible"``; for a unilateral walk the step where
        it ended inadmissible and the condition that ended it; for a bilateral walk the
        violating steps and the worst value of each violated quantity.

    Raises
    ------
    ValueError
        For another ``contact``.

    Examples
    --------
    >>> from walkbmi.hybrid.admissibility import Violation
    >>> from walkbmi.viz import admissibility_note
    >>> admissibility_note([])
    'unilateral contacts, every step admissible'
    >>> pull = Violation(0.9, 2, 3, "min_normal_force_N", -66.5, 0.0, t_first=0.85)
    >>> admissibility_note([pull])
    'unilateral contacts: ended inadmissible in step 3 (phase 2: min normal force -66.5 N)'
    >>> admissibility_note([pull], contact="bilateral")
    'bilateral contacts, NOT admissible in steps 3 (worst: min normal force -66.5 N)'
    """
    from walkbmi.hybrid.admissibility import is_worse

    if contact not in ("unilateral", "bilateral"):
        raise ValueError(f"contact must be 'unilateral' or 'bilateral', got {contact!r}")
    v = [x for x in violations if steps_limit is None or x.step < steps_limit]
    if not v:
        return f"{contact} contacts, every step admissible"
    if contact == "unilateral":  # the walk ended at its first violation
        first = min(v, key=lambda x: (x.t_first, x.step, x.phase))
        return (f"unilateral contacts: ended inadmissible in step {first.step} "
                f"(phase {first.phase}: {_describe(first)})")
    worst = {}
    for x in v:
        if is_worse(x.quantity, x.value, getattr(worst.get(x.quantity), "value", None)):
            worst[x.quantity] = x
    return (f"bilateral contacts, NOT admissible in steps {_step_ranges(x.step for x in v)} "
            f"(worst: {', '.join(_describe(x) for x in worst.values())})")


def _steps_label(res) -> str:
    """Where a walk was not admissible, for the decay figure's legend."""
    if not res.violations:
        return "every step admissible"
    if res.contact == "unilateral":
        return f"ended inadmissible in step {min(v.step for v in res.violations)}"
    return f"inadmissible steps {_step_ranges(v.step for v in res.violations)}"


def _contact_title(contacts) -> str:
    """What the walks of a figure did with the ground."""
    notes = {"unilateral": "unilateral contacts: a walk ends at its first admissibility "
                           "violation",
             "bilateral": "bilateral contacts: the walks continue past admissibility violations"}
    return "; ".join(notes[c] for c in sorted(set(contacts), reverse=True))


def _report(progress):
    if progress is None or progress is False:
        return lambda msg: None
    if callable(progress):
        return progress
    return lambda msg: print(msg, file=sys.stderr, flush=True)


#: how the two controllers are named in figures
NAMES = {"xi_star": "xi*", "xi0": "xi0"}


def walk_figures(runs: dict, portraits: dict, distance) -> None:
    """The paper's Fig. 2 per controller and the Poincare distance decay of simulated walks,
    each labelled with its admissibility (:func:`admissibility_note`).

    Parameters
    ----------
    runs : dict
        ``{"xi_star" | "xi0": (walkbmi.validation.ValidationResult, rho)}``: the walks and the
        spectral radius rho(A(xi)) of their controllers.
    portraits : dict
        ``{tag: path}`` of the phase-portrait figure of each walk.
    distance : str or Path
        The decay figure.

    Examples
    --------
    >>> from walkbmi.viz.reference import walk_figures
    >>> walk_figures({}, {}, "unused.png")                   # doctest: +SKIP
    """
    from matplotlib.figure import Figure

    from walkbmi.viz.figures import save_figure
    from walkbmi.viz.portraits import decay_plot, phase_portraits

    for tag, (res, rho) in runs.items():
        fig = Figure(figsize=(13, 4.4))
        note = admissibility_note(res.violations, contact=res.contact)
        phase_portraits(res.trajectory, axes=fig.subplots(1, 3),
                        title=f"{NAMES[tag]}: {res.status}, {res.steps} steps from the perturbed "
                              f"start (rho(A) = {rho:.4f})\n{note}")
        save_figure(fig, portraits[tag], dpi=PORTRAIT_DPI)
    fig = Figure(figsize=(7.5, 4.8))
    ax = fig.add_subplot()
    decay_plot({f"{NAMES[t]} (rho {rho:.4f}; {_steps_label(r)})": (r.distances, rho)
                for t, (r, rho) in runs.items()}, ax=ax)
    ax.set_title("distance to the fixed point on the Poincare section\n"
                 f"({_contact_title(r.contact for r, _ in runs.values())})", fontsize=9)
    # the rho^k guide lines run on below the integration floor; keep the measured range in view
    # (a unilateral walk may end before its first section crossing: no distance at all)
    measured = [d for r, _ in runs.values() for d in r.distances if d > 0]
    if measured:
        ax.set_ylim(bottom=0.2 * min(measured))
    fig.tight_layout()
    save_figure(fig, distance)


def write_reference_figures(out: Path, replay_steps: int = 10, progress=None,
                            bilateral: bool = False) -> dict:
    """Write the reference figures and the short replay page from the packaged artifacts.

    Parameters
    ----------
    out : Path
        Output folder (created); the repository's copy is ``figures/``.
    replay_steps : int
        Steps of the xi* walk in the replay page (10 keep it under 1 MB).
    progress : None, bool or callable
        True prints a line per figure to stderr (and the rollouts show progress bars); a
        callable receives each line instead.
    bilateral : bool
        Walk with bilateral contacts (carry on past violations); by default unilateral (the
        first violation ends a walk).

    Returns
    -------
    dict
        ``files`` (name -> path written), ``rho_bmi`` (rho per BMI iteration of the packaged
        history), ``rho_predicted_bmi``, ``rho_xi_star``, ``rho_xi0`` (rho(A) at the packaged
        xi* and at xi0), ``steps``, ``status_xi_star``/``_xi0``, ``final_distance_xi_star``/
        ``_xi0``, ``rate_xi_star``/``_xi0``, ``violating_steps_xi_star``/``_xi0``,
        ``admissibility_xi_star``/``_xi0`` (the note in the figures), ``contact``
        (``"unilateral"`` or ``"bilateral"``), ``replay_steps``,
        ``replay_frames``, ``replay_bytes`` and ``seconds``.

    Raises
    ------
    ValueError
        If ``replay_steps`` is not between 1 and the validation's 100 steps.

    Examples
    --------
    Two 100-step walks and the figures (about 40 s):

    >>> from pathlib import Path
    >>> from walkbmi.viz import write_reference_figures
    >>> s = write_reference_figures(Path("figures"))             # doctest: +SKIP
    >>> s["rho_bmi"][-1] < 0.75 < s["rho_bmi"][0]                # doctest: +SKIP
    True

    The replay's length is checked before anything is computed:

    >>> import tempfile
    >>> try:
    ...     write_reference_figures(Path(tempfile.mkdtemp()), replay_steps=0)
    ... except ValueError as exc:
    ...     print(exc)
    replay_steps must be in 1..100, got 0
    """

    from walkbmi.bmi.iteration import BMIHistory
    from walkbmi.poincare.orbit import default_orbit_path, load_orbit
    from walkbmi.control.params import xi0
    from walkbmi.control.rollout import Rollout
    from walkbmi.control.xifile import default_bmi_history_path, default_xi_path, load_xi
    from walkbmi.gait.gaitfile import default_gait_path, load_gait
    from walkbmi.hybrid import HybridModel
    from walkbmi.hybrid.worldframe import world_configurations
    from walkbmi.model.numeric import BipedModel
    from walkbmi.poincare.variational import PoincareJacobian
    from walkbmi.validation import Perturbation, contact_model, validate
    from walkbmi.viz.figures import bmi_history_figure, gait_figure, model_figure
    from walkbmi.viz.replay import write_html

    if not 1 <= replay_steps <= N_STEPS:
        raise ValueError(f"replay_steps must be in 1..{N_STEPS}, got {replay_steps}")
    say = _report(progress)
    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {k: out / v for k, v in FILES.items()}
    summary: dict = {}

    model = BipedModel()
    say("model figure")
    model_figure(model.params, files["model"])
    say("gait figure")
    gait_figure(load_gait(default_gait_path(), model), files["gait"])
    say("BMI history figure")
    hist = BMIHistory.load(default_bmi_history_path())
    bmi_history_figure(hist, files["bmi"])
    summary["rho_bmi"] = [float(r) for r in hist.rho]
    summary["rho_predicted_bmi"] = [float(r) for r in hist.rho_predicted]

    say("orbit, xi*, rho(A)")
    orbit = load_orbit(default_orbit_path(), HybridModel(model))
    xi_star = load_xi(default_xi_path(), orbit)
    pj = PoincareJacobian.from_orbit(orbit)
    xis = {"xi_star": xi_star, "xi0": xi0()}
    rollout = Rollout(orbit.closed_loop)
    runs = {}
    for tag, xi in xis.items():
        rho = float(np.abs(np.linalg.eigvals(pj.jacobian(xi))).max())
        say(f"{N_STEPS} steps with {NAMES[tag]} (rho(A) = {rho:.4f})")
        res = validate(orbit, xi, N_STEPS, Perturbation(), rollout=rollout,
                       progress=progress is True, bilateral=bilateral)
        runs[tag] = (res, rho)
        summary.update({f"rho_{tag}": rho, f"status_{tag}": res.status,
                        f"steps_{tag}": res.steps, f"rate_{tag}": res.rate,
                        f"final_distance_{tag}": res.final_distance,
                        f"violating_steps_{tag}": sorted({v.step for v in res.violations}),
                        f"admissibility_{tag}": admissibility_note(res.violations,
                                                                   contact=res.contact)})
    summary.update(steps=N_STEPS, contact=contact_model(bilateral))
    say("Fig. 2 portraits and the Poincare distance decay")
    walk_figures(runs, {tag: files[f"portraits_{tag}"] for tag in runs}, files["distance"])
    runs = {tag: res for tag, (res, _) in runs.items()}
    say(f"replay page ({replay_steps} steps of the xi* walk)")
    star = runs["xi_star"]
    traj = star.trajectory
    k0 = traj.segments[0].step
    segments = [s for s in traj.segments if s.step - k0 < replay_steps]
    times, q_world = world_configurations(segments, fps=REPLAY_FPS, model=model)
    shown = segments[-1].step - k0  # a unilateral walk may end before replay_steps
    caption = (f"walkbmi: xi* from the perturbed start, steps 0-{shown} "
               f"(rho(A) = {summary['rho_xi_star']:.4f}); "
               f"{admissibility_note(star.violations, replay_steps, star.contact)}")
    write_html(files["replay"], model.params, times, q_world, caption=caption)
    summary.update(replay_steps=replay_steps, replay_frames=int(times.size),
                   replay_bytes=files["replay"].stat().st_size,
                   files={k: str(v) for k, v in files.items()},
                   seconds=time.perf_counter() - t_start)
    return summary
