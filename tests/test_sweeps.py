"""Sweeps on Dask: stable task ids, the resumable store, serial vs Dask exact equality, and
resuming a study killed midway in a subprocess."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import xarray as xr
from trade_helpers import write_tiny_study

from lunanav.results.datasets import read_netcdf
from lunanav.studies.store import TaskStore
from lunanav.studies.sweeps import run_tasks
from lunanav.studies.task import SweepError, make_task, task_id
from lunanav.studies.trade.load import load_study
from lunanav.studies.trade.run import run_study
from lunanav.studies.trade.tasks import geometry_task, study_tasks

ROOT = Path(__file__).resolve().parents[1]


def _dataset_task(spec: dict) -> xr.Dataset:
    return xr.Dataset({"x": ("i", list(range(spec["n"])))}, attrs={"kind": "test"})


def test_task_ids_are_stable_hashes_of_function_and_spec():
    a = make_task(dict, {"b": [1, 2.5], "a": {"y": 1, "x": "s"}})
    b = make_task(dict, {"a": {"x": "s", "y": 1}, "b": [1, 2.5]})  # other key order
    assert a.id == b.id == task_id("builtins:dict", {"a": {"x": "s", "y": 1}, "b": [1, 2.5]})
    assert make_task(dict, {"b": [1, 2.5000000000000004], "a": {"y": 1, "x": "s"}}).id != a.id
    assert make_task(geometry_task, a.spec).id != a.id  # the function is part of the id
    with pytest.raises(SweepError, match="module-level"):
        make_task(lambda spec: spec, {})


def test_dict_results_round_trip_and_are_not_recomputed(tmp_path):
    tasks = [make_task(dict, {"k": k, "x": 0.1 * k, "nan": float("nan")}) for k in range(4)]
    rep = run_tasks(tasks, tmp_path, scheduler="serial")
    assert sorted(rep.computed) == sorted(t.id for t in tasks) and rep.reused == []
    again = run_tasks(tasks, tmp_path, scheduler="serial")
    assert again.computed == [] and sorted(again.reused) == sorted(t.id for t in tasks)
    for t in tasks:
        got = again.result(t)
        assert got["x"] == t.spec["x"] and got["k"] == t.spec["k"] and got["nan"] != got["nan"]
    store = TaskStore(tmp_path)
    assert set(store.computation_counts().values()) == {1}
    runs = store.read_manifest()["runs"]
    assert ([(r["computed"], r["reused"], r["finished"]) for r in runs]
            == [(4, 0, True), (0, 4, True)])
    fresh = run_tasks(tasks, tmp_path, scheduler="serial", resume=False)
    assert len(fresh.computed) == 4
    assert set(store.computation_counts().values()) == {2}


def test_a_result_whose_log_line_was_lost_still_counts_once(tmp_path):
    """A kill between moving a result into place and appending its log line: the stamp in the
    file still records the computation, the rerun reuses it, and nothing counts twice."""
    ds_task = make_task(_dataset_task, {"n": 3})
    dict_task = make_task(dict, {"k": 1})
    run_tasks([ds_task, dict_task], tmp_path, scheduler="serial")
    store = TaskStore(tmp_path)
    lines = store.log_path.read_text(encoding="utf-8").splitlines()
    assert len(lines) == 2
    store.log_path.write_text("", encoding="utf-8")  # both log lines lost
    assert store.computation_counts() == {ds_task.id: 1, dict_task.id: 1}
    again = run_tasks([ds_task, dict_task], tmp_path, scheduler="serial")
    assert again.computed == [] and store.computation_counts() == {ds_task.id: 1,
                                                                   dict_task.id: 1}
    store.log_path.write_text(lines[0] + "\n", encoding="utf-8")  # one line back: same id
    assert store.computation_counts() == {ds_task.id: 1, dict_task.id: 1}
    got = again.result(ds_task)
    assert "lunanav_computation" not in got.attrs and got.attrs["kind"] == "test"
    assert again.result(dict_task) == {"k": 1}


def test_a_failing_task_keeps_the_others_and_says_which(tmp_path):
    good = make_task(dict, {"ok": 1})
    bad = make_task(geometry_task, {"scenario": {"scenario": {}}}, "geometry broken")
    with pytest.raises(SweepError, match="1 of 2 task.*geometry broken.*rerun to resume"):
        run_tasks([good, bad], tmp_path, scheduler="serial")
    store = TaskStore(tmp_path)
    assert store.has(good.id) and not store.has(bad.id)
    assert [e["status"] for e in store.log_entries() if e["id"] == bad.id] == ["failed"]


def _identical_stores(a: TaskStore, b: TaskStore, ids) -> None:
    for tid in ids:
        xr.testing.assert_identical(a.load(tid), b.load(tid))
        assert a.path(tid).suffix == ".nc"


def test_dask_equals_serial_exactly_and_resumes_a_partial_store(tmp_path):
    """The same study serially and on a 2-worker local Dask cluster that resumes a store
    already holding some tasks: every stored dataset identical, nothing recomputed."""
    study = load_study(write_tiny_study(tmp_path, lander=False))
    tasks = study_tasks(study).all()
    assert len(tasks) == 2 * (1 + 2 * 2)  # architectures x (geometry + 2 SISE x 2 windows)
    serial = run_tasks(tasks, tmp_path / "serial", scheduler="serial")
    part = run_tasks(tasks[:3], tmp_path / "dask", scheduler="serial")
    assert len(part.computed) == 3
    dask = run_tasks(tasks, tmp_path / "dask", scheduler="local", n_workers=2)
    assert sorted(dask.reused) == sorted(t.id for t in tasks[:3])
    assert sorted(dask.computed) == sorted(t.id for t in tasks[3:])
    store = TaskStore(tmp_path / "dask")
    assert set(store.computation_counts().values()) == {1}
    assert {e["worker"] for e in store.log_entries() if e["run"] == 1} <= {"0", "1"}
    _identical_stores(serial.store, store, [t.id for t in tasks])
    assert store.read_manifest()["runs"][-1]["scheduler"] == "local"


def _mtimes(folder: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in folder.iterdir() if p.suffix == ".nc"}


def test_killed_study_resumes_without_recomputing(tmp_path):
    """`lunanav trade` in a subprocess is killed (SIGKILL) once k task files exist; the rerun
    (here in-process, same folder) keeps those files untouched, computes only the rest, and
    ends equal to an uninterrupted run."""
    orbit = tuple(float(v) for v in range(1, 10))
    path = write_tiny_study(tmp_path, orbit_m=orbit, architectures=("walker-24",),
                            filter_step_s=1.0, lander=False)
    study = load_study(path)
    n_tasks = len(study_tasks(study).all())
    assert n_tasks == 1 + 2 * len(orbit)
    out = tmp_path / "killed"
    tasks_dir = out / "store" / "tasks"
    cmd = [sys.executable, "-m", "lunanav.cli.trade", str(path), "-o", str(out),
           "--scheduler", "serial", "--no-plots", "--no-progress"]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    log = open(tmp_path / "killed.log", "wb")  # noqa: SIM115 - closed below
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    k = 4
    deadline = time.monotonic() + 120.0
    try:
        while time.monotonic() < deadline:
            done = [p for p in tasks_dir.glob("*.nc")] if tasks_dir.is_dir() else []
            if len(done) >= k or proc.poll() is not None:
                break
            time.sleep(0.005)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
        log.close()
    assert proc.returncode == -signal.SIGKILL, (tmp_path / "killed.log").read_text()[-2000:]
    before = _mtimes(tasks_dir)
    assert k <= len(before) < n_tasks, f"kill landed after {len(before)} of {n_tasks} tasks"
    print(f"killed after {len(before)} of {n_tasks} tasks")
    manifest = json.loads((out / "store" / "manifest.json").read_text())
    assert manifest["runs"][0]["finished"] is False  # killed: the run never closed

    run_study(load_study(path), out, scheduler="serial", plots=False)  # the rerun, resuming
    after = _mtimes(tasks_dir)
    assert len(after) == n_tasks
    assert {n: after[n] for n in before} == before  # completed tasks were not rewritten
    store = TaskStore(out / "store")
    counts = store.computation_counts()
    assert len(counts) == n_tasks and set(counts.values()) == {1}
    runs = store.read_manifest()["runs"]
    assert runs[-1]["reused"] == len(before) and runs[-1]["computed"] == n_tasks - len(before)
    assert not list(tasks_dir.glob(".*.tmp"))

    whole = run_study(study, tmp_path / "whole", scheduler="serial", plots=False, report=False)
    xr.testing.assert_identical(read_netcdf(out / "summary.nc"), whole.summary)
    assert ((out / "compliance.csv").read_text()
            == (tmp_path / "whole" / "compliance.csv").read_text())
    for tid in counts:
        xr.testing.assert_identical(store.load(tid), whole_store(tmp_path).load(tid))


def whole_store(tmp_path: Path) -> TaskStore:
    return TaskStore(tmp_path / "whole" / "store")


def test_existing_cluster_by_address(tmp_path):
    """`scheduler=ADDRESS` connects to a running cluster; the results travel back and this
    process writes the store."""
    from distributed import LocalCluster

    tasks = [make_task(dict, {"k": k, "x": k / 3}) for k in range(3)]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        rep = run_tasks(tasks, tmp_path, scheduler=cluster.scheduler_address)
    assert rep.scheduler == f"address {cluster.scheduler_address}"
    assert [rep.result(t) for t in tasks] == [t.spec for t in tasks]
    assert set(TaskStore(tmp_path).computation_counts().values()) == {1}


def test_task_cache_is_lru_by_canonical_key():
    """One value per canonical key (dict order does not matter); the least recently used
    beyond the size is dropped and computed again."""
    from lunanav.studies.task import TaskCache

    calls = []
    cache = TaskCache(2)

    def compute(tag):
        return lambda: calls.append(tag) or tag

    assert cache.get({"a": 1, "b": 2}, compute("x")) == "x"
    assert cache.get({"b": 2, "a": 1}, compute("y")) == "x"  # same canonical key
    assert cache.get({"c": 3}, compute("c")) == "c"
    assert cache.get({"a": 1, "b": 2}, compute("z")) == "x"  # hit: now most recent
    assert cache.get({"d": 4}, compute("d")) == "d"  # drops {"c": 3}
    assert cache.get({"c": 3}, compute("c2")) == "c2"
    assert calls == ["x", "c", "d", "c2"]


def test_local_cluster_leaves_this_process_environment_as_it_was():
    """distributed's nanny writes its pre-spawn environment into the parent's os.environ;
    the local cluster puts it back (the workers still get it)."""
    import os

    import dask
    from distributed import Client

    from lunanav.studies.sweeps import _local_cluster

    before = dict(os.environ)
    key = "LUNANAV_TEST_PRESPAWN"
    with dask.config.set({f"distributed.nanny.pre-spawn-environ.{key}": "7"}):
        cluster = _local_cluster(1, processes=True)
    try:
        assert dict(os.environ) == before
        with Client(cluster) as client:
            assert list(client.run(lambda: os.environ.get(key)).values()) == ["7"]
    finally:
        cluster.close()
