"""The DEM representation term of the height aiding (lunanav.estimation.height_aiding): the
statistical linearisation against closed forms (a plane: zero; a paraboloid: the second-order
term; the sphere: its curvature term), against a brute-force Monte Carlo on the bundled DEM,
and in the filter at one epoch against the closed-form update."""

import numpy as np
import pytest
from estimation_helpers import R_MOON, args, surface_scenario
from test_fusion import SISE, _run, flat_terrain

from lunanav.estimation import ekf
from lunanav.estimation.fusion import FusionSpec
from lunanav.estimation.height_aiding import (
    HeightAidingSpec,
    height_linearisation,
    representation_time_s,
    statistical_linearisation,
)
from lunanav.estimation.precision import FilterConfig, covariance_analysis
from lunanav.geometry.terrain import bundled_terrain
from lunanav.geometry.terrain_ray import height_above_terrain_m


def _spd(rng, scale):
    M = rng.standard_normal((3, 3))
    return scale * (M @ M.T + 0.3 * np.eye(3))


@pytest.mark.parametrize("with_truth_departure", [False, True])
def test_plane_has_no_representation_error(with_truth_departure):
    rng = np.random.default_rng(1)
    P, D = _spd(rng, 50.0), _spd(rng, 30.0) if with_truth_departure else None
    a = np.array([0.3, -0.1, 1.0])
    H, s2 = statistical_linearisation(lambda x: 7.0 + x @ a, P, D=D)
    np.testing.assert_allclose(H, a, atol=1e-12)
    assert s2 == pytest.approx(0.0, abs=1e-18)


def test_paraboloid_gives_the_second_order_term():
    """g = x^T A x / 2, estimate x + e, e ~ N(0, P), truth x ~ N(0, D): H = 0 and
    s_lin^2 = tr(A D A P) + (tr(A P)^2 + 2 tr(A P A P)) / 4 (Gauss-Hermite is exact for
    degree 4)."""
    rng = np.random.default_rng(2)
    A = _spd(rng, 1e-3) - 2e-3 * np.eye(3)  # indefinite: a saddle as well
    P, D = _spd(rng, 40.0), _spd(rng, 25.0)
    for Dx in (None, D):
        H, s2 = statistical_linearisation(lambda x: 0.5 * np.einsum("ki,ij,kj->k", x, A, x),
                                          P, D=Dx)
        AP = A @ P
        expect = (np.trace(AP) ** 2 + 2 * np.trace(AP @ AP)) / 4
        if Dx is not None:
            expect += np.trace(A @ D @ AP)
        np.testing.assert_allclose(H, 0.0, atol=1e-12)
        assert s2 == pytest.approx(expect, rel=1e-10)


def test_sphere_curvature_term_and_the_gradient():
    """A flat DEM (the sphere): g = |r + e| - R, A = (I - u u^T) / |r| to second order."""
    r0 = (R_MOON + 2.0) * np.array([0.6, 0.0, -0.8])
    u = r0 / np.linalg.norm(r0)
    P = np.diag([400.0**2, 300.0**2, 5.0**2])
    H, s2 = height_linearisation(flat_terrain(3.0), r0, P)
    A = (np.eye(3) - np.outer(u, u)) / np.linalg.norm(r0)
    AP = A @ P
    np.testing.assert_allclose(H, u, atol=1e-6)
    assert s2 == pytest.approx((np.trace(AP) ** 2 + 2 * np.trace(AP @ AP)) / 4, rel=1e-3)


def test_bundled_dem_term_matches_a_brute_force_monte_carlo():
    """The rover's site on the bundled 3.8 km grid (bilinear: slope jumps at the cell edges,
    36 m apart in longitude at 89.45 S), 10-30 m horizontal sigmas, with and without a truth
    departure: Gauss-Hermite against 200 000 samples to 5 %."""
    terrain = bundled_terrain()
    lat, lon = np.radians(-89.45), np.radians(-137.31)
    h0 = float(terrain.height_m(lat, lon))
    r0 = (R_MOON + h0 + 2.0) * np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon),
                                         np.sin(lat)])
    rng = np.random.default_rng(3)
    for sig_h, D in ((10.0, None), (30.0, np.diag([8.0**2, 8.0**2, 1.0]))):
        P = np.diag([sig_h**2, (0.7 * sig_h) ** 2, 2.0**2])
        H, s2 = height_linearisation(terrain, r0, P, D_me=D)
        x = np.zeros((200_000, 3)) if D is None else rng.multivariate_normal(np.zeros(3), D,
                                                                              200_000)
        e = rng.multivariate_normal(np.zeros(3), P, 200_000)
        dg = height_above_terrain_m(terrain, r0 + x + e) - height_above_terrain_m(terrain,
                                                                                 r0 + x)
        H_mc = np.linalg.lstsq(e, dg, rcond=None)[0]
        s2_mc = np.mean((dg - e @ H_mc) ** 2)
        assert s2 > 1e-4  # the term is there: metres-scale cells, not a plane
        assert np.sqrt(s2) == pytest.approx(np.sqrt(s2_mc), rel=0.05)
        np.testing.assert_allclose(H, H_mc, atol=2e-3)


def test_representation_time_closed_form():
    assert representation_time_s(np.diag([9.0, 16.0, 0.0]), np.diag([0.04, 0.0, 0.21])) == \
        pytest.approx(5.0 / 0.5)
    assert representation_time_s(np.eye(3), np.zeros((3, 3))) == 0.0


def test_height_row_at_one_epoch_matches_the_closed_form():
    """One epoch on the sphere (flat DEM): the statistical row has H = up and the sphere's
    term over the prior P0 (the predicted covariance at the first fix):
    P = P_L - P_L h h^T P_L / (h^T P_L h + sigma_dem^2 + sigma_mast^2 + s_lin^2)."""
    sc = surface_scenario(np.array([0.0]))
    cfg = FilterConfig()
    ref = covariance_analysis(*args(sc), cfg, SISE, store_full=True)
    P_L = ref["P"][0, 0]
    sig_dem, sig_mast = 7.0, 0.3
    spec = FusionSpec(height_aiding=HeightAidingSpec(0.0, None, sig_mast, "statistical"),
                      sigma_dem_m=sig_dem)
    out = _run(sc, spec, cfg, flat_terrain(sig_dem))
    r0 = sc["user_pos"][0, 0]
    u = r0 / np.linalg.norm(r0)
    AP = (np.eye(3) - np.outer(u, u)) / np.linalg.norm(r0) @ cfg.P0()[0:3, 0:3]
    s2 = (np.trace(AP) ** 2 + 2 * np.trace(AP @ AP)) / 4
    assert s2 > 0.01  # 577 m per axis on the sphere: 0.1 m of curvature
    h = np.zeros(8)
    h[0:3] = u
    Ph = P_L @ h
    P = P_L - np.outer(Ph, Ph) / (h @ Ph + sig_dem**2 + sig_mast**2 + s2)
    expect = ekf.local_variances(P, sc["user_axes"][0, 0])
    np.testing.assert_allclose(out["var"][0], expect, rtol=1e-6)
    assert out["used"][0].tolist() == [True, False, True, False]
