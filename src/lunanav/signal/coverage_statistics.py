"""Every per-point coverage statistic in ONE compiled pass over the epochs, all DOP kinds.

``one_pass_statistics`` takes the (T, P) arrays of ``coverage_kernel.surface_grid_dop``
(``n_tracked`` int8, ``gdop``/``pdop``/``hdop``/``vdop`` float32, NaN where there is no fix)
and returns, per grid point (P,), exactly what ``grid_statistics.multi_pass_statistics`` returns
today from five compiled passes and two numpy reductions:

- ``availability``: share of epochs with a fix (finite PDOP) and PDOP <= pdop_max;
- ``max_outage_s``: longest run of consecutive unavailable epochs x step_s, at most the span
  (T - 1) x step_s (a run touching the first or last epoch counts in full);
- ``<dop>_p50``, ``<dop>_p95`` for dop in pdop, gdop, hdop, vdop: percentiles over the epochs
  where that DOP is finite, numpy's default "linear" method (Hyndman & Fan 1996 type 7):
  with the k finite values sorted, position h = (k - 1) q, x = v[floor h] + (h - floor h)
  (v[floor h + 1] - v[floor h]), evaluated with numpy's own lerp rounding; NaN where k = 0;
- ``fix_share``, ``mean_in_view``, ``min_in_view`` (int16);
- ``gdop_mean`` .. ``vdop_mean``: float64 sums in epoch order over the fixes / their number;
- ``gdop_below_share``, ``pdop_below_share`` (P, L): share of all epochs with a fix and
  DOP <= limit.

How: ``prange`` over blocks of ``chunk`` points (both cores). A block first copies its tile of
the four DOP arrays into per-point rows with contiguous reads (float32; the order of float32
values is that of their exact float64 images, so selection on float32 is exact), then for
each point makes one loop over the epochs for every counter, run length and sum, compacting
the finite values to the front of each row, and finally takes the two order statistics of
each percentile by quickselect (Hoare partition, median-of-three pivot: O(k) expected) and
the neighbour above by a minimum over the upper part. No sort, no (T, P) temporary.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from lunanav.signal.grid_statistics import DOP_LIMITS, EXTRA_DOP_KEYS, lerp_linear, select_kth

__all__ = ["DOP_LIMITS", "EXTRA_DOP_KEYS", "STAT_DOP_KEYS", "one_pass_statistics"]

#: DOP kinds whose percentiles and means are computed, in the order of the kernel's rows.
STAT_DOP_KEYS = ("gdop", "pdop", "hdop", "vdop")
#: the DOPs whose percentiles `dop_percentiles=False` leaves out (as studies.coverage).
#: default points per parallel work item: 4 rows x 64 points x 1441 epochs x 4 B = 1.5 MB.
DEFAULT_CHUNK = 64
# rows of the float64 result matrix (the percentiles follow: 8 + 2 d + (0 | 1) for p50 | p95)
_AVAIL, _FIX, _MEAN_N, _MEAN0 = 0, 1, 2, 3
_P0 = _MEAN0 + 4
_N_ROWS = _P0 + 2 * 4
#: histogram bins of the radix selection (see _percentiles_50_95)
_N_BINS = 512
#: epochs per tile of the block transposition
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


def _check_inputs(dop_arrays, step_s, pdop_max, dop_limits, chunk):
    """(dops: 4-tuple of float32 (T, P), n_tracked int8 (T, P), limits (L,));
    ValueError with one line for anything the kernel cannot take."""
    missing = [k for k in (*STAT_DOP_KEYS, "n_tracked") if k not in dop_arrays]
    if missing:
        raise ValueError(f"dop_arrays lacks {missing} (give surface_grid_dop's output)")
    n_tracked = np.ascontiguousarray(dop_arrays["n_tracked"], dtype=np.int8)
    if any(np.asarray(dop_arrays[k]).dtype != np.float32 for k in STAT_DOP_KEYS):
        raise ValueError("gdop, pdop, hdop and vdop must be float32 (surface_grid_dop's output)")
    dops = tuple(np.ascontiguousarray(dop_arrays[k]) for k in STAT_DOP_KEYS)
    if n_tracked.ndim != 2 or any(a.shape != n_tracked.shape for a in dops):
        shapes = {k: np.shape(dop_arrays[k]) for k in (*STAT_DOP_KEYS, "n_tracked")}
        raise ValueError(f"gdop, pdop, hdop, vdop and n_tracked must all be (T, P), got {shapes}")
    if n_tracked.shape[0] == 0:
        raise ValueError("no epochs")
    return dops, n_tracked, check_settings(step_s, pdop_max, dop_limits, chunk)


def check_settings(step_s, pdop_max, dop_limits, chunk) -> np.ndarray:
    """The DOP limits (L,) float64; ValueError with one line for a bad step, pdop_max,
    limit or chunk (shared with lunanav.signal.coverage_fused)."""
    if not (math.isfinite(step_s) and step_s > 0.0):
        raise ValueError(f"step_s must be finite and > 0, got {step_s}")
    if not (pdop_max > 0.0):
        raise ValueError(f"pdop_max must be > 0, got {pdop_max}")
    lim = np.ascontiguousarray(dop_limits, dtype=np.float64).ravel()
    if lim.size == 0 or not np.all(np.isfinite(lim) & (lim > 0.0)):
        raise ValueError(f"DOP limits must be finite and > 0, got {list(lim)}")
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    return lim


def one_pass_statistics(
    dop_arrays: dict[str, np.ndarray],
    step_s: float,
    pdop_max: float,
    dop_percentiles: bool = True,
    dop_limits=DOP_LIMITS,
    chunk: int = DEFAULT_CHUNK,
) -> dict[str, np.ndarray]:
    """Drop-in for ``grid_statistics.multi_pass_statistics``: same arguments (plus `chunk`,
    points per parallel work item), same keys in the same order, same dtypes, same values.

    dop_arrays: ``surface_grid_dop`` output, ``n_tracked`` and ``gdop``/``pdop``/``hdop``/
    ``vdop`` (T, P) (``tdop`` is not used). Returns float64 (P,) arrays ``availability``,
    ``max_outage_s``, ``pdop_p50``, ``pdop_p95``, with `dop_percentiles` also ``gdop_p50`` ..
    ``vdop_p95``, then ``fix_share``, ``mean_in_view``, ``min_in_view`` (int16),
    ``gdop_mean`` .. ``vdop_mean``, and ``gdop_below_share``, ``pdop_below_share`` (P, L)
    float64 for L = len(dop_limits). Definitions: this module's docstring.
    """
    dops, n_tracked, lim = _check_inputs(dop_arrays, float(step_s), pdop_max, dop_limits,
                                         int(chunk))
    n_t, n_p = n_tracked.shape
    res, below, max_run, min_n = result_buffers(n_p, lim.size)
    _stats_kernel(dops, n_tracked, float(pdop_max), lim, bool(dop_percentiles), int(chunk),
                  res, below, max_run, min_n)
    return statistics_dict(res, below, max_run, min_n, n_t, step_s, dop_percentiles)


def result_buffers(n_p: int, n_limits: int) -> tuple:
    """(res, below, max_run, min_n): the per-point outputs `_stats_block` fills."""
    return (np.full((_N_ROWS, n_p), np.nan), np.empty((2, n_p, n_limits)),
            np.empty(n_p, dtype=np.int64), np.empty(n_p, dtype=np.int16))


def statistics_dict(res, below, max_run, min_n, n_t: int, step_s: float,
                    dop_percentiles: bool) -> dict[str, np.ndarray]:
    """The statistics by name (one_pass_statistics' keys, order and dtypes) from the buffers
    `_stats_block` filled over n_t epochs."""
    span_s = (n_t - 1) * float(step_s)  # an outage cannot outlast the analysed span
    out = {"availability": res[_AVAIL], "max_outage_s": np.minimum(max_run * float(step_s),
                                                                   span_s)}
    pct_keys = ("pdop", *EXTRA_DOP_KEYS) if dop_percentiles else ("pdop",)
    for key in pct_keys:
        r = _P0 + 2 * STAT_DOP_KEYS.index(key)
        out[f"{key}_p50"], out[f"{key}_p95"] = res[r], res[r + 1]
    out["fix_share"], out["mean_in_view"] = res[_FIX], res[_MEAN_N]
    out["min_in_view"] = min_n
    for d, key in enumerate(STAT_DOP_KEYS):
        out[f"{key}_mean"] = res[_MEAN0 + d]
    out["gdop_below_share"], out["pdop_below_share"] = below[0], below[1]
    return out
