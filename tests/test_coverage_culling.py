"""The visibility-cap culling of the coverage kernels (issue 15 target 5, issue 13 speed).

The culled kernels (`coverage_kernel.surface_grid_dop`, `coverage_terrain_kernel.
surface_grid_dop_terrain`) skip the satellite/point pairs outside the satellite's visibility
cap and the terrain interpolation of pairs above a point's highest or below its lowest
horizon; every pair they skip would have added zeros, so their outputs must be bit-identical
to the kernels before culling (`coverage_kernel_reference`, main at 4fdb1e9). Checked on
random constellations (radii 1.9-20 Mm, below and above the beam's reach), masks -5..20 deg,
per-point masks, shells, beams from 5 to 120 deg, block sizes, point orders (grid rows,
shuffled), and the cap's closed form against the elevation at its edge.
"""

from __future__ import annotations

import math
from dataclasses import replace

import coverage_kernel_reference as ref
import numpy as np
import pytest
from test_coverage import PAYLOAD, RECEIVER

from lunanav.core.constants import R_MOON_M
from lunanav.signal import coverage_kernel as ck
from lunanav.signal.antenna import TransmitBeam
from lunanav.signal.coverage_terrain_kernel import surface_grid_dop_terrain

DEG = math.pi / 180.0


def _sats(rng, n_t, n_s, r_lo=1.9e6, r_hi=2.0e7):
    """Random satellites (T, S, 3) in MOON_ME, radius r_lo..r_hi m."""
    v = rng.normal(size=(n_t, n_s, 3))
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    return v * rng.uniform(r_lo, r_hi, (n_t, n_s, 1))


def _grid(step_deg, lat_lo=-90.0, lat_hi=90.0):
    lat, lon = np.meshgrid(np.arange(lat_lo + step_deg / 2, lat_hi, step_deg) * DEG,
                           np.arange(-180 + step_deg / 2, 180, step_deg) * DEG, indexing="ij")
    return lat.ravel(), lon.ravel()


def _assert_same(got, want):
    assert got.keys() == want.keys()
    for key in want:
        assert got[key].dtype == want[key].dtype
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


def _payload(half_angle_deg):
    return replace(PAYLOAD, beam=TransmitBeam(half_angle_deg * DEG))


@pytest.mark.parametrize("mask_deg, beam_deg, height_m, chunk", [
    (5.0, 30.0, 0.0, 128), (0.0, 20.0, 0.0, 7), (-5.0, 30.0, 0.0, 128), (20.0, 60.0, 0.0, 33),
    (5.0, 120.0, 0.0, 128), (10.0, 5.0, 0.0, 128), (0.0, 30.0, 50e3, 64), (-2.0, 30.0, 4e5, 1),
])
def test_surface_kernel_bit_identical(mask_deg, beam_deg, height_m, chunk):
    rng = np.random.default_rng(int(mask_deg * 10 + beam_deg + height_m / 1e3 + chunk))
    sat = _sats(rng, 40, 9)
    sat[:, 0] = sat[:, 0] / np.linalg.norm(sat[:, 0], axis=-1, keepdims=True) * 5.2122e6
    lat, lon = _grid(6.0)
    pay = _payload(beam_deg)
    args = (sat, lat, lon, mask_deg * DEG, pay, RECEIVER)
    got = ck.surface_grid_dop(*args, chunk=chunk, height_m=height_m)
    want = ref.surface_grid_dop(*args, chunk=chunk, height_m=height_m)
    _assert_same(got, want)
    assert (want["n_tracked"] > 0).mean() > 0.2 and np.isfinite(want["pdop"]).any()
    # shuffled points (tiles no longer compact): still identical, point by point
    perm = rng.permutation(lat.size)
    got = ck.surface_grid_dop(sat, lat[perm], lon[perm], mask_deg * DEG, pay, RECEIVER,
                              chunk=chunk, height_m=height_m)
    _assert_same(got, {k: v[:, perm] for k, v in want.items()})


def test_surface_kernel_per_point_mask_and_walker_shell():
    """Per-point masks (the cap uses the smallest) and a Walker shell at 5212 km radius, the
    global-grid benchmark's geometry, on a 3-degree grid."""
    rng = np.random.default_rng(3)
    n_t, n_s = 30, 24
    ang = rng.uniform(0, 2 * np.pi, (n_t, n_s))
    inc = rng.uniform(0, np.pi, (n_t, n_s))
    sat = 5.2122e6 * np.stack([np.sin(inc) * np.cos(ang), np.sin(inc) * np.sin(ang),
                               np.cos(inc)], -1)
    lat, lon = _grid(3.0)
    mask = rng.uniform(2.0, 15.0, lat.size) * DEG
    got = ck.surface_grid_dop(sat, lat, lon, mask, PAYLOAD, RECEIVER)
    want = ref.surface_grid_dop(sat, lat, lon, mask, PAYLOAD, RECEIVER)
    _assert_same(got, want)
    assert np.isfinite(want["gdop"]).mean() > 0.5


@pytest.mark.parametrize("seed", [0, 1])
def test_terrain_kernel_bit_identical(seed):
    rng = np.random.default_rng(seed)
    sat = _sats(rng, 30, 7, 2.5e6, 1.7e7)
    lat, lon = _grid(1.0, -90.0, -78.0)
    lat, lon = lat[::7], lon[::7]
    n_az = 36
    az = 2 * np.pi * np.arange(n_az) / n_az
    # horizons from -3 to 30 deg; every 5th point flat (min = max) at 8 deg
    hz = (rng.uniform(-3, 12, (lat.size, 1))
          + rng.uniform(0, 18, (lat.size, 1)) * np.sin(az * rng.integers(1, 4)) ** 2) * DEG
    hz[::5] = 8.0 * DEG
    for mask in (5.0 * DEG, -1.0 * DEG):
        args = (sat, lat, lon, mask, hz, PAYLOAD, RECEIVER)
        got = surface_grid_dop_terrain(*args, chunk=64)
        want = ref.surface_grid_dop_terrain(*args, chunk=64)
        _assert_same(got, want)
        assert want["n_tracked"].max() >= 4


@pytest.mark.parametrize("r_sat, mask_deg, beam_deg", [
    (5.2122e6, 5.0, 30.0), (2.9e6, 5.0, 30.0), (1.6e7, 0.0, 30.0), (3.0e6, -4.0, 30.0),
    (2.2e6, 10.0, 50.0)])
def test_cap_edge_closed_form(r_sat, mask_deg, beam_deg):
    """At central angle a - 1e-6 rad (the margin) a point sees the satellite at the mask
    elevation or at the beam edge; 1e-5 rad further out it fails one of the two tests."""
    e, b = mask_deg * DEG, beam_deg * DEG
    sat = np.array([[[0.0, 0.0, r_sat]]])
    _, _, caps = ck.visibility_caps(sat, R_MOON_M, e, b)
    a = math.atan2(caps[0, 0, 1], caps[0, 0, 0])

    def elev_offnadir(theta):
        p = R_MOON_M * np.array([math.sin(theta), 0.0, math.cos(theta)])
        d = sat[0, 0] - p
        el = math.asin(np.dot(d, p) / (R_MOON_M * np.linalg.norm(d)))
        off = math.acos(np.dot(d, sat[0, 0]) / (r_sat * np.linalg.norm(d)))
        return el, off

    el, off = elev_offnadir(a - 1e-6)
    by_beam = mask_deg >= 0.0 and r_sat * math.sin(b) < R_MOON_M
    if by_beam and abs(off - b) < 1e-6:  # the cone's edge: above the mask there
        assert el >= e - 1e-9
    else:  # the mask's edge (with a negative mask the cone is not used: a looser cap)
        assert abs(el - e) < 1e-5 and (off <= b + 1e-9 or mask_deg < 0.0)
    el, off = elev_offnadir(a + 1e-5)
    assert el < e or off > b


def test_cull_range_keeps_every_point_in_the_cap():
    rng = np.random.default_rng(11)
    lat, lon = _grid(2.0)
    up = ck.grid_up_vectors(lat, lon)
    sat = _sats(rng, 50, 6)
    unit, _, caps = ck.visibility_caps(sat, R_MOON_M, 5 * DEG, 30 * DEG)
    n_skipped = 0
    for p0 in range(0, lat.size, 128):
        u = up[p0:p0 + 128]
        tiles = ck.tile_caps(*(np.ascontiguousarray(u[:, k]) for k in range(3)))
        for t in range(sat.shape[0]):
            for s in range(sat.shape[1]):
                lo, hi = ck.cull_range(*(np.ascontiguousarray(u[:, k]) for k in range(3)),
                                       *unit[t, s], caps[t, s, 0], caps[t, s, 1], tiles)
                inside = u @ unit[t, s] >= caps[t, s, 0]
                assert not inside[:lo].any() and not inside[hi:].any()
                n_skipped += u.shape[0] - (hi - lo)
    assert n_skipped > 0.3 * lat.size * sat.shape[0] * sat.shape[1]


def test_cn0_range_tables_bound_every_angle_of_their_bin():
    """Brute force: at 200 angles per bin, C/N0 at d^2 = row 0 is >= the threshold and at
    d^2 = row 1 <= it (receive gain from the pattern table), and the bins are tight (the
    bounds differ by the gain's spread over the bin, under 0.2 dB, not the whole range)."""
    tab = ck.cn0_range_tables(PAYLOAD, RECEIVER, n_bins=64)
    k0 = ck.link_constant_db(PAYLOAD, RECEIVER)
    thr = RECEIVER.tracking_threshold_dbhz
    edges = np.linspace(-1.0, 1.0, 65)
    for k in range(64):
        ang = np.arccos(np.linspace(edges[k], edges[k + 1], 200))
        gain = RECEIVER.pattern.gain_dbi(ang)
        assert (k0 - 10 * np.log10(tab[0, k]) + gain >= thr).all()
        assert (k0 - 10 * np.log10(tab[1, k]) + gain <= thr).all()
        spread = gain.max() - gain.min()
        assert 10 * np.log10(tab[1, k] / tab[0, k]) <= spread + 1e-6
    full = ck.cn0_range_tables(PAYLOAD, RECEIVER)
    assert 10 * np.log10(full[1] / full[0]).max() < 0.2
