"""Reference: the per-point coverage statistics kernel as it was before the single-pass
histogram selection (issue 15 target 5, t-pct).

`_stats_block` and its helpers of lunanav.signal.coverage_statistics at main 89540ab (tile
transposition, SIMD epoch pass over the points, compaction, 512-bin radix selection with one
gather pass per order-statistic pair), kept only as the oracle the tests compare the new
statistics against bit for bit and the benchmark times them against. Input checks and result
assembly (`_check_inputs`, `check_settings`, `result_buffers`, `statistics_dict`), the
scalar helpers (`lerp_linear`, `select_kth`) and the coverage kernel's block (`_grid_block`,
for `surface_grid_statistics_reference`, the fused path with these statistics) are the
product's.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from lunanav.signal.coverage_fused import FUSED_CHUNK
from lunanav.signal.coverage_kernel import _grid_block, grid_kernel_inputs
from lunanav.signal.coverage_statistics import (
    _AVAIL,
    _FIX,
    _MEAN0,
    _MEAN_N,
    _P0,
    DEFAULT_CHUNK,
    DOP_LIMITS,
    _check_inputs,
    check_settings,
    result_buffers,
    statistics_dict,
)
from lunanav.signal.grid_statistics import lerp_linear, select_kth

_N_BINS = 512
_TILE = 16

_jit = nb.njit(cache=True, error_model="numpy")


@_jit
def _min_from(a, start, stop):
    best = a[start]
    for i in range(start + 1, stop):
        if a[i] < best:
            best = a[i]
    return best


@_jit
def _select_sorted(row, k):
    """(p50, p95) of row[:k] by quickselect (numpy "linear", float64); row reordered."""
    pos50, pos95 = (k - 1) * 0.50, (k - 1) * 0.95  # numpy: virtual index (n - 1) q
    lo50, lo95 = int(math.floor(pos50)), int(math.floor(pos95))
    select_kth(row, 0, k - 1, lo50)
    a50 = np.float64(row[lo50])
    b50 = np.float64(_min_from(row, lo50 + 1, k)) if lo50 + 1 < k else a50
    if lo95 > lo50:  # row[lo50+1:] holds the values above the median
        select_kth(row, lo50 + 1, k - 1, lo95)
    a95 = np.float64(row[lo95])
    b95 = np.float64(_min_from(row, lo95 + 1, k)) if lo95 + 1 < k else a95
    return lerp_linear(a50, b50, pos50 - lo50), lerp_linear(a95, b95, pos95 - lo95)


@_jit
def _gather_bin(row, key, k, kmin, shift, b, cand):
    """Copy the values of row[:k] whose key falls in bin b to cand; returns their number."""
    n = 0
    for i in range(k):  # branch-free compaction
        cand[n] = row[i]
        n += ((key[i] - kmin) >> shift) == b
    return n


@_jit
def _order_stats_pair(row, key, k, kmin, shift, hist, rank, cand):
    """(x_(rank), x_(rank+1)) of row[:k] (0-based order statistics; x_(rank) twice when rank
    is the last), from the histogram of the keys: each bin's values are gathered at most
    once and selected among themselves only."""
    b, below = 0, 0  # below: number of values in the bins before b
    while below + hist[b] <= rank:
        below += hist[b]
        b += 1
    n = _gather_bin(row, key, k, kmin, shift, b, cand)
    r = rank - below
    select_kth(cand, 0, n - 1, r)
    lo = np.float64(cand[r])
    if rank + 1 >= k:
        return lo, lo
    if r + 1 < n:  # the next one is in the same bin: the least above position r
        return lo, np.float64(_min_from(cand, r + 1, n))
    b += 1
    while hist[b] == 0:
        b += 1
    n = _gather_bin(row, key, k, kmin, shift, b, cand)
    return lo, np.float64(_min_from(cand, 0, n))


@_jit
def _percentiles_50_95(row, k, hist, cand):
    """(p50, p95) of the float32 row[:k] (numpy "linear", float64), exact, k >= 1.

    Radix selection: the bits of a float32 >= +0 read as uint32 order like the values, so
    a histogram of (bits - min bits) >> shift over len(hist) bins gives the bin and the rank
    inside it of every order statistic needed (positions floor(h) and floor(h) + 1 of
    h = (k - 1) q); each is then selected exactly among its bin's values only. Rows with a
    sign bit set (negative values or -0.0) take the plain quickselect instead.
    """
    key = row[:k].view(np.uint32)
    kmin, kmax = key[0], key[0]
    for i in range(1, k):
        kmin = min(kmin, key[i])
        kmax = max(kmax, key[i])
    if kmax >= np.uint32(0x80000000):
        return _select_sorted(row, k)
    n_bins = hist.shape[0]
    shift = np.uint32(0)
    while ((kmax - kmin) >> shift) >= n_bins:
        shift += np.uint32(1)
    hist[:] = 0
    for i in range(k):
        hist[(key[i] - kmin) >> shift] += 1
    pos50, pos95 = (k - 1) * 0.50, (k - 1) * 0.95  # numpy: virtual index (n - 1) q
    lo50, lo95 = int(math.floor(pos50)), int(math.floor(pos95))
    a50, b50 = _order_stats_pair(row, key, k, kmin, shift, hist, lo50, cand)
    a95, b95 = _order_stats_pair(row, key, k, kmin, shift, hist, lo95, cand)
    return lerp_linear(a50, b50, pos50 - lo50), lerp_linear(a95, b95, pos95 - lo95)


@_jit
def _transpose_tile(dops, p0, m, t0, t1, rows):
    """rows[d, j, t] = dops[d][t, p0 + j] for epochs t0 .. t1 - 1: each read is a run of m
    values of one epoch, each write a run of t1 - t0 epochs of one point (cache lines)."""
    for d in range(4):
        src = dops[d]
        for j in range(m):
            out = rows[d, j]
            for t in range(t0, t1):
                out[t] = src[t, p0 + j]


@_jit
def _epoch_pass(p0, m, t0, t1, dops, n_tracked, pdop_max, limits, acc, cnt, below_cnt):
    """Epochs t0 .. t1 - 1 of points p0 .. p0 + m - 1: update every counter, run length and
    sum, SIMD over the points (contiguous reads of each epoch's row).

    acc (4, m) float64: DOP sums over the fixes, in epoch order; cnt (6, m) int64: epochs
    available, current run, longest run, fixes, sum and min of n_tracked; below_cnt (2, L, m):
    fixes with GDOP, PDOP <= limit.
    """
    n_l = limits.shape[0]
    g_all, p_all, h_all, v_all = dops[0], dops[1], dops[2], dops[3]
    n_ok, run, best, n_fix = cnt[0], cnt[1], cnt[2], cnt[3]
    n_sum, n_min = cnt[4], cnt[5]
    s_g, s_p, s_h, s_v = acc[0], acc[1], acc[2], acc[3]
    for t in range(t0, t1):
        g_row, p_row = g_all[t, p0:p0 + m], p_all[t, p0:p0 + m]
        h_row, v_row, n_row = h_all[t, p0:p0 + m], v_all[t, p0:p0 + m], n_tracked[t, p0:p0 + m]
        for j in range(m):
            pd = p_row[j]
            fix = np.isfinite(pd)  # a fix: finite PDOP (the kernel sets all DOPs NaN together)
            ok = fix & (pd <= pdop_max)
            n_ok[j] += ok
            r = 0 if ok else run[j] + 1  # current outage, in epochs
            run[j] = r
            best[j] = max(best[j], r)
            n_fix[j] += fix
            n_sum[j] += n_row[j]
            n_min[j] = min(n_min[j], n_row[j])
            s_g[j] += g_row[j] if fix else 0.0  # float64 sums of the float32 values
            s_p[j] += pd if fix else 0.0
            s_h[j] += h_row[j] if fix else 0.0
            s_v[j] += v_row[j] if fix else 0.0
        for k in range(n_l):
            lim = limits[k]
            c_g, c_p = below_cnt[0, k], below_cnt[1, k]
            for j in range(m):
                fix = np.isfinite(p_row[j])
                c_g[j] += fix & (g_row[j] <= lim)
                c_p[j] += fix & (p_row[j] <= lim)


@_jit
def _compact_finite(row, n_t):
    """Move the finite values of row[:n_t] to its front, in order; returns their number."""
    n = 0
    for t in range(n_t):
        v = row[t]
        row[n] = v
        n += np.isfinite(v)
    return n


@_jit
def _stats_block(p0, m, dops, n_tracked, pdop_max, limits, all_pct, res, below, max_run,
                 min_n, q0):
    """Every statistic of points p0 .. p0 + m - 1 (one parallel work item), read from the
    columns q0 .. q0 + m - 1 of the (T, .) inputs (q0 = p0: the whole grid's arrays; a
    block-local buffer in lunanav.signal.coverage_fused)."""
    n_t, n_l = n_tracked.shape[0], limits.shape[0]
    rows = np.empty((4, m, n_t), dtype=np.float32)
    hist = np.empty(_N_BINS, dtype=np.int64)
    cand = np.empty(n_t, dtype=np.float32)
    acc = np.zeros((4, m))
    cnt = np.zeros((6, m), dtype=np.int64)
    cnt[5, :] = 127  # n_tracked is int8
    below_cnt = np.zeros((2, n_l, m), dtype=np.int64)
    for t0 in range(0, n_t, _TILE):  # each tile of the inputs is read from memory once
        t1 = min(t0 + _TILE, n_t)
        _transpose_tile(dops, q0, m, t0, t1, rows)
        _epoch_pass(q0, m, t0, t1, dops, n_tracked, pdop_max, limits, acc, cnt, below_cnt)
    for j in range(m):
        p = p0 + j
        n_fix = cnt[3, j]
        res[_AVAIL, p] = cnt[0, j] / n_t
        res[_FIX, p] = n_fix / n_t
        res[_MEAN_N, p] = cnt[4, j] / n_t
        max_run[p] = cnt[2, j]
        min_n[p] = cnt[5, j]
        for d in range(4):
            res[_MEAN0 + d, p] = acc[d, j] / n_fix if n_fix > 0 else np.nan
        for k in range(n_l):
            below[0, p, k] = below_cnt[0, k, j] / n_t
            below[1, p, k] = below_cnt[1, k, j] / n_t
        for d in range(4):
            if d != 1 and not all_pct:
                continue
            r = _P0 + 2 * d
            n_fin = _compact_finite(rows[d, j], n_t)  # percentiles over this DOP's finite
            if n_fin == 0:
                res[r, p] = np.nan
                res[r + 1, p] = np.nan
            else:
                res[r, p], res[r + 1, p] = _percentiles_50_95(rows[d, j], n_fin, hist, cand)


@nb.njit(parallel=True, cache=True)
def _stats_kernel(dops, n_tracked, pdop_max, limits, all_pct, block, res, below, max_run,
                  min_n):
    """prange over blocks of points (the body is one call: short parallel compile)."""
    n_p = n_tracked.shape[1]
    for b in nb.prange((n_p + block - 1) // block):
        p0 = b * block
        _stats_block(p0, min(block, n_p - p0), dops, n_tracked, pdop_max, limits, all_pct,
                     res, below, max_run, min_n, p0)


def one_pass_statistics_reference(dop_arrays, step_s, pdop_max, dop_percentiles=True,
                                  dop_limits=DOP_LIMITS, chunk=DEFAULT_CHUNK):
    """coverage_statistics.one_pass_statistics as at main 89540ab (same arguments, keys,
    dtypes)."""
    dops, n_tracked, lim = _check_inputs(dop_arrays, float(step_s), pdop_max, dop_limits,
                                         int(chunk))
    n_t, n_p = n_tracked.shape
    res, below, max_run, min_n = result_buffers(n_p, lim.size)
    _stats_kernel(dops, n_tracked, float(pdop_max), lim, bool(dop_percentiles), int(chunk),
                  res, below, max_run, min_n)
    return statistics_dict(res, below, max_run, min_n, n_t, step_s, dop_percentiles)


@nb.njit(cache=True, error_model="numpy")
def _fused_block(p0, m, sat, sat_norm, sat_unit, caps, ux, uy, uz, sin_mask, par, r2tab,
                 pat_ang, pat_gain, sweep, pdop_max, limits, all_pct, stats_block, res, below,
                 max_run, min_n):
    """coverage_fused._fused_block with this module's `_stats_block`."""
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
    n_p = ux.shape[0]
    for b in nb.prange((n_p + block - 1) // block):
        p0 = b * block
        _fused_block(p0, min(block, n_p - p0), sat, sat_norm, sat_unit, caps, ux, uy, uz,
                     sin_mask, par, r2tab, pat_ang, pat_gain, sweep, pdop_max, limits,
                     all_pct, stats_block, res, below, max_run, min_n)


def surface_grid_statistics_reference(sat_pos_me, lat_rad, lon_rad, elevation_mask_rad, payload,
                                      receiver, step_s, pdop_max, dop_percentiles=True,
                                      dop_limits=DOP_LIMITS, height_m=0.0, chunk=FUSED_CHUNK,
                                      stats_chunk=DEFAULT_CHUNK):
    """coverage_fused.surface_grid_statistics (the product's kernel block) with the
    statistics as at main 89540ab: what `lunanav coverage` computed before (benchmarks,
    tests; a drop-in for studies.coverage.surface_grid_statistics)."""
    lim = check_settings(float(step_s), pdop_max, dop_limits, int(stats_chunk))
    args = grid_kernel_inputs(sat_pos_me, lat_rad, lon_rad, elevation_mask_rad, payload,
                              receiver, int(chunk), height_m)
    n_t, n_p = args[0].shape[0], args[4].shape[0]
    if n_t == 0:
        raise ValueError("no epochs")
    res, below, max_run, min_n = result_buffers(n_p, lim.size)
    _fused_kernel(*args, int(chunk), float(pdop_max), lim, bool(dop_percentiles),
                  int(stats_chunk), res, below, max_run, min_n)
    return statistics_dict(res, below, max_run, min_n, n_t, float(step_s), dop_percentiles)
