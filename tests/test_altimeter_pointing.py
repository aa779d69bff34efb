"""The altimeter's body-fixed boresight ([sensors.altimeter] boresight = "body", off_axis_deg):
slant range, position and attitude Jacobians against closed forms on a sphere and a tilted
plane, the nonlinear Monte Carlo with the pointing error entering through the attitude, and
the scenario keys."""

import tomllib

import numpy as np
import pytest
from estimation_helpers import R_MOON, enu_axes
from test_fusion import descent, flat_terrain
from test_fusion_truth import _fractions, _nl

from lunanav.core.errors import ScenarioError
from lunanav.estimation.altimeter import AltimeterSpec, body_boresight
from lunanav.estimation.fusion import FusionSpec, fusion_geometry
from lunanav.estimation.imu import imu_preset
from lunanav.estimation.precision import FilterConfig
from lunanav.geometry.terrain import Terrain
from lunanav.scenario.load import resolve_scenario_path, validate_scenario_dict

OFF = np.radians(25.0)


def _hover(h_m=2000.0, lat=-75.0, lon=141.0, T=3):
    """A user hovering h_m above the sphere (test frame = body-fixed = inertial)."""
    t = np.arange(float(T))
    up = enu_axes(lat, lon)[2]
    pos = np.broadcast_to((R_MOON + h_m) * up, (T, 3)).copy()
    return t, pos, np.zeros((T, 3)), np.tile(np.eye(3), (T, 1, 1))


def _geo(terrain, off=OFF, h_m=2000.0):
    spec = FusionSpec(imu=imu_preset("ln-200s"),
                      altimeter=AltimeterSpec(boresight_body=body_boresight(off)),
                      sigma_dem_m=terrain.sigma_m)
    t, pos, vel, R = _hover(h_m)
    geo = fusion_geometry(spec, terrain, t, pos, vel, R, 0.0)
    d = geo.body_to_icrf[0] @ np.asarray(body_boresight(off))
    return geo, pos[0], d


def _sphere_range(o, d, radius):
    """First intersection of o + s d with the sphere |x| = radius."""
    b = o @ d
    return -b - np.sqrt(b * b - (o @ o - radius**2))


def _perturbed(d, psi):
    """The boresight seen through an attitude error: (I - [psi x]) d, renormalised."""
    v = d - np.cross(psi, d)
    return v / np.linalg.norm(v)


def test_body_boresight_on_a_sphere_matches_the_closed_form():
    """Flat DEM (the sphere), boresight 25 deg off the thrust axis (hover: the vertical):
    range, H_r = -u^T / (u . d) at the hit, and H_psi against central differences of the
    closed-form ray-sphere range, all to 1e-6 relative."""
    geo, o, d = _geo(flat_terrain())
    assert np.degrees(np.arccos(-d @ o / np.linalg.norm(o))) == pytest.approx(25.0, abs=1e-9)
    s = _sphere_range(o, d, R_MOON)
    assert geo.alt_range_m[0] == pytest.approx(s, rel=1e-9, abs=1e-6)
    hit = o + s * d
    u = hit / np.linalg.norm(hit)
    np.testing.assert_allclose(geo.alt_H_r[0], -u / (u @ d), rtol=1e-6, atol=1e-9)
    eps = 1e-6
    fd = [(_sphere_range(o, _perturbed(d, eps * e), R_MOON)
           - _sphere_range(o, _perturbed(d, -eps * e), R_MOON)) / (2 * eps) for e in np.eye(3)]
    np.testing.assert_allclose(geo.alt_H_psi[0], fd, rtol=1e-5, atol=1e-3)
    assert np.abs(geo.alt_H_psi[0]).max() > 100.0  # m/rad: the pointing error matters


def _plane_terrain(n_hat, p_m, sigma_m=30.0):
    """A regional DEM whose surface is the plane n.x = p: h = p / (u . n) - R on a 0.001 deg
    grid (bilinear error ~ pixel^2 / (8 R) ~ 0.1 mm)."""
    lat = -75.1 + 0.001 * np.arange(201)
    lon = 140.9 + 0.001 * np.arange(201)
    la, lo = np.radians(np.meshgrid(lat, lon, indexing="ij"))
    u = np.stack([np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)], -1)
    h = p_m / (u @ n_hat) - R_MOON
    return Terrain(h, -75.1, 0.001, 140.9, 0.001, R_MOON, sigma_m, "plane")


def test_body_boresight_on_a_tilted_plane_matches_the_closed_form():
    """A plane tilted 11 deg (towards east) through the site: s = (p - n.o) / (n.d) to 5 mm,
    H_r = -n^T / (n.d) and H_psi = s H_r [d x] (closed form of the plane) to 1e-3."""
    E, _, U = enu_axes(-75.0, 141.0)
    n_hat = (U + 0.2 * E) / np.linalg.norm(U + 0.2 * E)
    p = n_hat @ (R_MOON * U)
    geo, o, d = _geo(_plane_terrain(n_hat, p), h_m=1500.0)
    s = (p - n_hat @ o) / (n_hat @ d)
    assert geo.alt_range_m[0] == pytest.approx(s, abs=5e-3)
    H_r = -n_hat / (n_hat @ d)
    np.testing.assert_allclose(geo.alt_H_r[0], H_r, rtol=1e-3, atol=1e-3)
    skew = np.array([[0, -d[2], d[1]], [d[2], 0, -d[0]], [-d[1], d[0], 0]])
    np.testing.assert_allclose(geo.alt_H_psi[0], s * H_r @ skew, rtol=1e-3, atol=0.5)


def test_nadir_boresight_is_unchanged_and_has_no_attitude_row():
    geo, _, _ = _geo(flat_terrain(), off=0.0)
    spec = FusionSpec(altimeter=AltimeterSpec(), sigma_dem_m=100.0)
    t, pos, vel, R = _hover()
    nadir = fusion_geometry(spec, flat_terrain(), t, pos, vel, R, 0.0)
    assert nadir.alt_H_psi is None
    # body boresight along the thrust axis of a hovering lander = the nadir
    assert geo.alt_range_m[0] == pytest.approx(nadir.alt_range_m[0], abs=1e-6)
    np.testing.assert_allclose(geo.alt_H_psi[0], 0.0, atol=1e-6)


def test_nonlinear_monte_carlo_with_a_body_boresight_is_consistent():
    """The descent with a 20 deg off-axis body boresight: truth ranges along the true beam,
    predictions along the beam turned by the computed attitude; NEES and NIS inside the 95 %
    bounds on >= 85 % of the epochs (300 runs)."""
    sc = descent()
    spec = FusionSpec(imu=imu_preset("ln-200s"), sigma_dem_m=30.0,
                      altimeter=AltimeterSpec(boresight_body=body_boresight(np.radians(20.0))))
    n = 300
    cov, out = _nl(sc, spec, FilterConfig(), flat_terrain(30.0), n, seed=7)
    assert cov["used"][:, 1].sum() > 200
    nees_in, nis_in = _fractions(cov, out, n)
    assert nees_in >= 0.85 and nis_in >= 0.85


def _landing(**alt):
    path = resolve_scenario_path("lcns-landing-fusion")
    d = tomllib.loads(path.read_text())
    d["sensors"]["altimeter"].update(alt)
    return d, path


def test_off_axis_without_a_body_boresight_is_a_one_line_error():
    d, path = _landing(off_axis_deg=10.0)
    with pytest.raises(ScenarioError) as exc:
        validate_scenario_dict(d, str(path), path.parent)
    msg = str(exc.value)
    assert "\n" not in msg and "sensors.altimeter.off_axis_deg" in msg and str(path) in msg
    d, path = _landing(boresight="beam")
    with pytest.raises(ScenarioError) as exc:
        validate_scenario_dict(d, str(path), path.parent)
    assert "sensors.altimeter.boresight" in str(exc.value)


def test_body_boresight_in_the_bundled_descent(tmp_path):
    """lcns-landing-fusion with boresight = "body", 15 deg off the thrust axis: the beam
    follows the attitude, so during the braking phase (thrust axis far from the vertical) it
    misses the ground within 30 km and the altimeter updates on fewer epochs than along the
    nadir; the height above the ground at touchdown stays pinned (< 1 m 3-sigma) and the
    absolute vertical is no better than with the nadir beam. precision.nc says how it points."""
    from lunanav.scenario.run import run_scenario

    d, path = _landing(boresight="body", off_axis_deg=15.0)
    prec = run_scenario(validate_scenario_dict(d, str(path), path.parent)).precision
    assert "15 deg off -z" in prec.attrs["sensors_assumptions"]
    p = prec.sel(user="lander")
    assert "body boresight" in p["altimeter_range_m"].attrs["long_name"]
    d0, _ = _landing()
    prec0 = run_scenario(validate_scenario_dict(d0, str(path), path.parent)).precision
    assert "along the local nadir to the DEM, pointing known" in prec0.attrs[
        "sensors_assumptions"]
    p0 = prec0.sel(user="lander")
    n_body, n_nadir = (int(x["altimeter_used"].values.sum()) for x in (p, p0))
    assert 100 < n_body < n_nadir
    assert p["height_above_ground_3sigma_m"].values[-1] < 1.0
    assert p["pos_v_3sigma_m"].values[-1] >= p0["pos_v_3sigma_m"].values[-1] - 1e-6
