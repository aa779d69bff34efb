"""The store of a sweep: one verified result file per finished task.

Store (the folder ``store_dir``): local workers write their own result files (in parallel;
with a remote ``scheduler`` address the results travel back and this process writes them);
the manifest and the log are written by this process only:

    manifest.json     what was asked: task ids, labels and functions; one entry per run
                      (scheduler, workers, computed / reused / failed, wall time)
    tasks/<id>.nc     one finished task (Dataset, NetCDF4), or tasks/<id>.json (dict),
                      stamped with the id of the computation that wrote it, the task id
                      and the inputs hash
    log.jsonl         one line per computation: id, computation, label, run, seconds,
                      worker, UTC time
    records/<id>.json the sha256 of the task's inputs (the canonical JSON of function and
                      spec: the id is its first 20 hex digits) and of its result file, and
                      the code that computed it (version and source hash)
    lock              held (``flock``) by the run using the store; a second run is refused

A result file is written to a temporary name, hashed, its record written, and then moved
into place (``os.replace``), so a killed study leaves only complete files, each with its
record. Stored results are verified, never trusted by name: before a rerun
(``resume=True``) reuses a file, its hash must match its record, the record's inputs hash
the task's, the file must parse and the task id and inputs hash stamped in it must be the
task's, and the record must name the same code (`lunanav.core.version.code_identity`: the
version and a hash of the package's sources, so a result computed by another build of lunanav
is not reused); otherwise one line ``store: tasks/<id>.nc: <what>; recomputing`` and the task
is computed again (a truncated or edited file never stops the study).

The log is append-only; the distinct computation ids of a task, in its log lines and in its
file, say how often it was computed (the file's stamp covers a kill between the file's move
and its log line). Results are always read back from the store, so a resumed run returns
exactly what an uninterrupted one does, whatever the scheduler.
"""

from __future__ import annotations

import json
import logging
import os
import threading
from collections import Counter
from collections.abc import Callable, Iterable
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

import netCDF4
import xarray as xr

from lunanav.core.atomic import atomic_path
from lunanav.core.output_folder import sha256_file
from lunanav.core.version import code_identity
from lunanav.results.datasets import read_netcdf, write_netcdf, write_text_atomic
from lunanav.studies.task import SweepError, Task, canonical_json

STORE_FORMAT = "lunanav-sweep-store/1"
# result-file key holding the id of the computation that wrote it (see TaskStore.save)
_STAMP = "lunanav_computation"
# result-file keys holding the task id and the sha256 of its inputs (checked on reuse)
_TASK_ID = "lunanav_task_id"
_INPUTS = "lunanav_inputs_sha256"
_META = (_STAMP, _TASK_ID, _INPUTS)
log = logging.getLogger(__name__)


def _local_dask_locks():
    """Make xarray pick local locks (dask scheduler 'synchronous') for one file operation."""
    import dask  # lazy: a serial run and the store's readers need no Dask

    return dask.config.set(scheduler="synchronous")


def utc_stamp() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


# stores locked by this process: resolved lock path -> [fd, depth] (re-entrant within a
# process, so run_study can hold the lock around run_tasks, which takes it too)
_HELD_LOCKS: dict[str, list[int]] = {}
_HELD_MUTEX = threading.Lock()


class TaskStore:
    """One file per finished task under `root/tasks`, a manifest and a completion log."""

    def __init__(self, root: Path | str):
        self.root = Path(root)
        self.tasks_dir = self.root / "tasks"
        self.records_dir = self.root / "records"
        self.log_path = self.root / "log.jsonl"
        self.manifest_path = self.root / "manifest.json"
        self.lock_path = self.root / "lock"

    # ---- results
    def path(self, tid: str) -> Path | None:
        for ext in (".nc", ".json"):
            p = self.tasks_dir / f"{tid}{ext}"
            if p.is_file():
                return p
        return None

    def has(self, tid: str) -> bool:
        return self.path(tid) is not None

    def done_ids(self) -> set[str]:
        if not self.tasks_dir.is_dir():
            return set()
        return {p.stem for p in self.tasks_dir.iterdir()
                if p.suffix in (".nc", ".json") and not p.name.startswith(".")}

    def save(self, tid: str, result: xr.Dataset | dict, computation: str = "",
             inputs_sha256: str = "") -> Path:
        """Write one result atomically, stamped with the id of the computation that made it,
        the task id and its inputs hash (NetCDF global attributes, or the envelope of a JSON
        file). The temporary file is hashed and the record written before the file moves
        into place, so every stored result has its record."""
        self.tasks_dir.mkdir(parents=True, exist_ok=True)
        meta = {_STAMP: computation, _TASK_ID: tid, _INPUTS: inputs_sha256}
        path = self.tasks_dir / f"{tid}.{'nc' if isinstance(result, xr.Dataset) else 'json'}"
        with atomic_path(path) as tmp:
            if isinstance(result, xr.Dataset):
                stamped = result.copy(deep=False)
                stamped.attrs = {**result.attrs, **meta}
                # Inside a Dask worker (or next to a Client) xarray would guard the write with
                # a distributed.Lock, a round trip to the scheduler per file; one file has one
                # writer here, so the local (threaded) lock is enough.
                with _local_dask_locks():
                    write_netcdf(stamped, tmp)
            else:
                write_text_atomic(tmp, canonical_json({**meta, "result": result}))
            write_text_atomic(self.records_dir / f"{tid}.json", canonical_json({
                "id": tid, "inputs_sha256": inputs_sha256, "result_file": path.name,
                "result_sha256": sha256_file(tmp), "computation": computation,
                "code": code_identity()}))
        return path

    def _read_meta(self, tid: str) -> tuple[xr.Dataset | dict, dict]:
        """(result, the stamps in the file: computation, task id, inputs hash)."""
        p = self.path(tid)
        if p is None:
            raise KeyError(f"task {tid} is not in the store {self.root}")
        if p.suffix == ".nc":
            with _local_dask_locks():
                ds = read_netcdf(p)
            return ds, {k: str(ds.attrs.pop(k, "")) for k in _META}
        data = json.loads(p.read_text(encoding="utf-8"))
        if isinstance(data, dict) and "result" in data and set(data) - {"result"} <= set(_META) \
                and _STAMP in data:
            return data["result"], {k: str(data.get(k, "")) for k in _META}
        return data, {}  # written before results were stamped

    def _stamps(self, path: Path) -> dict:
        """The stamps of a result file, parsing it: the NetCDF header (netCDF4 opens the
        HDF5 structure; the data, whose bytes the hash has checked, is not read: ~5x
        faster than loading it), or the whole JSON."""
        if path.suffix == ".nc":
            with netCDF4.Dataset(path, "r") as nc:
                names = set(nc.ncattrs())
                return {k: str(nc.getncattr(k)) for k in _META if k in names}
        return self._read_meta(path.stem)[1]

    def _read(self, tid: str) -> tuple[xr.Dataset | dict, str]:
        """(result, computation id stamped in the file; "" if none)."""
        result, meta = self._read_meta(tid)
        return result, meta.get(_STAMP, "")

    def record(self, tid: str) -> dict | None:
        """The hash record of a stored result (None: none, or unreadable)."""
        try:
            rec = json.loads((self.records_dir / f"{tid}.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return rec if isinstance(rec, dict) else None

    def check(self, task: Task) -> str | None:
        """Why the stored result of `task` cannot be reused (None: it can): its record, the
        file's hash, that it parses, and the task id / inputs hash stamped in it."""
        p = self.path(task.id)
        if p is None:
            return "missing"
        rec = self.record(task.id)
        if rec is None:
            return "hash record missing"
        if rec.get("inputs_sha256") != task.inputs_sha256 or rec.get("id") != task.id:
            return "inputs hash mismatch"
        if rec.get("result_file") != p.name:
            return "result file name mismatch"
        if rec.get("code") != code_identity():  # other code (or a record from before it)
            return f"computed by {rec.get('code') or 'an unnamed build'}, not {code_identity()}"
        try:
            if sha256_file(p) != rec.get("result_sha256"):
                return "result hash mismatch"
            meta = self._stamps(p)
        except Exception as exc:  # noqa: BLE001 - any unreadable file is recomputed
            return f"unreadable file ({type(exc).__name__})"
        if meta.get(_TASK_ID) != task.id or meta.get(_INPUTS) != task.inputs_sha256:
            return "embedded task id mismatch"
        return None

    def verified_ids(self, tasks: Iterable[Task],
                     notify: Callable[[str], None] | None = None) -> set[str]:
        """Ids of `tasks` whose stored results pass :meth:`check`; the others' files are
        removed (one line each to `notify`), so they are computed again."""
        notify = notify or log.warning
        done = self.done_ids()
        ok = set()
        for task in tasks:
            if task.id not in done:
                continue
            problem = self.check(task)
            if problem is None:
                ok.add(task.id)
                continue
            p = self.path(task.id)
            notify(f"store: tasks/{p.name}: {problem}; recomputing")
            self.discard(task.id)
        return ok

    def discard(self, tid: str) -> None:
        """Remove a stored result and its record."""
        for p in (self.tasks_dir / f"{tid}.nc", self.tasks_dir / f"{tid}.json",
                  self.records_dir / f"{tid}.json"):
            p.unlink(missing_ok=True)

    @contextmanager
    def lock(self):
        """Hold an exclusive lock on the store (``flock`` on `root/lock`) or raise SweepError
        if another process holds it. The kernel releases it when the process ends, however
        it ends, so a killed run leaves no stale lock. Re-entrant within a process."""
        import fcntl  # lazy: POSIX only (flock); the rest of the store works anywhere

        self.root.mkdir(parents=True, exist_ok=True)
        key = str(self.lock_path.resolve())
        with _HELD_MUTEX:
            held = _HELD_LOCKS.get(key)
            if held is not None:
                held[1] += 1
            else:
                try:  # owner-only: another account cannot open it to hold the lock
                    fd = os.open(key, os.O_RDWR | os.O_CREAT, 0o600)
                except OSError as exc:
                    raise SweepError(f"{self.lock_path}: cannot open the store's lock file "
                                     f"({exc.strerror or exc})") from None
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError as exc:
                    other = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
                    os.close(fd)
                    if isinstance(exc, BlockingIOError):
                        who = f" (pid {other})" if other.isdigit() else ""
                        raise SweepError(
                            f"{self.root}: another lunanav run{who} is using this store; "
                            "wait for it to finish or use another output folder") from None
                    raise SweepError(f"{self.lock_path}: cannot lock the store "
                                     f"({exc.strerror or exc})") from None
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
                _HELD_LOCKS[key] = held = [fd, 1]
        try:
            yield self
        finally:
            with _HELD_MUTEX:
                held[1] -= 1
                if held[1] == 0:
                    del _HELD_LOCKS[key]
                    os.close(held[0])  # closing the descriptor releases the flock

    def load(self, tid: str) -> xr.Dataset | dict:
        return self._read(tid)[0]

    def clean_temporaries(self) -> int:
        """Remove half-written temporaries left by a killed run."""
        n = 0
        for folder in (self.tasks_dir, self.records_dir):
            if folder.is_dir():
                for p in folder.iterdir():
                    if p.name.startswith(".") and p.name.endswith(".tmp"):
                        p.unlink(missing_ok=True)
                        n += 1
        return n

    def clear(self) -> int:
        """Remove every stored result (the log keeps the history)."""
        n = 0
        for tid in self.done_ids():
            p = self.path(tid)
            if p is not None:
                p.unlink()
                n += 1
            (self.records_dir / f"{tid}.json").unlink(missing_ok=True)
        return n

    # ---- log and manifest
    def append_log(self, entry: dict) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        with open(self.log_path, "a", encoding="utf-8") as fh:
            fh.write(canonical_json(entry) + "\n")
            fh.flush()

    def log_entries(self) -> list[dict]:
        if not self.log_path.is_file():
            return []
        out = []
        for line in self.log_path.read_text(encoding="utf-8").splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut off by a kill
                continue
        return out

    def computation_counts(self) -> Counter:
        """How many times each task id was computed (over all runs in this store): the distinct
        computation ids in the log's "done" lines and in the stored files. A run killed after
        it moved a result into place but before its log line still counts, from the file."""
        seen: set[tuple[str, str]] = set()
        for i, e in enumerate(self.log_entries()):
            if e.get("status") == "done":
                seen.add((e["id"], e.get("computation") or f"log-line-{i}"))
        for tid in self.done_ids():
            try:
                stamp = self._read(tid)[1]
            except (OSError, ValueError, KeyError):
                continue
            if stamp:
                seen.add((tid, stamp))
        return Counter(tid for tid, _ in seen)

    def read_manifest(self) -> dict:
        try:
            return json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            return {}

    def write_manifest(self, manifest: dict) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        write_text_atomic(self.manifest_path, json.dumps(manifest, indent=1, sort_keys=True))
