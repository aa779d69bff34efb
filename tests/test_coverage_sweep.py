"""The time-bound culling of the coverage kernel (lunanav.signal.coverage_cull: `sweep_bounds`,
`block_sweep`, `sweep_skip`), the flag-free pair loop (`coverage_kernel._no_flags`) and the
Z-order of the fused kernels (`compact_order`), issue 15 target 5.

Each skips work only where it provably adds zeros, so: brute force that a skipped (block,
satellite, epoch) has no point that sees the satellite (elevation >= mask and inside the
transmit cone, numpy), on smooth orbits (where the bound skips most of the far satellites),
polar points and blocks in row and Z-order; the kernels bit-identical to the reference kernel
(tests/coverage_kernel_reference.py, every pair through the full test) on those orbits; the
range bound of `_no_flags` against every visible pair; `compact_order` a permutation that
makes blocks compact.
"""

from __future__ import annotations

import math

import coverage_kernel_reference as ref
import numpy as np
import pytest
from test_coverage import PAYLOAD, RECEIVER

from lunanav.core.constants import R_MOON_M
from lunanav.signal import coverage_kernel as ck
from lunanav.signal.coverage_cull import block_sweep, compact_order, sweep_bounds, sweep_skip
from lunanav.signal.coverage_fused import surface_grid_statistics
from lunanav.signal.coverage_statistics import one_pass_statistics

DEG = math.pi / 180.0


def _orbits(rng, n_t, n_s, r_lo=1.9e6, r_hi=2.0e7, step_s=60.0, ecc=0.0):
    """(T, S, 3) satellites on Keplerian-rate circular (or, with ecc, elliptical-looking)
    orbits in random planes, sampled every step_s, in a frame rotating with the Moon."""
    mu = 4.9028e12
    r0 = rng.uniform(r_lo, r_hi, n_s)
    n = np.sqrt(mu / r0**3)
    t = np.arange(n_t) * step_s
    m = rng.uniform(0, 2 * np.pi, n_s)[None, :] + n[None, :] * t[:, None]
    r = r0[None, :] * (1.0 - ecc * np.cos(m))
    inc, raan = rng.uniform(0, np.pi, n_s), rng.uniform(0, 2 * np.pi, n_s)
    x, y = r * np.cos(m), r * np.sin(m)
    pos = np.stack([x * np.cos(raan) - y * np.cos(inc) * np.sin(raan),
                    x * np.sin(raan) + y * np.cos(inc) * np.cos(raan),
                    y * np.sin(inc)], axis=-1)
    rot = 2.6617e-6 * t  # the Moon's rotation rate, rad/s
    c, s = np.cos(rot)[:, None], np.sin(rot)[:, None]
    return np.stack([c * pos[..., 0] + s * pos[..., 1], -s * pos[..., 0] + c * pos[..., 1],
                     pos[..., 2]], axis=-1)


def _grid(step_deg, lat_lo=-90.0, lat_hi=90.0):
    lat, lon = np.meshgrid(np.arange(lat_lo + step_deg / 2, lat_hi, step_deg) * DEG,
                           np.arange(-180 + step_deg / 2, 180, step_deg) * DEG, indexing="ij")
    return lat.ravel(), lon.ravel()


def _sees(sat, up, rho, mask_rad, beam_rad):
    """(P,) numpy: which points u (radius rho) see satellite `sat` (elevation >= mask, inside
    the cone of half-angle beam around nadir)."""
    d = sat[None, :] - rho * up
    dn = np.linalg.norm(d, axis=1)
    el = np.arcsin(np.clip((d * up).sum(1) / dn, -1, 1))
    off = np.arccos(np.clip((d @ sat) / (dn * np.linalg.norm(sat)), -1, 1))  # from nadir
    return (el >= mask_rad - 1e-9) & (off <= beam_rad + 1e-9)


@pytest.mark.parametrize("order", ["rows", "zorder"])
@pytest.mark.parametrize("mask_deg, beam_deg", [(5.0, 30.0), (0.0, 60.0), (10.0, 120.0)])
def test_sweep_never_skips_a_visible_pair(order, mask_deg, beam_deg):
    rng = np.random.default_rng(int(mask_deg + beam_deg) + len(order))
    sat = _orbits(rng, 240, 8, ecc=0.1)
    lat, lon = _grid(4.0)
    lat = np.concatenate([lat, [89.99 * DEG, -89.99 * DEG, 90.0 * DEG]])  # polar points
    lon = np.concatenate([lon, [0.3, 2.0, 0.0]])
    if order == "zorder":
        perm = compact_order(lat, lon)
        lat, lon = lat[perm], lon[perm]
    up = ck.grid_up_vectors(lat, lon)
    unit, _, caps = ck.visibility_caps(sat, R_MOON_M, mask_deg * DEG, beam_deg * DEG)
    sweep = sweep_bounds(unit, caps)
    n_t, n_s = sat.shape[:2]
    skipped = total = 0
    for p0 in range(0, lat.size, 64):
        u = up[p0:p0 + 64]
        centre, lim = block_sweep(*(np.ascontiguousarray(u[:, k]) for k in range(3)), sweep)
        t_next = np.zeros(n_s, dtype=np.int64)
        for t in range(n_t):
            for s in range(n_s):
                total += 1
                if t < t_next[s] or sweep_skip(t, n_t, s, centre, lim, sweep, *unit[t, s],
                                               t_next):
                    skipped += 1
                    # every point of the block is outside the epoch's cap, and none sees it
                    assert (u @ unit[t, s] < caps[t, s, 0]).all()
                    assert not _sees(sat[t, s], u, R_MOON_M, mask_deg * DEG,
                                     beam_deg * DEG).any()
    assert skipped > 0.15 * total  # the bound does skip (not a vacuous test)


def test_sweep_bounds_cover_every_step():
    rng = np.random.default_rng(5)
    sat = _orbits(rng, 100, 5)
    unit, _, caps = ck.visibility_caps(sat, R_MOON_M, 5 * DEG, 30 * DEG)
    sweep = sweep_bounds(unit, caps)
    step = np.arccos(np.clip(np.einsum("tsi,tsi->ts", unit[1:], unit[:-1]), -1, 1))
    assert (step.max(axis=0) <= sweep[:, 1]).all()
    assert (sweep[:, 1] < 1.001 * step.max(axis=0) + 1e-9).all()  # and tight
    assert (np.arccos(caps[..., 0]).max(axis=0) <= sweep[:, 0] + 1e-12).all()
    # one epoch: no step; a cap without culling: never skipped (a_max = pi)
    assert (sweep_bounds(unit[:1], caps[:1])[:, 1] == 0.0).all()
    caps2 = caps.copy()
    caps2[3, 2, 0] = -1.0
    assert sweep_bounds(unit, caps2)[2, 0] == pytest.approx(math.pi)


@pytest.mark.parametrize("chunk", [1, 37, 128, 512])
def test_kernel_bit_identical_on_smooth_orbits(chunk):
    """Smooth orbits (the time bound skips most far satellites), radii on both sides of the
    C/N0 shortcut's range bound (flag-free and flagged loops), polar rows."""
    rng = np.random.default_rng(chunk)
    sat = _orbits(rng, 120, 10, r_lo=1.85e6, r_hi=2.5e7, ecc=0.2)
    lat, lon = _grid(5.0)
    lat = np.concatenate([lat, [89.999 * DEG, -89.999 * DEG]])
    lon = np.concatenate([lon, [1.0, -2.0]])
    for mask_deg, height in ((5.0, 0.0), (-3.0, 0.0), (2.0, 3e5)):
        args = (sat, lat, lon, mask_deg * DEG, PAYLOAD, RECEIVER)
        got = ck.surface_grid_dop(*args, chunk=chunk, height_m=height)
        want = ref.surface_grid_dop(*args, chunk=chunk, height_m=height)
        for key in want:
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)
        assert np.isfinite(want["pdop"]).mean() > 0.05


def test_fused_zorder_bit_identical_with_per_point_masks():
    """The fused kernel (points in Z-order, statistics permuted back) against the reference
    kernel's DOPs + the one-pass statistics in the caller's order, per-point masks from -2
    to 15 deg (the flagged loop for the negative ones)."""
    rng = np.random.default_rng(9)
    sat = _orbits(rng, 90, 12, r_lo=2.0e6, r_hi=1.2e7)
    lat, lon = _grid(6.0)
    mask = rng.uniform(-2.0, 15.0, lat.size) * DEG
    got = surface_grid_statistics(sat, lat, lon, mask, PAYLOAD, RECEIVER, 60.0, 6.0)
    want = one_pass_statistics(ref.surface_grid_dop(sat, lat, lon, mask, PAYLOAD, RECEIVER),
                               60.0, 6.0)
    assert list(got) == list(want)
    for key in want:
        assert got[key].dtype == want[key].dtype
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


def test_no_flags_bound_holds_for_every_visible_pair():
    """Where `_no_flags` holds (masks >= 0, (|s|^2 - rho^2)(1 + 1e-9) <= r2_accept), every
    visible pair has d . up >= 0 and |d|^2 <= r2_accept: brute force over satellites from just
    above the surface to 20 Mm and points on a 2-degree grid, at two user radii."""
    rng = np.random.default_rng(2)
    lat, lon = _grid(2.0)
    up = ck.grid_up_vectors(lat, lon)
    for rho in (R_MOON_M, R_MOON_M + 2e5):
        r_sat = rng.uniform(rho * 1.001, 2e7, 300)
        v = rng.normal(size=(300, 3))
        sats = v / np.linalg.norm(v, axis=1, keepdims=True) * r_sat[:, None]
        for s in sats:
            sn = float(np.linalg.norm(s))
            r2_accept = (sn * sn - rho * rho) * (1.0 + 1e-9)  # the smallest that passes
            assert ck._no_flags(sn, rho, 0.0, r2_accept)
            assert not ck._no_flags(sn, rho, 0.0, r2_accept * (1.0 - 1e-12))
            d = s[None, :] - rho * up
            vis = (d * up).sum(1) >= 0.0
            # the bound holds without the 1e-9 margin (up to rounding)
            assert ((d[vis] ** 2).sum(1) <= (s @ s - rho * rho) * (1.0 + 1e-12)).all()
        assert not ck._no_flags(float(np.linalg.norm(s)), rho, -1e-3, 1e30)  # negative mask


def test_compact_order_is_a_permutation_of_compact_blocks():
    lat, lon = _grid(1.0)
    perm = compact_order(lat, lon)
    assert np.array_equal(np.sort(perm), np.arange(lat.size))
    up = ck.grid_up_vectors(lat, lon)

    def mean_block_radius(u):
        r = []
        for p0 in range(0, len(u), 128):
            b = u[p0:p0 + 128]
            c = b.mean(0) / np.linalg.norm(b.mean(0))
            r.append(np.arccos(np.clip(b @ c, -1, 1)).max())
        return np.mean(r)

    # blocks of 128 points: patches (mean radius 13 deg on the 1-degree grid, the Z-curve's
    # jumps included) instead of row strips (38 deg)
    assert mean_block_radius(up[perm]) < 0.4 * mean_block_radius(up)
    assert compact_order(lat[:1], lon[:1]).tolist() == [0]
