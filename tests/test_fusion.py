"""The fused LCNS + IMU + altimeter + DEM-height filter (lunanav.estimation.fusion): against
the kinematic EKF (a second implementation), a closed-form height constraint, and its Monte
Carlo consistency (NEES / NIS inside the chi-square bounds)."""

import numpy as np
import pytest
from estimation_helpers import R_MOON, args, enu_axes, kepler_states, surface_scenario, visibility

from lunanav.estimation import ekf
from lunanav.estimation.altimeter import AltimeterSpec
from lunanav.estimation.consistency import chi2_bounds, fraction_inside
from lunanav.estimation.fusion import FusionSpec, fusion_covariance, fusion_geometry
from lunanav.estimation.height_aiding import HeightAidingSpec
from lunanav.estimation.imu import imu_preset
from lunanav.estimation.precision import (
    FilterConfig,
    covariance_analysis,
    measurement_variances,
)
from lunanav.geometry.terrain import Terrain
from lunanav.signal.noise import TrackingLoops
from lunanav.signal.sise import SiseModel

SISE = SiseModel(orbit_m=15.0, orbit_rate_mps=0.15, clock_m=10.0, clock_drift_mps=0.1)


def flat_terrain(sigma_m=100.0):
    """A global DEM at 0 m (the sphere): 1 deg pixels, longitude wraps."""
    return Terrain(np.zeros((180, 360)), 89.5, -1.0, -179.5, 1.0, R_MOON, sigma_m, "flat")


def _run(sc, spec, cfg, terrain, n_runs=0, seed=3):
    t = sc["t_s"]
    var_pr, var_rr = measurement_variances(sc["cn0_dbhz"], sc["tracked"], TrackingLoops())
    R = np.tile(np.eye(3), (len(t), 1, 1))  # the test frame is body-fixed and inertial
    geo = fusion_geometry(spec, terrain, t, sc["user_pos"][:, 0], sc["user_vel"][:, 0], R, 0.0)
    return fusion_covariance(spec, cfg, t, sc["sat_pos"], sc["sat_vel"], sc["user_pos"][:, 0],
                             sc["user_vel"][:, 0], sc["user_axes"][:, 0], sc["tracked"][:, 0],
                             var_pr[:, 0], var_rr[:, 0], SISE.consider_variances(), geo,
                             n_runs, np.random.default_rng(seed))


@pytest.mark.parametrize("model", ["seed", "continuous"])
def test_without_sensors_equals_the_kinematic_filter(model):
    """No sensor: the seed's constant-velocity filter, to 1e-9 relative, gaps included."""
    sc = surface_scenario(np.arange(0.0, 600.0, 1.0))
    sc["tracked"][200:260, 0, :2] = False  # an epoch range with fewer than 4 satellites
    cfg = FilterConfig(process_noise_model=model)
    ref = covariance_analysis(*args(sc), cfg, SISE)
    out = _run(sc, FusionSpec(), cfg, flat_terrain())
    for key, col in (("pos_h_3sigma_m", "pos_h"), ("pos_v_3sigma_m", "pos_v"),
                     ("vel_h_3sigma_mps", "vel_h"), ("clock_3sigma_m", "clock")):
        mine = 3 * np.sqrt(out["var"][:, ekf.LOCAL_NAMES.index(col)])
        np.testing.assert_allclose(mine, ref[key][:, 0], rtol=1e-9, equal_nan=True)
    np.testing.assert_array_equal(out["no_update"], ref["no_update"][:, 0])


def test_height_constraint_matches_the_closed_form_at_one_epoch():
    """One epoch: LCNS rows, then z = up . r - b + v (flat DEM, b ~ N(0, sigma_dem^2)):
    P = P_L - P_L h h^T P_L / (h^T P_L h + sigma_dem^2 + sigma_mast^2), h = up on position
    (the reference linearisation: no representation term)."""
    sc = surface_scenario(np.array([0.0]))
    cfg = FilterConfig()
    ref = covariance_analysis(*args(sc), cfg, SISE, store_full=True)
    P_L = ref["P"][0, 0]
    sig_dem, sig_mast = 7.0, 0.3
    spec = FusionSpec(height_aiding=HeightAidingSpec(0.0, None, sig_mast, "reference"),
                      sigma_dem_m=sig_dem)
    out = _run(sc, spec, cfg, flat_terrain(sig_dem))
    h = np.zeros(8)
    h[0:3] = sc["user_axes"][0, 0, 2]
    Ph = P_L @ h
    P = P_L - np.outer(Ph, Ph) / (h @ Ph + sig_dem**2 + sig_mast**2)
    expect = ekf.local_variances(P, sc["user_axes"][0, 0])
    np.testing.assert_allclose(out["var"][0], expect, rtol=1e-9)
    assert out["used"][0].tolist() == [True, False, True, False]


def test_static_rover_cannot_beat_the_dem_error():
    """A parked rover: the DEM error is one random constant, so hours of height constraints
    add exactly one sigma_dem^2 of vertical information: var_v = V sd^2 / (V + sd^2)
    (V: LCNS alone), where white DEM noise would add one per epoch."""
    sc = surface_scenario(np.arange(34800.0, 38400.0, 10.0))
    assert sc["tracked"][:, 0].sum(-1).min() >= 4  # the same LCNS rows in both filters
    # a parked receiver known to be at rest: a static position, so the bound below is exact
    cfg = FilterConfig(step_s=10.0, process_noise={"pos_m": 0.0, "vel_mps": 0.0},
                       initial_sigma={"vel_3d_mps": 1e-6})
    lcns = covariance_analysis(*args(sc), cfg, SISE)
    V = (lcns["pos_v_3sigma_m"][-1, 0] / 3) ** 2
    sd = 20.0
    spec = FusionSpec(height_aiding=HeightAidingSpec(0.0, None, 0.1), sigma_dem_m=sd)
    var_v = _run(sc, spec, cfg, flat_terrain(sd))["var"][-1, 1]
    bound = V * sd**2 / (V + sd**2)
    assert var_v == pytest.approx(bound, rel=1e-3)


def descent(T=241, v_mps=-5.0, lat=-75.0, lon=140.99, h0=1200.0):
    """A vertical descent at constant speed to the ground over a flat DEM (test frame)."""
    t = np.arange(0.0, float(T), 1.0)
    sat_pos, sat_vel = kepler_states(t + 30000.0)
    up = enu_axes(lat, lon)[2]
    h = h0 + v_mps * t
    pos = ((R_MOON + h)[:, None] * up)[:, None, :]
    vel = np.broadcast_to(v_mps * up, pos.shape).copy()
    tracked, rho = visibility(sat_pos, pos)
    cn0 = np.where(tracked, 40.0 - 10.0 * (rho - 5e6) / 1e7, np.nan).clip(30.0, 40.0)
    axes = np.broadcast_to(enu_axes(lat, lon), (len(t), 1, 3, 3)).copy()
    return {"t_s": t, "sat_pos": sat_pos, "sat_vel": sat_vel, "user_pos": pos,
            "user_vel": vel, "user_axes": axes, "tracked": tracked, "cn0_dbhz": cn0}


def test_fused_monte_carlo_is_consistent():
    """IMU + altimeter + height at touchdown: NEES and NIS run averages inside the 95 %
    chi-square bounds on >= 85 % of the epochs (300 runs, truth from the linear model)."""
    sc = descent()
    assert sc["tracked"][:, 0].sum(-1).min() >= 4
    spec = FusionSpec(imu=imu_preset("ln-200s"), altimeter=AltimeterSpec(),
                      height_aiding=HeightAidingSpec(0.0, None, 0.1), sigma_dem_m=30.0)
    n = 300
    out = _run(sc, spec, FilterConfig(), flat_terrain(30.0), n_runs=n)
    assert out["used"][:, 1].sum() > 200 and out["used"][-1, 2]  # altimeter; touchdown
    live = out["fixed"]
    lo, hi = chi2_bounds(out["n"], n)
    assert fraction_inside(out["nees"].mean(0), lo, hi, live) >= 0.85
    nlo, nhi = chi2_bounds(np.maximum(out["nis_dof"], 1), n)
    assert fraction_inside(out["nis"].mean(0), nlo, nhi, live) >= 0.85


def test_altimeter_fixes_the_height_above_ground_not_the_absolute_height():
    """Over a DEM with a 100 m error the altimeter pins the height above the true ground to
    metres; the absolute vertical stays LCNS's (no better than with the IMU alone beyond
    what tying every epoch to one terrain bias adds) and far from the DEM's 100 m."""
    sc = descent()
    cfg = FilterConfig()
    base = _run(sc, FusionSpec(imu=imu_preset("ln-200s")), cfg, flat_terrain())
    alt = _run(sc, FusionSpec(imu=imu_preset("ln-200s"), altimeter=AltimeterSpec(),
                              sigma_dem_m=100.0), cfg, flat_terrain())
    assert 3 * np.sqrt(alt["hag_var"][-1]) < 5.0  # 3-sigma height above ground, m
    v_base, v_alt = base["var"][-1, 1], alt["var"][-1, 1]
    assert v_alt <= v_base
    assert 3 * np.sqrt(alt["bias_var"][-1]) > 3 * np.sqrt(v_alt) - 1.0  # bias ~ LCNS vertical
    assert 3 * np.sqrt(alt["bias_var"][-1]) < 300.0


def test_velocimeter_matches_the_information_form_at_one_epoch():
    """One epoch of the descent (200 m up, 5 m/s down): LCNS rows, then three beams
    (20 deg cant): P = (P_L^-1 + H^T W H)^-1 with H_v = the beams in the test frame, and the
    beams' own velocity covariance is the closed form sigma_z^2 = s^2 / (3 cos^2 20 deg)."""
    from lunanav.estimation.altimeter import VelocimeterSpec

    sc = descent()
    one = {k: (v[200:201] if k != "t_s" else v[200:201] - v[200]) for k, v in sc.items()}
    cfg = FilterConfig()
    P_L = covariance_analysis(*args(one), cfg, SISE, store_full=True)["P"][0, 0]
    spec = FusionSpec(velocimeter=VelocimeterSpec(sigma_fraction=0.0), sigma_dem_m=30.0)
    out = _run(one, spec, cfg, flat_terrain())
    assert out["used"][0].tolist() == [True, False, False, True]
    # beams: body z along f = +up (constant velocity), canted 20 deg from -z
    t = np.arange(0.0, 3.0)
    geo = fusion_geometry(spec, flat_terrain(), t, np.repeat(one["user_pos"][:, 0], 3, 0),
                          np.repeat(one["user_vel"][:, 0], 3, 0), np.tile(np.eye(3), (3, 1, 1)),
                          0.0)
    Hv = geo.vel_H_v[0]
    up = one["user_axes"][0, 0, 2]
    np.testing.assert_allclose(Hv @ up, -np.cos(np.radians(20.0)) * np.ones(3), atol=1e-9)
    H = np.zeros((3, 8))
    H[:, 3:6] = Hv
    W = np.eye(3) / 0.02**2
    P = np.linalg.inv(np.linalg.inv(P_L) + H.T @ W @ H)
    expect = ekf.local_variances(P, one["user_axes"][0, 0])
    np.testing.assert_allclose(out["var"][0], expect, rtol=1e-6)
    Pv = np.linalg.inv(Hv.T @ Hv / 0.02**2)
    assert up @ Pv @ up == pytest.approx(0.02**2 / (3 * np.cos(np.radians(20.0)) ** 2), rel=1e-9)
