"""`lunanav coverage`: surface coverage maps of a scenario's constellation over its time grid.

    lunanav coverage SCENARIO -o DIR [--grid-deg 1] [--pdop-max 6] [--lat-min -90]
        [--lat-max 90] [--lon-min -180] [--lon-max 180] [--cap-lat -80]
        [--dop-limits 3,5,6,10] [--no-plots] [--terrain]
        [--scheduler local|serial|ADDRESS [--workers N] [--chunks N | --chunk-points N]
         [--worker-memory-gb G] [--no-resume] [--tls-ca-file F --tls-cert F --tls-key F]
         [--insecure]]

writes `DIR/coverage.nc` (dims `lat`, `lon`: cell centres; `availability`, `max_outage_s`,
`pdop_p50`, `pdop_p95`, GDOP/HDOP/VDOP percentiles, `fix_share`, `mean_in_view`,
`min_in_view`, the mean DOPs `gdop_mean`/`pdop_mean`/`hdop_mean`/`vdop_mean` over the epochs
with a fix and the time shares `gdop_below_share`/`pdop_below_share` along `dop_limit`,
`cell_area_m2`, and the same statistics at the named sites along `site`;
attributes: receiver, mask, thresholds, time grid; see `lunanav.studies.coverage`),
`DIR/coverage_summary.json` (the printed figures) and the maps `availability_global.png`,
`pdop_p95_global.png`, `availability_south_polar.png`, `pdop_p95_south_polar.png`; with
`--terrain` (a DEM horizon at every cell: lunanav.studies.coverage_terrain) the statistics are
the terrain run's, `<stat>_no_terrain` and `<stat>_terrain_change` lie beside them and the maps
of availability without terrain and of the change are added. It prints
the area-weighted mean availability, the share of the area with availability >= 90 %, the
mean GDOP/PDOP and the time shares below the DOP limits, the south polar cap figures (cells
at or south of `--cap-lat`) and the sites.

The work is `lunanav.api.coverage`; `register(app)` adds the command to a typer app; bad input
(scenario, options) is one line on stderr and exit code 2. A progress bar over the chunks of
grid points is shown when stderr is a terminal.

With `--scheduler` the grid is split into chunks of points run as sweep tasks on Dask
(lunanav.studies.coverage_chunks): the chunk plan with its memory estimate is printed first,
the chunks are kept in `DIR/store`, a rerun after an interruption computes only the missing
ones, and coverage.nc, the maps and the summary are the single-process run's.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import typer
from rich.table import Table

from lunanav.cli import chunk_options as co
from lunanav.cli.common import console, err_console, max_memory_option, user_errors
from lunanav.core.errors import LunanavError


def coverage_cmd(
    scenario: str = typer.Argument(..., help="scenario file or bundled name"),
    out: Path = typer.Option(..., "-o", "--out", help="output folder"),
    grid_deg: float = typer.Option(1.0, "--grid-deg", help="cell size, degrees (0 < x <= 90)"),
    pdop_max: float = typer.Option(6.0, "--pdop-max", help="availability needs PDOP <= this"),
    lat_min: float = typer.Option(-90.0, "--lat-min", help="region, degrees"),
    lat_max: float = typer.Option(90.0, "--lat-max", help="region, degrees"),
    lon_min: float = typer.Option(-180.0, "--lon-min", help="region, degrees"),
    lon_max: float = typer.Option(180.0, "--lon-max", help="region, degrees"),
    cap_lat: float = typer.Option(-80.0, "--cap-lat",
                                  help="south polar cap of the summary: cells at or south"),
    dop_limits: str = typer.Option("3,5,6,10", "--dop-limits",
                                   help="limits of the time share with DOP <= limit"),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="write the PNG maps"),
    terrain: bool = typer.Option(False, "--terrain/--no-terrain",
                                 help="DEM horizon at every cell ([terrain] DEM or bundled)"),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="progress bar"),
    max_memory_gb: float | None = max_memory_option(),
    shells_km: str | None = typer.Option(
        None, "--shells-km", help="service volume: shell heights in km, e.g. 0,50,100,200 "
        "(writes service_volume.nc and the LCRNS/Moonlight coverage compliance)"),
    shell_mask_deg: float | None = typer.Option(
        None, "--shell-mask-deg", help="elevation mask on the shells (default: the receiver's)"),
    requirements: str = typer.Option(
        "LCRNS-GDOP6-40,MOONLIGHT-POLE-15H", "--requirements",
        help="coverage requirements checked on the shells"),
    scheduler: str | None = co.scheduler_option(),
    workers: int = co.workers_option(),
    chunks: int | None = co.chunks_option(),
    chunk_points: int | None = typer.Option(
        None, "--chunk-points", min=1, help="--scheduler: grid points per chunk"),
    worker_memory_gb: float | None = co.worker_memory_option(),
    resume: bool = co.resume_option(),
    tls_ca_file: Path | None = co.tls_ca_option(),
    tls_cert: Path | None = co.tls_cert_option(),
    tls_key: Path | None = co.tls_key_option(),
    insecure: bool = co.insecure_option(),
) -> None:
    """Surface coverage of the scenario's constellation on a lat/lon grid: coverage.nc,
    maps (global and south polar) and a summary; with --shells-km, coverage over a 3-D
    service volume and the programmes' coverage requirements."""
    t0 = time.perf_counter()
    split = co.Split(scheduler, workers, chunks, chunk_points, worker_memory_gb, resume,
                     tls_ca_file, tls_cert, tls_key, insecure).check("--chunk-points")
    if shells_km is not None and scheduler is not None:
        raise LunanavError("--shells-km and --scheduler: the service volume is not split into "
                           "chunks (allowed: one of them)")
    if shells_km is not None:
        from lunanav.api import service_volume  # the library on first use

        res = service_volume(scenario, out, shells_km=shells_km, grid_deg=grid_deg,
                             lat_min=lat_min, lat_max=lat_max, lon_min=lon_min,
                             lon_max=lon_max, pdop_max=pdop_max, shell_mask_deg=shell_mask_deg,
                             requirements=requirements, plots=plots,
                             progress=progress and sys.stderr.isatty(),
                             max_memory_gb=max_memory_gb)
        _print_service_volume(console, res.dataset, res.compliance)
        console.print(f"wrote {len(res.files)} files to {out} in "
                      f"{time.perf_counter() - t0:.1f} s", highlight=False)
        return
    # the library on first use: `lunanav --help` stays fast
    from lunanav.api import coverage

    extra = {} if scheduler is None else {**split.keywords(), "chunk_points": chunk_points,
                                          "notify": _notify}
    with co.interrupted(console, out, scheduler):
        res = coverage(scenario, out, grid_deg=grid_deg, pdop_max=pdop_max, lat_min=lat_min,
                       lat_max=lat_max, lon_min=lon_min, lon_max=lon_max, cap_lat=cap_lat,
                       dop_limits=dop_limits, plots=plots,
                       progress=progress and sys.stderr.isatty(), max_memory_gb=max_memory_gb,
                       terrain=terrain, **extra)
    co.print_counts(console, res.chunks)
    _print_summary(console, res.dataset, res.summary)
    if "cap_mean_availability_no_terrain" in res.summary:
        f = res.summary
        console.print(
            f"terrain ({res.dataset.attrs['terrain_dem']} DEM): south cap mean availability "
            f"{_pct(f['cap_mean_availability_no_terrain'])} without, "
            f"{_pct(f['cap_mean_availability'])} with; "
            f"{f['cap_cells_losing_availability']} cells lose availability",
            highlight=False, soft_wrap=True)
    console.print(f"wrote {len(res.files)} files to {out} in {time.perf_counter() - t0:.1f} s",
                  highlight=False)


def _notify(line: str) -> None:
    err_console.print(line, highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add `coverage` to `app`."""
    app.command("coverage")(user_errors(coverage_cmd))


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100.0 * x:.1f} %"


def _hours(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x / 3600.0:.2f} h"


def _num(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.2f}"


def _print_summary(console, ds, f: dict) -> None:
    a = ds.attrs
    region = ("global" if a["region"] == "lat -90..90, lon -180..180 deg"
              else f"region {a['region']}")
    console.print(
        f"{f['scenario']}: {f['n_satellites']} satellites, {f['n_epochs']} epochs "
        f"{a['start_utc'][:16]} .. {a['stop_utc'][:16]} UTC at {f['step_s']:g} s, "
        f"{f['grid_cells']:,} cells of {f['grid_deg']:g} deg, PDOP <= {f['pdop_max']:g}",
        highlight=False, soft_wrap=True)
    console.print(
        f"{region}: mean availability {_pct(f['mean_availability'])} (area-weighted), "
        f"area with availability >= {f['good']:.0%}: {_pct(f['area_share_good'])}, "
        f"worst outage {_hours(f['worst_outage_s'])}", highlight=False, soft_wrap=True)
    if f["cap_cells"]:
        console.print(
            f"south cap (lat <= {f['cap_lat_deg']:g}): mean availability "
            f"{_pct(f['cap_mean_availability'])}, min {_pct(f['cap_min_availability'])}, "
            f"area >= {f['good']:.0%}: {_pct(f['cap_area_share_good'])}, worst outage "
            f"{_hours(f['cap_worst_outage_s'])}, median PDOP p95 {_num(f['cap_median_pdop_p95'])}",
            highlight=False, soft_wrap=True)
    else:
        console.print(f"south cap (lat <= {f['cap_lat_deg']:g}): not in the grid", highlight=False)
    for prefix, where in (("", region), ("cap_", f"south cap (lat <= {f['cap_lat_deg']:g})")):
        if f"{prefix}gdop_below_share" not in f:
            continue
        shares = ", ".join(f"<= {lim}: {_pct(v)}"
                           for lim, v in f[f"{prefix}gdop_below_share"].items())
        console.print(
            f"{where}: mean GDOP {_num(f[f'{prefix}mean_gdop_mean'])}, mean PDOP "
            f"{_num(f[f'{prefix}mean_pdop_mean'])} (over the epochs with a fix, area-weighted); "
            f"time with GDOP {shares}", highlight=False, soft_wrap=True)
    if f.get("sites"):
        table = Table(title="sites")
        cols = ["site", "lat", "lon", "avail.", "max outage", "PDOP p95", "in view"]
        means = "gdop_mean" in next(iter(f["sites"].values()))
        cols += ["GDOP mean", "PDOP mean"] if means else []
        for col in cols:
            table.add_column(col, no_wrap=(col == "site"))
        for name, s in f["sites"].items():
            extra = [_num(s["gdop_mean"]), _num(s["pdop_mean"])] if means else []
            table.add_row(name, f"{float(ds['site_lat'].sel(site=name)):.2f}",
                          f"{float(ds['site_lon'].sel(site=name)):.2f}", _pct(s["availability"]),
                          _hours(s["max_outage_s"]), _num(s["pdop_p95"]), _num(s["mean_in_view"]),
                          *extra)
        console.print(table)


def _print_service_volume(console, ds, rows: list[dict]) -> None:
    a = ds.attrs
    console.print(
        f"{a['scenario']}: {a['n_satellites']} satellites, {a['n_epochs']} epochs at "
        f"{a['step_s']:g} s, {a['region']}, {a['grid_deg']:g} deg cells, shells "
        f"{', '.join(f'{h:g}' for h in ds['shell_km'].values)} km, mask "
        f"{a['shell_elevation_mask']}", highlight=False, soft_wrap=True)
    table = Table(title="coverage requirements over the service volume")
    for col in ("requirement", "shell", "cells", "area met", "least share", "mean share",
                "status"):
        table.add_column(col)
    for r in rows:
        volume = r["shell_km"] != r["shell_km"]  # NaN: the whole volume
        table.add_row(r["requirement"], "volume" if volume else f"{r['shell_km']:g} km",
                      str(r["cells"]), _pct(r["area_share_met"]), _pct(r["min_share"]),
                      "" if volume else _pct(r["mean_share"]), r["status"])
    console.print(table)
