"""The study as a map over independent samples, its rows streamed to Parquet.

:func:`run_sample` is one task: build the sample's start (:mod:`walkbmi.robustness.sampler`),
walk it with the compiled rollout (:meth:`walkbmi.control.rollout.Rollout.simulate`, the
simulator of :func:`walkbmi.validation.validate`, with its admissibility checks and the study's
contact model), measure the
section distances as validation does, and return one row (:func:`outcome`). It needs only the
sample and a :class:`StudyContext`, which is built once (per process, or per worker) and
holds no per-sample state.

:func:`run_study` maps :func:`run_sample` over the samples not yet in the rows file. The map
is a plain loop (:func:`serial_map`) or Dask tasks (:class:`walkbmi.robustness.DaskMap`, in
:mod:`walkbmi.robustness.distributed`); any callable with their signature can take its place
as long as it yields rows as samples finish.

Rows file: the whole table is rewritten after each finished sample, sorted by sample, through
:func:`walkbmi.io.atomic_write`. One file is always a complete, valid table (a killed run
leaves the last complete one; there is no part file to reconcile and no compaction step),
and rewriting a few thousand rows takes milliseconds against seconds per sample. Rows carry
the study's :meth:`~walkbmi.robustness.study.Study.fingerprint`; a rows file written with
other settings is refused, never reused.
"""
from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from walkbmi.io import atomic_write
from walkbmi.robustness.sampler import (perturbed_start, push_disturbance, sample_rng,
                                        terrain_disturbance)
from walkbmi.validation import orbit_start, walk_from
from walkbmi.robustness.study import CONVERGENCE_RATIO, Study, StudyError

#: the outcomes of a sample, in the order of the summary
OUTCOMES = ("success", "inadmissible", "fell", "missed guard", "not converged")
#: the columns of a row, in the order of the rows file
COLUMNS = ("fingerprint", "controller", "amplitude", "index", "seed", "steps", "outcome",
           "status", "end_reason", "steps_completed", "steps_survived", "failure",
           "failure_quantity", "failure_value", "failure_limit", "failure_step", "failure_reason",
           "initial_distance", "final_distance", "violations", "disturbance", "push_direction",
           "seconds")
_SORT = ["amplitude", "index", "controller"]


@dataclass
class StudyContext:
    """What every sample of one study needs, built once: orbit, rollout, start, controllers.

    Parameters
    ----------
    orbit : walkbmi.poincare.Orbit
        The orbit (closed loop, hybrid model, fixed point).
    xis : dict
        Controller tag (``"xi_star"``, ``"xi0"``) -> parameters, shape (275,).
    study : Study
        The settings.
    x_start : ndarray, shape (28,), optional
        The orbit's phase-1 start (default: :func:`walkbmi.validation.orbit_start`).
    rollout : walkbmi.control.rollout.Rollout, optional
        The compiled rollout to reuse (default: a new one with the study's ``h``).

    Examples
    --------
    >>> from walkbmi.control import xi0
    >>> from walkbmi.robustness import Study, StudyContext
    >>> context = StudyContext(orbit, {"xi_star": xi0(), "xi0": xi0()}, Study(n=1, steps=1))
    >>> context.x_start.shape, len(context.fingerprint)
    ((28,), 16)
    """

    orbit: object
    xis: dict
    study: Study
    x_start: np.ndarray = None
    rollout: object = field(default=None, repr=False)

    def __post_init__(self):
        from walkbmi.control.rollout import Rollout
        from walkbmi.control.xifile import orbit_fingerprint

        if self.x_start is None:
            self.x_start = orbit_start(self.orbit)
        if self.rollout is None:
            self.rollout = Rollout(self.orbit.closed_loop, h=self.study.h)
        self.fingerprint = self.study.fingerprint(self.xis["xi_star"],
                                                  orbit_fingerprint(self.orbit))

    def start(self, sample) -> np.ndarray:
        """The start of ``sample``: the same for both controllers (common random numbers).

        The basin study perturbs the orbit's start; the terrain and push studies start on it.

        Parameters
        ----------
        sample : Sample
            The sample.

        Returns
        -------
        ndarray, shape (28,)
            :func:`walkbmi.robustness.perturbed_start` with the sample's own generator.

        Examples
        --------
        >>> from walkbmi.control import xi0
        >>> from walkbmi.robustness import Sample, Study, StudyContext
        >>> context = StudyContext(orbit, {"xi_star": xi0(), "xi0": xi0()}, Study(n=1))
        >>> a, b = (context.start(Sample(c, 0.01, 0, 0)) for c in ("xi_star", "xi0"))
        >>> bool(np.array_equal(a, b))
        True
        """
        if self.study.kind != "basin":
            return self.x_start.copy()
        return perturbed_start(self.orbit.closed_loop.hybrid, self.x_start, sample.amplitude,
                               sample_rng(sample.seed, sample.amplitude, sample.index))

    def disturbance(self, sample):
        """The terrain or the push of ``sample`` (None for the basin study): the same for both
        controllers.

        Parameters
        ----------
        sample : Sample
            The sample.

        Returns
        -------
        walkbmi.hybrid.disturbance.Disturbance or None
            From the sample's own generator (:func:`walkbmi.robustness.sample_rng`).

        Examples
        --------
        >>> from walkbmi.control import xi0
        >>> from walkbmi.robustness import Sample, Study, StudyContext
        >>> context = StudyContext(orbit, {"xi_star": xi0(), "xi0": xi0()},
        ...                        Study(n=1, steps=4, kind="terrain"))
        >>> len(context.disturbance(Sample("xi0", 0.01, 0, 0)).tile_heights)
        4
        """
        rng = sample_rng(sample.seed, sample.amplitude, sample.index)
        if self.study.kind == "terrain":
            return terrain_disturbance(sample.amplitude, self.study.steps, rng)
        if self.study.kind == "push":
            return push_disturbance(sample.amplitude, self.study.steps, self.orbit.durations,
                                    rng)
        return None


_FALL_CAUSE = re.compile(r"^step \d+ phase (\d+): (.*) at t = [-+.\deE]+ s$")


def outcome(trajectory, distances, steps: int, converge: bool = True) -> dict:
    """Classify one walk: its outcome and its first failure.

    The first failure is the earliest in time: the first admissibility violation
    (``inadmissible``: with unilateral contacts it ended the walk, whose status is then
    ``"inadmissible"``; with bilateral contacts the walk carried on, so a later fall is not the
    cause), else the fall or the missed guard that ended the run, else a final section
    distance above ``CONVERGENCE_RATIO`` times the initial one (``not converged``; only when
    ``converge``: the terrain and push studies ask a walk to survive, not to return).

    Parameters
    ----------
    trajectory : walkbmi.hybrid.Trajectory
        The walk (status, reason, steps completed, violations).
    distances : sequence of float
        Section distances at each crossing of S_{1->2}.
    steps : int
        The steps the walk had to complete.
    converge : bool
        Whether a success must end near the orbit.

    Returns
    -------
    dict
        ``outcome``, ``status`` and ``end_reason`` (how and why the simulator's walk ended:
        a fall after a violation shows here), ``steps_completed``, ``steps_survived`` (steps
        completed before the first failure), ``failure`` (a label to count: the outcome and
        its cause), ``failure_quantity``, ``failure_value``, ``failure_limit``, ``failure_step``,
        ``failure_reason`` (empty and NaN on success), ``initial_distance``,
        ``final_distance``, ``violations`` (how many).

    Examples
    --------
    >>> from walkbmi.hybrid import Trajectory
    >>> from walkbmi.hybrid.admissibility import Violation
    >>> from walkbmi.robustness import outcome
    >>> walk = Trajectory(status="completed", steps_completed=3)
    >>> outcome(walk, [1e-2, 1e-3, 1e-5], steps=3)["outcome"]
    'success'
    >>> outcome(walk, [1e-2, 1e-3, 1e-3], steps=3)["failure_reason"]
    'final/initial distance 0.1 > 0.01'
    >>> walk.violations = [Violation(0.9, 2, 1, "min_normal_force_N", -3.0, 0.0)]
    >>> row = outcome(walk, [1e-2, 1e-3, 1e-5], steps=3)
    >>> row["outcome"], row["failure"], row["steps_survived"]
    ('inadmissible', 'inadmissible: min_normal_force_N', 1)

    A unilateral walk that the violation ended:

    >>> ended = Trajectory(status="inadmissible", steps_completed=1, violations=walk.violations,
    ...                    reason="step 1 phase 2: min_normal_force_N = -3 (limit 0) at t = "
    ...                           "0.9000 s, unilateral contact")
    >>> row = outcome(ended, [1e-2, 1e-3], steps=3)
    >>> row["outcome"], row["status"], row["failure_step"], row["failure_value"]
    ('inadmissible', 'inadmissible', 1, -3.0)
    """
    d = [float(v) for v in distances]
    row = {"status": trajectory.status, "end_reason": trajectory.reason,
           "steps_completed": int(trajectory.steps_completed),
           "steps_survived": int(steps), "failure": "", "failure_quantity": "",
           "failure_value": np.nan, "failure_limit": np.nan, "failure_step": -1,
           "failure_reason": "", "initial_distance": d[0] if d else np.nan,
           "final_distance": d[-1] if d else np.nan,
           "violations": len(trajectory.violations)}
    if trajectory.violations:
        first = min(trajectory.violations, key=lambda v: (v.t_first, v.step, v.phase))
        row.update(outcome="inadmissible", failure=f"inadmissible: {first.quantity}",
                   failure_quantity=first.quantity, failure_value=float(first.value),
                   failure_limit=float(first.limit), failure_step=int(first.step),
                   failure_reason=str(first), steps_survived=int(first.step))
    elif trajectory.status != "completed":
        match = _FALL_CAUSE.match(trajectory.reason)
        cause = f"phase {match[1]}: {match[2]}" if match else trajectory.reason
        row.update(outcome=trajectory.status, failure=f"{trajectory.status}: {cause}",
                   failure_quantity=trajectory.status, failure_step=int(trajectory.steps_completed),
                   failure_reason=trajectory.reason,
                   steps_survived=int(trajectory.steps_completed))
    else:
        ratio = d[-1] / d[0] if d and d[0] > 0 else np.inf
        if ratio <= CONVERGENCE_RATIO or not converge:
            row["outcome"] = "success"
        else:
            row.update(outcome="not converged", failure="not converged",
                       failure_quantity="final/initial distance", failure_value=float(ratio),
                       failure_limit=CONVERGENCE_RATIO, failure_step=int(steps) - 1,
                       failure_reason=f"final/initial distance {ratio:.3g} > "
                                      f"{CONVERGENCE_RATIO:g}")
    return row


def lost_robot_errors() -> tuple:
    """The errors that mean the controller has lost the robot, counted as a fall.

    Far from the orbit the decoupling matrix of the virtual constraints or the contact
    constraint matrix can become singular.

    Returns
    -------
    tuple of exception types
        For an ``except`` clause.

    Examples
    --------
    >>> from walkbmi.robustness.runner import lost_robot_errors
    >>> [e.__name__ for e in lost_robot_errors()]
    ['SingularDecouplingError', 'SingularConstraintError', 'LinAlgError']
    """
    from walkbmi.control.virtual import SingularDecouplingError
    from walkbmi.hybrid.domains import SingularConstraintError

    return SingularDecouplingError, SingularConstraintError, np.linalg.LinAlgError


def run_sample(context: StudyContext, sample) -> dict:
    """One task: walk ``sample`` and return its row (a pure function of its arguments).

    Parameters
    ----------
    context : StudyContext
        The study's shared objects.
    sample : Sample
        Which controller, amplitude and index.

    Returns
    -------
    dict
        The row: ``fingerprint``, the sample's fields, ``steps``, :func:`outcome`'s fields and
        ``seconds`` (:data:`COLUMNS`).

    Examples
    --------
    >>> from walkbmi.control import xi0
    >>> from walkbmi.robustness import Sample, Study, StudyContext, run_sample
    >>> study = Study(n=1, steps=1, bilateral=True)
    >>> context = StudyContext(orbit, {"xi_star": xi0(), "xi0": xi0()}, study)
    >>> row = run_sample(context, Sample("xi0", 0.01, 0, seed=0))
    >>> row["steps_completed"], row["outcome"] in ("inadmissible", "not converged")
    (1, True)
    """
    from walkbmi.hybrid.cycle import Trajectory
    t0 = time.perf_counter()
    x0 = context.start(sample)
    disturbance = context.disturbance(sample)
    distances = []
    try:
        traj, distances = walk_from(context.orbit, context.rollout, x0,
                                    context.xis[sample.controller], context.study.steps,
                                    bilateral=context.study.bilateral, disturbance=disturbance)
    except lost_robot_errors() as exc:
        traj = Trajectory(status="fell", steps_completed=0,
                          reason=f"{type(exc).__name__}: {exc}")
    row = {"fingerprint": context.fingerprint, "controller": sample.controller,
           "amplitude": float(sample.amplitude), "index": int(sample.index),
           "seed": int(sample.seed), "steps": int(context.study.steps),
           **outcome(traj, distances, context.study.steps, context.study.converge),
           "disturbance": "" if disturbance is None else disturbance.describe(),
           "push_direction": disturbance.pushes[0].direction
           if disturbance is not None and disturbance.pushes else "",
           "seconds": time.perf_counter() - t0}
    return {k: row[k] for k in COLUMNS}


def progress_bar(total: int, enabled: bool):
    """A tqdm bar over ``total`` finished samples on stderr, or None when not ``enabled``.

    Parameters
    ----------
    total : int
        The samples to run.
    enabled : bool
        Whether to show one.

    Returns
    -------
    tqdm.tqdm or None
        The bar (the caller closes it); advance it with :func:`advance_bar`.

    Examples
    --------
    >>> from walkbmi.robustness.runner import progress_bar
    >>> print(progress_bar(3, enabled=False))
    None
    """
    if not enabled:
        return None
    import sys

    from tqdm import tqdm

    return tqdm(total=total, desc="robustness", unit="sample", file=sys.stderr)


def advance_bar(bar, sample, row: dict) -> None:
    """Count one finished sample on ``bar`` (None: nothing), showing its amplitude and outcome.

    Parameters
    ----------
    bar : tqdm.tqdm or None
        From :func:`progress_bar`.
    sample : Sample
        The sample that finished.
    row : dict
        Its row.

    Examples
    --------
    >>> from walkbmi.robustness import Sample
    >>> from walkbmi.robustness.runner import advance_bar
    >>> advance_bar(None, Sample("xi0", 0.01, 0, 0), {"outcome": "success"})
    """
    if bar is not None:
        bar.set_postfix(amplitude=sample.amplitude, last=row["outcome"])
        bar.update(1)


def serial_map(context: StudyContext, samples, progress: bool = False):
    """Run the samples one after the other in this process, yielding each row when done.

    Parameters
    ----------
    context : StudyContext
        The study's shared objects.
    samples : sequence of Sample
        The samples to run.
    progress : bool
        Show a tqdm bar over the samples (on stderr).

    Yields
    ------
    dict
        The row of each sample (:func:`run_sample`), in the order of ``samples``.

    Examples
    --------
    >>> from walkbmi.control import xi0
    >>> from walkbmi.robustness import Sample, Study, StudyContext, serial_map
    >>> context = StudyContext(orbit, {"xi_star": xi0(), "xi0": xi0()}, Study(n=1, steps=1))
    >>> [row["controller"] for row in serial_map(context, [Sample("xi0", 0.01, 0, 0)])]
    ['xi0']
    """
    bar = progress_bar(len(samples), progress)
    try:
        for sample in samples:
            row = run_sample(context, sample)
            advance_bar(bar, sample, row)
            yield row
    finally:
        if bar is not None:
            bar.close()


def read_rows(path, fingerprint: str | None = None):
    """The rows file as a DataFrame (empty if there is none), checked against ``fingerprint``.

    Parameters
    ----------
    path : str or Path
        The Parquet rows file.
    fingerprint : str, optional
        The study's fingerprint; rows with another one are refused.

    Returns
    -------
    pandas.DataFrame
        The rows (:data:`COLUMNS`).

    Raises
    ------
    StudyError
        If the file holds rows of another study (other seed, steps, xi*, orbit, contact
        model, ...).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.robustness import read_rows
    >>> len(read_rows(Path(tempfile.mkdtemp()) / "robustness.parquet"))
    0
    """
    import pandas as pd

    path = Path(path)
    if not path.exists():
        return pd.DataFrame({c: [] for c in COLUMNS})
    rows = pd.read_parquet(path)
    if fingerprint is not None and len(rows) and set(rows["fingerprint"]) != {fingerprint}:
        old = rows.iloc[0]
        raise StudyError(
            f"{path} holds rows of another study (fingerprint {old['fingerprint']}: seed "
            f"{old['seed']}, steps {old['steps']}; this run is {fingerprint}): the seed, steps, "
            "xi*, orbit, integrator, contact model (--bilateral) or rows format differ; use "
            "another --out or remove it")
    return rows


def write_rows(path, rows):
    """Write the rows (a DataFrame or a list of dicts) to ``path`` atomically, sorted by sample.

    Parameters
    ----------
    path : str or Path
        The Parquet file.
    rows : pandas.DataFrame or list of dict
        The rows (:data:`COLUMNS`).

    Returns
    -------
    pandas.DataFrame
        The table written.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.robustness import read_rows, write_rows
    >>> from walkbmi.robustness.runner import COLUMNS
    >>> path = Path(tempfile.mkdtemp()) / "robustness.parquet"
    >>> row = {c: 0 for c in COLUMNS} | {"fingerprint": "f", "controller": "xi0"}
    >>> len(write_rows(path, [row])), read_rows(path, "f")["controller"].tolist()
    (1, ['xi0'])
    """
    import pandas as pd

    table = pd.DataFrame(rows, columns=list(COLUMNS)) if not isinstance(rows, pd.DataFrame) \
        else rows[list(COLUMNS)]
    table = table.sort_values(_SORT, kind="stable").reset_index(drop=True)
    with atomic_write(path, "wb") as f:
        table.to_parquet(f, index=False)
    return table


def run_study(context: StudyContext, rows_path, progress: bool = False,
              max_samples: int | None = None, mapper=serial_map):
    """Run the study's samples not yet in ``rows_path``, writing the table after each one.

    Parameters
    ----------
    context : StudyContext
        The study (``context.study``) and its shared objects.
    rows_path : str or Path
        The Parquet rows file: finished samples found there (same fingerprint) are skipped.
    progress : bool
        Show a progress bar over the samples.
    max_samples : int, optional
        Stop after this many new samples (as if the run were killed there).
    mapper : callable
        ``mapper(context, samples, progress=...)`` yielding a row per finished sample, in any
        order: :func:`serial_map`, or a :class:`walkbmi.robustness.DaskMap`.

    Returns
    -------
    tuple
        ``(rows, computed)``: the table (pandas.DataFrame, every row in the file) and how many
        samples this call ran.

    Raises
    ------
    StudyError
        If the rows file holds another study's rows (:func:`read_rows`), or a row comes back
        with another fingerprint or for a sample that was not asked for (a worker that built
        another context), or twice.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from walkbmi.control import xi0
    >>> from walkbmi.robustness import Study, StudyContext, run_study
    >>> study = Study(n=1, amplitudes=(0.01,), steps=1)
    >>> context = StudyContext(orbit, {"xi_star": xi0(), "xi0": xi0()}, study)
    >>> path = Path(tempfile.mkdtemp()) / "robustness.parquet"
    >>> rows, computed = run_study(context, path)
    >>> len(rows), computed, run_study(context, path)[1]     # the second run resumes
    (2, 2, 0)
    """
    rows = read_rows(rows_path, context.fingerprint)
    done = set(zip(rows["controller"], rows["amplitude"], rows["index"]))
    pending = [s for s in context.study.samples() if s.key not in done]
    if max_samples is not None:
        pending = pending[:max_samples]
    table = rows.to_dict("records")
    computed = 0
    expected = {s.key for s in pending}
    for row in mapper(context, pending, progress=progress):
        key = (row["controller"], row["amplitude"], row["index"])
        if row["fingerprint"] != context.fingerprint or key not in expected:
            raise StudyError(f"a row for {key} with fingerprint {row['fingerprint']} is not one "
                             f"this study ({context.fingerprint}) asked for, or came twice: "
                             "did a worker build the study from other files?")
        expected.discard(key)
        table.append(row)
        computed += 1
        rows = write_rows(rows_path, table)
    return rows, computed
