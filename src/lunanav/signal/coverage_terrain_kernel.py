"""The compiled coverage kernel with a terrain horizon per grid point (issue 13).

``surface_grid_dop_terrain`` is ``lunanav.signal.coverage_kernel.surface_grid_dop`` with one
more visibility test per (epoch, point, satellite), on top of the elevation mask:

    az  = atan2(d . east, d . north)          (from North towards East, [0, 2 pi))
    h   = (1 - w) H[p, i] + w H[p, i + 1]     (i = floor(az A / 2 pi), w the rest; periodic)
    visible &= d . up >= |d| sin(h)           (el >= h, as HorizonMask.blocked)

with H (P, A) the horizon elevations of the points (lunanav.geometry.terrain, A azimuths from
0, evenly spaced). Everything else (occultation, beam, C/N0 shortcut and exact test, G'WG,
Cholesky DOPs, the condition band) is the plain kernel's code, called from here.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from lunanav.signal.coverage_cull import cull_range, tile_caps, visibility_caps
from lunanav.signal.coverage_kernel import (
    _COND_HI2,
    _COND_LO2,
    _COND_MAX,
    _COS_BEAM,
    _R2_ACCEPT,
    _R2_REJECT,
    _RADIUS,
    _accumulate,
    _dops,
    _sym4_eig_extremes,
    accumulate_flagged_pairs,
    cn0_range_tables,
    kernel_parameters,
)
from lunanav.signal.linkbudget import Payload, Receiver

_jit = nb.njit(cache=True, error_model="numpy")
_TWO_PI = 2.0 * math.pi


@_jit
def _phase1(t, m, sat, sat_norm, sat_unit, caps, tiles, ux, uy, uz, ex, ey, nx, ny, nz, smask,
            hz, sh_bounds, par, acc, slow, n_slow, lo_s, hi_s):
    """Decide and accumulate one epoch for the block's points; flag pairs for the exact test.
    Only the points inside the satellite's visibility cap (coverage_cull.cull_range) are
    tested; the terrain's azimuth interpolation only where the elevation lies between the
    point's lowest and highest horizon (sh_bounds: their sines -/+ 1e-12)."""
    n_s, n_az = sat.shape[1], hz.shape[1]
    radius, cos_beam = par[_RADIUS], par[_COS_BEAM]
    r2_accept, r2_reject = par[_R2_ACCEPT], par[_R2_REJECT]
    for s in range(n_s):
        sx, sy, sz, sn = sat[t, s, 0], sat[t, s, 1], sat[t, s, 2], sat_norm[t, s]
        lo, hi = cull_range(ux, uy, uz, sat_unit[t, s, 0], sat_unit[t, s, 1], sat_unit[t, s, 2],
                            caps[t, s, 0], caps[t, s, 1], tiles)
        lo_s[s], hi_s[s] = lo, hi
        for j in range(np.uint64(lo), np.uint64(hi)):  # unsigned: no index wraparound
            dx = sx - radius * ux[j]
            dy = sy - radius * uy[j]
            dz = sz - radius * uz[j]
            dup = dx * ux[j] + dy * uy[j] + dz * uz[j]
            d2 = dx * dx + dy * dy + dz * dz
            r = math.sqrt(d2)
            geo = (dup >= smask[j] * r) & (dx * sx + dy * sy + dz * sz >= cos_beam * sn * r)
            # the terrain: above the highest horizon (sin + 1e-12 bounds the interpolated
            # horizon's sine and its rounding) visible, below the lowest blocked, else at the
            # satellite's azimuth
            if geo and dup < sh_bounds[j, 1] * r:
                geo = dup >= sh_bounds[j, 0] * r
            if geo and dup < sh_bounds[j, 1] * r:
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
def _block(p0, m, sat, sat_norm, sat_unit, caps, ux_all, uy_all, uz_all, ex_all, ey_all, nx_all,
           ny_all, nz_all, sin_mask, hz_all, sh_all, par, r2tab, pat_ang, pat_gain, n_out, dops,
           q0):
    """All epochs for grid points p0 .. p0 + m - 1 (as coverage_kernel._grid_block), written
    to the columns q0 .. q0 + m - 1 of n_out (T, .) and dops (5, T, .)."""
    n_t, n_s = sat.shape[0], sat.shape[1]
    radius = par[_RADIUS]
    e = slice(p0, p0 + m)
    ux, uy, uz, smask, hz = ux_all[e], uy_all[e], uz_all[e], sin_mask[e], hz_all[e]
    tiles = tile_caps(ux, uy, uz)
    lo_s = np.zeros(n_s, dtype=np.int64)
    hi_s = np.zeros(n_s, dtype=np.int64)
    acc = np.empty((10, m))
    res = np.empty((6, m))
    n_slow = np.empty(m, dtype=np.int64)
    slow = np.empty((n_s, m), dtype=np.bool_)
    for t in range(n_t):
        acc[:, :] = 0.0
        n_slow[:] = 0
        _phase1(t, m, sat, sat_norm, sat_unit, caps, tiles, ux, uy, uz, ex_all[e], ey_all[e],
                nx_all[e], ny_all[e], nz_all[e], smask, hz, sh_all[e], par, acc, slow, n_slow,
                lo_s, hi_s)
        # exact test of the flagged pairs (they passed the terrain test)
        accumulate_flagged_pairs(t, m, sat, sat_norm, ux, uy, uz, smask, radius, par, r2tab,
                                 pat_ang, pat_gain, slow, n_slow, lo_s, hi_s, acc)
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
            n_out[t, q0 + j] = np.int8(res[0, j])
            for k in range(5):
                dops[k, t, q0 + j] = res[1 + k, j]


@nb.njit(parallel=True, cache=True)
def _kernel(sat, sat_norm, sat_unit, caps, ux, uy, uz, ex, ey, nx, ny, nz, sin_mask, hz, sh,
            par, r2tab, pat_ang, pat_gain, block, n_out, dops):
    n_p = ux.shape[0]
    n_blocks = (n_p + block - 1) // block
    for b in nb.prange(n_blocks):
        p0 = b * block
        _block(p0, min(block, n_p - p0), sat, sat_norm, sat_unit, caps, ux, uy, uz, ex, ey, nx,
               ny, nz, sin_mask, hz, sh, par, r2tab, pat_ang, pat_gain, n_out, dops, p0)


def surface_grid_dop_terrain(sat_pos_me: np.ndarray, lat_rad: np.ndarray, lon_rad: np.ndarray,
                             elevation_mask_rad, horizon_rad: np.ndarray, payload: Payload,
                             receiver: Receiver, chunk: int = 128) -> dict[str, np.ndarray]:
    """``surface_grid_dop`` with the terrain horizon ``horizon_rad`` (P, A) of every point
    (azimuths 2 pi k / A from North towards East) applied on top of the elevation mask."""
    args = terrain_kernel_inputs(sat_pos_me, lat_rad, lon_rad, elevation_mask_rad, horizon_rad,
                                 payload, receiver, chunk)
    n_t = np.shape(sat_pos_me)[0]
    n_p = 0 if args is None else args[4].shape[0]
    out = {"n_tracked": np.zeros((n_t, n_p), dtype=np.int8)}
    dops = np.empty((5, n_t, n_p), dtype=np.float32)
    if n_t and n_p:
        _kernel(*args, int(chunk), out["n_tracked"], dops)
    for k, key in enumerate(("gdop", "pdop", "hdop", "vdop", "tdop")):
        out[key] = dops[k]
    return out


def terrain_kernel_inputs(sat_pos_me, lat_rad, lon_rad, elevation_mask_rad, horizon_rad,
                          payload: Payload, receiver: Receiver, chunk: int = 128):
    """The arguments of `_block` before the block size (sat, norm, unit, caps, up, east and
    north components, sin(mask), horizons, their sine bounds, par, C/N0 tables, pattern),
    checked (ValueError, one line); None where there are no points. Shared by
    `surface_grid_dop_terrain` and lunanav.signal.coverage_fused."""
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
    if lat.size == 0:
        return None
    mask = np.broadcast_to(np.asarray(elevation_mask_rad, dtype=float), (lat.size,))
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    c = np.ascontiguousarray
    par = kernel_parameters(mask, payload, receiver)
    unit, norm, caps = visibility_caps(sat, par[_RADIUS], float(mask.min()),
                                       payload.beam.half_angle_rad)
    # sines of each point's lowest and highest horizon, widened by 1e-12
    half_pi = 0.5 * math.pi
    sh = c(np.stack([np.sin(np.clip(hz.min(axis=1), -half_pi, half_pi)) - 1e-12,
                     np.sin(np.clip(hz.max(axis=1), -half_pi, half_pi)) + 1e-12], -1))
    # up (cl co, cl so, sl), east (-so, co, 0), north (-sl co, -sl so, cl)
    return (sat, norm, unit, caps, c(cl * co), c(cl * so), c(sl), c(-so), c(co),
            c(-sl * co), c(-sl * so), c(cl), c(np.sin(mask)), hz, sh, par,
            cn0_range_tables(payload, receiver), c(receiver.pattern.angles_rad),
            c(receiver.pattern.gains_dbi))
