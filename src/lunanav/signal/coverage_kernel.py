"""Compiled (numba) fast path: visibility, tracking and DOP over large surface grids.

``surface_grid_dop`` gives, for every epoch and grid point on the Moon sphere (height 0), the
number of tracked satellites and GDOP/PDOP/HDOP/VDOP/TDOP with the semantics of
``visibility.evaluate`` + ``dop.compute_dop``:

    visible = not occulted & elevation >= mask & off-nadir <= beam half-angle
    tracked = visible & C/N0 >= receiver.tracking_threshold_dbhz
    DOP     = from Q = (G' W G)^-1, rows [-u, 1]; NaN where < 4 tracked or cond_2 > COND_MAX

It works in the body-fixed MOON_ME frame (the caller rotates the satellites; a grid point does
not move there and no velocities are needed). ``prange`` runs over blocks of ``chunk`` grid
points; each block loops over epochs and keeps only per-point accumulators (no per-pair
arrays), in two branch-free loops over the block's points that LLVM vectorises:

0. culling: a point sees a satellite only inside its visibility cap (`visibility_caps`: the
   central angle of elevation = the smallest mask, or of the transmit cone's edge, + 1e-6 rad),
   tested as u . s_hat >= cos(cap) on unit vectors; per satellite and epoch, tiles of 16
   consecutive points whose bounding cap misses it are skipped, and only the points from the
   first to the last inside the cap go through step 1 (`cull_range`); before that, whole
   epochs of a satellite are skipped for a block while a time bound on the satellite's angular
   step keeps the block outside its caps (`coverage_cull.sweep_skip`). A skipped pair fails
   the elevation or beam test and would add zeros, so the sums are unchanged bit for bit;
1. for each satellite: elevation and beam tests as comparisons of sin(el) and cos(off-nadir)
   (no arcsin/arccos); C/N0 >= threshold decided from the range alone wherever the receive
   gain cannot change the answer (its min/max over the visible off-boresight range bound it);
   G'WG accumulated in MOON_ME axes (10 sums). Pairs the cheap tests cannot decide (C/N0 near
   the threshold, or below the local horizontal plane with a negative mask, which needs the
   segment-sphere occultation test) are flagged (`_pairs_flagged`; where no pair of a
   satellite can be, `_no_flags`, the same test runs without the flags, `_pairs_plain`); of
   them, the C/N0 bounds of the pair's bin of
   cos(off-boresight) (`cn0_range_tables`, 512 bins, the gain's spread in a bin < 0.2 dB)
   decide most, and the rest go through the exact scalar test (arccos, gain table, log10),
   summed after the others in the same order as before (bit-identical); in a block of at most
   `_ROW` points the sums and the point arrays live in rows of that constant stride
   (`_block_body`), so LLVM checks the vector loop's aliasing once per array, not per row;
2. per point: Cholesky of G'WG, Q = L^-T L^-1, the Frobenius condition bound, and the DOPs;
   HDOP/VDOP rotate Q's position block onto the local up: VDOP^2 = up' Q_pos up,
   HDOP^2 = tr Q_pos - VDOP^2. The rare matrices in the narrow band of the bound where the
   2-norm condition number decides are settled by a 4x4 Jacobi eigenvalue solve.

Per-point statistics of the (T, P) arrays: :mod:`lunanav.signal.grid_statistics`.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from lunanav.core.constants import BOLTZMANN_DBW_PER_K_HZ, C_MPS, R_MOON_M
from lunanav.geometry.dop import _COND_MARGIN, COND_MAX
from lunanav.geometry.line_of_sight import OCCULTATION_TOLERANCE_M
from lunanav.signal.coverage_cull import (
    block_sweep,
    cull_range,
    sweep_bounds,
    sweep_skip,
    tile_caps,
    visibility_caps,
)
from lunanav.signal.linkbudget import Payload, Receiver

DOP_KEYS = ("gdop", "pdop", "hdop", "vdop", "tdop")
# Relative margin on the range^2 bounds of the C/N0 shortcut (4e-9 dB): pairs that close to
# the bounds always take the exact path.
_R2_MARGIN = 1e-9
# Layout of the float parameter vector passed to the kernel.
# _RADIUS: the Moon's (occulting) sphere; _USER_RADIUS: the grid points' (R + height; a
# height >= 0 keeps the elevation >= 0 shortcut exact: the Moon lies below a point's horizon)
(_RADIUS, _OCC_TOL, _COS_BEAM, _K0_DB, _THRESHOLD, _R2_ACCEPT, _R2_REJECT, _COND_LO2,
 _COND_HI2, _COND_MAX, _USER_RADIUS, _N_PAR) = range(12)

_jit = nb.njit(cache=True, error_model="numpy")
_jit_inline = nb.njit(cache=True, error_model="numpy", inline="always")


@_jit
def _interp(x, xp, fp):
    """numpy.interp for a scalar: linear in x, end values held outside [xp[0], xp[-1]]."""
    n = xp.shape[0]
    if x <= xp[0]:
        return fp[0]
    if x >= xp[n - 1]:
        return fp[n - 1]
    i = 0
    while xp[i + 1] <= x:
        i += 1
    slope = (fp[i + 1] - fp[i]) / (xp[i + 1] - xp[i])
    return slope * (x - xp[i]) + fp[i]


@_jit
def _exact_pair(sx, sy, sz, s_norm, ux, uy, uz, smask, par, pat_ang, pat_gain):
    """Full scalar test of one pair: True if tracked (the visibility.evaluate rules)."""
    radius, rho = par[_RADIUS], par[_USER_RADIUS]
    px, py, pz = rho * ux, rho * uy, rho * uz
    dx, dy, dz = sx - px, sy - py, sz - pz
    dup = dx * ux + dy * uy + dz * uz
    d2 = dx * dx + dy * dy + dz * dz
    r = math.sqrt(d2)
    if dup < smask * r:
        return False  # below the elevation mask
    if dup < 0.0:  # segment-sphere test (closest point to the centre), as moon_occulted:
        # tau* = -(p . d) / |d|^2 = -rho (u . d) / |d|^2
        tau = min(1.0, -rho * dup / d2)
        cx, cy, cz = px + tau * dx, py + tau * dy, pz + tau * dz
        if math.sqrt(cx * cx + cy * cy + cz * cz) < radius - par[_OCC_TOL]:
            return False
    if sx * dx + sy * dy + sz * dz < par[_COS_BEAM] * s_norm * r:
        return False  # outside the transmit cone
    gain = _interp(math.acos(min(1.0, max(-1.0, dup / r))), pat_ang, pat_gain)
    return par[_K0_DB] - 20.0 * math.log10(r) + gain >= par[_THRESHOLD]


@_jit_inline
def _accumulate(acc, j, lx, ly, lz, w):
    """Add LOS l (zeros if untracked) with weight w to column j of G'WG, rows g = [-l, 1].

    acc rows: a00 a01 a02 a03 a11 a12 a13 a22 a23 a33 (a33 = number tracked).
    """
    acc[0, j] += lx * lx
    acc[1, j] += lx * ly
    acc[2, j] += lx * lz
    acc[3, j] -= lx
    acc[4, j] += ly * ly
    acc[5, j] += ly * lz
    acc[6, j] -= ly
    acc[7, j] += lz * lz
    acc[8, j] -= lz
    acc[9, j] += w


@_jit_inline
def _dops(a00, a01, a02, a03, a11, a12, a13, a22, a23, n, x, y, z, cond_lo2, cond_hi2):
    """(in_band, GDOP, PDOP, HDOP, VDOP, TDOP) of G'WG (NaN if no fix); in_band is True where
    the Frobenius bound cannot decide cond_2 <= COND_MAX (the DOPs are returned anyway).

    Cholesky A = L L', M = L^-1, Q = M'M, branch-free and scalar-only so the loop over
    points vectorises; (x, y, z) is the local up in MOON_ME.
    """
    valid = (n >= 4.0) & (a00 > 0.0)
    m00 = 1.0 / math.sqrt(a00 if a00 > 0.0 else 1.0)
    l10, l20, l30 = a01 * m00, a02 * m00, a03 * m00
    c1 = a11 - l10 * l10
    valid &= c1 > 0.0
    m11 = 1.0 / math.sqrt(c1 if c1 > 0.0 else 1.0)
    l21 = (a12 - l20 * l10) * m11
    l31 = (a13 - l30 * l10) * m11
    c2 = a22 - l20 * l20 - l21 * l21
    valid &= c2 > 0.0
    m22 = 1.0 / math.sqrt(c2 if c2 > 0.0 else 1.0)
    l32 = (a23 - l30 * l20 - l31 * l21) * m22
    c3 = n - l30 * l30 - l31 * l31 - l32 * l32
    valid &= c3 > 0.0
    m33 = 1.0 / math.sqrt(c3 if c3 > 0.0 else 1.0)
    m10 = -l10 * m00 * m11
    m21 = -l21 * m11 * m22
    m20 = -(l20 * m00 + l21 * m10) * m22
    m32 = -l32 * m22 * m33
    m31 = -(l31 * m11 + l32 * m21) * m33
    m30 = -(l30 * m00 + l31 * m10 + l32 * m20) * m33
    q00 = m00 * m00 + m10 * m10 + m20 * m20 + m30 * m30
    q11 = m11 * m11 + m21 * m21 + m31 * m31
    q22 = m22 * m22 + m32 * m32
    q33 = m33 * m33
    q01 = m10 * m11 + m20 * m21 + m30 * m31
    q02 = m20 * m22 + m30 * m32
    q12 = m21 * m22 + m31 * m32
    q03 = m30 * m33
    q13 = m31 * m33
    q23 = m32 * m33
    # cond_2 <= ||A||_F ||Q||_F <= 4 cond_2, as in dop._valid_inverse (squared here)
    na = (a00 * a00 + a11 * a11 + a22 * a22 + n * n
          + 2.0 * (a01 * a01 + a02 * a02 + a03 * a03 + a12 * a12 + a13 * a13 + a23 * a23))
    nq = (q00 * q00 + q11 * q11 + q22 * q22 + q33 * q33
          + 2.0 * (q01 * q01 + q02 * q02 + q03 * q03 + q12 * q12 + q13 * q13 + q23 * q23))
    cond_f2 = na * nq
    in_band = valid & (cond_f2 > cond_lo2) & (cond_f2 <= cond_hi2)
    valid &= cond_f2 <= cond_hi2
    tr_pos = q00 + q11 + q22
    v2 = (x * x * q00 + y * y * q11 + z * z * q22
          + 2.0 * (x * y * q01 + x * z * q02 + y * z * q12))
    nan = np.nan
    return (
        in_band,
        math.sqrt(tr_pos + q33) if valid else nan,
        math.sqrt(tr_pos) if valid else nan,
        math.sqrt(max(tr_pos - v2, 0.0)) if valid else nan,
        math.sqrt(max(v2, 0.0)) if valid else nan,
        math.sqrt(q33) if valid else nan,
    )


@_jit
def _sym4_eig_extremes(col):
    """(lambda_min, lambda_max) of the symmetric 4x4 matrix packed as the 10 acc entries.

    Cyclic Jacobi, which keeps the small eigenvalues of a positive definite matrix to high
    relative accuracy (the 2-norm condition number test needs lambda_min).
    """
    a = np.empty((4, 4))
    a[0, 0], a[0, 1], a[0, 2], a[0, 3] = col[0], col[1], col[2], col[3]
    a[1, 1], a[1, 2], a[1, 3] = col[4], col[5], col[6]
    a[2, 2], a[2, 3], a[3, 3] = col[7], col[8], col[9]
    for i in range(4):
        for k in range(i):
            a[i, k] = a[k, i]
    for _ in range(50):
        converged = True
        for i in range(3):
            for k in range(i + 1, 4):
                aik = a[i, k]
                if abs(aik) <= 1e-18 * math.sqrt(abs(a[i, i] * a[k, k])):
                    continue
                converged = False
                theta = (a[k, k] - a[i, i]) / (2.0 * aik)
                if abs(theta) > 1e150:
                    t = 0.5 / theta
                else:
                    t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for r in range(4):  # A <- A J
                    x, y = a[r, i], a[r, k]
                    a[r, i] = c * x - s * y
                    a[r, k] = s * x + c * y
                for r in range(4):  # A <- J' A
                    x, y = a[i, r], a[k, r]
                    a[i, r] = c * x - s * y
                    a[k, r] = s * x + c * y
        if converged:
            break
    return (min(min(a[0, 0], a[1, 1]), min(a[2, 2], a[3, 3])),
            max(max(a[0, 0], a[1, 1]), max(a[2, 2], a[3, 3])))


@_jit
def accumulate_flagged_pairs(t, m, sat, sat_norm, ux, uy, uz, smask, radius, par, r2tab, pat_ang,
                             pat_gain, slow, n_slow, lo_s, hi_s, acc):
    """Epoch t: the pairs the fast test flagged (`slow`, set for the points lo_s[s] ..
    hi_s[s] - 1 of satellite s, the others culled; all geometrically visible), decided and
    each tracked one added to the points' G'WG (`acc`). Above the local horizontal the C/N0
    bounds of the pair's bin of cos(off-boresight) (`cn0_range_tables`) decide most; the
    rest, and the pairs below it (occultation), take the exact scalar test (`_exact_pair`).
    Shared by this kernel and the terrain kernel (lunanav.signal.coverage_terrain_kernel)."""
    half_bins, n_bins = 0.5 * r2tab.shape[1], r2tab.shape[1]
    for j in range(m):
        if n_slow[j] == 0:
            continue
        for s in range(sat.shape[1]):
            if not (lo_s[s] <= j < hi_s[s] and slow[s, j]):
                continue
            dx = sat[t, s, 0] - radius * ux[j]
            dy = sat[t, s, 1] - radius * uy[j]
            dz = sat[t, s, 2] - radius * uz[j]
            dup = dx * ux[j] + dy * uy[j] + dz * uz[j]
            d2 = dx * dx + dy * dy + dz * dz
            r = math.sqrt(d2)
            k = min(max(int((dup / r + 1.0) * half_bins), 0), n_bins - 1)
            if dup >= 0.0 and d2 <= r2tab[0, k]:
                tracked = True
            elif dup >= 0.0 and d2 > r2tab[1, k]:
                tracked = False
            else:
                tracked = _exact_pair(sat[t, s, 0], sat[t, s, 1], sat[t, s, 2],
                                      sat_norm[t, s], ux[j], uy[j], uz[j], smask[j], par,
                                      pat_ang, pat_gain)
            if tracked:
                ir = 1.0 / r
                _accumulate(acc, j, dx * ir, dy * ir, dz * ir, 1.0)


@_jit_inline
def _pairs_flagged(lo, hi, sx, sy, sz, sn, px, py, pz, ux, uy, uz, smask, cos_beam, r2_accept,
                   r2_reject, acc, slow_row, n_slow):
    """Phase 1 for one satellite over the points lo .. hi - 1 (SIMD): the elevation and beam
    tests, the C/N0 range shortcut; tracked pairs added to G'WG, undecided ones flagged."""
    # unsigned j: no negative-index wraparound select, so the loop vectorises
    for j in range(np.uint64(lo), np.uint64(hi)):
        dx = sx - px[j]  # px = radius * ux, the same product as before (bit-identical)
        dy = sy - py[j]
        dz = sz - pz[j]
        dup = dx * ux[j] + dy * uy[j] + dz * uz[j]  # d . up = |d| sin(el)
        d2 = dx * dx + dy * dy + dz * dz
        r = math.sqrt(d2)
        geo = (dup >= smask[j] * r) & (dx * sx + dy * sy + dz * sz >= cos_beam * sn * r)
        ok = geo & (dup >= 0.0) & (d2 <= r2_accept)
        sl = geo & ((dup < 0.0) | ((d2 > r2_accept) & (d2 <= r2_reject)))
        slow_row[j] = sl
        n_slow[j] += sl
        ir = 1.0 / r
        _accumulate(acc, j, dx * ir if ok else 0.0, dy * ir if ok else 0.0,
                    dz * ir if ok else 0.0, 1.0 if ok else 0.0)


@_jit_inline
def _pairs_plain(lo, hi, sx, sy, sz, sn, px, py, pz, ux, uy, uz, smask, cos_beam, r2_accept,
                 acc):
    """`_pairs_flagged` where no pair can be flagged (`_no_flags`): the same decisions
    without the flag stores."""
    for j in range(np.uint64(lo), np.uint64(hi)):
        dx = sx - px[j]
        dy = sy - py[j]
        dz = sz - pz[j]
        dup = dx * ux[j] + dy * uy[j] + dz * uz[j]
        d2 = dx * dx + dy * dy + dz * dz
        r = math.sqrt(d2)
        geo = (dup >= smask[j] * r) & (dx * sx + dy * sy + dz * sz >= cos_beam * sn * r)
        ok = geo & (dup >= 0.0) & (d2 <= r2_accept)
        ir = 1.0 / r
        _accumulate(acc, j, dx * ir if ok else 0.0, dy * ir if ok else 0.0,
                    dz * ir if ok else 0.0, 1.0 if ok else 0.0)


@_jit_inline
def _no_flags(sn, radius, min_smask, r2_accept):
    """True if no pair of this satellite (|s| = sn) can be flagged: with every mask >= 0 a
    visible pair has d . up >= 0, so |d|^2 = |s|^2 + rho^2 - 2 rho s . u <= |s|^2 - rho^2
    (s . u >= rho); at most r2_accept (with a 1e-9 margin), it is decided by the range alone."""
    return min_smask >= 0.0 and (sn * sn - radius * radius) * (1.0 + 1e-9) <= r2_accept


# Row stride of the block's packed per-point arrays where m <= _ROW (`_grid_block`): a
# compile-time constant, so LLVM sees every row of acc (and of pts) at a constant offset from
# one base pointer and merges the pair loops' runtime alias checks into a few (about 50 per
# (epoch, satellite) pass with separate arrays of runtime shape).
_ROW = 128


@_jit
def _grid_block(p0, m, sat, sat_norm, sat_unit, caps, ux_all, uy_all, uz_all, sin_mask, par,
                r2tab, pat_ang, pat_gain, sweep, n_out, gdop, pdop, hdop, vdop, tdop, q0):
    """All epochs for grid points p0 .. p0 + m - 1 (one parallel work item), written to the
    columns q0 .. q0 + m - 1 of the (T, .) outputs (q0 = p0: the whole grid's arrays; q0 = 0:
    a block-local buffer, lunanav.signal.coverage_fused)."""
    if m <= _ROW:  # the same body with a constant row stride (two call sites: two copies)
        _block_body(p0, m, _ROW, sat, sat_norm, sat_unit, caps, ux_all, uy_all, uz_all,
                    sin_mask, par, r2tab, pat_ang, pat_gain, sweep, n_out, gdop, pdop, hdop,
                    vdop, tdop, q0)
    else:
        _block_body(p0, m, m, sat, sat_norm, sat_unit, caps, ux_all, uy_all, uz_all,
                    sin_mask, par, r2tab, pat_ang, pat_gain, sweep, n_out, gdop, pdop, hdop,
                    vdop, tdop, q0)


@_jit_inline
def _block_body(p0, m, row, sat, sat_norm, sat_unit, caps, ux_all, uy_all, uz_all, sin_mask,
                par, r2tab, pat_ang, pat_gain, sweep, n_out, gdop, pdop, hdop, vdop, tdop, q0):
    """`_grid_block` with its per-point arrays in rows of stride `row` >= m: acc (10, row), the
    sums, and pts (7, row) = rho ux, rho uy, rho uz, ux, uy, uz, sin(mask) (copies: the same
    values, the same products)."""
    n_t, n_s = sat.shape[0], sat.shape[1]
    radius, cos_beam = par[_USER_RADIUS], par[_COS_BEAM]  # the points' radius
    r2_accept, r2_reject = par[_R2_ACCEPT], par[_R2_REJECT]
    ux, uy, uz = ux_all[p0:p0 + m], uy_all[p0:p0 + m], uz_all[p0:p0 + m]
    smask = sin_mask[p0:p0 + m]
    pts = np.zeros((7, row))
    pts[0, :m], pts[1, :m], pts[2, :m] = radius * ux, radius * uy, radius * uz
    pts[3, :m], pts[4, :m], pts[5, :m], pts[6, :m] = ux, uy, uz, smask
    px, py, pz, vx, vy, vz, vmask = pts[0], pts[1], pts[2], pts[3], pts[4], pts[5], pts[6]
    min_smask = smask.min()
    tiles = tile_caps(ux, uy, uz)
    centre, lim = block_sweep(ux, uy, uz, sweep)
    t_next = np.zeros(n_s, dtype=np.int64)  # per satellite: first epoch not skipped
    lo_s = np.zeros(n_s, dtype=np.int64)  # per satellite: the points lo_s .. hi_s - 1 flagged
    hi_s = np.zeros(n_s, dtype=np.int64)
    acc = np.empty((10, row))  # G'WG per point, see _accumulate
    n_slow = np.empty(m, dtype=np.int64)
    slow = np.empty((n_s, m), dtype=np.bool_)  # valid in lo_s .. hi_s - 1 only
    band = np.empty(m, dtype=np.bool_)
    for t in range(n_t):
        acc[:, :] = 0.0
        n_slow[:] = 0
        # phase 1 (SIMD over points): decide and accumulate, flag what needs the exact test;
        # only the points inside the satellite's visibility cap (the others add zeros)
        for s in range(n_s):
            lo_s[s], hi_s[s] = 0, 0
            ex, ey, ez = sat_unit[t, s, 0], sat_unit[t, s, 1], sat_unit[t, s, 2]
            if t < t_next[s] or sweep_skip(t, n_t, s, centre, lim, sweep, ex, ey, ez, t_next):
                continue  # the block is outside the satellite's caps (time bound)
            lo, hi = cull_range(ux, uy, uz, ex, ey, ez, caps[t, s, 0], caps[t, s, 1], tiles)
            sx, sy, sz, sn = sat[t, s, 0], sat[t, s, 1], sat[t, s, 2], sat_norm[t, s]
            if _no_flags(sn, radius, min_smask, r2_accept):
                _pairs_plain(lo, hi, sx, sy, sz, sn, px, py, pz, vx, vy, vz, vmask, cos_beam,
                             r2_accept, acc)
            else:
                lo_s[s], hi_s[s] = lo, hi
                _pairs_flagged(lo, hi, sx, sy, sz, sn, px, py, pz, vx, vy, vz, vmask,
                               cos_beam, r2_accept, r2_reject, acc, slow[s], n_slow)
        # exact scalar test of the flagged pairs
        accumulate_flagged_pairs(t, m, sat, sat_norm, ux, uy, uz, smask, radius, par, r2tab,
                                 pat_ang, pat_gain, slow, n_slow, lo_s, hi_s, acc)
        _block_dops(t, m, acc, band, ux, uy, uz, par, n_out, gdop, pdop, hdop, vdop, tdop, q0)


@_jit_inline
def _block_dops(t, m, acc, band, ux, uy, uz, par, n_out, gdop, pdop, hdop, vdop, tdop, q0):
    """Phase 2 (SIMD over points): Cholesky inverse and DOPs of epoch t into the block's
    output columns q0 .. q0 + m - 1 (no solve where no point has 4 satellites: NaN, as
    `_dops` gives); then the narrow band of the Frobenius bound, decided from the
    eigenvalues."""
    cond_lo2, cond_hi2, cond_max = par[_COND_LO2], par[_COND_HI2], par[_COND_MAX]
    e = slice(q0, q0 + m)
    nt_row, g_row, p_row, h_row = n_out[t, e], gdop[t, e], pdop[t, e], hdop[t, e]
    v_row, t_row = vdop[t, e], tdop[t, e]
    if acc[9, :m].max() < 4.0:  # no point has a fix: _dops would give NaN, out of band
        for j in range(m):
            nt_row[j] = np.int8(acc[9, j])
            g_row[j] = p_row[j] = h_row[j] = v_row[j] = t_row[j] = np.nan
        return
    for j in range(m):
        band[j], g_row[j], p_row[j], h_row[j], v_row[j], t_row[j] = _dops(
            acc[0, j], acc[1, j], acc[2, j], acc[3, j], acc[4, j], acc[5, j], acc[6, j],
            acc[7, j], acc[8, j], acc[9, j], ux[j], uy[j], uz[j], cond_lo2, cond_hi2)
        nt_row[j] = np.int8(acc[9, j])
    for j in range(m):
        if band[j]:
            lam_min, lam_max = _sym4_eig_extremes(acc[:, j])
            if not (lam_min > 0.0 and lam_max / lam_min <= cond_max):
                g_row[j] = p_row[j] = h_row[j] = v_row[j] = t_row[j] = np.nan


@nb.njit(parallel=True, cache=True)
def _grid_kernel(sat, sat_norm, sat_unit, caps, ux, uy, uz, sin_mask, par, r2tab, pat_ang,
                 pat_gain, sweep, block, n_out, gdop, pdop, hdop, vdop, tdop):
    """prange over blocks of grid points (the body is one call: short parallel compile)."""
    n_p = ux.shape[0]
    n_blocks = (n_p + block - 1) // block
    for b in nb.prange(n_blocks):
        p0 = b * block
        _grid_block(p0, min(block, n_p - p0), sat, sat_norm, sat_unit, caps, ux, uy, uz,
                    sin_mask, par, r2tab, pat_ang, pat_gain, sweep, n_out, gdop, pdop, hdop,
                    vdop, tdop, p0)


def grid_up_vectors(lat_rad: np.ndarray, lon_rad: np.ndarray) -> np.ndarray:
    """Local up unit vectors (P, 3) of MOON_ME latitudes/longitudes (rad) on the sphere."""
    lat = np.asarray(lat_rad, dtype=float)
    lon = np.asarray(lon_rad, dtype=float)
    return np.stack(
        [np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=-1
    )


def link_constant_db(payload: Payload, receiver: Receiver) -> float:
    """``C/N0 + 20 log10(d) - G_rx`` (dB): every link budget term that depends on neither range
    nor receive gain (EIRP + G_tx - 20 log10(4 pi f / c) - L_other - 10 log10(k T_sys))."""
    return float(
        payload.eirp_dbw
        + payload.beam.boresight_gain_dbi
        - 20.0 * np.log10(4.0 * np.pi * payload.frequency_hz / C_MPS)
        - receiver.other_losses_db
        - (BOLTZMANN_DBW_PER_K_HZ + 10.0 * np.log10(receiver.t_sys_k))
    )


def kernel_parameters(mask: np.ndarray, payload: Payload, receiver: Receiver) -> np.ndarray:
    """The kernel's float parameter vector (layout _RADIUS .. _COND_MAX) for elevation masks
    ``mask`` (P,) rad: radius, occultation tolerance, beam, link constant, threshold, the
    range^2 bounds of the C/N0 shortcut and the condition-number band."""
    k0 = link_constant_db(payload, receiver)
    threshold = float(receiver.tracking_threshold_dbhz)
    # A visible pair has off-boresight <= pi/2 - mask (+ grazing tolerance), where the receive
    # gain lies in [g_min, g_max]; C/N0 = k0 - 10 log10(d^2) + G_rx >= threshold is then
    # certain for d^2 <= r2_accept and impossible for d^2 > r2_reject.
    g_min, g_max = receiver.pattern.gain_range_dbi(0.5 * np.pi - float(mask.min()) + 1e-3)
    par = np.empty(_N_PAR)
    par[_RADIUS] = R_MOON_M
    par[_OCC_TOL] = OCCULTATION_TOLERANCE_M
    par[_COS_BEAM] = np.cos(payload.beam.half_angle_rad)
    par[_K0_DB] = k0
    par[_THRESHOLD] = threshold
    par[_R2_ACCEPT] = 10.0 ** ((k0 + g_min - threshold) / 10.0) * (1.0 - _R2_MARGIN)
    par[_R2_REJECT] = 10.0 ** ((k0 + g_max - threshold) / 10.0) * (1.0 + _R2_MARGIN)
    par[_COND_LO2] = (COND_MAX * (1.0 - _COND_MARGIN)) ** 2
    par[_COND_HI2] = (4.0 * COND_MAX * (1.0 + _COND_MARGIN)) ** 2
    par[_COND_MAX] = COND_MAX
    par[_USER_RADIUS] = R_MOON_M  # points on the surface; surface_grid_dop sets a height
    return par


N_CN0_BINS = 512  # bins of cos(off-boresight) in [-1, 1] of the C/N0 range tables


def cn0_range_tables(payload: Payload, receiver: Receiver,
                     n_bins: int = N_CN0_BINS) -> np.ndarray:
    """(2, n_bins): per bin k of c = cos(off-boresight) (= d . up / |d|) in [-1 + 2k/n,
    -1 + 2(k+1)/n], the range^2 bounds of the C/N0 shortcut with the receive gain's min/max
    over the bin's angles (the piecewise-linear table's extremes lie at its knots or at the
    ends; the ends widened by 1e-12 in c against rounding): C/N0 = k0 - 10 log10(d^2) + G_rx
    >= threshold is certain for d^2 <= row 0 and impossible for d^2 > row 1 (the
    kernel_parameters bounds, narrowed from the whole visible range to one bin)."""
    k0 = link_constant_db(payload, receiver)
    threshold = float(receiver.tracking_threshold_dbhz)
    edges = np.linspace(-1.0, 1.0, n_bins + 1)
    ang_lo = np.arccos(np.minimum(edges[1:] + 1e-12, 1.0))  # smaller angle: larger c
    ang_hi = np.arccos(np.maximum(edges[:-1] - 1e-12, -1.0))
    knots, pattern = receiver.pattern.angles_rad, receiver.pattern
    g_lo, g_hi = pattern.gain_dbi(ang_lo), pattern.gain_dbi(ang_hi)
    inside = (knots[None, :] > ang_lo[:, None]) & (knots[None, :] < ang_hi[:, None])
    g_knot = pattern.gain_dbi(knots)[None, :]
    g_min = np.minimum(np.minimum(g_lo, g_hi), np.where(inside, g_knot, np.inf).min(axis=1))
    g_max = np.maximum(np.maximum(g_lo, g_hi), np.where(inside, g_knot, -np.inf).max(axis=1))
    return np.ascontiguousarray(np.stack([
        10.0 ** ((k0 + g_min - threshold) / 10.0) * (1.0 - _R2_MARGIN),
        10.0 ** ((k0 + g_max - threshold) / 10.0) * (1.0 + _R2_MARGIN)]))


def surface_grid_dop(
    sat_pos_me: np.ndarray,
    lat_rad: np.ndarray,
    lon_rad: np.ndarray,
    elevation_mask_rad,
    payload: Payload,
    receiver: Receiver,
    chunk: int = 128,
    height_m: float = 0.0,
) -> dict[str, np.ndarray]:
    """Number tracked and DOPs for every epoch and grid point (on the sphere, or `height_m`
    >= 0 above it: a shell of a service volume; the Moon sphere still occults).

    sat_pos_me (T, S, 3): satellite positions in MOON_ME (body-fixed), m, S <= 127.
    lat_rad, lon_rad (P,): grid points on the R_MOON_M sphere (height 0).
    elevation_mask_rad: scalar or (P,). chunk: grid points per parallel work item (the
    kernel keeps only per-point accumulators, so memory is the outputs: 21 bytes per epoch
    and point, 1.96 GB for 1441 epochs x 64,800 points).

    Returns {"n_tracked": int8 (T, P), "gdop", "pdop", "hdop", "vdop", "tdop": float32 (T, P)},
    DOPs NaN where fewer than 4 tracked or the geometry is ill-conditioned. HDOP/VDOP are in
    the local East/North/Up axes.
    """
    args = grid_kernel_inputs(sat_pos_me, lat_rad, lon_rad, elevation_mask_rad, payload,
                              receiver, chunk, height_m)
    n_t, n_p = args[0].shape[0], args[4].shape[0]
    out = {"n_tracked": np.zeros((n_t, n_p), dtype=np.int8)}
    for key in DOP_KEYS:
        out[key] = np.empty((n_t, n_p), dtype=np.float32)
    if n_t == 0 or n_p == 0:
        return out
    _grid_kernel(*args, int(chunk), out["n_tracked"], out["gdop"], out["pdop"], out["hdop"],
                 out["vdop"], out["tdop"])
    return out


def grid_kernel_inputs(sat_pos_me, lat_rad, lon_rad, elevation_mask_rad, payload: Payload,
                       receiver: Receiver, chunk: int = 128, height_m: float = 0.0) -> tuple:
    """The arguments of `_grid_block` before the block size (sat, norm, unit, caps, ux, uy,
    uz, sin(mask), par, C/N0 tables, pattern angles, gains, sweep bounds), checked (ValueError,
    one line); shared by `surface_grid_dop` and lunanav.signal.coverage_fused."""
    sat = np.ascontiguousarray(sat_pos_me, dtype=np.float64)
    if sat.ndim != 3 or sat.shape[2] != 3:
        raise ValueError(f"sat_pos_me must be (T, S, 3), got {sat.shape}")
    if sat.shape[1] > 127:
        raise ValueError("at most 127 satellites (n_tracked is int8)")
    if chunk < 1:
        raise ValueError("chunk must be >= 1")
    if not (math.isfinite(height_m) and height_m >= 0.0):
        raise ValueError(f"height_m must be finite and >= 0, got {height_m}")
    up = grid_up_vectors(lat_rad, lon_rad).reshape(-1, 3)
    mask = np.broadcast_to(np.asarray(elevation_mask_rad, dtype=float), (up.shape[0],))
    if up.shape[0] == 0:
        mask = np.zeros(1)  # no points: kernel_parameters still needs a mask
    par = kernel_parameters(mask, payload, receiver)
    par[_USER_RADIUS] = R_MOON_M + float(height_m)
    unit, norm, caps = visibility_caps(sat, par[_USER_RADIUS], float(mask.min()),
                                       payload.beam.half_angle_rad)
    return (sat, norm, unit, caps, up[:, 0].copy(), up[:, 1].copy(), up[:, 2].copy(),
            np.ascontiguousarray(np.sin(mask[:up.shape[0]])), par,
            cn0_range_tables(payload, receiver),
            np.ascontiguousarray(receiver.pattern.angles_rad),
            np.ascontiguousarray(receiver.pattern.gains_dbi), sweep_bounds(unit, caps))
