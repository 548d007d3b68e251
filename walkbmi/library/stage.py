"""``walkbmi library``: the gait library as a command-line stage (rows, summary, figure)."""
from __future__ import annotations

import time
from pathlib import Path

from walkbmi.io import atomic_write, write_json
from walkbmi.library.build import (LIBRARY_FIGURE, LIBRARY_ROWS, LIBRARY_SUMMARY,
                                   LibrarySettings, run_library)
from walkbmi.registry import Option, Stage


def library_stage(out: Path, data=None, speeds: str = "0.5:1.4:0.1", human_like: bool = False,
                  rho_target: float = LibrarySettings.rho_target,
                  max_iterations: int = LibrarySettings.max_iterations,
                  screen_n: int = LibrarySettings.screen_n,
                  basin_amplitude: float = LibrarySettings.basin_amplitude,
                  basin_n: int = LibrarySettings.basin_n,
                  basin_steps: int = LibrarySettings.basin_steps,
                  seed: int = LibrarySettings.seed,
                  normative=None, eps: float | None = None,
                  workers: int | None = None, scheduler: str | None = None,
                  progress: bool = True) -> dict:
    """Make the gait library in ``out`` (resumable) and write its rows, summary and figure.

    Writes ``library.parquet`` (one row per speed), ``library.json`` (this summary) and
    ``figures/library.png``; each speed's own files are in ``out/speed_<v>/``
    (:mod:`walkbmi.library.build`).

    Parameters
    ----------
    out : Path
        The library's folder.
    data : str or Path, optional
        The model data file.
    speeds : str
        ``START:STOP:STEP`` (m/s, both ends included) or a list ``0.6,0.8``.
    human_like : bool
        Ask the gait NLP for the human-likeness targets (:class:`walkbmi.gait.HumanTargets`);
        by default the NLP's plain options.
    rho_target, max_iterations, screen_n : float, int, int
        The BMI's target, iteration limit and admissibility screen.
    basin_amplitude, basin_n, basin_steps : float, int, int
        The basin study at one amplitude (rad), its starts per controller and steps per walk.
    seed : int
        Seed of the basin's starts.
    normative : str or Path, optional
        A normative data file (:func:`walkbmi.gait.load_normative`; default the packaged one).
    eps : float, optional
        Time constant (s) of the output dynamics of every speed's controllers (default 0.05 s
        for human-like gaits, else 0.2 s; :class:`walkbmi.library.LibrarySettings`).
    workers : int, optional
        Worker processes of the local Dask cluster (default one per core; 0: serial here).
    scheduler : str, optional
        Address of an existing Dask scheduler.
    progress : bool
        A progress bar over the speeds.

    Returns
    -------
    dict
        ``speeds``, ``settings``, ``executor``, ``seconds``, ``made`` (speeds with a gait),
        ``stabilized`` (of those, with rho(xi*) <= the target), ``admissible``,
        ``least_stable_speed_mps`` (largest rho(xi0)), ``rows_file``, ``figure`` (both
        relative to ``out``, as the rows' ``warm_start`` and ``basin_file`` are) and ``rows``
        (one dict per speed, :data:`walkbmi.library.ROW_KEYS`; last, as the issue asks).

    Raises
    ------
    walkbmi.library.LibraryError
        For malformed speeds or settings, or a folder of another library.

    Examples
    --------
    The default library takes tens of minutes (``walkbmi library``):

    >>> from pathlib import Path
    >>> from walkbmi.library import library_stage
    >>> summary = library_stage(Path("library"))                          # doctest: +SKIP
    >>> library_stage(Path("library"), speeds="1.4:0.5:0.1")
    Traceback (most recent call last):
    ...
    walkbmi.library.speeds.LibraryError: speeds '1.4:0.5:0.1': STOP 0.5 is below START 1.4
    """
    from walkbmi.library.speeds import parse_speeds
    from walkbmi.viz.library import library_figure

    parse_speeds(speeds)  # malformed requests fail before any folder is made
    settings = LibrarySettings(human_like=human_like, rho_target=rho_target,
                               max_iterations=max_iterations, screen_n=screen_n,
                               basin_amplitude=basin_amplitude, basin_n=basin_n,
                               basin_steps=basin_steps, seed=seed,
                               normative=None if normative is None else str(normative),
                               eps=eps)
    t0 = time.perf_counter()
    table, executor = run_library(out, speeds, settings, workers=workers, scheduler=scheduler,
                                  data=data, progress=progress)
    out = Path(out)
    with atomic_write(out / LIBRARY_ROWS) as f:
        table.to_parquet(f, index=False)
    library_figure(table, out / LIBRARY_FIGURE, rho_target=rho_target)
    ok = table[table["status"] == "ok"]
    rows = [{k: (None if _missing(v) else v) for k, v in r.items()}
            for r in table.to_dict(orient="records")]
    summary = {"speeds": [float(v) for v in table["speed_mps"]],
               "settings": settings.__dict__, "executor": executor.summary(),
               "seconds": time.perf_counter() - t0, "made": int(len(ok)),
               "stabilized": int(ok["stabilized"].astype(bool).sum()),
               "admissible": int(ok["admissible"].astype(bool).sum()),
               "least_stable_speed_mps": (float(ok.loc[ok["rho_xi0"].idxmax(), "speed_mps"])
                                          if len(ok) else None),
               "rows_file": LIBRARY_ROWS, "figure": LIBRARY_FIGURE, "rows": rows}
    write_json(out / LIBRARY_SUMMARY, summary)
    return summary


def _missing(value) -> bool:
    """None, or pandas' NaN for a value a row does not have."""
    return value is None or (isinstance(value, float) and value != value)


def _speeds_option():
    return Option("--speeds", "speeds", "speeds START:STOP:STEP (m/s, both ends included) or "
                  "a list v1,v2 (default %(default)s)", type=str)


#: the ``walkbmi library`` subcommand (declared here: it runs the pipeline's stages per speed)
LIBRARY_STAGE = Stage(
    "library", "gaits across speeds by continuation: gait, orbit, rho(xi0), BMI xi*, basin, "
    "kinematics vs normative data (Dask; resumable)", library_stage,
    outputs=(LIBRARY_SUMMARY, LIBRARY_ROWS, LIBRARY_FIGURE), in_design=False,
    default_out=Path("library"),
    options=(_speeds_option(),
             Option("--human-like", "human_like", "ask the gait NLP for the human-likeness "
                    "targets (swing knee >= 40 deg, trunk roll range <= 5 deg, |pitch| <= 6 "
                    "deg, step length within 15 %% of the normative; default: the NLP's plain "
                    "options)", action="store_true"),
             Option("--rho-target", "rho_target", "the BMI's target (default %(default)s)",
                    type=float),
             Option("--max-iterations", "max_iterations", "most BMI iterations (default "
                    "%(default)s)", type=int),
             Option("--screen", "screen_n", "walks of the BMI's admissibility screen (default "
                    "%(default)s)", type=int),
             Option("--basin-amplitude", "basin_amplitude", "amplitude of the basin's random "
                    "starts, rad (default %(default)s)", type=float),
             Option("--basin-n", "basin_n", "random starts per controller (default "
                    "%(default)s)", type=int),
             Option("--basin-steps", "basin_steps", "steps of each basin walk (default "
                    "%(default)s)", type=int),
             Option("--seed", "seed", "seed of the basin's starts (default %(default)s)",
                    type=int),
             Option("--normative", "normative", "normative walking data file (JSON, "
                    "walkbmi.gait.load_normative; default: the packaged one)", type=Path),
             Option("--eps", "eps", "time constant of every speed's output dynamics, s "
                    "(default: 0.05 with --human-like, whose gaits are far more stable with "
                    "it, else 0.2)", type=float),
             Option("--workers", "workers", "worker processes of the local Dask cluster "
                    "(default: one per core; 0 = serial, in this process)", type=int),
             Option("--scheduler", "scheduler", "address of an existing Dask scheduler",
                    type=str)))
