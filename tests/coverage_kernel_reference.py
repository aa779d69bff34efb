"""Reference: the coverage kernels as they were before the visibility-cap culling.

`surface_grid_dop` and `surface_grid_dop_terrain` of lunanav.signal.coverage_kernel and
lunanav.signal.coverage_terrain_kernel at main 4fdb1e9 (every pair of every block through the
full test), kept only as the reference the tests compare the culled kernels against bit for
bit and the benchmarks time them against. The shared scalar helpers are the product's.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from lunanav.core.constants import R_MOON_M
from lunanav.signal.coverage_kernel import (
    _COND_HI2,
    _COND_LO2,
    _COND_MAX,
    _COS_BEAM,
    _R2_ACCEPT,
    _R2_REJECT,
    _RADIUS,
    _USER_RADIUS,
    DOP_KEYS,
    _accumulate,
    _dops,
    _exact_pair,
    _sym4_eig_extremes,
    grid_up_vectors,
    kernel_parameters,
)
from lunanav.signal.linkbudget import Payload, Receiver

_jit = nb.njit(cache=True, error_model="numpy")
_TWO_PI = 2.0 * math.pi


@_jit
def accumulate_flagged_pairs(t, m, sat, sat_norm, ux, uy, uz, smask, radius, par, pat_ang,
                             pat_gain, slow, n_slow, acc):
    """Epoch t: the pairs the fast test flagged (`slow`), decided by the exact scalar test
    (`_exact_pair`); each visible and tracked one added to the points' G'WG (`acc`). Shared
    by this kernel and the terrain kernel (lunanav.signal.coverage_terrain_kernel)."""
    for j in range(m):
        if n_slow[j] == 0:
            continue
        for s in range(sat.shape[1]):
            if slow[s, j] and _exact_pair(sat[t, s, 0], sat[t, s, 1], sat[t, s, 2],
                                          sat_norm[t, s], ux[j], uy[j], uz[j], smask[j],
                                          par, pat_ang, pat_gain):
                dx = sat[t, s, 0] - radius * ux[j]
                dy = sat[t, s, 1] - radius * uy[j]
                dz = sat[t, s, 2] - radius * uz[j]
                ir = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
                _accumulate(acc, j, dx * ir, dy * ir, dz * ir, 1.0)


@_jit
def _grid_block(p0, m, sat, sat_norm, ux_all, uy_all, uz_all, sin_mask, par, pat_ang,
                pat_gain, n_out, gdop, pdop, hdop, vdop, tdop):
    """All epochs for grid points p0 .. p0 + m - 1 (one parallel work item)."""
    n_t, n_s = sat.shape[0], sat.shape[1]
    radius, cos_beam = par[_USER_RADIUS], par[_COS_BEAM]  # the points' radius
    r2_accept, r2_reject = par[_R2_ACCEPT], par[_R2_REJECT]
    cond_lo2, cond_hi2, cond_max = par[_COND_LO2], par[_COND_HI2], par[_COND_MAX]
    ux, uy, uz = ux_all[p0:p0 + m], uy_all[p0:p0 + m], uz_all[p0:p0 + m]
    smask = sin_mask[p0:p0 + m]
    acc = np.empty((10, m))  # G'WG per point, see _accumulate
    res = np.empty((6, m))  # n, gdop, pdop, hdop, vdop, tdop
    n_slow = np.empty(m, dtype=np.int64)
    slow = np.empty((n_s, m), dtype=np.bool_)
    band = np.empty(m, dtype=np.bool_)
    for t in range(n_t):
        acc[:, :] = 0.0
        n_slow[:] = 0
        # phase 1 (SIMD over points): decide and accumulate, flag what needs the exact test
        for s in range(n_s):
            sx, sy, sz, sn = sat[t, s, 0], sat[t, s, 1], sat[t, s, 2], sat_norm[t, s]
            for j in range(m):
                dx = sx - radius * ux[j]
                dy = sy - radius * uy[j]
                dz = sz - radius * uz[j]
                dup = dx * ux[j] + dy * uy[j] + dz * uz[j]  # d . up = |d| sin(el)
                d2 = dx * dx + dy * dy + dz * dz
                r = math.sqrt(d2)
                geo = (dup >= smask[j] * r) & (dx * sx + dy * sy + dz * sz >= cos_beam * sn * r)
                ok = geo & (dup >= 0.0) & (d2 <= r2_accept)
                sl = geo & ((dup < 0.0) | ((d2 > r2_accept) & (d2 <= r2_reject)))
                slow[s, j] = sl
                n_slow[j] += sl
                ir = 1.0 / r
                _accumulate(acc, j, dx * ir if ok else 0.0, dy * ir if ok else 0.0,
                            dz * ir if ok else 0.0, 1.0 if ok else 0.0)
        # exact scalar test of the flagged pairs
        accumulate_flagged_pairs(t, m, sat, sat_norm, ux, uy, uz, smask, radius, par, pat_ang,
                                 pat_gain, slow, n_slow, acc)
        # phase 2 (SIMD over points): Cholesky inverse and DOPs
        for j in range(m):
            in_band, res[1, j], res[2, j], res[3, j], res[4, j], res[5, j] = _dops(
                acc[0, j], acc[1, j], acc[2, j], acc[3, j], acc[4, j], acc[5, j], acc[6, j],
                acc[7, j], acc[8, j], acc[9, j], ux[j], uy[j], uz[j], cond_lo2, cond_hi2)
            res[0, j] = acc[9, j]
            band[j] = in_band
        # the narrow band of the Frobenius bound: decide cond_2 from the eigenvalues
        for j in range(m):
            if band[j]:
                lam_min, lam_max = _sym4_eig_extremes(acc[:, j])
                if not (lam_min > 0.0 and lam_max / lam_min <= cond_max):
                    res[1:, j] = np.nan
        nt_row, g_row, p_row, h_row = n_out[t], gdop[t], pdop[t], hdop[t]
        v_row, t_row = vdop[t], tdop[t]
        for j in range(m):
            nt_row[p0 + j] = np.int8(res[0, j])
            g_row[p0 + j] = res[1, j]
            p_row[p0 + j] = res[2, j]
            h_row[p0 + j] = res[3, j]
            v_row[p0 + j] = res[4, j]
            t_row[p0 + j] = res[5, j]


@nb.njit(parallel=True, cache=True)
def _grid_kernel(sat, sat_norm, ux, uy, uz, sin_mask, par, pat_ang, pat_gain, block,
                 n_out, gdop, pdop, hdop, vdop, tdop):
    """prange over blocks of grid points (the body is one call: short parallel compile)."""
    n_p = ux.shape[0]
    n_blocks = (n_p + block - 1) // block
    for b in nb.prange(n_blocks):
        p0 = b * block
        _grid_block(p0, min(block, n_p - p0), sat, sat_norm, ux, uy, uz, sin_mask, par,
                    pat_ang, pat_gain, n_out, gdop, pdop, hdop, vdop, tdop)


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
    n_p, n_t = up.shape[0], sat.shape[0]
    mask = np.broadcast_to(np.asarray(elevation_mask_rad, dtype=float), (n_p,))

    out = {"n_tracked": np.zeros((n_t, n_p), dtype=np.int8)}
    for key in DOP_KEYS:
        out[key] = np.empty((n_t, n_p), dtype=np.float32)
    if n_t == 0 or n_p == 0:
        return out

    par = kernel_parameters(mask, payload, receiver)
    par[_USER_RADIUS] = R_MOON_M + float(height_m)
    _grid_kernel(
        sat, np.linalg.norm(sat, axis=-1), up[:, 0].copy(), up[:, 1].copy(), up[:, 2].copy(),
        np.ascontiguousarray(np.sin(mask)), par,
        np.ascontiguousarray(receiver.pattern.angles_rad),
        np.ascontiguousarray(receiver.pattern.gains_dbi), int(chunk),
        out["n_tracked"], out["gdop"], out["pdop"], out["hdop"], out["vdop"], out["tdop"],
    )
    return out


@_jit
def _phase1(t, m, sat, sat_norm, ux, uy, uz, ex, ey, nx, ny, nz, smask, hz, par, acc, slow,
            n_slow):
    """Decide and accumulate one epoch for the block's points; flag pairs for the exact test."""
    n_s, n_az = sat.shape[1], hz.shape[1]
    radius, cos_beam = par[_RADIUS], par[_COS_BEAM]
    r2_accept, r2_reject = par[_R2_ACCEPT], par[_R2_REJECT]
    for s in range(n_s):
        sx, sy, sz, sn = sat[t, s, 0], sat[t, s, 1], sat[t, s, 2], sat_norm[t, s]
        for j in range(m):
            dx = sx - radius * ux[j]
            dy = sy - radius * uy[j]
            dz = sz - radius * uz[j]
            dup = dx * ux[j] + dy * uy[j] + dz * uz[j]
            d2 = dx * dx + dy * dy + dz * dz
            r = math.sqrt(d2)
            geo = (dup >= smask[j] * r) & (dx * sx + dy * sy + dz * sz >= cos_beam * sn * r)
            if geo:  # the terrain horizon at the satellite's azimuth
                az = math.atan2(dx * ex[j] + dy * ey[j], dx * nx[j] + dy * ny[j] + dz * nz[j])
                f = (az + _TWO_PI if az < 0.0 else az) * (n_az / _TWO_PI)
                i0 = min(int(f), n_az - 1)
                w = f - i0
                h = (1.0 - w) * hz[j, i0] + w * hz[j, (i0 + 1) % n_az]
                geo = dup >= math.sin(h) * r
            ok = geo & (dup >= 0.0) & (d2 <= r2_accept)
            sl = geo & ((dup < 0.0) | ((d2 > r2_accept) & (d2 <= r2_reject)))
            slow[s, j] = sl
            n_slow[j] += sl
            ir = 1.0 / r
            _accumulate(acc, j, dx * ir if ok else 0.0, dy * ir if ok else 0.0,
                        dz * ir if ok else 0.0, 1.0 if ok else 0.0)


@_jit
def _terrain_block(p0, m, sat, sat_norm, ux_all, uy_all, uz_all, ex_all, ey_all, nx_all, ny_all,
           nz_all, sin_mask, hz_all, par, pat_ang, pat_gain, n_out, dops):
    """All epochs for grid points p0 .. p0 + m - 1 (as coverage_kernel._grid_block)."""
    n_t, n_s = sat.shape[0], sat.shape[1]
    radius = par[_RADIUS]
    e = slice(p0, p0 + m)
    ux, uy, uz, smask, hz = ux_all[e], uy_all[e], uz_all[e], sin_mask[e], hz_all[e]
    acc = np.empty((10, m))
    res = np.empty((6, m))
    n_slow = np.empty(m, dtype=np.int64)
    slow = np.empty((n_s, m), dtype=np.bool_)
    for t in range(n_t):
        acc[:, :] = 0.0
        n_slow[:] = 0
        _phase1(t, m, sat, sat_norm, ux, uy, uz, ex_all[e], ey_all[e], nx_all[e], ny_all[e],
                nz_all[e], smask, hz, par, acc, slow, n_slow)
        # exact test of the flagged pairs (they passed the terrain test)
        accumulate_flagged_pairs(t, m, sat, sat_norm, ux, uy, uz, smask, radius, par, pat_ang,
                                 pat_gain, slow, n_slow, acc)
        for j in range(m):
            in_band, res[1, j], res[2, j], res[3, j], res[4, j], res[5, j] = _dops(
                acc[0, j], acc[1, j], acc[2, j], acc[3, j], acc[4, j], acc[5, j], acc[6, j],
                acc[7, j], acc[8, j], acc[9, j], ux[j], uy[j], uz[j], par[_COND_LO2],
                par[_COND_HI2])
            res[0, j] = acc[9, j]
            if in_band:
                lam_min, lam_max = _sym4_eig_extremes(acc[:, j])
                if not (lam_min > 0.0 and lam_max / lam_min <= par[_COND_MAX]):
                    res[1:, j] = np.nan
            n_out[t, p0 + j] = np.int8(res[0, j])
            for k in range(5):
                dops[k, t, p0 + j] = res[1 + k, j]


@nb.njit(parallel=True, cache=True)
def _terrain_kernel(sat, sat_norm, ux, uy, uz, ex, ey, nx, ny, nz, sin_mask, hz, par, pat_ang,
            pat_gain, block, n_out, dops):
    n_p = ux.shape[0]
    n_blocks = (n_p + block - 1) // block
    for b in nb.prange(n_blocks):
        p0 = b * block
        _terrain_block(p0, min(block, n_p - p0), sat, sat_norm, ux, uy, uz, ex, ey, nx, ny, nz,
               sin_mask, hz, par, pat_ang, pat_gain, n_out, dops)


def surface_grid_dop_terrain(sat_pos_me: np.ndarray, lat_rad: np.ndarray, lon_rad: np.ndarray,
                             elevation_mask_rad, horizon_rad: np.ndarray, payload: Payload,
                             receiver: Receiver, chunk: int = 128) -> dict[str, np.ndarray]:
    """``surface_grid_dop`` with the terrain horizon ``horizon_rad`` (P, A) of every point
    (azimuths 2 pi k / A from North towards East) applied on top of the elevation mask."""
    lat = np.ascontiguousarray(lat_rad, dtype=float).ravel()
    lon = np.ascontiguousarray(lon_rad, dtype=float).ravel()
    hz = np.ascontiguousarray(horizon_rad, dtype=np.float64)
    if hz.ndim != 2 or hz.shape[0] != lat.size or hz.shape[1] < 4:
        raise ValueError(f"horizon_rad must be (P, A >= 4) with P = {lat.size}, got {hz.shape}")
    sat = np.ascontiguousarray(sat_pos_me, dtype=np.float64)
    if sat.ndim != 3 or sat.shape[2] != 3 or sat.shape[1] > 127:
        raise ValueError(f"sat_pos_me must be (T, S <= 127, 3), got {sat.shape}")
    if chunk < 1:
        raise ValueError("chunk must be >= 1")
    n_t, n_p = sat.shape[0], lat.size
    mask = np.broadcast_to(np.asarray(elevation_mask_rad, dtype=float), (n_p,))
    out = {"n_tracked": np.zeros((n_t, n_p), dtype=np.int8)}
    dops = np.empty((5, n_t, n_p), dtype=np.float32)
    if n_t and n_p:
        sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
        c = np.ascontiguousarray
        # up (cl co, cl so, sl), east (-so, co, 0), north (-sl co, -sl so, cl)
        _terrain_kernel(sat, np.linalg.norm(sat, axis=-1), c(cl * co), c(cl * so), c(sl), c(-so),
                c(co), c(-sl * co), c(-sl * so), c(cl), c(np.sin(mask)), hz,
                kernel_parameters(mask, payload, receiver),
                c(receiver.pattern.angles_rad), c(receiver.pattern.gains_dbi), int(chunk),
                out["n_tracked"], dops)
    for k, key in enumerate(("gdop", "pdop", "hdop", "vdop", "tdop")):
        out[key] = dops[k]
    return out
