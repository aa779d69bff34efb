"""Sweeps on Dask: many small, pure tasks, each result kept on disk as soon as it is done.

A *task* is a module-level function and a small JSON-able spec (a dict of numbers, strings,
lists and dicts); the function is a pure function of the spec and returns an
``xarray.Dataset`` (or a dict of JSON-able values). Its id is a stable hash of both:

    id = sha256(canonical JSON of {"fn": "module:qualname", "spec": spec})[:20]

so the same task in a later run, on another machine or scheduler, has the same id, and a
changed spec has a new one. :func:`run_tasks` runs the tasks that are not yet in the store:

- ``scheduler="local"`` (default): an in-process ``distributed.LocalCluster`` with
  ``n_workers`` worker *processes* and ``threads_per_worker=1``. Processes, not threads: the
  compiled EKF kernels (numba, no ``nogil``) and the pydantic/xarray glue around them hold the
  GIL, so threads would run one at a time; separate processes also keep HDF5/netCDF (not
  thread-safe) and matplotlib state out of each other's way. The cost is a few seconds of
  worker start-up (imports, numba cache loading) and one geometry computation per worker
  where tasks share it (see ``lunanav.studies.trade.tasks``).
  The cluster is closed to other users: TLS with credentials made for this run, on
  127.0.0.1, no HTTP server (see :mod:`lunanav.studies.cluster`).
- ``scheduler="tls://host:port"`` (any other string): an existing cluster via
  ``distributed.Client(address)``, with the TLS files of ``ClusterOptions`` (or the Dask
  config); a plain ``tcp://`` address only with ``ClusterOptions(insecure=True)``. Its workers
  need lunanav installed and the same paths.
- ``scheduler="serial"``: one task after the other in this process (tests, equality checks).

Worker processes are started with ``spawn``: a script that calls :func:`run_tasks` with the
local cluster needs the ``if __name__ == "__main__":`` guard.

The store and how results are verified before reuse: :mod:`lunanav.studies.store`; tasks
and their ids: :mod:`lunanav.studies.task`.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import xarray as xr
from tqdm import tqdm

from lunanav.studies.cluster import external_security, local_cluster
from lunanav.studies.store import STORE_FORMAT, TaskStore, utc_stamp
from lunanav.studies.task import SweepError, Task, inputs_sha256, resolve_function

__all__ = ["ClusterOptions", "SweepReport", "run_tasks"]

log = logging.getLogger(__name__)


def _execute(fn_path: str, spec_json: str, store_root: str | None = None,
             tid: str = "") -> tuple[Any, float, str, str]:
    """Run one task (in a worker or in-process): (result, seconds, worker name, computation
    id). With `store_root` the worker writes the result into the store itself (in parallel,
    atomic) and returns None in its place. The computation id (a fresh UUID) is written into
    the result file and into the log line, so a kill between the two still leaves a record."""
    t0 = time.perf_counter()
    result = resolve_function(fn_path)(json.loads(spec_json))
    if not isinstance(result, (xr.Dataset, dict)):
        raise TypeError(f"{fn_path} returned {type(result).__name__}; tasks return an "
                        "xarray.Dataset or a dict")
    seconds = time.perf_counter() - t0
    worker = _worker_name()
    computation = uuid.uuid4().hex
    if store_root is not None:
        TaskStore(store_root).save(tid, result, computation,
                                   inputs_sha256(fn_path, json.loads(spec_json)))
        result = None
    return result, seconds, worker, computation


# ---------------------------------------------------------------------------------------------
# running


@dataclass
class SweepReport:
    """What a call to :func:`run_tasks` did; results are read from the store on demand."""

    store: TaskStore
    tasks: list[Task]
    computed: list[str]
    reused: list[str]
    wall_s: float
    scheduler: str
    n_workers: int
    compute_s: float = 0.0  # sum of the task run times (worker-side)

    def result(self, task: Task | str):
        return self.store.load(task if isinstance(task, str) else task.id)

    def results(self) -> dict[str, Any]:
        return {t.id: self.store.load(t.id) for t in self.tasks}


def _progress(total: int, initial: int, enabled: bool, desc: str):
    return tqdm(total=total, initial=initial, desc=desc, unit="task", disable=not enabled,
                dynamic_ncols=True, leave=True)


@dataclass(frozen=True)
class ClusterOptions:
    """How to reach the cluster (see :mod:`lunanav.studies.cluster`): TLS files for a ``tls://``
    scheduler address (None: the Dask config's ``distributed.comm.tls.*``), `insecure` to
    accept a plain ``tcp://`` one, `dashboard` for the local cluster's dashboard (127.0.0.1,
    a free port)."""

    tls_ca_file: str | Path | None = None
    tls_cert: str | Path | None = None
    tls_key: str | Path | None = None
    insecure: bool = False
    dashboard: bool = False


def _worker_name() -> str:
    """The Dask worker's name, or pid-PID outside a worker (a serial run, which need not
    import distributed: a worker process has imported it)."""
    if "distributed" in sys.modules:
        from distributed import get_worker  # lazy: clusters only (0.2-0.3 s of start-up)

        try:
            return str(get_worker().name)
        except ValueError:  # not in a worker
            pass
    return f"pid-{os.getpid()}"


def _local_cluster(n_workers: int, processes: bool, dashboard: bool = False):
    """The closed TLS cluster (lunanav.studies.cluster.local_cluster): one thread per worker,
    no HTTP server unless `dashboard`, quiet logs, glibc's malloc defaults.

    Dask starts workers with MALLOC_TRIM_THRESHOLD_=65536 (to hand freed memory back to the
    OS eagerly). Setting any malloc threshold turns off glibc's dynamic mmap threshold, so
    every multi-MB numpy temporary is mmapped and page-faulted afresh: the covariance
    analysis of a 24 h, 1 Hz case (86,401-epoch arrays) ran 2x slower in a worker than in
    this process. Our tasks are short and bounded in memory, so the workers keep the
    defaults (an explicit MALLOC_TRIM_THRESHOLD_ in the environment still applies).
    """
    import dask  # lazy: clusters only, as distributed

    env = dict(os.environ)
    try:
        with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_":
                              None}):
            return local_cluster(n_workers, processes=processes, dashboard=dashboard,
                                 silence_logs=logging.ERROR)
    finally:
        _restore_environ(env)


def _restore_environ(env: dict[str, str]) -> None:
    """Put this process's environment back as it was before the cluster started.

    distributed's nanny writes its pre-spawn environment (OMP_NUM_THREADS=1 and the like, and
    a chunked job's NUMBA_NUM_THREADS, `lunanav.studies.chunked.local_threads`) into *this*
    process's os.environ before it spawns a worker, and leaves it there: numba then refuses its
    next config reload ("Cannot set NUMBA_NUM_THREADS ... once the threads have been
    launched"), and every later subprocess inherits the workers' settings. The workers have
    been spawned when the cluster is returned (a nanny that restarts one sets it again)."""
    for key in set(os.environ) - set(env):
        del os.environ[key]
    for key, value in env.items():
        if os.environ.get(key) != value:
            os.environ[key] = value


def run_tasks(
    tasks: Iterable[Task],
    store_dir: Path | str,
    scheduler: str = "local",
    n_workers: int | None = None,
    resume: bool = True,
    progress: bool = False,
    processes: bool = True,
    name: str = "",
    desc: str = "tasks",
    cluster: ClusterOptions | None = None,
    notify: Callable[[str], None] | None = None,
) -> SweepReport:
    """Run `tasks` (skipping those already in the store, and verified, when `resume`),
    storing each result as it completes; see the module docstring for schedulers and the
    store. `cluster`: TLS files / --insecure / dashboard; `notify`: where one-line notices go
    (a rejected stored result, a plain tcp scheduler, the dashboard link; default: the log).
    The store is locked for the call: a second run on it raises SweepError."""
    cluster = cluster or ClusterOptions()
    notify = notify or log.warning
    access = None
    if scheduler not in ("serial", "local"):
        access = external_security(scheduler, cluster.tls_ca_file, cluster.tls_cert,
                                   cluster.tls_key, cluster.insecure)
        if access.insecure:
            notify(f"warning: --scheduler {scheduler}: plain tcp:// (--insecure): not encrypted,"
                   " not authenticated; anyone who can reach it can run code on its workers")
    store = TaskStore(store_dir)
    store.root.mkdir(parents=True, exist_ok=True)
    with store.lock():
        return _run_tasks_locked(tasks, store, scheduler, n_workers, resume, progress,
                                 processes, name, desc, cluster, notify, access)


def _run_tasks_locked(tasks, store, scheduler, n_workers, resume, progress, processes, name,
                      desc, cluster, notify, access) -> SweepReport:
    t_start = time.perf_counter()
    tasks, n_workers, manifest, pending, reused = _pending_tasks(tasks, store, n_workers,
                                                                 resume, notify)
    run_no, known, run_entry, sched_name = _open_run(store, manifest, tasks, scheduler,
                                                     n_workers, name, reused)

    computed: list[str] = []
    failures: list[tuple[Task, BaseException]] = []
    compute_s = 0.0
    bar = _progress(len(tasks), len(reused), progress, desc)

    def finish(task: Task, result, seconds: float, worker: str, computation: str) -> None:
        nonlocal compute_s
        if result is not None:  # else the worker wrote it
            store.save(task.id, result, computation, task.inputs_sha256)
        elif not store.has(task.id):
            raise SweepError(f"task {task.label}: the worker reported success but "
                             f"{store.tasks_dir} has no result (do the workers share "
                             "this folder?)")
        store.append_log({"id": task.id, "label": task.label, "run": run_no, "status": "done",
                          "computation": computation, "seconds": round(seconds, 6),
                          "worker": worker, "utc": utc_stamp()})
        computed.append(task.id)
        compute_s += seconds
        bar.update(1)

    def fail(task: Task, exc: BaseException) -> None:
        store.append_log({"id": task.id, "label": task.label, "run": run_no,
                          "status": "failed", "error": f"{type(exc).__name__}: {exc}",
                          "utc": utc_stamp()})
        failures.append((task, exc))

    try:
        if not pending:
            pass
        elif scheduler == "serial":
            for task in pending:
                try:
                    result, seconds, _, computation = _execute(task.fn_path, task.spec_json)
                except Exception as exc:  # noqa: BLE001 - recorded, reported below
                    fail(task, exc)
                    continue
                finish(task, result, seconds, "serial", computation)
        else:
            # local worker processes write their results into the store in parallel; with
            # threads (HDF5 is not thread-safe) or a remote cluster the results come back
            # here and this process writes them
            root = str(store.root.resolve()) if scheduler == "local" and processes else None
            _run_distributed(pending, scheduler, n_workers, processes, root, finish, fail,
                             access, cluster.dashboard, notify)
    finally:
        bar.close()
        _close_run(store, manifest, known, run_entry, tasks, len(computed), len(failures),
                   t_start)
    if failures:
        task, exc = failures[0]
        raise SweepError(
            f"{len(failures)} of {len(tasks)} task(s) failed; first: {task.label}: "
            f"{type(exc).__name__}: {exc}. The {len(computed) + len(reused)} finished ones "
            f"are kept in {store.root}; rerun to resume") from exc
    return SweepReport(store, tasks, computed, reused, time.perf_counter() - t_start,
                       sched_name, run_entry["workers"], compute_s)


def _pending_tasks(tasks, store: TaskStore, n_workers: int | None, resume: bool, notify):
    """(unique tasks, workers, manifest, tasks to compute, ids of verified stored ones)."""
    unique: dict[str, Task] = {}
    for t in tasks:
        unique.setdefault(t.id, t)
    tasks = list(unique.values())
    n_workers = n_workers or min(4, os.cpu_count() or 1)
    if n_workers < 1:
        raise SweepError(f"--workers must be >= 1 (got {n_workers})")
    manifest = store.read_manifest()
    if manifest.get("format") not in (None, STORE_FORMAT):
        raise SweepError(f"{store.manifest_path}: not a {STORE_FORMAT} store "
                         f"(format {manifest.get('format')!r})")
    store.clean_temporaries()
    if not resume:
        store.clear()
    done = store.verified_ids(tasks, notify)
    pending = [t for t in tasks if t.id not in done]
    reused = [t.id for t in tasks if t.id in done]
    return tasks, n_workers, manifest, pending, reused


def _open_run(store: TaskStore, manifest: dict, tasks: list[Task], scheduler: str,
              n_workers: int, name: str, reused: list[str]):
    """Record the run in the manifest: (run number, tasks known, run entry, scheduler name)."""
    runs = manifest.get("runs", [])
    run_no = len(runs)
    known = manifest.get("tasks", {})
    known.update({t.id: {"label": t.label, "fn": t.fn_path} for t in tasks})
    sched_name = scheduler if scheduler in ("serial", "local") else f"address {scheduler}"
    run_entry = {"run": run_no, "started_utc": utc_stamp(), "scheduler": sched_name,
                 "workers": 1 if scheduler == "serial" else n_workers, "tasks": len(tasks),
                 "reused": len(reused), "computed": 0, "failed": 0, "finished": False}
    manifest.update({"format": STORE_FORMAT, "name": name or manifest.get("name", ""),
                     "tasks": known, "runs": [*runs, run_entry],
                     "current": sorted(t.id for t in tasks)})
    store.write_manifest(manifest)
    if reused:
        log.info("resuming: %d of %d tasks already in %s", len(reused), len(tasks), store.root)
    return run_no, known, run_entry, sched_name


def _close_run(store: TaskStore, manifest: dict, known: dict, run_entry: dict,
               tasks: list[Task], n_computed: int, n_failed: int, t_start: float) -> None:
    """The tasks' hashes and the run's counts and times into the manifest."""
    for t in tasks:  # the hashes, for the record (verification reads records/<id>.json)
        rec = store.record(t.id)
        if rec is not None:
            known[t.id].update(inputs_sha256=rec.get("inputs_sha256"),
                               result_file=rec.get("result_file"),
                               result_sha256=rec.get("result_sha256"))
    run_entry.update(computed=n_computed, failed=n_failed, finished=True,
                     wall_s=round(time.perf_counter() - t_start, 3),
                     finished_utc=utc_stamp())
    store.write_manifest(manifest)


def _run_distributed(pending, scheduler, n_workers, processes, store_root, finish,
                     fail, access=None, dashboard=False, notify=log.warning) -> None:
    from distributed import Client, as_completed  # lazy: clusters only (see _worker_name)

    cluster = None
    try:
        if scheduler == "local":
            cluster = _local_cluster(n_workers, processes, dashboard)
            client = Client(cluster)  # with the cluster's per-run credentials
            if dashboard:
                notify(f"dashboard: {cluster.dashboard_link} (this machine only)")
        else:
            try:
                client = Client(access.address, security=access.security, timeout="30s")
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                raise SweepError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        try:
            by_key = {}
            futures = []
            for task in pending:
                fut = client.submit(_execute, task.fn_path, task.spec_json, store_root,
                                    task.id, key=f"lunanav-task-{task.id}", pure=False)
                by_key[fut.key] = task
                futures.append(fut)
            for fut in as_completed(futures):
                task = by_key[fut.key]
                if fut.status == "error":
                    fail(task, fut.exception())
                else:
                    finish(task, *fut.result())
                fut.release()
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()
