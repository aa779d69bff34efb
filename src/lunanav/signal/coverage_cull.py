"""Visibility-cap culling of the compiled coverage kernels (lunanav.signal.coverage_kernel,
lunanav.signal.coverage_terrain_kernel): which (epoch, satellite, point) pairs can be skipped
because they would add exact zeros to G'WG.

- `visibility_caps`: per epoch and satellite, the cap of half-angle a around the satellite's
  direction outside which no point of the user sphere sees it (elevation >= the smallest
  mask, inside the transmit cone);
- `tile_caps` / `cull_range`: per block of points, tiles of 16 consecutive points with a
  bounding cap; the leading and trailing tiles that miss the satellite's cap are skipped,
  then the points of the two boundary tiles outside it;
- `sweep_bounds` / `block_sweep` / `sweep_skip`: whole epochs per (block, satellite) from a
  time bound. The satellite's direction moves by at most w_s rad from one epoch to the next
  (the largest angle between consecutive sampled directions), so by the triangle inequality
  on the sphere angle(c, e_{t+k}) >= angle(c, e_t) - k w_s; a block of cap (c, r_b) that is
  delta = angle(c, e_t) - (a_max_s + r_b) > 0 outside the satellite's largest cap a_max_s
  stays outside for the next floor(delta / w_s) epochs, and those epochs skip the satellite
  without a test.

Every skipped pair fails the elevation or beam test, so the kernels' sums are unchanged bit
for bit (tests/test_coverage_culling.py, tests/test_coverage_sweep.py).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

_jit = nb.njit(cache=True, error_model="numpy")
_jit_inline = nb.njit(cache=True, error_model="numpy", inline="always")

_TILE = 16  # points per culling tile (consecutive points of a block)


@_jit_inline
def _points_cap(ux, uy, uz, j0, j1, out, k):
    """Row k of out = a cap (unit centre c, cos r, sin r) holding the up vectors j0 .. j1 - 1,
    r over-estimated by 1e-9 rad against rounding (r = pi where the points' mean is too short
    to give a centre)."""
    cx, cy, cz = 0.0, 0.0, 0.0
    for j in range(j0, j1):
        cx, cy, cz = cx + ux[j], cy + uy[j], cz + uz[j]
    cn = math.sqrt(cx * cx + cy * cy + cz * cz)
    r = math.pi
    if cn > 1e-3 * (j1 - j0):
        cx, cy, cz = cx / cn, cy / cn, cz / cn
        cos_r = 1.0
        for j in range(j0, j1):
            cos_r = min(cos_r, cx * ux[j] + cy * uy[j] + cz * uz[j])
        r = min(math.acos(max(-1.0, cos_r)) + 1e-9, math.pi)
    out[k, 0], out[k, 1], out[k, 2] = cx, cy, cz
    out[k, 3], out[k, 4] = math.cos(r), math.sin(r)


@_jit
def tile_caps(ux, uy, uz):
    """(n_tiles, 5): per tile of _TILE consecutive points, a cap (unit centre c, cos r, sin r)
    holding their up vectors (`_points_cap`)."""
    m = ux.shape[0]
    n_tiles = (m + _TILE - 1) // _TILE
    out = np.empty((n_tiles, 5))
    for k in range(n_tiles):
        _points_cap(ux, uy, uz, k * _TILE, min(m, (k + 1) * _TILE), out, k)
    return out


@_jit_inline
def _tile_outside(tiles, k, ex, ey, ez, cos_cap, sin_cap):
    """True if no point of tile k lies in the cap (e, a): angle(c, e) > a + r, tested as
    cos angle < cos(a + r) (addition theorem; a + r < pi, i.e. sin(a + r) > 0)."""
    cos_r, sin_r = tiles[k, 3], tiles[k, 4]
    cos_sum = cos_cap * cos_r - sin_cap * sin_r
    sin_sum = sin_cap * cos_r + cos_cap * sin_r
    dce = tiles[k, 0] * ex + tiles[k, 1] * ey + tiles[k, 2] * ez
    return (sin_sum > 1e-9) & (dce < cos_sum - 1e-12)


@_jit_inline
def cull_range(ux, uy, uz, ex, ey, ez, cos_cap, sin_cap, tiles):
    """(lo, hi): only the block's points lo .. hi - 1 can see the satellite in direction e
    (unit), whose visibility cap has half-angle a (cos_cap, sin_cap from `visibility_caps`):
    the first and last tile that reaches the cap, then, point by point inside those two
    tiles, the first and last u_j with u_j . e >= cos a. The points outside cannot see it;
    the ones inside still get the exact test."""
    m = ux.shape[0]
    if cos_cap <= -1.0:
        return 0, m
    n_tiles = tiles.shape[0]
    k_lo = 0
    while k_lo < n_tiles and _tile_outside(tiles, k_lo, ex, ey, ez, cos_cap, sin_cap):
        k_lo += 1
    if k_lo == n_tiles:
        return 0, 0
    k_hi = n_tiles - 1
    while k_hi > k_lo and _tile_outside(tiles, k_hi, ex, ey, ez, cos_cap, sin_cap):
        k_hi -= 1
    lo, hi = k_lo * _TILE, min(m, (k_hi + 1) * _TILE)
    while lo < hi and ux[lo] * ex + uy[lo] * ey + uz[lo] * ez < cos_cap:
        lo += 1
    while hi > lo and ux[hi - 1] * ex + uy[hi - 1] * ey + uz[hi - 1] * ez < cos_cap:
        hi -= 1
    return lo, hi




def visibility_caps(sat: np.ndarray, user_radius_m: float, min_mask_rad: float,
                    beam_half_angle_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(unit (T, S, 3), norm (T, S), caps (T, S, 2) = cos, sin of a): the cap of half-angle a
    around each satellite's direction outside which no point of the radius-rho sphere sees
    it (elevation >= the smallest mask e, inside the transmit cone), a culling bound.

    Triangle centre O, point P, satellite S (|OS| = r_s): at elevation e the angle at S is
    eta = asin(rho cos e / r_s) (law of sines) and the central angle theta = pi/2 - e - eta,
    decreasing in e, so el >= e <=> theta <= arccos(rho cos e / r_s) - e. With e >= 0 (the
    near side, where off-nadir grows with theta) the cone of half-angle b meets the sphere at
    theta_b = asin(r_s sin b / rho) - b when r_s sin b < rho. a = min of the two + 1e-6 rad
    (margin over rounding); a = pi (no culling) where r_s <= rho.
    """
    norm = np.linalg.norm(sat, axis=-1)
    unit = sat / np.where(norm > 0.0, norm, 1.0)[..., None]
    e = float(min_mask_rad)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = user_radius_m * math.cos(e) / norm
        a = np.where(c < 1.0, np.arccos(np.minimum(c, 1.0)) - e, np.pi)
        if e >= 0.0 and beam_half_angle_rad < 0.5 * math.pi:
            sb = norm * math.sin(beam_half_angle_rad) / user_radius_m
            theta_b = np.arcsin(np.minimum(sb, 1.0)) - beam_half_angle_rad
            a = np.where((sb < 1.0) & (norm > user_radius_m), np.minimum(a, theta_b), a)
    a = np.minimum(np.maximum(a, 0.0) + 1e-6, np.pi)
    caps = np.stack([np.cos(a), np.sin(a)], axis=-1)
    caps[..., 0][a >= np.pi] = -1.0  # no culling
    return np.ascontiguousarray(unit), norm, np.ascontiguousarray(caps)




# Margins of the time bound (rad): on the per-epoch step (relative and absolute) and on the
# distance outside the cap, far above the rounding of the unit vectors and of acos.
_SWEEP_REL, _SWEEP_ABS, _SWEEP_GAP = 1e-9, 1e-12, 1e-9


def sweep_bounds(unit: np.ndarray, caps: np.ndarray) -> np.ndarray:
    """(S, 2): per satellite, [0] the largest cap half-angle a_max over the epochs (rad, pi
    where any epoch has no culling) and [1] w, an upper bound of the angle its direction moves
    from one epoch to the next (rad; the largest angle between consecutive unit vectors,
    atan2(|e x e'|, e . e'), widened by _SWEEP_REL and _SWEEP_ABS). unit (T, S, 3), caps
    (T, S, 2) from `visibility_caps`."""
    n_s = unit.shape[1]
    out = np.zeros((n_s, 2))
    if unit.shape[0] == 0:
        return out
    a = np.arctan2(caps[..., 1], caps[..., 0])
    a[caps[..., 0] <= -1.0] = np.pi
    out[:, 0] = np.minimum(a.max(axis=0) + _SWEEP_GAP, np.pi)
    if unit.shape[0] > 1:
        cross = np.linalg.norm(np.cross(unit[1:], unit[:-1]), axis=-1)
        dot = np.einsum("tsi,tsi->ts", unit[1:], unit[:-1])
        out[:, 1] = np.arctan2(cross, dot).max(axis=0) * (1.0 + _SWEEP_REL) + _SWEEP_ABS
    return np.ascontiguousarray(out)


@_jit
def block_sweep(ux, uy, uz, sweep):
    """(centre (3,), limits (S, 2)) of one block of points: the block's bounding cap centre and,
    per satellite, [0] = a_max + r_b (the angle beyond which the block misses every cap of
    the satellite; pi + 1 where it never does) and [1] = its cosine."""
    cap = np.empty((1, 5))
    _points_cap(ux, uy, uz, 0, ux.shape[0], cap, 0)
    r_b = math.atan2(cap[0, 4], cap[0, 3])
    lim = np.empty((sweep.shape[0], 2))
    for s in range(sweep.shape[0]):
        ang = sweep[s, 0] + r_b
        if ang >= math.pi - 1e-6 or r_b >= math.pi:
            lim[s, 0], lim[s, 1] = math.pi + 1.0, -2.0
        else:
            lim[s, 0], lim[s, 1] = ang, math.cos(ang)
    return cap[0, :3].copy(), lim


@_jit_inline
def sweep_skip(t, n_t, s, centre, lim, sweep, ex, ey, ez, t_next):
    """True if satellite s (direction e, unit) is outside the block at epoch t by the time
    bound (then t_next[s] = the first epoch it may be inside again). Call only where
    t >= t_next[s]."""
    dce = centre[0] * ex + centre[1] * ey + centre[2] * ez
    if not dce < lim[s, 1] - 1e-12:
        return False
    gap = math.acos(max(-1.0, dce)) - lim[s, 0] - _SWEEP_GAP
    w = sweep[s, 1]
    k = n_t if gap >= w * n_t else int(gap / w) if gap > 0.0 else 0
    t_next[s] = t + 1 + k
    return True


def compact_order(lat_rad: np.ndarray, lon_rad: np.ndarray, bits: int = 10) -> np.ndarray:
    """A permutation of the points (P,) that puts near points next to each other: the stable
    sort by the Z-order (Morton) code of the up vector, each component quantised to 2^bits
    steps over [-1, 1] (bits interleaved x, y, z from the lowest). Blocks of consecutive points
    are then compact patches of the sphere instead of strips of a latitude row, so the culling
    (`cull_range`, the time bound) skips more and leaves longer runs of points to test; the
    kernels' per-point outputs do not depend on the order (lunanav.signal.coverage_fused
    permutes back)."""
    lat = np.asarray(lat_rad, dtype=float).ravel()
    lon = np.asarray(lon_rad, dtype=float).ravel()
    up = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], -1)
    q = np.clip(((up + 1.0) * (0.5 * (1 << bits))).astype(np.int64), 0, (1 << bits) - 1)
    code = np.zeros(lat.size, dtype=np.int64)
    for b in range(bits):
        for k in range(3):
            code |= ((q[:, k] >> b) & 1) << (3 * b + k)
    return np.argsort(code, kind="stable")
