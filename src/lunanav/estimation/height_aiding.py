"""DEM height aiding: a pseudo-measurement that the user is at a known height above the DEM.

A satellite solution gives the height above the sphere; the DEM turns "on the ground" (a rover,
a lander at touchdown) into a measurement (ESA seed, Section 4.1: the ellipsoidal height "could
only be used with very precise digital elevation models"). In the DEM's body-fixed frame:

    z   = h_known              (height of the antenna above the ground, e.g. its mast, m)
    h(r) = |r| - R - h_DEM(lat(r), lon(r))     (lunanav.geometry.terrain_ray.height_above_terrain_m)
    H   = dh/dr = u - (R/|r|)(slope_e e + slope_n n)   (1 x 3, m/m)
    var = sigma_dem^2 + sigma_mast^2

On flat terrain H = u (a pure vertical constraint); on a slope it also pulls the horizontal
position along the slope, which is how DEM aiding tightens the 2-D error on steep south-pole
terrain. sigma_dem is the DEM's height error at the user (terrain.sigma_m by default). For a
MOON_ICRF filter state, H_icrf = H_me R (R: MOON_ICRF -> MOON_ME at the epoch).

DEM representation (linearisation) error. The filter linearises h(r) at a point the estimate
wanders about: over the predicted position error dr ~ N(0, P_rr) the DEM's interpolant
(bilinear: its slope jumps at every cell edge) is not the plane H dr. The statistical
linearisation of terrain-aided navigation (SITAN: Hostetler & Andreas 1983, IEEE TAC 28(3),
315, "Nonlinear Kalman filtering techniques for terrain-aided navigation") fits the plane over
that error distribution and adds the fit's residual to the measurement variance:

    dg(dr) = g(r + dr) - g(r)
    H      = E[dg dr^T] P_rr^-1                      (least-squares slope over N(0, P_rr))
    s_lin^2 = E[(dg - H dr)^2]                      (the representation error, m^2)
    var    = sigma_mast^2 + s_lin^2                 (+ sigma_dem^2, here the state b_t)

with the expectations by a 3-D Gauss-Hermite rule (``GH_POINTS`` per axis, exact for
polynomials of degree 2 GH_POINTS - 1 per axis). On a plane H is its slope and s_lin = 0; on a
paraboloid dg = dr^T A dr / 2 about its vertex H = 0 and s_lin^2 = E[(dr^T A dr / 2)^2] =
(tr(A P)^2 + 2 tr(A P A P)) / 4 (the second-order Taylor term; it includes its mean, so the
term is the mean square, a conservative bound on the variance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lunanav.core.errors import LunanavError
from lunanav.geometry.terrain_ray import height_above_terrain_m, height_gradient

GH_POINTS = 7  # Gauss-Hermite points per axis of the statistical linearisation (343 in 3-D)
GH_OUTER = 5  # ... and of the outer expectation over the truth's departure (125 in 3-D)
LINEARISATIONS = ("statistical", "reference")


@dataclass(frozen=True)
class HeightAidingSpec:
    """Known antenna height above the DEM surface, m, and the 1-sigma errors: the DEM's
    (None: the terrain's ``sigma_m``) and of the mast / suspension (``sigma_mast_m``)."""

    height_above_terrain_m: float = 0.0
    sigma_dem_m: float | None = None
    sigma_mast_m: float = 0.1
    # "statistical": the representation term (below); "reference": grad g at the reference,
    # var = sigma_mast^2, every epoch (the default: the model before the term)
    linearisation: str = "reference"

    def __post_init__(self) -> None:
        if self.sigma_mast_m < 0 or (self.sigma_dem_m is not None and self.sigma_dem_m < 0):
            raise LunanavError("height aiding: sigmas must be >= 0")
        if self.linearisation not in LINEARISATIONS:
            raise LunanavError(f"height aiding: linearisation {self.linearisation!r}, allowed: "
                               + ", ".join(LINEARISATIONS))


def height_residual_m(terrain, pos_me_m: np.ndarray, spec: HeightAidingSpec) -> np.ndarray:
    """z - h(r): known height minus the predicted height above the DEM, m (...,)."""
    return spec.height_above_terrain_m - height_above_terrain_m(terrain, pos_me_m)


def height_jacobian(terrain, pos_me_m: np.ndarray, delta_m: float | None = None) -> np.ndarray:
    """H = dh/dr (..., 3), body-fixed, with the DEM slopes over ``delta_m``."""
    return height_gradient(terrain, pos_me_m, delta_m)


def height_variance_m2(terrain, spec: HeightAidingSpec) -> float:
    """var = sigma_dem^2 + sigma_mast^2, m^2."""
    sigma_dem = terrain.sigma_m if spec.sigma_dem_m is None else spec.sigma_dem_m
    return float(sigma_dem**2 + spec.sigma_mast_m**2)


def height_update(P: np.ndarray, H_pos: np.ndarray, var_m2: float, pos_index=slice(0, 3)):
    """Covariance after one height constraint (Joseph form, scalar): h = H on the position
    states ``pos_index`` of P (n, n), P = (I - k h) P (I - k h)^T + k r k^T."""
    P = np.asarray(P, dtype=float)
    h = np.zeros(P.shape[0])
    h[pos_index] = H_pos
    Ph = P @ h
    k = Ph / (h @ Ph + var_m2)
    A = np.eye(P.shape[0]) - np.outer(k, h)
    return A @ P @ A.T + var_m2 * np.outer(k, k)


def _gauss_hermite(dim: int, m: int):
    """Nodes xi (m^dim, dim) and weights (m^dim,) of E[f(xi)], xi ~ N(0, I)."""
    x, w = np.polynomial.hermite_e.hermegauss(m)
    w = w / np.sqrt(2.0 * np.pi)
    grids = np.meshgrid(*([x] * dim), indexing="ij")
    wg = np.meshgrid(*([w] * dim), indexing="ij")
    return np.stack(grids, -1).reshape(-1, dim), np.prod(np.stack(wg, -1), -1).ravel()


def statistical_linearisation(fun, P: np.ndarray, H_ref: np.ndarray | None = None,
                              n_points: int = GH_POINTS, D: np.ndarray | None = None,
                              n_outer: int = GH_OUTER):
    """(H (d,), s_lin^2) of the scalar ``fun`` (x (K, d) -> (K,)) (see the module): the
    estimate x + e, e ~ N(0, P), about a truth x ~ N(0, D) (None: x = 0),
    dg = fun(x + e) - fun(x), H = E[dg e^T] P^-1, s_lin^2 = E[(dg - H e)^2]. Along
    directions of P with (numerically) zero variance H keeps ``H_ref`` (default 0)."""
    P = np.asarray(P, float)
    d = P.shape[0]
    lam, V = np.linalg.eigh(0.5 * (P + P.T))
    lam = np.clip(lam, 0.0, None)
    xi, w = _gauss_hermite(d, n_points)
    e = xi @ (V * np.sqrt(lam)).T
    x, wo = np.zeros((1, d)), np.ones(1)
    if D is not None and np.any(D):
        lam_d, V_d = np.linalg.eigh(0.5 * (D + D.T))
        xo, wo = _gauss_hermite(d, n_outer)
        x = xo @ (V_d * np.sqrt(np.clip(lam_d, 0.0, None))).T
    pts = x[:, None, :] + np.vstack([np.zeros((1, d)), e])[None]  # (Ko, 1 + K, d)
    f = fun(pts.reshape(-1, d)).reshape(len(x), -1)
    dg = f[:, 1:] - f[:, :1]  # (Ko, K)
    c = (wo @ dg * w) @ xi  # E[dg xi]: the slope along each principal axis times sqrt(lam)
    ok = lam > 1e-12 * max(lam.max(), 1e-300)
    ref = np.zeros(d) if H_ref is None else V.T @ np.asarray(H_ref, float)
    H = V @ np.where(ok, c / np.sqrt(np.where(ok, lam, 1.0)), ref)
    return H, float(wo @ ((dg - (e @ H)[None]) ** 2 @ w))


def height_linearisation(terrain, pos_me_m: np.ndarray, P_me: np.ndarray,
                         H_ref: np.ndarray | None = None, n_points: int = GH_POINTS,
                         D_me: np.ndarray | None = None):
    """Statistical linearisation of g(r) = |r| - R - h_DEM at the body-fixed ``pos_me_m`` (3,)
    over the position error N(0, ``P_me``) about a truth departing from it by N(0, ``D_me``)
    (MOON_ME, m^2): (H (3,), s_lin^2 m^2)."""
    r0 = np.asarray(pos_me_m, float)
    return statistical_linearisation(lambda dr: height_above_terrain_m(terrain, r0 + dr),
                                     P_me, H_ref, n_points, D_me)


def representation_time_s(P_pos: np.ndarray, P_vel: np.ndarray) -> float:
    """Correlation time of the representation error, s: it is a function of the position
    error, which moves by its own 1-sigma in tau = sqrt(tr P_rr / tr P_vv) (at the 1-sigma
    velocity error); 0 without a velocity uncertainty (then every epoch is independent)."""
    pv = float(np.trace(P_vel))
    return 0.0 if pv <= 0.0 else float(np.sqrt(max(float(np.trace(P_pos)), 0.0) / pv))
