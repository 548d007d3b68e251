"""The robustness study on Dask (walkbmi.robustness.distributed): the same rows as the serial
loop, resumable after an interruption, complete after a worker dies, each worker building the
study's context once, and clear errors for a wrong address or mismatched files.

One LocalCluster of 2 single-threaded worker processes is shared by the module (starting one
takes seconds); the command-line test starts its own, as a user's run does.
"""
import contextlib
import json
import multiprocessing
import os
import signal
import socket
import time

import pandas as pd
import pytest

from walkbmi.cli import main
from walkbmi.robustness import (ContextSpec, DaskMap, Executor, Study, StudyContext, StudyError,
                                choose_executor, read_rows, run_study, serial_map)
from walkbmi.robustness import distributed as dist

#: 2 amplitudes x 3 samples x 2 controllers = 12 walks of 2 steps (a fraction of a second each)
SMALL = dict(n=3, amplitudes=(0.005, 0.02), steps=2)


@pytest.fixture(scope="module")
def spec():
    return ContextSpec.describe(Study(**SMALL))


@pytest.fixture(scope="module")
def context(spec, orbit, rollout):
    """This process's context, from the same files as the workers' (the session's rollout)."""
    from walkbmi.control import default_xi_path, load_xi, xi0

    return StudyContext(orbit, {"xi_star": load_xi(default_xi_path(), orbit), "xi0": xi0()},
                        spec.study, rollout=rollout)


@pytest.fixture(scope="module")
def serial_rows(context, tmp_path_factory):
    rows, computed = run_study(context, tmp_path_factory.mktemp("serial") / "rows.parquet")
    assert computed == 12
    return rows


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster
    import logging

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=logging.ERROR) as cluster, \
            Client(cluster, set_as_default=False) as c:
        yield c


@pytest.fixture(scope="module")
def dask_map(spec, client):
    with DaskMap(spec, Executor("local", 2), client=client) as m:
        yield m


def _same_rows(a, b):
    """Equal rows, timing aside."""
    cols = [c for c in a.columns if c != "seconds"]
    pd.testing.assert_frame_equal(a[cols].reset_index(drop=True), b[cols].reset_index(drop=True))


def _every_sample_once(rows, study):
    keys = list(zip(rows["controller"], rows["amplitude"], rows["index"]))
    assert len(keys) == len(set(keys)) == len(study.samples())
    assert set(keys) == {s.key for s in study.samples()}


def test_dask_rows_equal_the_serial_rows(context, dask_map, serial_rows, client, spec,
                                         tmp_path):
    rows, computed = run_study(context, tmp_path / "rows.parquet", mapper=dask_map)
    assert computed == 12
    _same_rows(rows, serial_rows)
    # both workers ran samples, and each built the context once for all its tasks
    assert len(client.nthreads()) == 2
    builds = client.run(lambda: dict(dist.BUILDS))
    assert all(b == {spec.digest: 1} for b in builds.values()), builds


def test_an_interrupted_study_resumes_with_every_sample_once(context, dask_map, serial_rows,
                                                             tmp_path):
    path = tmp_path / "rows.parquet"
    k = 4

    def interrupted(context, samples, progress=False):
        with contextlib.closing(dask_map(context, samples, progress)) as rows:
            for i, row in enumerate(rows):
                if i == k:
                    raise KeyboardInterrupt  # Ctrl-C while the cluster still has tasks
                yield row

    with pytest.raises(KeyboardInterrupt):
        run_study(context, path, mapper=interrupted)
    partial = read_rows(path, context.fingerprint)
    assert len(partial) == k
    rows, computed = run_study(context, path, mapper=dask_map)
    assert computed == 12 - k
    _every_sample_once(rows, context.study)
    _same_rows(rows, serial_rows)
    kept = rows.merge(partial, on=["controller", "amplitude", "index"], suffixes=("", "_first"))
    assert len(kept) == k and (kept["seconds"] == kept["seconds_first"]).all()  # not redone


def test_a_study_survives_a_killed_worker(context, dask_map, serial_rows, client, tmp_path):
    pids = client.run(os.getpid)
    killed = []

    def killing(context, samples, progress=False):
        for row in dask_map(context, samples, progress):
            if not killed:  # after the first row: kill a worker that is running a task
                busy = [w for w, tasks in client.processing().items() if tasks] or list(pids)
                killed.append(busy[0])
                os.kill(pids[busy[0]], signal.SIGKILL)
            yield row

    rows, computed = run_study(context, tmp_path / "rows.parquet", mapper=killing)
    assert killed and computed == 12
    _every_sample_once(rows, context.study)
    _same_rows(rows, serial_rows)
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it, for the next tests
    assert pids[killed[0]] not in client.run(os.getpid).values()


def test_ctrl_c_closes_the_cluster_the_study_started(context, spec, tmp_path):
    """A map that starts its own LocalCluster closes it (worker processes gone) on Ctrl-C."""
    before = set(multiprocessing.active_children())
    path = tmp_path / "rows.parquet"
    with pytest.raises(KeyboardInterrupt):
        with DaskMap(spec, Executor("local", 1)) as own:
            def interrupted(context, samples, progress=False):
                with contextlib.closing(own(context, samples, progress)) as rows:
                    for row in rows:
                        assert set(multiprocessing.active_children()) - before  # it runs
                        raise KeyboardInterrupt
                        yield row

            run_study(context, path, mapper=interrupted)
    assert own.client is None and own._cluster is None
    assert not set(multiprocessing.active_children()) - before
    assert len(read_rows(path, context.fingerprint)) == 0


def test_no_scheduler_at_the_address_is_a_clear_error_within_seconds(spec):
    with socket.socket() as s:  # a port where nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    executor = choose_executor(scheduler=address)
    t0 = time.perf_counter()
    with pytest.raises(StudyError, match=f"no Dask scheduler answered at {address}"):
        with DaskMap(spec, executor):
            pass
    assert time.perf_counter() - t0 < 10


def test_a_scheduler_without_workers_is_a_clear_error(spec, monkeypatch):
    from distributed import LocalCluster

    monkeypatch.setattr(dist, "WORKERS_TIMEOUT_S", 1.0)
    with LocalCluster(n_workers=0, dashboard_address=":0", silence_logs=50) as bare:
        t0 = time.perf_counter()
        with pytest.raises(StudyError, match="has no workers"):
            with DaskMap(spec, choose_executor(scheduler=bare.scheduler_address)):
                pass
        assert time.perf_counter() - t0 < 10


@pytest.mark.parametrize("workers, scheduler, environ, expected", [
    (0, None, {"DASK_SCHEDULER_ADDRESS": "tcp://h:1"}, ("serial", 1, None)),
    (3, None, {"DASK_SCHEDULER_ADDRESS": "tcp://h:1"}, ("local", 3, None)),
    (None, None, {"DASK_SCHEDULER_ADDRESS": "tcp://h:1"}, ("scheduler", None, "tcp://h:1")),
    (None, "tls://h:2", {"DASK_SCHEDULER_ADDRESS": "tcp://h:1"}, ("scheduler", None, "tls://h:2")),
    (None, None, {}, ("local", dist.default_workers(), None)),
])
def test_the_executor_follows_the_options_then_the_environment(workers, scheduler, environ,
                                                               expected):
    e = choose_executor(workers, scheduler, environ)
    assert (e.kind, e.workers, e.address) == expected


@pytest.mark.parametrize("workers, scheduler, fragment", [
    (-1, None, "workers must be an integer >= 0"), (1.5, None, "workers must be"),
    (2, "tcp://h:1", "give one or the other"), (0, "tcp://h:1", "give one or the other"),
    (None, "h", "is not of the form"), (None, "tcp://h", "is not of the form"),
])
def test_bad_executor_options_are_refused(workers, scheduler, fragment):
    with pytest.raises(StudyError, match=fragment):
        choose_executor(workers, scheduler, environ={})


def test_a_worker_with_other_files_refuses_to_build(tmp_path):
    from walkbmi.control import default_xi_path

    xi = tmp_path / "xi.npz"
    xi.write_bytes(default_xi_path().read_bytes())
    spec = ContextSpec.describe(Study(n=1, steps=1), xi_file=xi)
    assert spec.xi_file == str(xi.resolve()) and spec.orbit_file is None
    xi.write_bytes(xi.read_bytes() + b"\0")  # another file at the same path
    with pytest.raises(StudyError, match="not the file the study was started with"):
        spec.build()
    xi.unlink()
    with pytest.raises(StudyError, match="not found"):
        spec.build()
    with pytest.raises(StudyError, match=f"xi file {xi} not found"):
        ContextSpec.describe(Study(n=1, steps=1), xi_file=xi)


def test_rows_of_another_context_are_refused(context, tmp_path):
    def other(context, samples, progress=False):
        for row in serial_map(context, samples[:1]):
            yield {**row, "fingerprint": "0" * 16}

    with pytest.raises(StudyError, match="did a worker build the study from other files"):
        run_study(context, tmp_path / "rows.parquet", mapper=other)


def test_cli_on_a_local_cluster_one_json_line_and_the_executor(capfd, tmp_path, serial_rows):
    argv = ["robustness", "--out", str(tmp_path), "--n", "3", "--amplitudes", "0.005,0.02",
            "--steps", "2", "--workers", "2", "--json"]
    before = set(multiprocessing.active_children())
    assert main(argv) == 0
    assert not set(multiprocessing.active_children()) - before  # its cluster is closed
    out, err = capfd.readouterr()  # the file descriptors: worker processes write there too
    lines = out.strip().splitlines()
    assert len(lines) == 1, out
    s = json.loads(lines[0])
    assert s["executor"]["kind"] == "local" and s["executor"]["workers"] == 2
    assert s["executor"]["address"].startswith("tcp://")
    assert s["computed_samples"] == 12 and "12/12" in err  # the progress bar, on stderr
    _same_rows(pd.read_parquet(s["rows_file"]), serial_rows)
    # the serial path resumes the same rows file: nothing left
    assert main([*argv[:-3], "--workers", "0", "--json"]) == 0
    again = json.loads(capfd.readouterr().out.strip().splitlines()[-1])
    assert again["executor"] == {"kind": "serial", "workers": 1, "address": None}
    assert again["computed_samples"] == 0 and again["success_xi0"] == s["success_xi0"]
