"""`lunanav coverage --scheduler`: a lat/lon coverage grid split into chunks of points, run as
sweep tasks (:func:`lunanav.studies.sweeps.run_tasks`) on the local or an external Dask
cluster, resumable, merged into the dataset the single-process run returns.

    grid points (lat-major, ``LatLonGrid.points()``) -> chunks [p0, p1) -> per chunk, in a
    worker: coverage.point_statistics (the kernel and the one-pass statistics, exactly the
    single-process code) -> OUT/store/tasks/<id>.nc -> here: the chunks concatenated in
    point order -> coverage.grid_dataset (maps, sites, attributes as without --scheduler)

The statistics are per point (no point's value depends on another), so the merge is a
concatenation and the dataset equals the single-process one, bit for bit (tested). The task
spec holds the scenario (parsed TOML and the sha256 of the files it names), the grid, PDOP
limit, DOP limits and the point range: its id changes with any of them, so a rerun into the
same folder reuses exactly the chunks that are still valid (verified by hash before reuse)
and recomputes the rest. Each worker process computes the satellite states once per scenario
(cached, like the trade's filter geometry) and reuses them for its later chunks.

Memory per chunk (`plan`): BASE + satellite states (T x S x B_SAT_TS) + the kernel's (T,
points) DOP arrays of at most coverage.CHUNK_BYTES + B_CELL per point (preflight constants);
the merge holds B_CELL per cell in this process. The single-process estimate is the
preflight's (scenario_items with the cells).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr

from lunanav.geometry.grids import latlon_grid
from lunanav.scenario.preflight import (
    B_CELL,
    B_CELL_T,
    B_SAT_TS,
    Item,
    coverage_cells,
    n_epochs,
    n_satellites,
    refuse_above,
    scenario_items,
    total_bytes,
)
from lunanav.studies.chunked import (
    ChunkOptionError,
    ChunkPlan,
    loaded_from_spec,
    local_threads,
    plan_chunks,
    scenario_spec,
    worker_limit_bytes,
)
from lunanav.studies.coverage import (
    CHUNK_BYTES,
    LIMIT_STATISTICS,
    coverage_inputs,
    grid_dataset,
    point_statistics,
)
from lunanav.studies.sweeps import ClusterOptions, SweepReport, run_tasks
from lunanav.studies.task import TaskCache, make_task

_INPUTS = TaskCache(2)


def _inputs(spec: dict):
    """coverage_inputs of the spec's scenario, cached per process (the chunks of one grid
    share the satellite states)."""
    return _INPUTS.get({k: spec[k] for k in ("scenario", "files", "base_dir")},
                       lambda: coverage_inputs(loaded_from_spec(spec)))


def coverage_chunk_task(spec: dict) -> xr.Dataset:
    """The per-point statistics of grid points [p0, p1) (dim ``point``)."""
    grid = latlon_grid(spec["grid_deg"], *spec["region"])
    p0, p1 = spec["points"]
    pts = grid.points()
    stats = point_statistics(_inputs(spec), pts.lat_rad[p0:p1], pts.lon_rad[p0:p1],
                             spec["pdop_max"], dop_limits=tuple(spec["dop_limits"]))
    data = {k: (("point", "dop_limit") if k in LIMIT_STATISTICS else ("point",), v)
            for k, v in stats.items()}
    return xr.Dataset(data, attrs={"points": f"{p0}..{p1 - 1} of {grid.points().lat_rad.size}"})


def coverage_plan(loaded, grid_deg: float, region, scheduler: str, workers: int,
                  chunks: int | None = None, chunk_points: int | None = None,
                  worker_memory_gb: float | None = None) -> ChunkPlan:
    """The chunk plan of a grid (numbers only: nothing is allocated)."""
    m = loaded.model
    cells = coverage_cells(grid_deg, *region)
    n_t = n_epochs(m.scenario.duration_s, m.scenario.step_s)
    n_s = n_satellites(m)
    # a chunk: its statistics and, at most CHUNK_BYTES at a time, the kernel's DOP arrays
    kernel = min(CHUNK_BYTES, 21.0 * n_t * cells)
    per_point = B_CELL + (B_CELL_T * n_t if kernel < CHUNK_BYTES else 0.0)
    fixed = n_t * n_s * B_SAT_TS + (kernel if kernel >= CHUNK_BYTES else 0.0)
    return plan_chunks("grid points", cells, per_point, fixed,
                       total_bytes(scenario_items(m, cells)), cells * B_CELL,
                       worker_limit_bytes(scheduler, workers, worker_memory_gb), workers,
                       chunks, chunk_points, "--chunk-points")


def check_merge(loaded, plan: ChunkPlan, max_memory_gb: float | None = None) -> float:
    """Refuse (preflight ResourceError, one line) when this process cannot hold the merged
    grid next to the scenario's own states; the estimate (bytes)."""
    items = [*scenario_items(loaded.model),
             Item("--grid-deg", f"{plan.n_items:,} merged coverage cells", plan.merge_bytes)]
    return refuse_above(items, loaded.source, max_memory_gb)


@dataclass
class ChunkedCoverage:
    dataset: xr.Dataset
    plan: ChunkPlan
    report: SweepReport

    def counts(self) -> dict:
        return self.plan.counts(self.report)


def run_coverage_chunked(loaded, store_dir, grid_deg: float, pdop_max: float, region,
                         dop_limits, scheduler: str = "local", workers: int = 2,
                         plan: ChunkPlan | None = None, resume: bool = True,
                         progress: bool = False, cluster: ClusterOptions | None = None,
                         notify=None) -> ChunkedCoverage:
    """run_coverage's dataset, computed in chunks of grid points as sweep tasks in
    `store_dir` (see the module docstring). `region`: (lat_min, lat_max, lon_min, lon_max)."""
    region = tuple(float(x) for x in region)
    plan = plan or coverage_plan(loaded, grid_deg, region, scheduler, workers)
    base = {**scenario_spec(loaded), "grid_deg": float(grid_deg), "region": list(region),
            "pdop_max": float(pdop_max), "dop_limits": [float(x) for x in dop_limits]}
    tasks = [make_task(coverage_chunk_task, {**base, "points": [p0, p1]},
                       f"coverage points {p0}..{p1 - 1}") for p0, p1 in plan.ranges()]
    with local_threads(scheduler, workers):
        report = run_tasks(tasks, store_dir, scheduler=scheduler, n_workers=workers,
                           resume=resume, progress=progress, name="coverage",
                           desc="coverage chunks", cluster=cluster, notify=notify)
    parts = [report.store.load(t.id) for t in tasks]
    stats = {k: np.concatenate([p[k].values for p in parts]) for k in parts[0].data_vars}
    if any(p.sizes["point"] != b - a for p, (a, b) in zip(parts, plan.ranges(), strict=True)):
        raise ChunkOptionError(f"{store_dir}: a stored chunk has the wrong number of points")
    grid = latlon_grid(grid_deg, *region)
    ds = grid_dataset(loaded, coverage_inputs(loaded), grid, stats, grid_deg, pdop_max,
                      region, dop_limits=tuple(dop_limits))
    ds.attrs.update(chunks=plan.n_chunks, chunk_points=plan.size,
                    chunk_scheduler=report.scheduler)
    return ChunkedCoverage(ds, plan, report)
