"""The coverage kernel and the per-point statistics FUSED: no (T, P) DOP array exists.

``surface_grid_statistics`` returns exactly ``one_pass_statistics(surface_grid_dop(...))``
(same keys, order, dtypes and values, bit for bit) from one compiled ``prange`` over blocks of
``chunk`` grid points. Each work item

1. runs ``coverage_kernel._grid_block`` (visibility, tracking, DOPs of every epoch) for its
   points into block-local (T, chunk) buffers (int8 n_tracked, float32 GDOP .. TDOP), and
2. reduces them at once with ``coverage_statistics._stats_block`` (counters, run lengths,
   sums, exact radix-selection percentiles), in sub-blocks of ``stats_chunk`` points,

so the DOPs go from the kernel to the statistics through a buffer that is still in cache
instead of through main memory. The points are taken in Z-order (`coverage_cull.
compact_order`: a block is a compact patch of the sphere, which the culling skips better
than a strip of a latitude row) and the statistics permuted back to the caller's order.
Both steps are the unfused functions themselves, with a column offset (q0) into the
buffers; every value of a point depends only on that point's epochs (the culling adds only
zeros, the statistics are per point, sums in epoch order), so the result depends neither on
the block sizes nor on the point order.

Memory: per work item 21 B x T x chunk of DOP buffers (3.9 MB for 1441 epochs x 128 points)
plus the statistics' 16 B x T x stats_chunk rows (1.5 MB for 64 points), times the number of
threads; the two-step path held 21 B x T x P per chunk of P points (256 MiB by default).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from lunanav.signal.coverage_cull import compact_order
from lunanav.signal.coverage_kernel import _grid_block, grid_kernel_inputs
from lunanav.signal.coverage_statistics import (
    DEFAULT_CHUNK,
    DOP_LIMITS,
    _stats_block,
    check_settings,
    result_buffers,
    statistics_dict,
)
from lunanav.signal.coverage_terrain_kernel import _block as _terrain_block
from lunanav.signal.coverage_terrain_kernel import terrain_kernel_inputs
from lunanav.signal.linkbudget import Payload, Receiver

#: default grid points per work item (the kernel's block; surface_grid_dop's chunk).
FUSED_CHUNK = 128


@nb.njit(cache=True, error_model="numpy")
def _fused_block(p0, m, sat, sat_norm, sat_unit, caps, ux, uy, uz, sin_mask, par, r2tab,
                 pat_ang, pat_gain, sweep, pdop_max, limits, all_pct, stats_block, res, below,
                 max_run, min_n):
    """DOPs of points p0 .. p0 + m - 1 at every epoch into (T, m) buffers, then their
    statistics into res/below/max_run/min_n at p0 .. p0 + m - 1 (one parallel work item)."""
    n_t = sat.shape[0]
    n_out = np.zeros((n_t, m), dtype=np.int8)
    g, p, h = (np.empty((n_t, m), dtype=np.float32), np.empty((n_t, m), dtype=np.float32),
               np.empty((n_t, m), dtype=np.float32))
    v, td = np.empty((n_t, m), dtype=np.float32), np.empty((n_t, m), dtype=np.float32)
    _grid_block(p0, m, sat, sat_norm, sat_unit, caps, ux, uy, uz, sin_mask, par, r2tab, pat_ang,
                pat_gain, sweep, n_out, g, p, h, v, td, 0)
    dops = (g, p, h, v)
    for q0 in range(0, m, stats_block):
        _stats_block(p0 + q0, min(stats_block, m - q0), dops, n_out, pdop_max, limits, all_pct,
                     res, below, max_run, min_n, q0)


@nb.njit(parallel=True, cache=True)
def _fused_kernel(sat, sat_norm, sat_unit, caps, ux, uy, uz, sin_mask, par, r2tab, pat_ang,
                  pat_gain, sweep, block, pdop_max, limits, all_pct, stats_block, res, below,
                  max_run, min_n):
    """prange over blocks of grid points (the body is one call: short parallel compile)."""
    n_p = ux.shape[0]
    for b in nb.prange((n_p + block - 1) // block):
        p0 = b * block
        _fused_block(p0, min(block, n_p - p0), sat, sat_norm, sat_unit, caps, ux, uy, uz,
                     sin_mask, par, r2tab, pat_ang, pat_gain, sweep, pdop_max, limits,
                     all_pct, stats_block, res, below, max_run, min_n)


def surface_grid_statistics(
    sat_pos_me: np.ndarray,
    lat_rad: np.ndarray,
    lon_rad: np.ndarray,
    elevation_mask_rad,
    payload: Payload,
    receiver: Receiver,
    step_s: float,
    pdop_max: float,
    dop_percentiles: bool = True,
    dop_limits=DOP_LIMITS,
    height_m: float = 0.0,
    chunk: int = FUSED_CHUNK,
    stats_chunk: int = DEFAULT_CHUNK,
) -> dict[str, np.ndarray]:
    """``one_pass_statistics(surface_grid_dop(sat_pos_me, lat_rad, lon_rad,
    elevation_mask_rad, payload, receiver, height_m=height_m), step_s, pdop_max,
    dop_percentiles, dop_limits)`` without the (T, P) arrays: the same dict, bit for bit.

    Arguments as those two functions (sat_pos_me (T, S, 3) MOON_ME m, lat/lon (P,) rad);
    `chunk`: grid points per parallel work item; `stats_chunk`: points per statistics
    sub-block inside it. ValueError (one line) for what either function rejects.
    """
    lim = check_settings(float(step_s), pdop_max, dop_limits, int(stats_chunk))
    lat, lon, mask, perm = _compact(lat_rad, lon_rad, elevation_mask_rad)
    args = grid_kernel_inputs(sat_pos_me, lat, lon, mask, payload, receiver, int(chunk),
                              height_m)
    n_t, n_p = args[0].shape[0], args[4].shape[0]
    if n_t == 0:
        raise ValueError("no epochs")
    res, below, max_run, min_n = result_buffers(n_p, lim.size)
    _fused_kernel(*args, int(chunk), float(pdop_max), lim, bool(dop_percentiles),
                  int(stats_chunk), res, below, max_run, min_n)
    return _in_order(statistics_dict(res, below, max_run, min_n, n_t, float(step_s),
                                     dop_percentiles), perm)


def _compact(lat_rad, lon_rad, mask, *per_point):
    """(lat, lon, mask, perm, *per_point) with the points in `compact_order` (perm None and
    everything as given where lat and lon differ in size: the kernel's checks report it);
    a per-point mask and the `per_point` arrays (rows = points) permuted alike."""
    lat = np.asarray(lat_rad, dtype=float).ravel()
    lon = np.asarray(lon_rad, dtype=float).ravel()
    if lat.size != lon.size or lat.size < 2:
        return (lat_rad, lon_rad, mask, None, *per_point)
    perm = compact_order(lat, lon)
    if np.ndim(mask) > 0:
        mask = np.broadcast_to(np.asarray(mask, dtype=float).ravel(), lat.shape)[perm]
    rows = tuple(np.asarray(a)[perm] if np.ndim(a) > 0 and len(a) == lat.size else a
                 for a in per_point)
    return (lat[perm], lon[perm], mask, perm, *rows)


def _in_order(stats: dict, perm) -> dict:
    """The statistics (rows = points in `compact_order`) back in the caller's point order."""
    if perm is None:
        return stats
    out = {}
    for key, val in stats.items():
        out[key] = np.empty_like(val)
        out[key][perm] = val
    return out


@nb.njit(cache=True, error_model="numpy")
def _fused_terrain_block(p0, m, sat, sat_norm, sat_unit, caps, ux, uy, uz, ex, ey, nx, ny, nz,
                         sin_mask, hz, sh, par, r2tab, pat_ang, pat_gain, pdop_max, limits,
                         all_pct, stats_block, res, below, max_run, min_n):
    """`_fused_block` with the terrain kernel's block (coverage_terrain_kernel._block)."""
    n_t = sat.shape[0]
    n_out = np.zeros((n_t, m), dtype=np.int8)
    dops5 = np.empty((5, n_t, m), dtype=np.float32)
    _terrain_block(p0, m, sat, sat_norm, sat_unit, caps, ux, uy, uz, ex, ey, nx, ny, nz,
                   sin_mask, hz, sh, par, r2tab, pat_ang, pat_gain, n_out, dops5, 0)
    dops = (dops5[0], dops5[1], dops5[2], dops5[3])
    for q0 in range(0, m, stats_block):
        _stats_block(p0 + q0, min(stats_block, m - q0), dops, n_out, pdop_max, limits, all_pct,
                     res, below, max_run, min_n, q0)


@nb.njit(parallel=True, cache=True)
def _fused_terrain_kernel(sat, sat_norm, sat_unit, caps, ux, uy, uz, ex, ey, nx, ny, nz,
                          sin_mask, hz, sh, par, r2tab, pat_ang, pat_gain, block, pdop_max,
                          limits, all_pct, stats_block, res, below, max_run, min_n):
    n_p = ux.shape[0]
    for b in nb.prange((n_p + block - 1) // block):
        p0 = b * block
        _fused_terrain_block(p0, min(block, n_p - p0), sat, sat_norm, sat_unit, caps, ux, uy,
                             uz, ex, ey, nx, ny, nz, sin_mask, hz, sh, par, r2tab, pat_ang,
                             pat_gain, pdop_max, limits, all_pct, stats_block, res, below,
                             max_run, min_n)


def surface_grid_statistics_terrain(
    sat_pos_me: np.ndarray,
    lat_rad: np.ndarray,
    lon_rad: np.ndarray,
    elevation_mask_rad,
    horizon_rad: np.ndarray,
    payload: Payload,
    receiver: Receiver,
    step_s: float,
    pdop_max: float,
    dop_percentiles: bool = True,
    dop_limits=DOP_LIMITS,
    chunk: int = FUSED_CHUNK,
    stats_chunk: int = DEFAULT_CHUNK,
) -> dict[str, np.ndarray]:
    """``one_pass_statistics(surface_grid_dop_terrain(sat_pos_me, lat_rad, lon_rad,
    elevation_mask_rad, horizon_rad, payload, receiver), step_s, pdop_max, dop_percentiles,
    dop_limits)`` fused as `surface_grid_statistics`: the same dict, bit for bit."""
    lim = check_settings(float(step_s), pdop_max, dop_limits, int(stats_chunk))
    lat, lon, mask, perm, horizon = _compact(lat_rad, lon_rad, elevation_mask_rad, horizon_rad)
    args = terrain_kernel_inputs(sat_pos_me, lat, lon, mask, horizon, payload, receiver,
                                 int(chunk))
    n_t = np.shape(sat_pos_me)[0]
    if n_t == 0:
        raise ValueError("no epochs")
    n_p = 0 if args is None else args[4].shape[0]
    res, below, max_run, min_n = result_buffers(n_p, lim.size)
    if n_p:
        _fused_terrain_kernel(*args, int(chunk), float(pdop_max), lim, bool(dop_percentiles),
                              int(stats_chunk), res, below, max_run, min_n)
    return _in_order(statistics_dict(res, below, max_run, min_n, n_t, float(step_s),
                                     dop_percentiles), perm)
