"""Surface coverage of a scenario's constellation over its time grid, as an xarray dataset.

    scenario -> satellite states (pipeline.compute_states, MOON_ICRF) -> MOON_ME (r_me = R^T
    r_icrf) -> for each chunk of grid points: coverage_fused.surface_grid_statistics (numba:
    the DOPs of each block of points and their per-point statistics in one work item;
    surface_grid_statistics_terrain with a DEM horizon) -> (lat, lon) dataset

Per surface point (on the 1737.4 km sphere, height 0) and over the scenario's epochs:

- ``availability``: share of epochs with a fix (>= 4 tracked, well conditioned) and
  PDOP <= ``pdop_max``;
- ``max_outage_s``: the longest run of consecutive unavailable epochs times the step (a run
  touching the first or last epoch counts in full; a point never available reads
  T * step_s);
- ``pdop_p50``/``pdop_p95`` and, alongside, ``gdop_*``, ``hdop_*``, ``vdop_*`` percentiles
  (numpy "linear") over the epochs with a fix, NaN where there is none; HDOP/VDOP in local
  East/North/Up;
- ``fix_share`` (share of epochs with a fix, any PDOP), ``mean_in_view`` and
  ``min_in_view`` (satellites tracked);
- ``gdop_mean``, ``pdop_mean``, ``hdop_mean``, ``vdop_mean``: mean DOP over the epochs with a
  fix (published constellation designs quote mean GDOP), and ``gdop_below_share``,
  ``pdop_below_share`` along dim ``dop_limit``: share of all epochs with a fix and DOP <=
  the limit (default limits grid_statistics.DOP_LIMITS: 3, 5 (the ESA seed's GDOP < 5), 6, 10).

Receiver settings, elevation mask and tracking threshold come from the scenario's
``[payload]`` and ``[receiver]`` (the same link budget as ``lunanav run``). Tracking is
``visible & C/N0 >= tracking_threshold_dbhz`` at each epoch: the acquisition/tracking
hysteresis of ``lunanav run`` is not modelled (identical when both thresholds are equal, as
in the bundled scenarios; otherwise an upper bound on what is tracked).

Memory is bounded: no (T, P) DOP array exists (the fused kernel keeps 21 bytes per epoch and
point for one block of 128 points per thread, 3.9 MB at 1441 epochs; a full 1-degree grid
over one day at 60 s would take 1.96 GB); chunks of points give the progress bar.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import xarray as xr
from tqdm import tqdm

from lunanav.core.constants import DEG
from lunanav.core.frames import rotation_to_icrf
from lunanav.core.version import __version__
from lunanav.geometry.grids import SITES, LatLonGrid, PointGrid, Site, latlon_grid
from lunanav.scenario.build import build_payload, build_receiver
from lunanav.scenario.run import compute_states
from lunanav.signal.coverage_fused import (
    surface_grid_statistics,
    surface_grid_statistics_terrain,
)
from lunanav.signal.grid_statistics import DOP_LIMITS, EXTRA_DOP_KEYS
from lunanav.signal.linkbudget import assumption_attributes

#: statistics per point, in output order, with units and meaning.
STATISTICS: dict[str, tuple[str, str]] = {
    "availability": ("1", "share of epochs with a fix and PDOP <= pdop_max"),
    "max_outage_s": ("s", "longest run of consecutive unavailable epochs x step, at most the span"),
    "pdop_p50": ("1", "median PDOP over the epochs with a fix"),
    "pdop_p95": ("1", "95th percentile of PDOP over the epochs with a fix"),
    "gdop_p50": ("1", "median GDOP over the epochs with a fix"),
    "gdop_p95": ("1", "95th percentile of GDOP over the epochs with a fix"),
    "hdop_p50": ("1", "median HDOP (local East/North) over the epochs with a fix"),
    "hdop_p95": ("1", "95th percentile of HDOP over the epochs with a fix"),
    "vdop_p50": ("1", "median VDOP (local up) over the epochs with a fix"),
    "vdop_p95": ("1", "95th percentile of VDOP over the epochs with a fix"),
    "fix_share": ("1", "share of epochs with a fix (>= 4 tracked), any PDOP"),
    "mean_in_view": ("1", "mean number of satellites tracked"),
    "min_in_view": ("1", "least number of satellites tracked at any epoch"),
    "gdop_mean": ("1", "mean GDOP over the epochs with a fix"),
    "pdop_mean": ("1", "mean PDOP over the epochs with a fix"),
    "hdop_mean": ("1", "mean HDOP (local East/North) over the epochs with a fix"),
    "vdop_mean": ("1", "mean VDOP (local up) over the epochs with a fix"),
    "gdop_below_share": ("1", "share of all epochs with a fix and GDOP <= dop_limit"),
    "pdop_below_share": ("1", "share of all epochs with a fix and PDOP <= dop_limit"),
}
#: statistics with a trailing ``dop_limit`` dimension (one value per DOP limit).
LIMIT_STATISTICS = ("gdop_below_share", "pdop_below_share")
#: default bound on the (T, P) kernel outputs of one chunk of points, bytes.
CHUNK_BYTES = 256 * 2**20


@dataclass(frozen=True)
class CoverageInputs:
    """What the surface kernel needs from a scenario (SI units, MOON_ME satellites)."""

    sat_pos_me: np.ndarray  # (T, S, 3) m, body-fixed MOON_ME
    sat_names: tuple[str, ...]
    epochs: object  # lunanav.core.epochs.Epoch (T,)
    step_s: float
    elevation_mask_rad: float
    payload: object  # lunanav.signal.linkbudget.Payload
    receiver: object  # lunanav.signal.linkbudget.Receiver


def coverage_inputs(loaded, epochs=None) -> CoverageInputs:
    """Satellites of `loaded` on its time grid (or `epochs`) rotated into MOON_ME.

    The constellation, its frame, `exclude` and propagator come from
    `pipeline.compute_states`; the step (for outage lengths) is the scenario's ``step_s``
    (the grid is uniform in UTC) or the median TAI step of `epochs`; r_me = R^T r_icrf with R from
    `frames.rotation_to_icrf("MOON_ME", epochs)`. The elevation mask is the receiver's
    (``[receiver] elevation_mask_deg``), the default of surface users in ``lunanav run``.
    """
    states = compute_states(loaded, epochs)
    R, _ = rotation_to_icrf("MOON_ME", states.epochs)
    sat_me = np.einsum("tji,tsj->tsi", R, states.sat_pos_m)
    if epochs is None or len(epochs) < 2:  # the scenario grid: uniform in UTC
        step = float(loaded.model.scenario.step_s)
    else:  # a given grid: its typical TAI step, to the microsecond
        step = round(float(np.median(np.diff(epochs.tai_s))), 6)
    return CoverageInputs(
        np.ascontiguousarray(sat_me), tuple(states.sat_names), states.epochs, step,
        loaded.model.receiver.elevation_mask_deg * DEG, build_payload(loaded),
        build_receiver(loaded),
    )


def default_chunk_points(n_epochs: int, n_points: int) -> int:
    """Points per chunk so the chunk's (T, P) outputs stay within CHUNK_BYTES (multiple of
    128, the kernel's work item)."""
    per_point = 21 * max(1, n_epochs)
    chunk = max(128, (CHUNK_BYTES // per_point) // 128 * 128)
    return int(min(chunk, max(1, n_points)))


#: the statistics that need one more pass of the percentile kernel each (GDOP, HDOP, VDOP).


def statistic_keys(dop_percentiles: bool = True) -> tuple[str, ...]:
    """The STATISTICS computed with or without the GDOP/HDOP/VDOP percentiles."""
    extra = {f"{k}_p{q}" for k in EXTRA_DOP_KEYS for q in (50, 95)}
    return tuple(k for k in STATISTICS if dop_percentiles or k not in extra)


def check_dop_limits(dop_limits) -> tuple[float, ...]:
    """The DOP limits as a tuple of floats; ValueError unless non-empty, finite, > 0 and
    strictly increasing."""
    lim = tuple(float(x) for x in dop_limits)
    if not lim or not all(math.isfinite(x) and x > 0.0 for x in lim) \
            or any(b <= a for a, b in zip(lim, lim[1:], strict=False)):
        raise ValueError(f"DOP limits must be finite, > 0 and increasing, got {list(lim)}")
    return lim


def _limit_coord(dop_limits) -> dict:
    return {"dop_limit": ("dop_limit", np.asarray(check_dop_limits(dop_limits)), {
        "units": "1", "long_name": "DOP limit of the *_below_share statistics "
        "(share of all epochs with a fix and DOP <= limit)"})}


def point_statistics(
    inputs: CoverageInputs,
    lat_rad: np.ndarray,
    lon_rad: np.ndarray,
    pdop_max: float = 6.0,
    chunk_points: int | None = None,
    progress: bool = False,
    dop_percentiles: bool = True,
    dop_limits=DOP_LIMITS,
    height_m: float = 0.0,
    elevation_mask_rad: float | None = None,
    horizon_rad: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The STATISTICS (each (P,), LIMIT_STATISTICS (P, len(dop_limits))) of surface points
    (MOON_ME radians), chunk by chunk; `height_m` above the sphere (a service-volume shell)
    and `elevation_mask_rad` (default: the receiver's, `inputs.elevation_mask_rad`).

    Only one chunk's (T, chunk) DOP arrays exist at a time; `chunk_points` defaults to
    `default_chunk_points`. `progress` shows a tqdm bar over the chunks. With
    `dop_percentiles=False` the GDOP/HDOP/VDOP percentiles (one more percentile pass each,
    about a third of the time of a global run) are left out.
    """
    lat = np.ascontiguousarray(lat_rad, dtype=float).ravel()
    lon = np.ascontiguousarray(lon_rad, dtype=float).ravel()
    if lat.shape != lon.shape:
        raise ValueError(f"lat_rad and lon_rad must have the same size, got {lat.size}, {lon.size}")
    if not (pdop_max > 0.0):
        raise ValueError(f"pdop_max must be > 0, got {pdop_max}")
    n_t, n_p = inputs.sat_pos_me.shape[0], lat.size
    chunk = default_chunk_points(n_t, n_p) if chunk_points is None else int(chunk_points)
    if chunk < 1:
        raise ValueError("chunk_points must be >= 1")
    n_l = len(check_dop_limits(dop_limits))
    out = {k: np.empty((n_p, n_l) if k in LIMIT_STATISTICS else n_p,
                       dtype=np.int16 if k == "min_in_view" else np.float64)
           for k in statistic_keys(dop_percentiles)}
    starts = range(0, n_p, chunk)
    if progress and len(starts) > 1:
        starts = tqdm(starts, desc="coverage", unit="chunk", total=len(starts))
    for p0 in starts:
        sl = slice(p0, min(p0 + chunk, n_p))
        mask = inputs.elevation_mask_rad if elevation_mask_rad is None else elevation_mask_rad
        # fused kernel + statistics: no (T, chunk) DOP arrays
        if horizon_rad is None:
            stats = surface_grid_statistics(inputs.sat_pos_me, lat[sl], lon[sl], mask,
                                            inputs.payload, inputs.receiver, inputs.step_s,
                                            pdop_max, dop_percentiles, dop_limits, height_m)
        else:  # --terrain
            stats = surface_grid_statistics_terrain(
                inputs.sat_pos_me, lat[sl], lon[sl], mask, horizon_rad[sl], inputs.payload,
                inputs.receiver, inputs.step_s, pdop_max, dop_percentiles, dop_limits)
        for key, val in stats.items():
            out[key][sl] = val
    return out


def _settings_attrs(loaded, inputs: CoverageInputs, pdop_max: float) -> dict:
    """Dataset attributes: what was computed, from which scenario, with which settings."""
    m = loaded.model
    rx, pay = inputs.receiver, inputs.payload
    rx_spec = m.receiver
    utc = inputs.epochs.utc_iso(3)
    attrs = {
        "title": f"lunanav surface coverage: {m.scenario.name}",
        "lunanav_version": __version__,
        "scenario": m.scenario.name,
        "scenario_source": str(loaded.source),
        "constellation": ", ".join(inputs.sat_names),
        "n_satellites": len(inputs.sat_names),
        "constellation_source": (m.constellation.preset if m.constellation.preset
                                 else "walker" if m.constellation.walker else "satellites"),
        "propagator": m.constellation.propagator,
        "frame": "MOON_ME (body-fixed); points on the R = 1737.4 km sphere, height 0",
        "start_utc": utc[0],
        "stop_utc": utc[-1],
        "n_epochs": len(inputs.epochs),
        "step_s": inputs.step_s,
        "pdop_max": float(pdop_max),
        "availability_definition": (
            "share of epochs with >= 4 tracked satellites, cond(G'WG) <= 1e12 and "
            "PDOP <= pdop_max"),
        "dop_mean_definition": (
            "<dop>_mean: arithmetic mean of the DOP over the epochs with a fix (NaN where "
            "none); <dop>_below_share: share of all epochs with a fix and DOP <= dop_limit "
            "(no fix counts as not below); summary figures weight cells by area"),
        "elevation_mask_deg": float(rx_spec.elevation_mask_deg),
        "tracking_threshold_dbhz": float(rx.tracking_threshold_dbhz),
        "acquisition_threshold_dbhz": float(rx.acquisition_threshold_dbhz),
        "tracking_model": (
            "tracked = not occulted & elevation >= mask & inside the transmit beam & "
            "C/N0 >= tracking threshold, per epoch (acquisition hysteresis not modelled)"),
        "receiver_noise_figure_db": float(rx.noise_figure_db),
        "receiver_antenna_noise_temperature_k": float(rx.antenna_noise_temperature_k),
        "receiver_other_losses_db": float(rx.other_losses_db),
        "receiver_pattern_off_boresight_deg": np.degrees(rx.pattern.angles_rad),
        "receiver_pattern_gain_dbi": np.asarray(rx.pattern.gains_dbi, dtype=float),
        "receiver_antenna": "zenith-pointing (boresight = local up)",
        "payload_eirp_dbw": float(pay.eirp_dbw),
        "payload_beam_half_angle_deg": float(np.degrees(pay.beam.half_angle_rad)),
        "payload_tx_gain_dbi": float(m.payload.tx_gain_dbi),
        "payload_frequency_hz": float(pay.frequency_hz),
    }
    # the link-budget terms that are lunanav's, not the seeds' (as results.nc lists them)
    attrs.update(assumption_attributes(rx, rx_spec.antenna_pattern is None))
    return attrs


def _stat_vars(stats: dict, dims: tuple, shape: tuple, pdop_max: float) -> dict:
    out = {}
    for key, (units, long_name) in STATISTICS.items():
        if key not in stats:
            continue
        a = {"units": units, "long_name": long_name.replace("pdop_max", f"{pdop_max:g}")}
        if key in LIMIT_STATISTICS:  # (..., dop_limit)
            n_l = stats[key].shape[-1]
            out[key] = ((*dims, "dop_limit"), stats[key].reshape((*shape, n_l)), a)
        else:
            out[key] = (dims, stats[key].reshape(shape), a)
    return out


def site_statistics(inputs: CoverageInputs, sites: dict[str, Site], pdop_max: float,
                    dop_limits=DOP_LIMITS, terrain=None) -> xr.Dataset:
    """The STATISTICS at named sites, as variables ``site_<stat>`` along dim ``site``."""
    names = list(sites)
    lat = np.array([sites[n].lat_rad for n in names])
    lon = np.array([sites[n].lon_rad for n in names])
    horizon = None if terrain is None else terrain.point_horizon(lat, lon)
    stats = point_statistics(inputs, lat, lon, pdop_max, dop_limits=dop_limits,
                             horizon_rad=horizon)
    data = {f"site_{k}": v
            for k, v in _stat_vars(stats, ("site",), (len(names),), pdop_max).items()}
    coords = {
        "site": ("site", names),
        "site_lat": ("site", lat / DEG, {"units": "degrees_north"}),
        "site_lon": ("site", lon / DEG, {"units": "degrees_east"}),
        "site_source": ("site", [sites[n].source for n in names]),
        **_limit_coord(dop_limits),
    }
    return xr.Dataset(data, coords=coords)


def run_coverage(
    loaded,
    grid_deg: float = 1.0,
    pdop_max: float = 6.0,
    lat_min: float = -90.0,
    lat_max: float = 90.0,
    lon_min: float = -180.0,
    lon_max: float = 180.0,
    chunk_points: int | None = None,
    progress: bool = False,
    sites: dict[str, Site] | None = None,
    inputs: CoverageInputs | None = None,
    dop_percentiles: bool = True,
    dop_limits=DOP_LIMITS,
    terrain=None,
) -> xr.Dataset:
    """Surface coverage of `loaded` on a lat/lon grid of ``grid_deg`` cells (degrees).

    Returns a dataset with dims ``lat``, ``lon`` (cell centres, degrees; ``lat_bounds``,
    ``lon_bounds`` the cell edges), every entry of STATISTICS as a (lat, lon) variable,
    ``cell_area_m2`` (lat, lon), the statistics at `sites` (default SITES: every named site,
    inside the region or not) along dim ``site``, and attributes documenting the settings.
    `inputs` (from `coverage_inputs`) skips recomputing the states; `dop_percentiles=False`
    leaves out the GDOP/HDOP/VDOP percentiles (faster); `dop_limits` are the limits of the
    ``gdop_below_share``/``pdop_below_share`` statistics (dim ``dop_limit``); `terrain` (a
    `lunanav.studies.coverage_terrain.CoverageTerrain`) adds a DEM horizon at every cell and
    site. ValueError for a bad grid (see grids.latlon_grid), pdop_max <= 0 or bad DOP limits.
    """
    grid: LatLonGrid = latlon_grid(grid_deg, lat_min, lat_max, lon_min, lon_max)
    if not (pdop_max > 0.0):
        raise ValueError(f"pdop_max must be > 0, got {pdop_max}")
    inputs = coverage_inputs(loaded) if inputs is None else inputs
    pts = grid.points()
    horizon = None if terrain is None else terrain.grid_horizon(grid)
    stats = point_statistics(inputs, pts.lat_rad, pts.lon_rad, pdop_max, chunk_points, progress,
                             dop_percentiles, dop_limits, horizon_rad=horizon)
    return grid_dataset(loaded, inputs, grid, stats, grid_deg, pdop_max,
                        (lat_min, lat_max, lon_min, lon_max), sites, dop_limits, terrain)


def grid_dataset(loaded, inputs: CoverageInputs, grid: LatLonGrid, stats: dict, grid_deg: float,
                 pdop_max: float, region: tuple[float, float, float, float],
                 sites: dict[str, Site] | None = None, dop_limits=DOP_LIMITS,
                 terrain=None) -> xr.Dataset:
    """The coverage dataset of `run_coverage` from the per-point `stats` of `grid` (each (P,)
    in `grid.points()` order; computed here or in chunks, lunanav.studies.coverage_chunks):
    the (lat, lon) variables, cell areas and bounds, the site statistics and the attributes.
    `region`: (lat_min, lat_max, lon_min, lon_max), degrees."""
    lat_min, lat_max, lon_min, lon_max = region
    dims = ("lat", "lon")
    data = _stat_vars(stats, dims, grid.shape, pdop_max)
    data["cell_area_m2"] = (dims, grid.area_m2,
                            {"units": "m2", "long_name": "cell area on the sphere"})
    coords = {
        "lat": ("lat", grid.lat_deg, {"units": "degrees_north",
                                      "long_name": "cell centre latitude (MOON_ME)"}),
        "lon": ("lon", grid.lon_deg, {"units": "degrees_east",
                                      "long_name": "cell centre longitude (MOON_ME)"}),
        "lat_bounds": (("lat", "bounds"), np.stack(
            [grid.lat_edges_rad[:-1], grid.lat_edges_rad[1:]], -1) / DEG,
            {"units": "degrees_north"}),
        "lon_bounds": (("lon", "bounds"), np.stack(
            [grid.lon_edges_rad[:-1], grid.lon_edges_rad[1:]], -1) / DEG,
            {"units": "degrees_east"}),
        **_limit_coord(dop_limits),
    }
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update(_settings_attrs(loaded, inputs, pdop_max))
    ds.attrs.update(grid="latitude/longitude cell centres", grid_deg=float(grid_deg),
                    region=f"lat {lat_min:g}..{lat_max:g}, lon {lon_min:g}..{lon_max:g} deg")
    if sites is None:  # every named site, plus the scenario's own surface users
        sites = dict(SITES)
        for u in loaded.model.users:
            if getattr(u, "kind", None) != "surface":
                continue
            same = sites.get(u.name)
            if same is not None and (same.lat_deg, same.lon_deg) == (u.lat_deg, u.lon_deg):
                continue
            name = u.name if same is None else f"{u.name} (scenario)"
            sites[name] = Site(name, u.lat_deg, u.lon_deg, "scenario surface user")
    if sites:
        ds = ds.merge(site_statistics(inputs, sites, pdop_max, dop_limits, terrain))
    if terrain is not None:
        ds.attrs.update(terrain.attrs())
    return ds


def run_coverage_points(
    loaded,
    grid: PointGrid,
    pdop_max: float = 6.0,
    chunk_points: int | None = None,
    progress: bool = False,
    inputs: CoverageInputs | None = None,
    dop_limits=DOP_LIMITS,
) -> xr.Dataset:
    """The same statistics on any point grid (equal-area, polar cap), along dim ``point``,
    with ``lat``, ``lon`` (degrees) and ``area_m2`` per point."""
    if not (pdop_max > 0.0):
        raise ValueError(f"pdop_max must be > 0, got {pdop_max}")
    inputs = coverage_inputs(loaded) if inputs is None else inputs
    stats = point_statistics(inputs, grid.lat_rad, grid.lon_rad, pdop_max, chunk_points, progress,
                             dop_limits=dop_limits)
    data = _stat_vars(stats, ("point",), (len(grid),), pdop_max)
    data["area_m2"] = ("point", grid.area_m2, {"units": "m2"})
    ds = xr.Dataset(data, coords={"lat": ("point", grid.lat_deg, {"units": "degrees_north"}),
                                  "lon": ("point", grid.lon_deg, {"units": "degrees_east"}),
                                  **_limit_coord(dop_limits)})
    ds.attrs.update(_settings_attrs(loaded, inputs, pdop_max))
    ds.attrs.update(grid=grid.kind)
    return ds


def area_weighted(ds: xr.Dataset, var: str, where=None) -> float:
    """Area-weighted mean of `var` over the cells (or points) selected by `where` (a boolean
    array like `var`), NaN cells left out; NaN if nothing is selected."""
    area = ds["cell_area_m2"] if "cell_area_m2" in ds else ds["area_m2"]
    v = ds[var].values
    a = np.broadcast_to(area.values, v.shape)
    sel = np.isfinite(v) if where is None else (np.asarray(where) & np.isfinite(v))
    if not sel.any():
        return float("nan")
    return float((v[sel] * a[sel]).sum() / a[sel].sum())


def summary(ds: xr.Dataset, cap_lat_deg: float = -80.0, good: float = 0.9) -> dict:
    """Headline figures of a lat/lon coverage dataset (area-weighted over the grid's cells).

    - ``mean_availability``; ``area_share_good``: share of the area with availability >=
      `good`; ``min_availability``; ``worst_outage_s``; ``median_pdop_p95`` (cells);
    - the south polar cap (cell centres at or below `cap_lat_deg`): ``cap_*`` the same, or
      NaN where the grid has no cell there; ``cap_cells``;
    - ``mean_gdop_mean``, ``mean_pdop_mean``: area-weighted mean over the cells with a fix
      of each cell's mean DOP (over its epochs with a fix); ``gdop_below_share`` /
      ``pdop_below_share``: {limit: area-weighted time share with DOP <= limit}; the same
      with ``cap_`` for the polar cap (when the dataset has them);
    - ``sites``: {name: {availability, max_outage_s, pdop_p95, mean_in_view, gdop_mean,
      pdop_mean}} if present.
    """
    av = ds["availability"]
    area = np.broadcast_to(ds["cell_area_m2"].values, av.shape)
    lat2d = np.broadcast_to(ds["lat"].values[:, None], av.shape)
    out = {
        "grid_cells": int(av.size),
        "grid_area_m2": float(area.sum()),
        "mean_availability": area_weighted(ds, "availability"),
        "area_share_good": float(area[av.values >= good].sum() / area.sum()),
        "min_availability": float(np.nanmin(av.values)),
        "worst_outage_s": float(np.nanmax(ds["max_outage_s"].values)),
        "median_pdop_p95": float(np.nanmedian(ds["pdop_p95"].values))
        if np.isfinite(ds["pdop_p95"].values).any() else float("nan"),
        "good": good,
        "cap_lat_deg": cap_lat_deg,
    }
    cap = lat2d <= cap_lat_deg
    out["cap_cells"] = int(cap.sum())
    if cap.any():
        out["cap_mean_availability"] = area_weighted(ds, "availability", cap)
        out["cap_area_share_good"] = float(area[cap & (av.values >= good)].sum() / area[cap].sum())
        out["cap_min_availability"] = float(np.nanmin(av.values[cap]))
        out["cap_worst_outage_s"] = float(np.nanmax(ds["max_outage_s"].values[cap]))
        p95 = ds["pdop_p95"].values[cap]
        out["cap_median_pdop_p95"] = (float(np.nanmedian(p95)) if np.isfinite(p95).any()
                                      else float("nan"))
    else:
        for k in ("mean_availability", "area_share_good", "min_availability", "worst_outage_s",
                  "median_pdop_p95"):
            out[f"cap_{k}"] = float("nan")
    if "gdop_mean" in ds:
        for prefix, where in (("", None), ("cap_", cap)):
            if where is not None and not where.any():
                for k in ("mean_gdop_mean", "mean_pdop_mean"):
                    out[prefix + k] = float("nan")
                continue
            for k in ("gdop", "pdop"):
                out[f"{prefix}mean_{k}_mean"] = area_weighted(ds, f"{k}_mean", where)
                out[f"{prefix}{k}_below_share"] = {
                    f"{lim:g}": area_weighted(ds.sel(dop_limit=lim), f"{k}_below_share", where)
                    for lim in ds["dop_limit"].values}
    if "site" in ds.dims:
        keys = ("availability", "max_outage_s", "pdop_p95", "mean_in_view")
        keys += tuple(k for k in ("gdop_mean", "pdop_mean") if f"site_{k}" in ds)
        out["sites"] = {
            str(s): {k: float(ds[f"site_{k}"].sel(site=s)) for k in keys}
            for s in ds["site"].values
        }
    return out
