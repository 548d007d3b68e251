"""Benchmark of the robustness study on Dask against the serial loop, side by side in one run.

Run with ``python bench/bench_study.py`` (about a minute on 2 cores; ``--n N`` samples per
amplitude and controller, ``--steps S`` steps per walk, ``--workers W``). Uses the committed
orbit and xi*. The same study (the basin at 0.5 and 1 mrad, where most walks complete their 100
steps, so the tasks are as long as a real study's, about 1.5 s; unilateral contacts) runs

1. serially in this process (:func:`walkbmi.robustness.serial_map`), after one warm-up sample
   so that loading the compiled rollout is not counted;
2. on a ``LocalCluster`` of ``W`` single-threaded worker processes with the settings of the
   study's own (:data:`walkbmi.robustness.distributed.LOCAL_CLUSTER_CONFIG`;
   :class:`walkbmi.robustness.DaskMap`), after the worker plugin has built each worker's
   context and each worker has walked one warm-up sample (the cluster's start is not counted).

Both write the rows file after every sample, as ``walkbmi robustness`` does, and their rows are
checked equal (timing aside). Reported: the throughput ratio (serial wall time / Dask wall
time) and the scheduling overhead, ``W * wall / sum(task seconds) - 1`` (the time the workers
were not walking; the task seconds are the rows' own ``seconds``), and the CPU time of each
side: on a shared machine the other processes' load shows as fewer cores busy than workers
(``cpu_available``) and as longer tasks, not as more CPU per task; ``cpu_bound_speedup``,
``W * serial CPU / cluster CPU``, is the speedup that ``W`` free cores would allow.

Goals (issue 13): >= 1.8x the serial throughput with 2 workers on 2 cores; overhead <= 5 %.
The last stdout line is one JSON object.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import tempfile
import time
from pathlib import Path

import pandas as pd

from walkbmi.robustness import (ContextSpec, DaskMap, Executor, Study, context_for, run_sample,
                                run_study, serial_map)
from walkbmi.robustness.distributed import LOCAL_CLUSTER_CONFIG

GOAL_SPEEDUP = 1.8
GOAL_OVERHEAD = 0.05


def _warm(spec, sample):
    """On a worker: build (or reuse) the context and walk one sample (loads compiled code)."""
    run_sample(context_for(spec), sample)
    return os.getpid()


def main(n: int = 8, steps: int = 100, workers: int = 2) -> dict:
    import dask
    from distributed import Client, LocalCluster

    study = Study(n=n, amplitudes=(0.0005, 0.001), steps=steps)
    spec = ContextSpec.describe(study)
    warm_up = study.samples()[0]
    tmp = Path(tempfile.mkdtemp())
    load_before = os.getloadavg()[0]

    context = spec.build()
    run_sample(context, warm_up)
    t0, c0 = time.perf_counter(), time.process_time()
    serial, _ = run_study(context, tmp / "serial.parquet", mapper=serial_map)
    serial_wall, serial_cpu = time.perf_counter() - t0, time.process_time() - c0

    with dask.config.set(LOCAL_CLUSTER_CONFIG), \
            LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                         dashboard_address=":0", silence_logs=logging.ERROR) as cluster, \
            Client(cluster, set_as_default=False) as client, \
            DaskMap(spec, Executor("local", workers), client=client) as dask_map:
        dask_map._start(len(study.samples()))  # the plugin: every worker builds its context
        client.run(_warm, spec, warm_up)
        cpu0 = client.run(time.process_time)
        t0, c0 = time.perf_counter(), time.process_time()
        rows, _ = run_study(context, tmp / "dask.parquet", mapper=dask_map)
        dask_wall, client_cpu = time.perf_counter() - t0, time.process_time() - c0
        cpu1 = client.run(time.process_time)
        worker_cpu = sum(cpu1[w] - cpu0[w] for w in cpu1)

    cols = [c for c in rows.columns if c != "seconds"]
    pd.testing.assert_frame_equal(rows[cols], serial[cols])
    task_s = float(rows["seconds"].sum())
    out = {"samples": len(rows), "steps": steps, "workers": workers,
           "serial_wall_s": serial_wall, "serial_task_s": float(serial["seconds"].sum()),
           "dask_wall_s": dask_wall, "dask_task_s": task_s,
           "speedup": serial_wall / dask_wall,
           "overhead": workers * dask_wall / task_s - 1,
           "mean_task_s_serial": float(serial["seconds"].mean()),
           "mean_task_s_dask": float(rows["seconds"].mean()), "rows_equal": True,
           "serial_cpu_s": serial_cpu, "dask_worker_cpu_s": worker_cpu,
           "dask_client_cpu_s": client_cpu,
           "cpu_available": (worker_cpu + client_cpu) / dask_wall,
           "cpu_bound_speedup": workers * serial_cpu / (worker_cpu + client_cpu),
           "cores": os.cpu_count(), "load_average_1min": [load_before, os.getloadavg()[0]]}
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after (shared: "
          "other processes' load slows the cluster more than the serial run)")
    print(f"{len(rows)} samples of {steps} steps: serial {serial_wall:.2f} s, Dask "
          f"({workers} workers) {dask_wall:.2f} s: {out['speedup']:.2f}x (goal >= "
          f"{GOAL_SPEEDUP}x)")
    print(f"scheduling overhead {100 * out['overhead']:.1f} % of the task time (goal <= "
          f"{100 * GOAL_OVERHEAD:.0f} %); mean task {out['mean_task_s_serial']:.3f} s serial, "
          f"{out['mean_task_s_dask']:.3f} s on the cluster; rows equal")
    print(f"CPU: serial {serial_cpu:.2f} s; cluster {worker_cpu:.2f} s in the workers + "
          f"{client_cpu:.2f} s in this process (scheduler, client, rows file): "
          f"{out['cpu_available']:.2f} cores busy of {workers} + 1 processes; with {workers} "
          f"free cores the speedup would be at most {out['cpu_bound_speedup']:.2f}x")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=8)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    main(args.n, args.steps, args.workers)
