"""The public Python API of lunanav: what the command line does, as functions for notebooks.

    >>> import lunanav
    >>> sc = lunanav.load_scenario("lcns-south-pole")
    >>> res = lunanav.run(sc)                      # nothing written; res.results is xarray
    >>> float(res.results["pdop"].median())        # doctest: +SKIP

Every function takes a scenario as a bundled name, a path or an already loaded scenario
(`load_scenario`), checks the inputs as the command line does (LunanavError with one line
saying what is wrong), and with an output folder writes the same files as the matching
command (`lunanav run`, `coverage`, `trade`, `propagate`), manifest.json last
(`lunanav.core.output_folder`). The command line calls exactly these functions.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import tomli_w
import xarray as xr

from lunanav.core.errors import LunanavError
from lunanav.core.output_folder import OutputFolder
from lunanav.core.time_convert import convert_time_label
from lunanav.results.requirements import COVERAGE_BY_ID
from lunanav.scenario.load import load_scenario as _load
from lunanav.scenario.load import read_toml, resolve_scenario_path, validate_scenario_dict
from lunanav.scenario.preflight import (
    Item,
    check_scenario,
    check_study,
    coverage_cells,
    refuse_above,
)
from lunanav.scenario.run import run_scenario
from lunanav.scenario.schema import LoadedScenario
from lunanav.studies.coverage import run_coverage
from lunanav.studies.coverage_products import (
    CoverageOptionError,
    check_options,
    coverage_figures,
    parse_dop_limits,
    start_map_worker,
    write_coverage_outputs,
)
from lunanav.studies.coverage_terrain import coverage_terrain, with_and_without

if TYPE_CHECKING:  # the annotations only; the modules are imported where they are used
    from lunanav.studies.chunked import ChunkOptions
    from lunanav.studies.sweeps import ClusterOptions
    from lunanav.studies.trade.model import Study
    from lunanav.studies.trade.run import TradeResults

# Each command's own modules (plots, Dask, trade, service volume, run outputs) are imported in
# its function on first use, so `lunanav coverage` does not import matplotlib, dask or the
# trade study (docs/performance_coverage.md); `lunanav.scenario.run` is needed by all.

__all__ = ["CoverageResult", "Results", "ServiceVolumeResult", "convert_time", "coverage",
           "load_scenario", "propagate", "run", "service_volume", "trade"]

Scenario = str | Path | LoadedScenario


def load_scenario(scenario: str | Path, changes: dict[str, Any] | None = None) -> LoadedScenario:
    """A scenario file or bundled name, parsed and checked (as `lunanav validate`).

    `changes` sets keys before the checks, by dotted path (a list item by its index), so an
    edited scenario is checked like a file:

        >>> sc = load_scenario("lcns-south-pole", {"receiver.elevation_mask_deg": 15.0})
        >>> sc.model.receiver.elevation_mask_deg
        15.0
    """
    if not changes:
        return _load(scenario)
    path = resolve_scenario_path(str(scenario))
    _, data = read_toml(path)
    for key, value in changes.items():
        *parents, last = key.split(".")
        table = data
        for part in parents:
            table = table[int(part)] if isinstance(table, list) else table.setdefault(part, {})
        if isinstance(table, list):
            table[int(last)] = value
        else:
            table[last] = value
    edits = ", ".join(f"{k} = {v!r}" for k, v in changes.items())
    text = f"# {path.name} with {edits}\n" + tomli_w.dumps(data)
    return validate_scenario_dict(data, file=str(path), base_dir=path.parent, text=text)


def _loaded(scenario: Scenario) -> LoadedScenario:
    return scenario if isinstance(scenario, LoadedScenario) else load_scenario(scenario)


@dataclass
class Results:
    """What `run` computed: `results` (geometry and signal per time, user and satellite, the
    content of results.nc), `precision` and `monte_carlo` (with a [filter] section), the
    tables (`summary`: per-user availability, DOP and C/N0; `precision_summary`,
    `compliance`, `monte_carlo_rows`), `models` (the SISE and filter models in words) and
    `files` (the paths written, empty without an output folder)."""

    scenario: LoadedScenario
    results: xr.Dataset
    summary: list[dict]
    precision: xr.Dataset | None = None
    monte_carlo: xr.Dataset | None = None
    precision_summary: list[dict] | None = None
    compliance: list[dict] | None = None
    monte_carlo_rows: list[dict] | None = None
    models: str = ""
    files: list[Path] = field(default_factory=list)
    # with `scheduler`: chunks, tasks, computed, reused, scheduler, workers, wall_s, compute_s
    chunks: dict | None = None


def run(scenario: Scenario, out_dir: str | Path | None = None, *, progress: bool = False,
        plots: bool | str = True, max_memory_gb: float | None = None,
        tdm: bool = False, scheduler: str | None = None, workers: int = 2,
        chunks: int | None = None, chunk_users: int | None = None,
        worker_memory_gb: float | None = None, resume: bool = True,
        cluster: ClusterOptions | None = None,
        notify: Callable[[str], None] | None = None) -> Results:
    """Run a scenario (as `lunanav run`): geometry, signal and, with [filter] and [sise], the
    precision analysis and Monte Carlo. With `out_dir`, writes results.nc, summary.csv, the
    plots and the precision files there. `plots`: "auto" (per-user figures up to 5 users, else
    one summary figure per quantity), "per-user", "summary", "none" (as `--plots`); True: the
    scenario's ``[output] plots`` (default "auto"); False: "none". `tdm`: the simulated
    measurements as CCSDS TDM files (tdm/, one per satellite-user, station-user or crosslink
    pair; `lunanav.studies.tdm_export`). `scheduler` ("local", "serial" or a tls:// address, as
    `trade`): the users in chunks (`chunks` or `chunk_users`, sized by default to a worker's
    memory) run as sweep tasks stored in `out_dir/store` (resumable) and merged into the same
    files (lunanav.studies.run_chunks; refused where users are coupled); `notify` gets the
    chunk plan line.

        >>> res = run("lcns-south-pole")                          # doctest: +SKIP
        >>> res.summary[0]["availability"]                        # doctest: +SKIP
    """
    from lunanav.results.plot_jobs import resolve_plot_mode  # lazy: see the module top
    from lunanav.studies.chunked import ChunkOptions  # lazy, as above
    from lunanav.studies.run_outputs import summarise_run, write_run_outputs  # lazy, as above

    loaded = _loaded(scenario)
    if scheduler is not None:  # --scheduler: chunks of users on Dask
        return _run_chunked(loaded, out_dir, progress, plots, max_memory_gb, tdm, scheduler,
                            workers, ChunkOptions(chunks, chunk_users, worker_memory_gb, resume),
                            cluster, notify)
    # a streamed full series is held in memory only without an output folder (issue 15)
    check_scenario(loaded, max_memory_gb, series_to_file=out_dir is not None)
    if tdm and out_dir is None:
        raise LunanavError("tdm: the TDM files need an output folder (allowed: out_dir)")
    plots = resolve_plot_mode(plots, loaded.model.output.plots)  # a bad mode before the run
    if out_dir is None:
        res = run_scenario(loaded, progress=progress)
        tables = summarise_run(loaded, res)
    else:
        out = Path(out_dir)
        with OutputFolder(out, "run", loaded.source, loaded.text):
            # a streamed full series goes to precision.nc as the run advances (issue 15)
            res = run_scenario(loaded, progress=progress, keep_first_run=tdm,
                               precision_path=out / "precision.nc")
            try:
                tables = write_run_outputs(loaded, res, out, plots, tdm)
            finally:  # never left beside the outputs under its temporary name
                if res.precision_file is not None:
                    res.precision_file.unlink(missing_ok=True)
    return Results(loaded, res.results, tables.summary, res.precision, res.monte_carlo,
                   tables.precision_summary, tables.compliance, res.monte_carlo_rows,
                   tables.models, tables.files)


def _run_chunked(loaded, out_dir, progress, plots, max_memory_gb, tdm, scheduler, workers,
                 opts: ChunkOptions, cluster, notify) -> Results:
    """`run(..., scheduler=...)`: the users in chunks (lunanav.studies.run_chunks)."""
    from lunanav.results.plot_jobs import resolve_plot_mode  # lazy: see the module top
    from lunanav.studies.chunked import ChunkOptionError  # lazy, as above
    from lunanav.studies.run_chunks import check_split, run_chunked, run_plan  # lazy, as above
    from lunanav.studies.run_outputs import write_run_outputs  # lazy, as above
    from lunanav.studies.sweeps import ClusterOptions  # lazy, as above

    cluster = cluster or ClusterOptions()
    check_split(loaded, tdm)
    if out_dir is None:
        raise ChunkOptionError("--scheduler: the chunks are stored in the output folder "
                               "(allowed: with out_dir)")
    _check_cluster(scheduler, workers, cluster, 4 * (os.cpu_count() or 1))
    plots = resolve_plot_mode(plots, loaded.model.output.plots)
    plan = run_plan(loaded, scheduler, workers, opts.chunks, opts.chunk_size,
                    opts.worker_memory_gb)
    (notify or print)(plan.line())  # the estimate first, also when refused below
    refuse_above([Item("users", f"{plan.n_items:,} merged users", plan.merge_bytes)],
                 loaded.source, max_memory_gb)
    out = Path(out_dir)
    with OutputFolder(out, "run", loaded.source, loaded.text):  # DIR/store is left alone
        res, report = run_chunked(loaded, out / "store", plan, scheduler, workers, opts.resume,
                                  progress, cluster, notify)
        tables = write_run_outputs(loaded, res, out, plots)
    return Results(loaded, res.results, tables.summary, res.precision, None,
                   tables.precision_summary, tables.compliance, None, tables.models,
                   tables.files, plan.counts(report))


@dataclass
class CoverageResult:
    """What `coverage` computed: the lat/lon `dataset` (coverage.nc), the headline `summary`
    (coverage_summary.json) and the `files` written."""

    dataset: xr.Dataset
    summary: dict
    files: list[Path] = field(default_factory=list)
    # with `scheduler`: tasks, computed, reused, scheduler, workers, wall_s, compute_s
    chunks: dict | None = None


def coverage(scenario: Scenario, out_dir: str | Path | None = None, *, grid_deg: float = 1.0,
             pdop_max: float = 6.0, lat_min: float = -90.0, lat_max: float = 90.0,
             lon_min: float = -180.0, lon_max: float = 180.0, cap_lat: float = -80.0,
             dop_limits: str = "3,5,6,10", plots: bool = True, progress: bool = False,
             max_memory_gb: float | None = None, terrain: bool = False,
             scheduler: str | None = None, workers: int = 2, chunks: int | None = None,
             chunk_points: int | None = None, worker_memory_gb: float | None = None,
             resume: bool = True, cluster: ClusterOptions | None = None,
             notify: Callable[[str], None] | None = None) -> CoverageResult:
    """Surface coverage of the scenario's constellation on a lat/lon grid (as `lunanav
    coverage`); with `out_dir`, coverage.nc, coverage_summary.json and the maps. `terrain`:
    a DEM horizon at every cell as well (the scenario's [terrain] DEM, else the bundled one),
    with the statistics without terrain and the differences beside them. `scheduler` ("local",
    "serial" or a tls:// address, as `trade`): the grid in chunks of points as sweep tasks
    stored in `out_dir/store` (resumable; `chunks` or `chunk_points`, sized by default to a
    worker's memory, `worker_memory_gb`), merged into the same dataset
    (lunanav.studies.coverage_chunks); `notify` gets the chunk plan line.

        >>> cov = coverage("lcns-south-pole", grid_deg=10, lat_max=-60)   # doctest: +SKIP
        >>> cov.summary["mean_availability"]                              # doctest: +SKIP
    """
    check_options(grid_deg, pdop_max, lat_min, lat_max, lon_min, lon_max)
    if not (math.isfinite(cap_lat) and -90.0 < cap_lat <= 90.0):
        raise CoverageOptionError("--cap-lat", f"{cap_lat:g} is out of range", "-90 < x <= 90")
    limits = parse_dop_limits(dop_limits)
    loaded = _loaded(scenario)
    if scheduler is not None:  # --scheduler: chunks of grid points on Dask
        from lunanav.studies.chunked import ChunkOptions  # lazy: see the module top

        return _coverage_chunked(
            loaded, out_dir, grid_deg, pdop_max, (lat_min, lat_max, lon_min, lon_max), cap_lat,
            limits, plots, progress, max_memory_gb, terrain, scheduler, workers,
            ChunkOptions(chunks, chunk_points, worker_memory_gb, resume), cluster, notify)
    cells = coverage_cells(grid_deg, lat_min, lat_max, lon_min, lon_max)
    check_scenario(loaded, max_memory_gb, cells=cells)
    # a large run's maps: drawn in a process started now (it imports while this one computes)
    worker = start_map_worker(loaded, cells, plots and out_dir is not None)
    try:
        ds = run_coverage(loaded, grid_deg, pdop_max, lat_min, lat_max, lon_min, lon_max,
                          progress=progress, dop_limits=limits)
        if terrain:  # --terrain: the same grid with a DEM horizon per cell, beside the plain run
            ds = with_and_without(ds, run_coverage(
                loaded, grid_deg, pdop_max, lat_min, lat_max, lon_min, lon_max,
                progress=progress, dop_limits=limits, terrain=coverage_terrain(loaded)))
        if out_dir is None:
            return CoverageResult(ds, coverage_figures(ds, loaded, grid_deg, pdop_max, cap_lat))
        out = Path(out_dir)
        with OutputFolder(out, "coverage", loaded.source, loaded.text):
            figures, files = write_coverage_outputs(ds, loaded, out, grid_deg, pdop_max,
                                                    cap_lat, plots, worker)
    finally:
        if worker is not None:
            worker.close(cancel=True)
    return CoverageResult(ds, figures, files)


def _coverage_chunked(loaded, out_dir, grid_deg, pdop_max, region, cap_lat, limits, plots,
                      progress, max_memory_gb, terrain, scheduler, workers, opts: ChunkOptions,
                      cluster, notify) -> CoverageResult:
    """`coverage(..., scheduler=...)`: the grid in chunks (lunanav.studies.coverage_chunks)."""
    from lunanav.studies.chunked import ChunkOptionError  # lazy: see the module top
    from lunanav.studies.coverage_chunks import (  # lazy, as above
        check_merge,
        coverage_plan,
        run_coverage_chunked,
    )
    from lunanav.studies.sweeps import ClusterOptions  # lazy, as above

    cluster = cluster or ClusterOptions()
    if terrain:
        raise ChunkOptionError("--terrain and --scheduler: the DEM horizons are not split "
                               "into chunks (allowed: one of them)")
    if out_dir is None:
        raise ChunkOptionError("--scheduler: the chunks are stored in the output folder "
                               "(allowed: with out_dir)")
    _check_cluster(scheduler, workers, cluster, 4 * (os.cpu_count() or 1))
    plan = coverage_plan(loaded, grid_deg, region, scheduler, workers, opts.chunks,
                         opts.chunk_size, opts.worker_memory_gb)
    (notify or print)(plan.line())  # the estimate first, also when refused below
    check_merge(loaded, plan, max_memory_gb)
    out = Path(out_dir)
    with OutputFolder(out, "coverage", loaded.source, loaded.text):  # DIR/store is left alone
        res = run_coverage_chunked(loaded, out / "store", grid_deg, pdop_max, region, limits,
                                   scheduler, workers, plan, opts.resume, progress, cluster,
                                   notify)
        figures, files = write_coverage_outputs(res.dataset, loaded, out, grid_deg, pdop_max,
                                                cap_lat, plots)
    return CoverageResult(res.dataset, figures, files, res.counts())


@dataclass
class ServiceVolumeResult:
    """What `service_volume` computed: the (shell_km, lat, lon) `dataset`
    (service_volume.nc), the `compliance` rows of the coverage requirements and the `files`."""

    dataset: xr.Dataset
    compliance: list[dict]
    files: list[Path] = field(default_factory=list)


def _parse_numbers(option: str, text: str, allowed: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise CoverageOptionError(option, f"'{text}' is not a list of numbers", allowed) from None


def service_volume(scenario: Scenario, out_dir: str | Path | None = None, *,
                   shells_km: str = "0,50,100,200", grid_deg: float = 2.0,
                   lat_min: float = -90.0, lat_max: float = -75.0, lon_min: float = -180.0,
                   lon_max: float = 180.0, pdop_max: float = 6.0,
                   shell_mask_deg: float | None = None,
                   requirements: str = "LCRNS-GDOP6-40,MOONLIGHT-POLE-15H", plots: bool = True,
                   progress: bool = False,
                   max_memory_gb: float | None = None) -> ServiceVolumeResult:
    """Coverage over a 3-D service volume (altitude shells, as `lunanav coverage --shells-km`)
    and the coverage requirements (LCRNS GDOP < 6 for 40 % of a day over 90-75 S up to
    200 km; Moonlight 15 h/day at the pole); with `out_dir`, service_volume.nc, the
    compliance CSV/JSON and one figure per requirement.

        >>> sv = service_volume("lcns-south-pole", shells_km="0,100,200")   # doctest: +SKIP
        >>> [r["status"] for r in sv.compliance if r["shell_km"] != r["shell_km"]]  # +SKIP
    """
    from lunanav.studies.service_volume import requirement_table as service_volume_table  # lazy
    from lunanav.studies.service_volume import (  # lazy: see the module top
        run_service_volume,
        write_service_volume_outputs,
    )

    check_options(grid_deg, pdop_max, lat_min, lat_max, lon_min, lon_max)
    shells = _parse_numbers("--shells-km", shells_km, "heights in km >= 0, increasing, "
                            "e.g. 0,50,100,200")
    if not all(math.isfinite(h) and 0.0 <= h <= 1e5 for h in shells) \
            or any(b <= a for a, b in zip(shells, shells[1:], strict=False)):
        raise CoverageOptionError("--shells-km", f"'{shells_km}' is out of range",
                                  "heights 0 .. 100000 km, increasing")
    if shell_mask_deg is not None and not (math.isfinite(shell_mask_deg)
                                           and -90.0 <= shell_mask_deg <= 90.0):
        raise CoverageOptionError("--shell-mask-deg", f"{shell_mask_deg:g} is out of range",
                                  "-90 .. 90 (degrees)")
    ids = tuple(x.strip() for x in requirements.split(",") if x.strip())
    unknown = [i for i in ids if i not in COVERAGE_BY_ID]
    if unknown or not ids:
        bad = unknown[0] if unknown else requirements
        raise CoverageOptionError("--requirements", f"unknown requirement '{bad}'",
                                  ", ".join(COVERAGE_BY_ID))
    limits = tuple(sorted({6.0, *(COVERAGE_BY_ID[i].dop_max for i in ids)}))
    loaded = _loaded(scenario)
    cells = coverage_cells(grid_deg, lat_min, lat_max, lon_min, lon_max) * len(shells)
    check_scenario(loaded, max_memory_gb, cells=cells)
    ds = run_service_volume(loaded, shells, grid_deg, lat_min, lat_max, lon_min, lon_max,
                            pdop_max, limits, shell_mask_deg, progress)
    rows = service_volume_table(ds, ids)
    if out_dir is None:
        return ServiceVolumeResult(ds, rows)
    out = Path(out_dir)
    with OutputFolder(out, "coverage", loaded.source, loaded.text):
        files = write_service_volume_outputs(ds, rows, out, plots)
    return ServiceVolumeResult(ds, rows, files)


def _check_cluster(scheduler: str, workers: int, cluster: ClusterOptions,
                   max_workers: int) -> None:
    """ClusterError for a scheduler, TLS or worker option that cannot work, before anything
    is read or written."""
    from lunanav.studies.cluster import ClusterError, external_security  # lazy: module top

    tls = (cluster.tls_ca_file, cluster.tls_cert, cluster.tls_key)
    if scheduler not in ("local", "serial"):
        # refuse a bad address or TLS file before anything is read or written
        external_security(scheduler, *tls, cluster.insecure)
    elif any(v is not None for v in tls) or cluster.insecure:
        raise ClusterError(f"--scheduler {scheduler}: --tls-* and --insecure are for an "
                           "external cluster address (tls://HOST:PORT or tcp://HOST:PORT)")
    if scheduler == "local" and workers > max_workers:
        # each worker is a process with its own memory limit: 100000 of them never start
        raise ClusterError(f"--workers {workers}: more worker processes than this machine "
                           f"can run (allowed: 1 to {max_workers}, 4 per CPU core)")
    if cluster.dashboard and scheduler != "local":
        raise ClusterError(f"--dashboard is for --scheduler local (got {scheduler}); an "
                           "external cluster has its own")


def trade(study: str | Path | Study, out_dir: str | Path, *, scheduler: str = "local",
          workers: int = 2, resume: bool = True, plots: bool = True, progress: bool = False,
          cluster: ClusterOptions | None = None, max_workers: int | None = None,
          notify: Callable[[str], None] | None = None,
          max_memory_gb: float | None = None, tdm: bool = False) -> TradeResults:
    """Run an architecture trade study (as `lunanav trade`) into `out_dir`: datasets,
    compliance tables, maps, plots and report.html; finished tasks are kept in
    `out_dir/store`, so a run again resumes (`resume=False` recomputes). `scheduler`:
    "local" (an in-process Dask cluster of `workers` processes), "serial" or a
    tls://host:port address with the TLS files in `cluster`. `tdm`: each task's simulated
    measurements as CCSDS TDM files too (tdm/; `lunanav.studies.trade_tdm`).

        >>> res = trade("lcns-vs-walker", "out/trade", scheduler="serial")  # doctest: +SKIP
        >>> res.compliance[0]["status"]                                     # doctest: +SKIP
    """
    from lunanav.studies.sweeps import ClusterOptions  # lazy: see the module top
    from lunanav.studies.trade.load import load_study  # lazy, as above
    from lunanav.studies.trade.model import Study  # lazy, as above
    from lunanav.studies.trade.run import run_study  # lazy, as above

    cluster = cluster or ClusterOptions()
    _check_cluster(scheduler, workers, cluster, max_workers or 4 * (os.cpu_count() or 1))
    st = study if isinstance(study, Study) else load_study(study)
    # the workers run one task each at once (serial: one)
    check_study(st, max_memory_gb, workers=workers if scheduler == "local" else 1)
    out = Path(out_dir)
    with OutputFolder(out, "trade", st.source, st.text):  # DIR/store is left alone
        return run_study(st, out, scheduler=scheduler, n_workers=workers, resume=resume,
                         progress=progress, plots=plots, cluster=cluster, notify=notify,
                         tdm=tdm)


def propagate(scenario: Scenario, out_dir: str | Path, *, frame: str = "MOON_ICRF",
              formats: str = "oem,csv", plots: bool = True,
              max_memory_gb: float | None = None) -> dict:
    """Every satellite's and user's trajectory on the scenario's grid (as `lunanav
    propagate`): OEM and/or CSV per object in `frame` (MOON_ICRF or MOON_ME), plots and
    summary.json in `out_dir`; returns the summary (with `written`, the paths).

        >>> s = propagate("lcns-south-pole", "out/prop", formats="csv")   # doctest: +SKIP
        >>> s["objects"][0]["altitude_min_km"]                            # doctest: +SKIP
    """
    from lunanav.studies.propagation_export import (  # lazy: see the module top
        parse_formats,
        parse_frame,
        propagate_scenario,
    )

    fr, fmts = parse_frame(frame), parse_formats(formats)
    loaded = _loaded(scenario)
    check_scenario(loaded, max_memory_gb)
    out = Path(out_dir)
    with OutputFolder(out, "propagate", loaded.source, loaded.text):
        return propagate_scenario(loaded, out, fr, fmts, plots)


def convert_time(value: str, from_scale: str = "UTC", to_scale: str = "TCL") -> dict:
    """A calendar reading of one time scale as a reading of another (as `lunanav time
    convert`): UTC, TAI, TT, TDB, TCL (IAU 2024) or LRT (lunanav's lunar-surface realisation).

        >>> convert_time("2026-06-11T15:00:00", "UTC", "TT")["output"]
        '2026-06-11T15:01:09.184000000'

    Returns {from, to, input, output (ISO, ns), offset_s (to - from), from_label, to_label};
    models and sources: docs/standards.md (`lunanav.core.time_convert`)."""
    return convert_time_label(value, from_scale, to_scale)
