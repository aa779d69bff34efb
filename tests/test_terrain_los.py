"""Terrain blocking of lines of sight from users above the DEM (lunanav.geometry.terrain_los,
[terrain] for orbit / trajectory users): against a brute-force straight-ray march in numpy over
the bundled DEM, the band above the limb in closed form, and the run's terrain_blocked."""

import tomllib

import numpy as np
import pytest

from lunanav.core.frames import xyz_to_latlon
from lunanav.geometry.terrain import bundled_terrain
from lunanav.geometry.terrain_los import dem_max_height_m, los_terrain_blocked, terrain_band_deg


def _brute(terrain, pos, los, step_m=50.0, reach_m=1.2e6):
    """Straight ray x = o + s d every step_m: blocked where |x| - R - h_DEM(x) < 0 anywhere
    (after the start); also the smallest clearance (m) along it."""
    s = np.arange(step_m, reach_m, step_m)
    out, clear = np.zeros(len(pos), bool), np.zeros(len(pos))
    for i in range(len(pos)):
        x = pos[i] + s[:, None] * los[i]
        lat, lon, h = xyz_to_latlon(x, terrain.radius_m)
        g = h - terrain.height_m(lat, lon)
        out[i], clear[i] = (g < 0).any(), np.abs(g).min()
    return out, clear


def _grazing_rays(terrain, n, rng, h_lo=200.0, h_hi=40e3):
    """Users around the south polar cap at h above the DEM, lines of sight spread about their
    smooth-limb direction (where the terrain matters)."""
    R = terrain.radius_m
    lat = np.radians(rng.uniform(-89.5, -80.0, n))
    lon = np.radians(rng.uniform(-180.0, 180.0, n))
    h = terrain.height_m(lat, lon) + rng.uniform(h_lo, h_hi, n)
    up = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], -1)
    pos = (R + h)[:, None] * up
    east = np.stack([-np.sin(lon), np.cos(lon), 0 * lon], -1)
    north = np.cross(up, east)
    az = rng.uniform(0, 2 * np.pi, n)
    horiz = np.cos(az)[:, None] * north + np.sin(az)[:, None] * east
    limb = -np.arccos(np.minimum(1.0, R / (R + h)))  # depression of the smooth limb
    el = limb + np.radians(rng.uniform(-0.5, 4.0, n))
    los = np.cos(el)[:, None] * horiz + np.sin(el)[:, None] * up
    return pos, los


def test_line_of_sight_blocking_matches_a_brute_force_straight_ray_march():
    """150 grazing lines of sight from 0.2-40 km above the bundled DEM. With a 50 m march
    step both agree except on rays that clear the terrain by < 5 m; with the default step
    (half the DEM spacing, 1.9 km of ground) they disagree only where the clearance is below
    what a peak between two samples can hide (slope x half a step: < 250 m)."""
    terrain = bundled_terrain()
    pos, los = _grazing_rays(terrain, 150, np.random.default_rng(4))
    brute, clear = _brute(terrain, pos, los)
    assert 0.1 < brute.mean() < 0.9  # a real mix of blocked and clear rays
    fine = los_terrain_blocked(terrain, pos, los, step_m=50.0)
    assert np.all((fine == brute) | (clear < 5.0))
    coarse = los_terrain_blocked(terrain, pos, los)
    assert np.all((coarse == brute) | (clear < 250.0))
    assert (coarse != brute).mean() < 0.05


def test_lines_of_sight_above_the_dem_top_are_never_marched_or_blocked():
    """Rays whose lowest point is above R + H_max: not blocked, by the march and by brute
    force; and the band above the limb in which terrain can block, in closed form."""
    terrain = bundled_terrain()
    R, H = terrain.radius_m, dem_max_height_m(terrain)
    assert 10e3 < H < 11e3  # the bundled grid's highest point
    rng = np.random.default_rng(8)
    pos, los = _grazing_rays(terrain, 40, rng, 20e3, 100e3)
    r = np.linalg.norm(pos, axis=-1)
    sin_el = np.einsum("pi,pi->p", los, pos) / r
    lowest = np.where(sin_el < 0, r * np.sqrt(1 - sin_el**2), r)
    high = lowest > R + H + 10.0
    assert high.sum() >= 5
    assert not los_terrain_blocked(terrain, pos[high], los[high]).any()
    assert not _brute(terrain, pos[high], los[high])[0].any()
    # band = acos(R / r) - acos((R + H) / r): 100 km altitude over H = 10 km by hand
    a = 100e3
    band = np.degrees(np.arccos(R / (R + a)) - np.arccos((R + 10e3) / (R + a)))
    assert terrain_band_deg(a, 10e3, R) == pytest.approx(band, rel=1e-12)
    assert 0.9 < band < 1.1
    assert np.isnan(terrain_band_deg(5e3, 10e3, R))  # below the DEM top: everywhere


def test_trajectory_user_terrain_in_the_run():
    """lcns-landing with [terrain] enabled: the descent's lines of sight are marched; the
    pairs removed are in terrain_blocked (were visible on the smooth Moon); with
    trajectory_users = false the run is the smooth-Moon run."""
    from lunanav.scenario.load import resolve_scenario_path, validate_scenario_dict
    from lunanav.scenario.run import run_geometry

    path = resolve_scenario_path("lcns-landing")
    d = tomllib.loads(path.read_text())
    d.pop("filter", None)
    d.pop("sise", None)
    base = run_geometry(validate_scenario_dict(d, str(path), path.parent))
    d["terrain"] = {"enabled": True}
    ds = run_geometry(validate_scenario_dict(d, str(path), path.parent))
    blocked = ds["terrain_blocked"].values
    assert "lander" in ds.attrs["terrain_moving_users"]
    assert "marched over the DEM from the user's position" in ds.attrs["terrain_model"]
    vis0, vis1 = base["visible"].values, ds["visible"].values
    np.testing.assert_array_equal(vis1, vis0 & ~blocked)
    assert not (blocked & ~vis0).any()
    d["terrain"]["trajectory_users"] = False
    off = run_geometry(validate_scenario_dict(d, str(path), path.parent))
    np.testing.assert_array_equal(off["visible"].values, vis0)
    assert not off["terrain_blocked"].values.any()
