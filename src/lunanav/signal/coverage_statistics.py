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

How: ``prange`` over blocks of ``chunk`` points (both cores). A block is taken point by
point, in groups of up to 64 points: the group's columns of the four DOP arrays and
n_tracked are transposed once into per-point rows (contiguous reads of each epoch's run of
points), then for each point

1. one loop over its epochs updates every counter, run length and float64 sum (in epoch
   order), and one SIMD loop per DOP limit counts the below-limit fixes;
2. per DOP kind, from the row in L1 cache: a SIMD loop finds the number and the least and
   greatest bit patterns of the finite values; one histogram pass over
   ``(bits - least) >> shift`` (512 bins; the bits of a float32 >= +0 read as uint32 order
   like the values, so selection on them is exact) gives, from the counts alone, the bins
   and ranks of the four order statistics the two percentiles need (floor(h) and
   floor(h) + 1 for h = (k - 1) q, q = 0.50, 0.95); one SIMD loop marks the epochs whose
   bits fall in the (at most two) bin ranges holding them and only the marked 8-epoch words
   are gathered; each order statistic is then selected among those few values (quickselect,
   Hoare partition, median-of-three pivot) and the neighbour above by a minimum. A row with
   a finite value whose sign bit is set (negative values or -0.0, which DOPs never are)
   takes quickselect on its compacted finite values instead, as before.

All four DOP kinds are computed in the same pass over the inputs: each value is read from
the (T, P) arrays (or the fused kernel's block buffer) once. No sort, no (T, P) temporary.
The previous kernel (tile transposition, SIMD epoch pass over the points, compaction, one
gather pass per order-statistic pair) is kept as tests/coverage_statistics_reference.py,
the oracle of tests/test_coverage_statistics_selection.py (bit for bit).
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
#: default points per parallel work item: 4 rows x 64 points x 1441 epochs x 4 B = 1.5 MB of
#: transposed rows per thread (plus 64 x 1441 B of n_tracked).
DEFAULT_CHUNK = 64
# rows of the float64 result matrix (the percentiles follow: 8 + 2 d + (0 | 1) for p50 | p95)
_AVAIL, _FIX, _MEAN_N, _MEAN0 = 0, 1, 2, 3
_P0 = _MEAN0 + 4
_N_ROWS = _P0 + 2 * 4
#: histogram bins of the radix selection (see _by_histogram)
_N_BINS = 512
#: a bin index past every histogram (an unused gather range; << shift <= 23 stays < 2**63)
_NO_BIN = 1 << 34
#: points per transposed group (at most one statistics block: 4 x 64 x 1441 x 4 B = 1.5 MB)
_GROUP = 64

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
def _compact_finite(row, n_t):
    """Move the finite values of row[:n_t] to its front, in order; returns their number."""
    n = 0
    for t in range(n_t):
        v = row[t]
        row[n] = v
        n += np.isfinite(v)
    return n


@_jit
def _transpose_group(dops, n_tracked, q0, g, rows, n_rows):
    """rows[j, d, t] = dops[d][t, q0 + j], n_rows[j, t] = n_tracked[t, q0 + j] for the g
    points of a group: each read is a run of g values of one epoch (a cache line for 16
    points), each point's rows are contiguous for the passes that follow."""
    g_all, p_all, h_all, v_all = dops[0], dops[1], dops[2], dops[3]
    for t in range(n_tracked.shape[0]):
        for j in range(g):
            rows[j, 0, t] = g_all[t, q0 + j]
            rows[j, 1, t] = p_all[t, q0 + j]
            rows[j, 2, t] = h_all[t, q0 + j]
            rows[j, 3, t] = v_all[t, q0 + j]
            n_rows[j, t] = n_tracked[t, q0 + j]


@_jit
def _row_pass(rows, n_row, pdop_max, limits, cnt, acc, below_c):
    """One loop over the epochs of one point (rows (4, T): its GDOP, PDOP, HDOP, VDOP;
    n_row (T,) its n_tracked): every counter, run length and sum.

    cnt (5,) int64: epochs available, longest unavailable run, fixes, sum and min of
    n_tracked; acc (4,) float64: DOP sums over the fixes, in epoch order; below_c (2, L):
    fixes with GDOP, PDOP <= limit.
    """
    n_l = limits.shape[0]
    g_row, p_row, h_row, v_row = rows[0], rows[1], rows[2], rows[3]
    n_ok = run = best = n_fix = n_sum = 0
    n_min = 127  # n_tracked is int8
    s_g = s_p = s_h = s_v = 0.0
    for t in range(n_row.shape[0]):
        g, pd, h, v, n = g_row[t], p_row[t], h_row[t], v_row[t], n_row[t]
        fix = np.isfinite(pd)  # a fix: finite PDOP (the kernel sets all DOPs NaN together)
        ok = fix & (pd <= pdop_max)
        n_ok += ok
        run = 0 if ok else run + 1  # current outage, in epochs
        best = max(best, run)
        n_fix += fix
        n_sum += n
        n_min = min(n_min, n)
        s_g += g if fix else 0.0  # float64 sums of the float32 values
        s_p += pd if fix else 0.0
        s_h += h if fix else 0.0
        s_v += v if fix else 0.0
    for k in range(n_l):  # one SIMD loop over the epochs per limit
        lim, c_g, c_p = limits[k], 0, 0
        for t in range(n_row.shape[0]):
            fix = np.isfinite(p_row[t])
            c_g += fix & (g_row[t] <= lim)
            c_p += fix & (p_row[t] <= lim)
        below_c[0, k], below_c[1, k] = c_g, c_p
    cnt[0], cnt[1], cnt[2], cnt[3], cnt[4] = n_ok, best, n_fix, n_sum, n_min
    acc[0], acc[1], acc[2], acc[3] = s_g, s_p, s_h, s_v


@_jit
def _key_range(keys):
    """(number, least key, greatest key) of the finite values of one row (keys: uint32)."""
    n, lo, hi = 0, np.uint32(0xFFFFFFFF), np.uint32(0)
    for t in range(keys.shape[0]):
        key = keys[t]
        fin = (key & np.uint32(0x7FFFFFFF)) < np.uint32(0x7F800000)
        n += fin
        lo = min(lo, key if fin else np.uint32(0xFFFFFFFF))
        hi = max(hi, key if fin else np.uint32(0))
    return n, np.int64(lo), np.int64(hi)


@_jit
def _histogram(keys, least, greatest, shift, h):
    """h[b] = number of finite values of one row in bin b = (key - least) >> shift; the
    non-finite values (keys above the greatest finite one) in the last bin."""
    n_bins = h.shape[0] - 1
    h[:] = 0
    for t in range(keys.shape[0]):
        key = np.int64(keys[t])
        b = (key - least) >> shift
        h[b if key <= greatest else n_bins] += 1


@_jit
def _rank_bins(h, top, k, r_lo, r_hi):
    """(bin of rank r_lo, values in the bins before it, bin of rank r_hi) from the counts
    h[0 .. top] of the k values (0-based ranks, r_lo <= r_hi; scanned from the nearer end)."""
    if r_hi < k - r_hi:
        b, below = 0, 0
        while below + h[b] <= r_lo:
            below += h[b]
            b += 1
        b_lo, c_lo = b, below
        while below + h[b] <= r_hi:
            below += h[b]
            b += 1
        return b_lo, c_lo, b
    b, above = top, 0  # above: the values in the bins after b
    while k - above - h[b] > r_hi:
        above += h[b]
        b -= 1
    b_hi = b
    while k - above - h[b] > r_lo:
        above += h[b]
        b -= 1
    return b, k - above - h[b], b_hi


@_jit
def _gather(vals, keys, lo0, hi0, lo1, hi1, mask, cand):
    """cand[i, :n_i] = the values of one row (in epoch order) with lo_i <= key <= hi_i,
    i = 0, 1; returns (n_0, n_1). keys: the row's bits as int32 (the finite values >= +0
    are 0 .. 0x7F7FFFFF, every other value is above or negative: the ranges lie inside, so
    only finite values are taken). First a SIMD loop marks the epochs in a range (bit 0, 1
    of mask[t]), then only the 8-epoch words of the mask with a mark are visited."""
    n_t = keys.shape[0]
    for t in range(n_t):
        key = keys[t]
        mask[t] = (np.uint8((key >= lo0) & (key <= hi0))
                   | (np.uint8((key >= lo1) & (key <= hi1)) << np.uint8(1)))
    words = mask.view(np.uint64)  # mask[n_t:] stays 0
    c0, c1 = cand[0], cand[1]
    n0 = n1 = 0
    for w in range((n_t + 7) // 8):
        if words[w] != 0:
            for t in range(8 * w, min(8 * w + 8, n_t)):
                if mask[t] & 1:
                    c0[n0] = vals[t]
                    n0 += 1
                if mask[t] & 2:
                    c1[n1] = vals[t]
                    n1 += 1
    return n0, n1


@_jit
def _pair(cand, n, r, last):
    """(x_(r), x_(r+1)) of cand[:n] (0-based; x_(r) twice when `last`); cand reordered."""
    select_kth(cand, 0, n - 1, r)
    a = np.float64(cand[r])
    return (a, a) if last else (a, np.float64(_min_from(cand, r + 1, n)))


@_jit
def _ranks(k):
    """(lo50, lo95): floor of numpy's virtual indices (k - 1) q, q = 0.50, 0.95."""
    return int(math.floor((k - 1) * 0.50)), int(math.floor((k - 1) * 0.95))


@_jit
def _by_histogram(vals, keys, k, least, greatest, hist, mask, cand, out):
    """out[:4] = x_(lo50), x_(lo50 + 1), x_(lo95), x_(lo95 + 1) (the last value where the
    rank is past the end) of one row's k >= 1 finite values, all >= +0 (keys least ..
    greatest): histogram of (key - least) >> shift over the bins, the bins and ranks of the
    four order statistics from the counts, one loop gathering the values of the (at most
    two) bin ranges holding them, and a selection among those few."""
    shift = 0
    while ((greatest - least) >> shift) >= hist.shape[0] - 1:
        shift += 1
    _histogram(keys, least, greatest, shift, hist)
    lo50, lo95 = _ranks(k)
    top = (greatest - least) >> shift
    b1, c1, b2 = _rank_bins(hist, top, k, lo50, min(lo50 + 1, k - 1))
    b3, c3, b4 = _rank_bins(hist, top, k, lo95, min(lo95 + 1, k - 1))
    if b3 <= b2:  # the ranges meet: the first holds all four
        b2, b3, b4 = b4, _NO_BIN, _NO_BIN
    # bin b holds the keys least + (b << shift) .. least + ((b + 1) << shift) - 1
    lo0, hi0 = least + (b1 << shift), min(least + ((b2 + 1) << shift) - 1, greatest)
    lo1 = min(least + (b3 << shift), 0x7FFFFFFF)  # an empty range: lo1 > hi1
    hi1 = min(least + ((b4 + 1) << shift) - 1, greatest)
    n0, n1 = _gather(vals, keys.view(np.int32), np.int32(lo0), np.int32(hi0), np.int32(lo1),
                     np.int32(hi1), mask, cand)
    out[0], out[1] = _pair(cand[0], n0, lo50 - c1, lo50 + 1 >= k)
    if b3 == _NO_BIN:
        out[2], out[3] = _pair(cand[0], n0, lo95 - c1, lo95 + 1 >= k)
    else:
        out[2], out[3] = _pair(cand[1], n1, lo95 - c3, lo95 + 1 >= k)


@_jit
def _kind_percentiles(vals, keys, hist, mask, cand, out):
    """(p50, p95) (numpy "linear", float64; NaN, NaN for no finite value) of one row:
    `_by_histogram`; a row with a finite value whose sign bit is set (negative values,
    -0.0) takes the plain quickselect on its compacted values, as before."""
    k, least, greatest = _key_range(keys)
    if k == 0:
        return np.nan, np.nan
    if greatest >= 0x80000000:
        return _select_sorted(vals, _compact_finite(vals, vals.shape[0]))
    _by_histogram(vals, keys, k, least, greatest, hist, mask, cand, out)
    pos50, pos95 = (k - 1) * 0.50, (k - 1) * 0.95  # numpy: virtual index (n - 1) q
    lo50, lo95 = _ranks(k)
    return lerp_linear(out[0], out[1], pos50 - lo50), lerp_linear(out[2], out[3], pos95 - lo95)


@_jit
def _stats_block(p0, m, dops, n_tracked, pdop_max, limits, all_pct, res, below, max_run,
                 min_n, q0):
    """Every statistic of points p0 .. p0 + m - 1 (one parallel work item), read from the
    columns q0 .. q0 + m - 1 of the (T, .) inputs (q0 = p0: the whole grid's arrays; a
    block-local buffer in lunanav.signal.coverage_fused); point by point."""
    n_t, n_l = n_tracked.shape[0], limits.shape[0]
    rows = np.empty((_GROUP, 4, n_t), dtype=np.float32)
    n_rows = np.empty((_GROUP, n_t), dtype=np.int8)
    hist = np.empty(_N_BINS + 1, dtype=np.int32)
    cand = np.empty((2, n_t), dtype=np.float32)
    mask = np.zeros((n_t + 7) // 8 * 8, dtype=np.uint8)
    out = np.empty(4)
    cnt, acc = np.empty(5, dtype=np.int64), np.empty(4)
    below_c = np.empty((2, n_l), dtype=np.int64)
    for j in range(m):
        p, i = p0 + j, j % _GROUP
        if i == 0:
            _transpose_group(dops, n_tracked, q0 + j, min(_GROUP, m - j), rows, n_rows)
        _row_pass(rows[i], n_rows[i], pdop_max, limits, cnt, acc, below_c)
        n_fix = cnt[2]
        res[_AVAIL, p] = cnt[0] / n_t
        res[_FIX, p] = n_fix / n_t
        res[_MEAN_N, p] = cnt[3] / n_t
        max_run[p] = cnt[1]
        min_n[p] = cnt[4]
        for d in range(4):
            res[_MEAN0 + d, p] = acc[d] / n_fix if n_fix > 0 else np.nan
        for k in range(n_l):
            below[0, p, k] = below_c[0, k] / n_t
            below[1, p, k] = below_c[1, k] / n_t
        keys = rows[i].view(np.uint32)
        for d in range(4):  # the percentiles over each DOP's finite values
            if d == 1 or all_pct:
                res[_P0 + 2 * d, p], res[_P0 + 2 * d + 1, p] = _kind_percentiles(
                    rows[i, d], keys[d], hist, mask, cand, out)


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
