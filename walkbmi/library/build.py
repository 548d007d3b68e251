"""A library of stabilized gaits across speeds, made by continuation and run on Dask.

For each speed, in its own folder ``OUT/speed_0.80/`` (the pipeline's own stages and files,
so a speed's work resumes where it stopped):

1. the gait (:func:`walkbmi.stages.gait_stage`), warm-started from its neighbour in speed: two
   chains start at the speed nearest the default gait's and run up and down
   (:func:`walkbmi.library.speeds.continuation_chains`);
2. its invariant orbit, rho(A(xi0)) and a BMI design xi* (``orbit``, ``poincare``, ``bmi``
   stages; the library's rho target is 0.8);
3. its basin at one amplitude (the ``robustness`` stage's basin study, unilateral);
4. its kinematics against the normative data at that speed (:mod:`walkbmi.gait.normative`).

A speed whose gait cannot be made gets a row saying why (IPOPT's status and the worst
constraint group), and the continuation goes on from the last gait that was made. Each speed's
row is written to ``row.json`` in its folder when it is done; ``library.parquet``,
``library.json`` and ``figures/library.png`` gather them. The tasks are Dask futures (a gait
depends on its neighbour's, a design on its gait), on a local cluster or an existing scheduler
(:func:`walkbmi.robustness.choose_executor`), or one after the other in this process.
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

from walkbmi.bmi.settings import BMI_DEFAULTS
from walkbmi.control.virtual import GainSettings
from walkbmi.io import write_json
from walkbmi.library.speeds import LibraryError, continuation_plan, parse_speeds

LIBRARY_ROWS = "library.parquet"
LIBRARY_SUMMARY = "library.json"
LIBRARY_FIGURE = "figures/library.png"
SETTINGS_FILE = "library_settings.json"
ROW_FILE = "row.json"


#: The human-like gaits' output time constant (s). Their longer, faster-swinging steps leave
#: the default 0.2 s outputs unconverged at the impacts: rho(A(xi0)) 2.3-4.6 across the
#: library at 0.2 s (the orbits of 0.5 and 0.6 m/s not found), 0.53-1.65 at 0.05 s, where 10 of
#: 10 speeds end at rho <= 0.8 and every speed's basin at 1 mrad is 4-13 of 16 starts (at
#: 0.2 s: 0 of 16 but at 1.2 m/s; README).
HUMAN_LIKE_EPS = 0.05


@dataclass(frozen=True)
class LibrarySettings:
    """What each speed of a library does (the speeds themselves are the request).

    Parameters
    ----------
    human_like : bool
        Ask the gait NLP for the human-likeness targets
        (:func:`walkbmi.gait.human_like_options`); by default its plain options at the speed
        (integrated squared torque with the margins: a stiff-kneed, short-stepped walk). The
        human-like gaits' open-loop flows are far more unstable; their polish works on
        shooting legs and a finer mesh (:data:`walkbmi.gait.human.HUMAN_LIKE_INTERVALS`,
        README, Gait library).
    rho_target : float
        The BMI's target spectral radius.
    max_iterations : int
        Most BMI iterations.
    screen_n : int
        Walks of the BMI's admissibility screen (0: none).
    basin_amplitude : float
        Amplitude of the basin study's random starts (rad).
    basin_n : int
        Random starts per controller.
    basin_steps : int
        Steps of each basin walk.
    seed : int
        Seed of the basin's starts.
    normative : str, optional
        A normative data file (:func:`walkbmi.gait.load_normative`); default the packaged one.
    eps : float, optional
        Time constant (s) of every speed's output dynamics (the orbit stage's ``eps``,
        :class:`walkbmi.control.virtual.GainSettings`). Default :data:`HUMAN_LIKE_EPS` for
        human-like gaits, else ``GainSettings.eps`` (0.2 s). The orbits do not depend on it,
        but rho(A(xi0)) does, strongly on the human-like gaits: 6.08 at 0.2 s and 0.52 at
        0.05 s on the 0.7 m/s one (README, Gait library).

    Examples
    --------
    >>> from walkbmi.library import LibrarySettings
    >>> LibrarySettings().rho_target, LibrarySettings().basin_amplitude, LibrarySettings().eps
    (0.8, 0.001, 0.2)
    >>> LibrarySettings(human_like=True).eps, LibrarySettings(human_like=True, eps=0.2).eps
    (0.05, 0.2)
    """

    human_like: bool = False
    rho_target: float = 0.8
    max_iterations: int = BMI_DEFAULTS.max_iterations
    screen_n: int = 16
    basin_amplitude: float = 0.001
    basin_n: int = 16
    basin_steps: int = 50
    seed: int = 0
    normative: str | None = None
    eps: float | None = None

    def __post_init__(self):
        if self.eps is None:  # frozen: the resolved default is what the settings file records
            object.__setattr__(self, "eps", HUMAN_LIKE_EPS if self.human_like
                               else GainSettings.eps)
        if not 0 < self.rho_target:
            raise LibraryError(f"rho_target must be > 0, got {self.rho_target}")
        for name in ("max_iterations", "basin_n", "basin_steps"):
            if int(getattr(self, name)) < 1:
                raise LibraryError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.screen_n < 0 or self.seed < 0:
            raise LibraryError("screen_n and seed must be >= 0")
        if not self.basin_amplitude > 0:
            raise LibraryError(f"basin_amplitude must be > 0 rad, got {self.basin_amplitude}")
        try:
            GainSettings.with_eps(self.eps)  # the orbit stage's own check, before any work
        except ValueError as exc:
            raise LibraryError(str(exc)) from None
        if self.normative is not None:
            from walkbmi.gait import load_normative

            load_normative(self.normative)  # a bad file fails before any work


def speed_folder(out: Path, speed: float) -> Path:
    """The folder of one speed's work.

    Parameters
    ----------
    out : Path
        The library's folder.
    speed : float
        m/s.

    Returns
    -------
    Path

    Examples
    --------
    >>> from pathlib import Path
    >>> from walkbmi.library import speed_folder
    >>> speed_folder(Path("lib"), 0.8).as_posix()
    'lib/speed_0.80'
    """
    return Path(out) / f"speed_{speed:.2f}"


def _read(path: Path):
    return json.loads(path.read_text()) if path.exists() else None


def gait_task(out, speed: float, settings: dict, previous=None, data=None) -> dict:
    """Make (or find) the gait of one speed, warm-started from ``previous``'s gait.

    Parameters
    ----------
    out : str or Path
        The library's folder.
    speed : float
        m/s.
    settings : dict
        :class:`LibrarySettings` as a dict.
    previous : dict, optional
        The neighbour's :func:`gait_task` result (its ``next_guess`` is the warm start).
    data : str or Path, optional
        The model data file.

    Returns
    -------
    dict
        ``speed_mps``, ``status`` (``"ok"`` or ``"gait failed"``), ``error``, ``gait``
        (:func:`walkbmi.stages.gait_summary`, or None), ``warm_start`` (the gait file it
        started from, or None), ``next_guess`` (the gait file the next speed starts from),
        ``seconds``.

    Examples
    --------
    A speed the NLP's bounds cannot reach fails at once, and says why:

    >>> import tempfile
    >>> from walkbmi.library import LibrarySettings, gait_task
    >>> from dataclasses import asdict
    >>> result = gait_task(tempfile.mkdtemp(), 3.0, asdict(LibrarySettings(human_like=False)))
    >>> result["status"], result["error"][:40]
    ('gait failed', 'GaitSolveError: infeasible request: 3.0 ')
    """
    from walkbmi.gait import GaitOptions, human_like_options, load_gait, normative_at
    from walkbmi.stages import GAIT_FILE, gait_stage
    from walkbmi.registry import summary_file

    folder = speed_folder(out, speed)
    folder.mkdir(parents=True, exist_ok=True)
    guess_path = previous.get("next_guess") if previous else None
    done = _read(folder / summary_file("gait"))
    if done is not None and (folder / GAIT_FILE).exists():
        return {"speed_mps": speed, "status": "ok", "error": None, "gait": done,
                "warm_start": done.get("warm_start"), "next_guess": str(folder / GAIT_FILE),
                "seconds": done.get("total_seconds")}
    from walkbmi.stages import pipeline_errors

    t0 = time.perf_counter()
    norm = normative_at(speed, _normative(settings))
    if settings["human_like"]:
        options = human_like_options(speed, norm["step_length_m"])
    else:
        options = GaitOptions(speed=speed)
    guess = load_gait(guess_path) if guess_path else None
    try:
        summary = gait_stage(folder, data=data, progress=False, options=options, guess=guess)
    except pipeline_errors() as exc:
        return {"speed_mps": speed, "status": "gait failed",
                "error": f"{type(exc).__name__}: {exc}", "gait": None,
                "warm_start": guess_path, "next_guess": guess_path,
                "seconds": time.perf_counter() - t0}
    summary["warm_start"] = guess_path
    write_json(folder / summary_file("gait"), summary)
    return {"speed_mps": speed, "status": "ok", "error": None, "gait": summary,
            "warm_start": guess_path, "next_guess": str(folder / GAIT_FILE),
            "seconds": time.perf_counter() - t0}


def design_task(out, gait_result: dict, settings: dict, data=None) -> dict:
    """Orbit, rho(A(xi0)), BMI design, basin and kinematics of one speed's gait: its row.

    Each stage's files in the speed's folder are reused when present (resume).

    Parameters
    ----------
    out : str or Path
        The library's folder.
    gait_result : dict
        :func:`gait_task`'s result.
    settings : dict
        :class:`LibrarySettings` as a dict.
    data : str or Path, optional
        The model data file.

    Returns
    -------
    dict
        The speed's row (:data:`ROW_KEYS`), also written to ``row.json`` in its folder.

    Examples
    --------
    >>> import tempfile
    >>> from dataclasses import asdict
    >>> from walkbmi.library import LibrarySettings, design_task, gait_task
    >>> out, settings = tempfile.mkdtemp(), asdict(LibrarySettings(human_like=False))
    >>> row = design_task(out, gait_task(out, 3.0, settings), settings)
    >>> row["status"], row["rho_xi0"]
    ('gait failed', None)
    """
    from walkbmi.gait import HumanTargets, gait_kinematics, load_gait, normative_at
    from walkbmi.registry import summary_file
    from walkbmi.stages import (GAIT_FILE, JACOBIAN_FILE, ORBIT_FILE, XI_FILE, bmi_stage,
                                orbit_stage, pipeline_errors, poincare_stage, robustness_files,
                                robustness_stage)

    speed = gait_result["speed_mps"]
    folder = speed_folder(out, speed)
    row = {k: None for k in ROW_KEYS}
    warm = gait_result["warm_start"]
    row.update(speed_mps=speed, status=gait_result["status"], error=gait_result["error"],
               eps_s=settings["eps"],
               warm_start=Path(warm).parent.name if warm else None,
               gait_seconds=gait_result["seconds"])
    if gait_result["status"] != "ok":
        row["seconds"] = gait_result["seconds"]
        write_json(folder / ROW_FILE, row)
        return row
    t0 = time.perf_counter()
    eps = settings["eps"]
    steps = (("orbit", ORBIT_FILE, lambda: orbit_stage(folder, data=data, eps=eps)),
             ("poincare", JACOBIAN_FILE,
              lambda: poincare_stage(folder, data=data, finite_differences=False)),
             ("bmi", XI_FILE,
              lambda: bmi_stage(folder, data=data, rho_target=settings["rho_target"],
                                max_iterations=settings["max_iterations"],
                                screen_n=settings["screen_n"])))
    gait = load_gait(folder / GAIT_FILE)
    verified = gait.metadata["verification"]
    kin = gait_kinematics(gait)
    norm = normative_at(speed, _normative(settings))
    met = HumanTargets().check(kin, norm["step_length_m"])
    row.update(_kinematics_row(kin, norm, met), admissible=bool(verified["admissible"]),
               physically_admissible=bool(verified["physically_admissible"]),
               margin_violations=list(verified["violations"]))
    done = {}
    stage = "orbit"
    before = _read(folder / ROW_FILE) or {}  # a resumed stage keeps the seconds it took
    resumed = 0.0  # those seconds, so that design_seconds counts them too
    try:
        for stage, marker, run in steps:
            t = time.perf_counter()
            found = _read(folder / summary_file(stage))
            if found is not None and (folder / marker).exists():
                done[stage] = found
                row[f"{stage}_seconds"] = before.get(f"{stage}_seconds",
                                                     found.get(_SECONDS[stage]))
                resumed += row[f"{stage}_seconds"] or 0.0
            else:
                done[stage] = run()
                row[f"{stage}_seconds"] = time.perf_counter() - t
        stage = "basin"
        t = time.perf_counter()
        basin = robustness_stage(folder, data=data, n=settings["basin_n"],
                                 amplitudes=str(settings["basin_amplitude"]),
                                 seed=settings["seed"], n_steps=settings["basin_steps"],
                                 progress=False, workers=0)
        row["basin_seconds"] = (time.perf_counter() - t if basin["computed_samples"]
                                else before.get("basin_seconds"))
        if not basin["computed_samples"]:
            resumed += row["basin_seconds"] or 0.0
    except pipeline_errors() as exc:  # this speed stops here; the library goes on
        row.update(status=f"{stage} failed", error=f"{type(exc).__name__}: {exc}",
                   rho_xi0=(done.get("poincare") or {}).get("spectral_radius"))
        row["seconds"] = (gait_result["seconds"] or 0.0) + time.perf_counter() - t0
        write_json(folder / ROW_FILE, row)
        return row
    b = done["bmi"]
    row.update(
        rho_xi0=b["rho"][0], rho_xi_star=b["rho"][-1], bmi_iterations=b["iterations"],
        bmi_stopped=b["stopped"], stabilized=b["rho"][-1] <= settings["rho_target"],
        screen_rate=(b["admissible_rate"] or [None])[-1],
        basin_success=basin["success_xi_star"][0],
        basin_success_xi0=basin["success_xi0"][0],
        basin_amplitude_rad=settings["basin_amplitude"], basin_n=settings["basin_n"],
        basin_file=f"{folder.name}/{robustness_files('basin')[1]}")
    row["seconds"] = sum(row[f"{n}_seconds"] or 0.0
                         for n in ("gait", "orbit", "poincare", "bmi", "basin"))
    row["design_seconds"] = time.perf_counter() - t0 + resumed
    write_json(folder / ROW_FILE, row)
    return row


#: the key of a stage summary holding the seconds it took (for a stage found finished)
_SECONDS = {"orbit": "seconds", "poincare": "jacobian_seconds", "bmi": "bmi_seconds"}


def _normative(settings: dict):
    """The normative data of a library's settings (None: the packaged file)."""
    from walkbmi.gait import load_normative

    return load_normative(settings.get("normative"))


def _kinematics_row(kin: dict, norm: dict, met: dict) -> dict:
    """A row's kinematics, normative values and human-likeness targets."""
    return dict(
        period_s=kin["step_time_s"], step_length_m=kin["step_length_m"],
        normative_step_length_m=norm["step_length_m"],
        cadence_steps_per_min=kin["cadence_steps_per_min"],
        normative_cadence_steps_per_min=norm["cadence_steps_per_min"],
        peak_swing_knee_deg=kin["peak_swing_knee_deg"], stance_knee_deg=kin["stance_knee_deg"],
        hip_range_deg=kin["hip_range_deg"], ankle_range_deg=kin["ankle_range_deg"],
        trunk_roll_range_deg=kin["trunk_roll_range_deg"], trunk_pitch_deg=kin["trunk_pitch_deg"],
        trunk_pitch_range_deg=kin["trunk_pitch_range_deg"],
        human_targets_met=[k for k, v in met.items() if v and k != "all"],
        human_targets_missed=[k for k, v in met.items() if not v and k != "all"])


#: the keys of a library row (``walkbmi library --json``'s ``rows``)
ROW_KEYS = ("speed_mps", "status", "error", "rho_xi0", "rho_xi_star", "stabilized",
            "admissible", "physically_admissible", "margin_violations", "screen_rate",
            "bmi_iterations", "bmi_stopped",
            "basin_success", "basin_success_xi0", "basin_amplitude_rad", "basin_n",
            "peak_swing_knee_deg", "stance_knee_deg", "hip_range_deg", "ankle_range_deg",
            "trunk_roll_range_deg", "trunk_pitch_deg", "trunk_pitch_range_deg",
            "step_length_m", "normative_step_length_m", "period_s", "cadence_steps_per_min",
            "normative_cadence_steps_per_min", "human_targets_met", "human_targets_missed",
            "warm_start", "gait_seconds", "orbit_seconds", "poincare_seconds", "bmi_seconds",
            "basin_seconds", "design_seconds", "seconds", "basin_file", "eps_s")


def _check_settings(out: Path, settings: LibrarySettings) -> None:
    """Refuse a folder that holds a library of other settings (its rows would mix)."""
    path = out / SETTINGS_FILE
    mine = dataclasses.asdict(settings)
    found = _read(path)
    if found is not None:  # a setting added since the file was written has the value it had
        # then: eps, before it was a setting, was 0.2 s for either kind of gait
        found = {**dataclasses.asdict(LibrarySettings()), **found}
    if found is not None and found != mine:
        diff = sorted(k for k in set(found) | set(mine) if found.get(k) != mine.get(k))
        raise LibraryError(f"{out} holds a library made with other settings ({', '.join(diff)} "
                           "differ); give another --out or the same settings")
    write_json(path, mine)


def run_library(out, speeds, settings: LibrarySettings = LibrarySettings(), workers=None,
                scheduler=None, data=None, progress: bool = True, anchor: float | None = None):
    """Make the library: every speed's gait, design and basin; rows as a DataFrame.

    Parameters
    ----------
    out : str or Path
        The library's folder (resumes from what is there).
    speeds : str or sequence of float
        :func:`walkbmi.library.parse_speeds`'s input.
    settings : LibrarySettings
        What each speed does.
    workers : int, optional
        Worker processes of a local Dask cluster (default one per core; 0: this process, one
        speed after the other).
    scheduler : str, optional
        Address of an existing Dask scheduler.
    data : str or Path, optional
        The model data file.
    progress : bool
        A progress bar over the speeds.
    anchor : float, optional
        Where the continuation starts (default: :class:`walkbmi.gait.GaitOptions`'s speed).

    Returns
    -------
    pandas.DataFrame
        One row per speed (:data:`ROW_KEYS`), by speed.

    Raises
    ------
    LibraryError
        For malformed speeds or settings, or a folder of another library's settings.

    Examples
    --------
    >>> import tempfile
    >>> from walkbmi.library import LibrarySettings, run_library
    >>> plain = LibrarySettings(human_like=False)
    >>> table, executor = run_library(tempfile.mkdtemp(), "3.0", plain, workers=0,
    ...                               progress=False)
    >>> list(table["status"]), executor.kind
    (['gait failed'], 'serial')
    """
    import pandas as pd

    from walkbmi.gait import GaitOptions
    from walkbmi.robustness import choose_executor
    from walkbmi.stages import check_writable

    speeds = parse_speeds(speeds)
    executor = choose_executor(workers, scheduler)
    out = check_writable(Path(out))
    _check_settings(out, settings)
    plan = continuation_plan(speeds, GaitOptions().speed if anchor is None else anchor)
    cfg = dataclasses.asdict(settings)
    bar = _bar(len(speeds), progress)
    if executor.kind == "serial":
        gaits, rows = {}, []
        for v, start in plan:
            gaits[v] = gait_task(out, v, cfg, gaits.get(start), data)
            rows.append(design_task(out, gaits[v], cfg, data))
            bar.update(1)
    else:
        rows = _run_on_dask(out, plan, cfg, executor, data, bar)
    bar.close()
    table = pd.DataFrame(rows, columns=list(ROW_KEYS)).sort_values("speed_mps")
    return table.reset_index(drop=True), executor


def _bar(total, progress):
    import sys

    from tqdm import tqdm

    return tqdm(total=total, desc="walkbmi library", unit="speed", file=sys.stderr,
                disable=not progress)


def _run_on_dask(out, plan, cfg, executor, data, bar) -> list:
    """The continuation as Dask futures: each gait after its warm start, each design after
    its gait; the gaits first."""
    from distributed import as_completed

    from walkbmi.robustness.distributed import local_client, scheduler_client

    if executor.kind == "local":
        client, cluster = local_client(min(executor.workers, len(plan)))
    else:
        client, cluster = scheduler_client(executor.address), None
    try:
        gaits, designs = {}, []
        for v, start in plan:
            # every design waits for its gait, the next gait only for its warm start
            gaits[v] = client.submit(gait_task, str(out), v, cfg, gaits.get(start), data,
                                     key=f"gait-{v:.2f}-{time.time_ns()}", pure=False,
                                     priority=10)
            designs.append(client.submit(design_task, str(out), gaits[v], cfg, data,
                                         key=f"design-{v:.2f}-{time.time_ns()}", pure=False))
        rows = []
        for _, row in as_completed(designs, loop=client.loop, with_results=True):
            rows.append(row)
            bar.update(1)
        return rows
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
