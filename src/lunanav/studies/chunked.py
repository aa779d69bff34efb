"""Jobs too large for one process, split into chunks and run as sweep tasks on Dask.

What `lunanav coverage --scheduler` (:mod:`lunanav.studies.coverage_chunks`, chunks of grid
points) and `lunanav run --scheduler` (:mod:`lunanav.studies.run_chunks`, chunks of users)
share:

- the scenario travels in the task spec as its parsed TOML (plus where it came from and the
  sha256 of every file it names: a trajectory CSV/OEM, a DEM), so a task id changes when the
  scenario or one of its files does and a resumed run never reuses a stale chunk
  (:func:`scenario_spec`, :func:`loaded_from_spec`);
- the chunk plan (:func:`plan_chunks`): how many items (points, users) per chunk, from the
  per-item and fixed memory of one task against a worker's memory limit, with the estimate
  printed before anything is allocated;
- the tasks run with :func:`lunanav.studies.sweeps.run_tasks` into ``OUT/store`` (the trade's
  resumable, verified store: a rerun after a kill computes only the missing chunks).
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import psutil

from lunanav.core.errors import LunanavError
from lunanav.core.output_folder import sha256_file
from lunanav.scenario.load import validate_scenario_dict
from lunanav.scenario.preflight import BASE, gb_text

#: keys of a scenario whose string value names a file (users[].file, [terrain] dem)
FILE_KEYS = ("file", "dem")
#: the worker memory assumed for an external cluster unless given (bytes)
EXTERNAL_WORKER_BYTES = 4e9
#: share of a worker's memory limit one chunk may plan to use (Dask pauses a worker at 80 %)
WORKER_SHARE = 0.5


class ChunkOptionError(LunanavError):
    """A --scheduler/--chunks/--chunk-points/--workers option that cannot work (exit 2)."""


def _files(data, base_dir: Path, out: dict[str, str]) -> dict[str, str]:
    if isinstance(data, Mapping):
        for key, value in data.items():
            if key in FILE_KEYS and isinstance(value, str):
                p = Path(value) if Path(value).is_absolute() else base_dir / value
                if p.is_file():
                    out[value] = sha256_file(p)
            else:
                _files(value, base_dir, out)
    elif isinstance(data, list):
        for value in data:
            _files(value, base_dir, out)
    return out


def file_hashes(data: dict, base_dir: str | Path) -> dict[str, str]:
    """{name as written: sha256} of the files a scenario dict names (FILE_KEYS)."""
    return _files(data, Path(base_dir), {})


def scenario_spec(loaded) -> dict:
    """The scenario as a task spec: parsed TOML, source, base folder, files' sha256."""
    if not loaded.text:
        raise ChunkOptionError(f"{loaded.source}: --scheduler needs the scenario's TOML text "
                               "(allowed: a scenario file or bundled name)")
    data = tomllib.loads(loaded.text)
    base = Path(loaded.base_dir).resolve()
    return {"scenario": data, "source": str(loaded.source), "base_dir": str(base),
            "files": _files(data, base, {})}


def loaded_from_spec(spec: dict, scenario: dict | None = None):
    """The LoadedScenario of a task spec (optionally with a changed scenario dict)."""
    return validate_scenario_dict(spec["scenario"] if scenario is None else scenario,
                                  file=spec["source"], base_dir=Path(spec["base_dir"]))


def local_threads(scheduler: str, workers: int):
    """Context for run_tasks: the local cluster's worker processes get NUMBA_NUM_THREADS =
    cores // workers (at least 1), so N workers of the compiled kernels (numba `prange`)
    share the cores instead of starting N x cores threads. An explicit NUMBA_NUM_THREADS in
    the environment is kept; other schedulers are left alone. The kernels' per-point and
    per-user results do not depend on the thread count (tested equal)."""
    if scheduler != "local" or "NUMBA_NUM_THREADS" in os.environ:
        return nullcontext()
    import dask  # lazy: a local cluster only (dask is ~0.2-0.4 s of start-up)

    threads = max(1, (os.cpu_count() or 1) // max(1, workers))
    return dask.config.set({"distributed.nanny.pre-spawn-environ.NUMBA_NUM_THREADS":
                            str(threads)})


def worker_limit_bytes(scheduler: str, workers: int, worker_memory_gb: float | None) -> float:
    """A worker's memory limit: `worker_memory_gb`, else the local cluster's (Dask's
    "auto": this machine's memory / workers), else EXTERNAL_WORKER_BYTES for an address."""
    if worker_memory_gb is not None:
        if not (math.isfinite(worker_memory_gb) and worker_memory_gb > 0):
            raise ChunkOptionError(f"--worker-memory-gb: {worker_memory_gb:g} is out of range "
                                   "(allowed: a number of GB > 0)")
        return float(worker_memory_gb) * 1e9
    if scheduler in ("local", "serial"):
        return float(psutil.virtual_memory().total) / max(1, workers if scheduler == "local"
                                                          else 1)
    return EXTERNAL_WORKER_BYTES


@dataclass(frozen=True)
class ChunkOptions:
    """How to split: `chunks` or `chunk_size` items (None: by memory), a worker's memory
    (`worker_memory_gb`, None: see worker_limit_bytes), `resume` from the store."""

    chunks: int | None = None
    chunk_size: int | None = None
    worker_memory_gb: float | None = None
    resume: bool = True


@dataclass(frozen=True)
class ChunkPlan:
    """How a job of `n_items` is split: `size` items per chunk, `n_chunks` chunks; memory of
    the whole job in one process, of one chunk in a worker, and of the merge in this one."""

    what: str
    n_items: int
    size: int
    n_chunks: int
    single_bytes: float
    chunk_bytes: float
    merge_bytes: float
    worker_limit_bytes: float

    def counts(self, report) -> dict:
        """What a run of this plan did (a SweepReport): tasks, computed, reused, scheduler,
        workers, wall and summed task seconds."""
        return {"chunks": self.n_chunks, "chunk_size": self.size, "tasks": len(report.tasks),
                "computed": len(report.computed), "reused": len(report.reused),
                "scheduler": report.scheduler, "workers": report.n_workers,
                "wall_s": report.wall_s, "compute_s": report.compute_s}

    def ranges(self) -> list[tuple[int, int]]:
        return [(a, min(a + self.size, self.n_items)) for a in range(0, self.n_items, self.size)]

    def line(self) -> str:
        return (f"plan: {self.n_items:,} {self.what} in {self.n_chunks} chunk(s) of <= "
                f"{self.size:,}; estimated memory ~{gb_text(self.single_bytes).lstrip('~')} in "
                f"one process, ~{gb_text(self.chunk_bytes).lstrip('~')} per chunk (worker "
                f"limit {gb_text(self.worker_limit_bytes).lstrip('~')}), merge "
                f"~{gb_text(self.merge_bytes).lstrip('~')} here")


def plan_chunks(what: str, n_items: int, per_item_bytes: float, fixed_bytes: float,
                single_bytes: float, merge_bytes: float, worker_limit: float, workers: int,
                chunks: int | None = None, chunk_size: int | None = None,
                option: str = "--chunk-points") -> ChunkPlan:
    """Items per chunk: `chunk_size`, or ceil(n_items / `chunks`), or by default the most
    that fit WORKER_SHARE of `worker_limit` (a task: BASE + `fixed_bytes` + items x
    `per_item_bytes`), and at least 2 chunks per worker so the workers stay busy.
    ChunkOptionError when the options conflict or a chunk does not fit a worker."""
    if chunks is not None and chunk_size is not None:
        raise ChunkOptionError(f"--chunks and {option}: give one of them")
    if chunks is not None and not 1 <= chunks <= max(1, n_items):
        raise ChunkOptionError(f"--chunks {chunks}: out of range (allowed: 1 to {n_items:,}, "
                               f"the {what})")
    if chunk_size is not None and chunk_size < 1:
        raise ChunkOptionError(f"{option} {chunk_size}: out of range (allowed: >= 1)")
    room = worker_limit * WORKER_SHARE - BASE - fixed_bytes
    most = int(room // per_item_bytes) if room > per_item_bytes else 0
    if chunk_size is not None:
        size = min(chunk_size, n_items)
    elif chunks is not None:
        size = math.ceil(n_items / chunks)
    else:
        if most < 1:
            raise ChunkOptionError(
                f"{what}: one item needs ~{gb_text(BASE + fixed_bytes + per_item_bytes)} in a "
                f"worker, above {WORKER_SHARE:.0%} of its {gb_text(worker_limit)} limit "
                "(allowed: --worker-memory-gb larger)")
        size = min(most, math.ceil(n_items / (2 * max(1, workers))))
    size = max(1, size)
    chunk_bytes = BASE + fixed_bytes + size * per_item_bytes
    if chunk_bytes > worker_limit:
        given = f"{option} {chunk_size}" if chunk_size is not None else f"--chunks {chunks}"
        fits = max(int((worker_limit - BASE - fixed_bytes) // per_item_bytes), 1)
        raise ChunkOptionError(
            f"{given}: a chunk of {size:,} {what} needs ~{gb_text(chunk_bytes)}, above a "
            f"worker's {gb_text(worker_limit).lstrip('~')} (allowed: at most {fits:,} {what} "
            "per chunk, or --worker-memory-gb)")
    return ChunkPlan(what, n_items, size, math.ceil(n_items / size), single_bytes, chunk_bytes,
                     merge_bytes, worker_limit)
