"""The fused filter's nonlinear Monte Carlo (lunanav.estimation.fusion_truth): the true IMU
outputs and the strapdown mechanisation against closed forms (a circular orbit, a gyro bias in
hover), NEES / NIS consistency with the nonlinear truth, and that the nonlinear truth sees what
the filter's own linear model cannot (the DEM height constraint on a curved DEM)."""

import numpy as np
import pytest
from estimation_helpers import R_MOON, enu_axes, kepler_states, surface_scenario, visibility
from scipy.spatial.transform import Rotation
from test_fusion import SISE, descent, flat_terrain

from lunanav.core.constants import GM_MOON_M3S2
from lunanav.estimation.altimeter import AltimeterSpec, VelocimeterSpec
from lunanav.estimation.consistency import chi2_bounds, fraction_inside
from lunanav.estimation.fusion import FusionSpec, fusion_covariance, fusion_geometry
from lunanav.estimation.fusion_truth import (
    mechanisation_drift_m,
    nonlinear_monte_carlo,
    strapdown_step,
    true_imu,
)
from lunanav.estimation.height_aiding import HeightAidingSpec
from lunanav.estimation.imu import imu_preset
from lunanav.estimation.precision import FilterConfig, measurement_variances
from lunanav.geometry.terrain import Terrain
from lunanav.signal.noise import TrackingLoops


def _circular_orbit(t, h=100e3):
    """Circular equatorial orbit (x-y plane): r, v, and a body frame rotating with it
    (z radial up, x along track): f = 0, body rate n about the orbit normal."""
    a = R_MOON + h
    n = np.sqrt(GM_MOON_M3S2 / a**3)
    c, s = np.cos(n * t), np.sin(n * t)
    r = a * np.stack([c, s, 0 * t], -1)
    v = a * n * np.stack([-s, c, 0 * t], -1)
    z, x = r / a, v / (a * n)
    C = np.stack([x, np.cross(z, x), z], axis=-1)
    return r, v, C, n


def test_true_imu_of_a_circular_orbit_is_free_fall_at_the_orbital_rate():
    """Free fall: specific force 0 to the order of the step's gravity change (dt^2 n^2 g), body
    rate n (the body frame turns once per orbit), to 1e-9; a perfect-sensor strapdown stays
    on the orbit to the trapezoid rule's error."""
    t = np.arange(0.0, 600.0, 1.0)
    r, v, C, n = _circular_orbit(t)
    f_b, w_b = true_imu(t, r, v, C)
    g = GM_MOON_M3S2 / np.linalg.norm(r[0]) ** 2
    assert np.abs(f_b).max() < 1.0 * n**2 * g  # 1.6e-6 * 1.4 m/s^2 ~ 2e-6 m/s^2
    np.testing.assert_allclose(np.linalg.norm(w_b, axis=-1), n, rtol=1e-9)
    # perfect sensors: the strapdown solution stays on the orbit to the trapezoid rule's
    # error, |dr| <~ T dt^2 a n^3 / 12 per unit time (position error of the trapezoid on a
    # circle: a n^3 dt^3 / 12 per step)
    drift = mechanisation_drift_m(t, r, v, C)
    bound = len(t) * np.linalg.norm(r[0]) * n**3 / 12.0 * 1.0**3
    assert drift.max() < 2.0 * bound and drift.max() < 0.1  # metres


def test_strapdown_gyro_bias_in_hover_matches_the_psi_angle_model():
    """Hover (f = -g, at rest in the inertial frame), gyro bias b_g (body): psi = -C b_g t and
    dv = int f x psi dt = -(f x C b_g) t^2 / 2 (psi-angle model), horizontal to 1 %."""
    r0 = np.array([0.0, 0.0, R_MOON + 1000.0])
    C = np.eye(3)
    g = -GM_MOON_M3S2 * r0 / np.linalg.norm(r0) ** 3
    b_g = np.array([2e-5, -1e-5, 0.0])
    r, v, Ch, dt = r0.copy(), np.zeros(3), C.copy(), 0.1
    K = 600
    for _ in range(K):
        # the hovering body's true outputs: f_b = C^T (0 - g(r_true)), w = 0; r_true = r0
        r, v, Ch = strapdown_step(r, v, Ch, C.T @ (-g), b_g, dt)
    t = K * dt
    psi = -C @ b_g * t
    f = -g
    expect = -np.cross(f, C @ b_g) * t**2 / 2
    np.testing.assert_allclose(v[:2], expect[:2], rtol=1e-2)
    # vertical: second order only (f |psi|^2 t / 6 ~ 3e-5 m/s; the model's first order: 0)
    assert abs(v[2]) < 1e-4
    # C^ = Exp(-psi) C: the rotation vector of C^ C^T is -psi (exact for a constant rate)
    np.testing.assert_allclose(Rotation.from_matrix(Ch @ C.T).as_rotvec(), -psi, rtol=1e-9,
                               atol=1e-15)


def _nl(sc, spec, cfg, terrain, n_runs, seed, offset_m=0.0):
    t = sc["t_s"]
    var_pr, var_rr = measurement_variances(sc["cn0_dbhz"], sc["tracked"], TrackingLoops())
    R = np.tile(np.eye(3), (len(t), 1, 1))
    pos, vel = sc["user_pos"][:, 0], sc["user_vel"][:, 0]
    geo = fusion_geometry(spec, terrain, t, pos, vel, R, offset_m)
    cov = fusion_covariance(spec, cfg, t, sc["sat_pos"], sc["sat_vel"], pos, vel,
                            sc["user_axes"][:, 0], sc["tracked"][:, 0], var_pr[:, 0],
                            var_rr[:, 0], SISE.consider_variances(), geo, record=True)
    out = nonlinear_monte_carlo(spec, t, sc["sat_pos"], sc["sat_vel"], pos, vel,
                                sc["tracked"][:, 0], geo, cov, terrain, R, offset_m, n_runs,
                                np.random.default_rng(seed))
    return cov, out


def _fractions(cov, out, n):
    live = cov["fixed"]
    lo, hi = chi2_bounds(cov["n"], n)
    nlo, nhi = chi2_bounds(np.maximum(out["nis_dof"], 1), n)
    return (fraction_inside(out["nees"].mean(0), lo, hi, live),
            fraction_inside(out["nis"].mean(0), nlo, nhi, live))


@pytest.mark.parametrize("imu", ["ln-200s", None])
def test_nonlinear_monte_carlo_is_consistent(imu):
    """IMU (strapdown) or constant velocity + altimeter (ray march) + height at touchdown:
    NEES and NIS run averages inside the 95 % chi-square bounds on >= 85 % of the epochs
    (300 runs, nonlinear truth)."""
    sc = descent()
    spec = FusionSpec(imu=None if imu is None else imu_preset(imu), altimeter=AltimeterSpec(),
                      height_aiding=HeightAidingSpec(0.0, None, 0.1), sigma_dem_m=30.0)
    n = 300
    cov, out = _nl(sc, spec, FilterConfig(), flat_terrain(30.0), n, seed=3)
    assert cov["used"][:, 1].sum() > 200 and cov["used"][-1, 2]
    assert np.isfinite(out["err"][:, cov["fixed"]]).all()
    nees_in, nis_in = _fractions(cov, out, n)
    assert nees_in >= 0.85 and nis_in >= 0.85


def _braking_descent(T=241, a_mps2=0.4):
    """A vertical descent braking at a_mps2 (v = -100 + a t m/s): a trajectory the constant-
    velocity model does not describe."""
    sc = descent(T)
    t = sc["t_s"]
    up = enu_axes(-75.0, 140.99)[2]
    v = -100.0 + a_mps2 * t
    h = 13000.0 - 100.0 * t + 0.5 * a_mps2 * t**2  # 520 m at t = 240 s
    sc["user_pos"] = ((R_MOON + h)[:, None] * up)[:, None, :]
    sc["user_vel"] = (v[:, None] * up)[:, None, :]
    sc["sat_pos"], sc["sat_vel"] = kepler_states(t + 30000.0)
    sc["tracked"], rho = visibility(sc["sat_pos"], sc["user_pos"])
    sc["cn0_dbhz"] = np.where(sc["tracked"], 40.0 - 10.0 * (rho - 5e6) / 1e7,
                              np.nan).clip(30.0, 40.0)
    return sc


def test_braking_descent_is_consistent_with_the_imu_and_with_the_known_input():
    """A braking descent (0.4 m/s^2): the IMU senses the braking and the strapdown integrates
    it; without an IMU the constant-velocity prediction takes the nominal acceleration as a
    known input (as the kinematic Monte Carlo). Both consistent (>= 80 % inside, 200 runs)."""
    sc = _braking_descent()
    cfg = FilterConfig(process_noise={"pos_m": 0.01, "vel_mps": 0.001})
    for imu in (imu_preset("ln-200s"), None):
        spec = FusionSpec(imu=imu, altimeter=AltimeterSpec(), sigma_dem_m=30.0)
        cov, out = _nl(sc, spec, cfg, flat_terrain(30.0), 200, seed=5)
        nees_in, nis_in = _fractions(cov, out, 200)
        assert nees_in >= 0.8 and nis_in >= 0.8


def _ridged(sigma_m):
    """A regional DEM around (-75, 141) deg: 200 m corrugations 3.6 km x 9 km apart, on a
    0.02 deg grid (600 m): the curvature a 3.8 km LOLA grid shows on the Connecting Ridge."""
    lat = -76.0 + 0.02 * np.arange(101)
    lon = 139.0 + 0.02 * np.arange(201)
    h = 200.0 * np.sin(2 * np.pi * lat / 0.12)[:, None] * np.cos(2 * np.pi * lon / 0.3)[None]
    return Terrain(h, -76.0, 0.02, 139.0, 0.02, R_MOON, sigma_m, "ridged")


def test_dem_height_aiding_representation_error_makes_a_curved_dem_consistent():
    """A parked user with the DEM height constraint (mast 0.1 m, DEM 3 m). The reference
    linearisation (``linearisation="reference"``: grad g at the reference, var = mast^2, every
    epoch): consistent on the sphere, NEES far above the bound on a corrugated DEM, where the
    estimate's and the truth's wander (tens of metres) changes the DEM height by more than
    0.1 m, g(r^) - g(r) - grad g (r^ - r) ~ kappa dx^2 / 2. The statistical linearisation
    (the default: the representation term s_lin^2 over P and the truth's departure, the row
    once per its correlation time): consistent on both (>= 85 % of the epochs inside)."""
    sc = surface_scenario(np.arange(0.0, 1800.0, 10.0))
    cfg = FilterConfig(step_s=10.0)
    n = 60
    ridged = _ridged(3.0)
    lat, lon = np.radians(-75.0), np.radians(140.99318)
    off = float(ridged.height_m(lat, lon))
    for lin in ("reference", "statistical"):
        spec = FusionSpec(height_aiding=HeightAidingSpec(0.0, None, 0.1, lin), sigma_dem_m=3.0)
        cov, out = _nl(sc, spec, cfg, flat_terrain(3.0), n, seed=11)
        nees_in, nis_in = _fractions(cov, out, n)
        assert nees_in >= 0.85 and nis_in >= 0.85, (lin, nees_in, nis_in)
        cov, out = _nl(sc, spec, cfg, ridged, n, seed=11, offset_m=off)
        fixed = cov["fixed"]
        if lin == "reference":
            assert cov["used"][fixed, 2].all()
            _, hi = chi2_bounds(cov["n"], n)
            nees = out["nees"].mean(0)[fixed]
            assert np.mean(nees) > 10 * hi and np.median(nees) > 2 * hi
        else:
            assert cov["used"][fixed, 2][0] and 5 < cov["used"][fixed, 2].sum() < fixed.sum()
            nees_in, nis_in = _fractions(cov, out, n)
            assert nees_in >= 0.85 and nis_in >= 0.85, (nees_in, nis_in)


def test_nonlinear_monte_carlo_with_the_velocimeter_is_consistent():
    """IMU + altimeter + 3-beam Doppler velocimeter (beams turned by the computed attitude,
    velocity relative to the rotating ground), the velocimeter on below 5 km after 120 s of
    LCNS + altimeter: NEES and NIS inside on >= 85 % (300 runs). (On from the first fix, the
    prior's 57 m/s velocity error times the 0.05 deg attitude error is 0.05 m/s of second-order
    beam error against the velocimeter's 0.02 m/s: the first update is not linear, and the
    NEES stays above the bound for the rest of the run.)"""
    sc = descent(h0=5600.0)
    spec = FusionSpec(imu=imu_preset("ln-200s"), altimeter=AltimeterSpec(),
                      velocimeter=VelocimeterSpec(), sigma_dem_m=30.0)
    n = 300
    cov, out = _nl(sc, spec, FilterConfig(), flat_terrain(30.0), n, seed=13)
    assert 100 < cov["used"][:, 3].sum() < 125
    nees_in, nis_in = _fractions(cov, out, n)
    assert nees_in >= 0.85 and nis_in >= 0.85


def test_velocimeter_from_the_first_fix_with_its_second_order_term():
    """The velocimeter on from the first fix (a descent from 4 km): without the beams'
    second-order term (dv x psi: 57 m/s x 0.05 deg = 0.05 m/s against 0.02 m/s of noise) the
    first update is not linear and NEES leaves the bounds; with it in the beams' variance
    (``velocimeter_second_order``, Isserlis' mean square over the predicted P) NEES and NIS
    are inside on >= 85 % (300 runs)."""
    sc = descent(h0=4000.0)
    n = 300
    fractions = {}
    for second in (False, True):
        spec = FusionSpec(imu=imu_preset("ln-200s"), altimeter=AltimeterSpec(),
                          velocimeter=VelocimeterSpec(), sigma_dem_m=30.0,
                          velocimeter_second_order=second)
        cov, out = _nl(sc, spec, FilterConfig(), flat_terrain(30.0), n, seed=13)
        assert cov["used"][cov["fixed"], 3][0]  # on at the first fix
        fractions[second] = _fractions(cov, out, n)
    assert fractions[True][0] >= 0.85 and fractions[True][1] >= 0.85, fractions
    assert fractions[False][0] < 0.8, fractions
