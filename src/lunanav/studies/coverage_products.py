"""The products of `lunanav coverage` (and `lunanav.api.coverage`): the options' checks, the
headline figures and the files.

Writes `coverage.nc` (dims `lat`, `lon`: cell centres; `availability`, `max_outage_s`,
`pdop_p50`, `pdop_p95`, GDOP/HDOP/VDOP percentiles, `fix_share`, `mean_in_view`,
`min_in_view`, the mean DOPs `gdop_mean`/`pdop_mean`/`hdop_mean`/`vdop_mean` over the epochs
with a fix and the time shares `gdop_below_share`/`pdop_below_share` along `dop_limit`,
`cell_area_m2`, and the same statistics at the named sites along `site`; attributes:
receiver, mask, thresholds, time grid; see `lunanav.studies.coverage`),
`coverage_summary.json` (the headline figures) and the maps `availability_global.png`,
`pdop_p95_global.png`, `availability_south_polar.png`, `pdop_p95_south_polar.png`.

coverage.nc is written in a second thread while this one computes the summary and draws the
maps (netCDF4 releases the GIL in the netCDF-C/HDF5 calls, so the compression and the disk
write overlap the drawing; only that thread calls netCDF). The files are the same as written
one after the other; an error in either is raised here. The output folder checks the path
first and records coverage.nc once it is complete, after the summary and the maps (so
manifest.json lists the files in a fixed order: summary, maps, coverage.nc).

For a large run (`MAP_WORKER_MIN_POINT_EPOCHS` grid points x epochs or more: the global
1-degree day has 9.3e7) the maps are drawn in a second process, a
`lunanav.results.figure_pool.FigureWorker` started before the computation
(`start_map_worker`): it imports matplotlib while this process computes, then draws the maps
of pdop_p95 (and of the terrain variables) while this one writes coverage.nc (in its thread)
and the summary, and draws the availability maps. The maps are the same files either way.
"""

from __future__ import annotations

import json
import math
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from lunanav.core.atomic import active_folder
from lunanav.core.errors import LunanavError
from lunanav.results.datasets import write_netcdf, write_text_atomic
from lunanav.results.figure_pool import FigureWorker
from lunanav.results.maps import plot_coverage_maps
from lunanav.studies.coverage import summary
from lunanav.studies.coverage_terrain import cap_terrain_figures

#: grid points x epochs from which the maps are drawn in a worker started ahead (see the
#: module doc); below, the run is too short for the worker's imports (about 1 s of CPU) to hide
MAP_WORKER_MIN_POINT_EPOCHS = 10_000_000


class CoverageOptionError(LunanavError):
    """A `lunanav coverage` option has a value it does not accept."""

    def __init__(self, option: str, problem: str, allowed: str):
        super().__init__(f"{option}: {problem} (allowed: {allowed})")


def check_options(grid_deg: float, pdop_max: float, lat_min: float, lat_max: float,
                  lon_min: float, lon_max: float) -> None:
    """CoverageOptionError for the first option out of range."""
    if not (math.isfinite(grid_deg) and 0.0 < grid_deg <= 90.0):
        raise CoverageOptionError("--grid-deg", f"{grid_deg:g} is out of range",
                                  "0 < grid-deg <= 90 (degrees)")
    if not (math.isfinite(pdop_max) and 0.0 < pdop_max <= 1000.0):  # above: "any fix"
        raise CoverageOptionError("--pdop-max", f"{pdop_max:g} is out of range", "0 < x <= 1000")
    for opt, v in (("--lat-min", lat_min), ("--lat-max", lat_max)):
        if not (math.isfinite(v) and -90.0 <= v <= 90.0):
            raise CoverageOptionError(opt, f"{v:g} is out of range", "-90 .. 90 (degrees)")
    if not lat_min < lat_max:
        raise CoverageOptionError("--lat-min", f"{lat_min:g} is not below --lat-max {lat_max:g}",
                                  "lat-min < lat-max")
    for opt, v in (("--lon-min", lon_min), ("--lon-max", lon_max)):
        if not (math.isfinite(v) and -360.0 <= v <= 360.0):
            raise CoverageOptionError(opt, f"{v:g} is out of range", "-360 .. 360 (degrees)")
    if not lon_min < lon_max <= lon_min + 360.0:
        raise CoverageOptionError("--lon-min", f"{lon_min:g} .. {lon_max:g} is not a longitude "
                                  "range", "lon-min < lon-max <= lon-min + 360")


def parse_dop_limits(text: str) -> tuple[float, ...]:
    """`--dop-limits "3,5,6,10"` -> (3.0, 5.0, 6.0, 10.0); CoverageOptionError otherwise."""
    allowed = "comma-separated numbers > 0 in increasing order, e.g. 3,5,6,10"
    try:
        lim = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise CoverageOptionError("--dop-limits", f"'{text}' is not a list of numbers",
                                  allowed) from None
    if not all(math.isfinite(x) and x > 0.0 for x in lim) or any(
            b <= a for a, b in zip(lim, lim[1:], strict=False)):
        raise CoverageOptionError("--dop-limits", f"'{text}' is out of range", allowed)
    return lim


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def coverage_figures(ds, loaded, grid_deg: float, pdop_max: float, cap_lat: float) -> dict:
    """The headline figures of coverage_summary.json: the scenario and grid, then
    `lunanav.studies.coverage.summary` (region, south cap below `cap_lat`, sites)."""
    figures = summary(ds, cap_lat_deg=cap_lat)
    return {"scenario": loaded.model.scenario.name, "grid_deg": grid_deg,
            "pdop_max": pdop_max, "n_satellites": int(ds.attrs["n_satellites"]),
            "n_epochs": int(ds.attrs["n_epochs"]), "step_s": float(ds.attrs["step_s"]),
            **figures, **cap_terrain_figures(ds, cap_lat)}


def start_map_worker(loaded, cells: int, plots: bool) -> FigureWorker | None:
    """A FigureWorker for the maps of a run of `cells` grid points over `loaded`'s time grid,
    or None (no plots, a run too small to gain from it, or no process could be started)."""
    sc = loaded.model.scenario
    n_epochs = int(sc.duration_s // sc.step_s) + 1
    if not plots or cells * n_epochs < MAP_WORKER_MIN_POINT_EPOCHS:
        return None
    try:
        return FigureWorker("lunanav.results.maps")
    except OSError:  # no process can be started here: the maps are drawn in this one
        return None


def map_variables(ds) -> tuple[str, ...]:
    """The variables `lunanav coverage` maps (with --terrain, those without and the change)."""
    terrain = ("availability_no_terrain", "availability_terrain_change",
               "pdop_p95_no_terrain") if "availability_no_terrain" in ds else ()
    return ("availability", "pdop_p95", *terrain)


def write_coverage_outputs(ds, loaded, out: Path, grid_deg: float, pdop_max: float,
                           cap_lat: float, plots: bool = True,
                           worker: FigureWorker | None = None) -> tuple[dict, list[Path]]:
    """coverage.nc, coverage_summary.json and (with `plots`) the maps into `out`; returns the
    figures and the paths written (coverage.nc in a second thread, the maps in `worker` if
    given: see the module doc)."""
    written = [out / "coverage.nc", out / "coverage_summary.json"]
    folder = active_folder()
    if folder is not None:  # checked here; recorded below once written (see module doc)
        folder.will_write(written[0])
        for var in map_variables(ds) if plots and worker is not None else ():
            for kind in ("global", "south_polar"):
                folder.will_write(out / f"{var}_{kind}.png")
    maps = None
    if plots and worker is not None:  # only what its maps read goes to the worker
        variables = map_variables(ds)[1:]  # this process draws the first (see the module doc)
        small = ds.drop_vars([v for v in ds.data_vars if v not in variables])
        maps = worker.submit(plot_coverage_maps, small, out, variables)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="coverage-nc") as pool:
        nc = pool.submit(write_netcdf, ds, written[0])  # a thread: no active output folder
        try:
            figures = coverage_figures(ds, loaded, grid_deg, pdop_max, cap_lat)
            write_text_atomic(written[1], json.dumps(_json_safe(figures), indent=2) + "\n")
            if maps is not None:
                written += plot_coverage_maps(ds, out, map_variables(ds)[:1])
                drawn = maps.result()
                for p in drawn if folder is not None else ():
                    folder.wrote(p)
                written += drawn
            elif plots:
                written += plot_coverage_maps(ds, out, map_variables(ds))
        finally:
            nc.result()  # coverage.nc's error first, if both failed
    if folder is not None:
        folder.wrote(written[0])
    return figures, written
