"""LCNS fused with an IMU, a radar altimeter and DEM height aiding: the landing filter's
covariance analysis and its linear Monte Carlo (issue 13, section 2).

Error state (estimate minus truth, MOON_ICRF), laid out by :class:`Layout`:

    without an IMU  x = [dr, dv, dt, dtdot (, b_t)]                       (the seed's eq. 5)
    with an IMU     x = [dr, dv, psi, b_a, b_g (, s_a), dt, dtdot (, b_t)]

Prediction. Without an IMU: the seed's constant-velocity F and Q_d of
:mod:`lunanav.estimation.ekf` (``FilterConfig.Qd``). With an IMU the inertial navigation drives
the prediction (:func:`lunanav.estimation.imu.ins_error_transition`: psi-angle model, Van
Loan), at the nominal specific force f = a - g(r) and attitude C (body z along f; along the
local vertical while f < 0.05 m/s^2); the receiver clock is appended with
:func:`lunanav.estimation.imu.with_clock` (continuous densities ``process_noise.clock_m``,
``drift_mps``).

Terrain bias b_t = true ground minus DEM under the altimeter footprint or the user (m). The DEM
error is correlated over the ground (docs/terrain_and_sensors.md, section 4), so it is a state,
not white noise: first-order Gauss-Markov in the distance the footprint travels,

    b_t,k+1 = phi b_t,k + w,   phi = exp(-d_k / L),   E[w^2] = sigma_dem^2 (1 - phi^2)

(L = ``terrain_correlation_m``, default one DEM pixel; a static rover: phi = 1, a random
constant). Its initial sigma is sigma_dem.

Measurements (scalar Joseph updates, sequential; the diagonal noise makes this the batch
update, see :mod:`lunanav.estimation.ekf`):

    LCNS pseudorange / rate   eq. 9 rows (:func:`lunanav.estimation.measurements.design_rows`)
                              on dr, dv, dt, dtdot; variance DLL/FLL + white SISE
                              (r = r_rx + m^T diag(sise_var) m, as the kinematic filter)
    radar altimeter           z = s (slant range along the boresight d to the ground): d the
                              local nadir, or a body-fixed boresight d = C d_body
                              (``AltimeterSpec.boresight_body``); H_r = ds/dr
                              (lunanav.estimation.altimeter), H_b = -1/|u.d|, with an IMU
                              and a body boresight H_psi = H_d [d x] (the attitude error
                              turns the beam), var = sigma_0^2 + (k s)^2 (the DEM term is
                              the state b_t; its correlation follows the footprint)
    DEM height aiding         z = h_mast = |r| - R - (h_DEM + b_t): H_r = grad g, H_b = -1,
                              var = sigma_mast^2 + s_lin^2 (the DEM term is the state b_t;
                              grad g and s_lin^2, the DEM's representation error, by the
                              statistical linearisation over the predicted P_rr, SITAN,
                              lunanav.estimation.height_aiding)
    Doppler velocimeter       z_i = b_i . v_rel per beam (lunanav.estimation.altimeter), b_i =
                              C b_i,body, v_rel = v - w_moon x r (w_moon along the ME z axis,
                              libration neglected): H_v = b_i^T, H_psi = -(b_i x v_rel)^T
                              (with an IMU), var_i = sigma_v0^2 + (k_v |v_rel|)^2; used while
                              the height above the DEM is within ``velocimeter_max_range_m``

LCNS updates need ``min_sats`` tracked satellites without aiding (the seed's filter, same
numbers as :func:`lunanav.estimation.ekf.covariance_filter`); with an IMU, an altimeter or
height aiding the coupling is tight: every tracked satellite is used. The filter starts at
the first epoch with ``min_sats`` tracked (the first fix) from P0, like the kinematic filter.

Monte Carlo (:func:`fusion_covariance` with ``n_runs``): the truth error is drawn from the
same linear model (x0 ~ N(0, P0), w_k ~ N(0, Q_d), v ~ N(0, r)), the filter's error follows
e <- (I - k h) e + k v per row; NEES = e^T P^-1 e (n states), NIS = sum nu^2 / s over an
epoch's rows (chi-square with that many rows). It checks the recursion and its bookkeeping,
not the linearisation: the truth is the linear model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lunanav.core.constants import GM_MOON_M3S2
from lunanav.estimation import ekf
from lunanav.estimation.altimeter import (
    AltimeterSpec,
    VelocimeterSpec,
    altimeter_jacobians,
    altimeter_range_m,
    altimeter_terrain_bias_partial,
    altimeter_variance_m2,
    velocimeter_beams,
    velocimeter_jacobians,
    velocimeter_variance_m2s2,
)
from lunanav.estimation.height_aiding import (
    HeightAidingSpec,
    height_jacobian,
    height_linearisation,
    representation_time_s,
)
from lunanav.estimation.imu import (
    ImuSpec,
    initial_error_covariance,
    ins_error_transition,
    with_clock,
)
from lunanav.estimation.measurements import design_rows
from lunanav.geometry.terrain_ray import height_above_terrain_m

__all__ = ["FusionGeometry", "FusionSpec", "Layout", "fusion_covariance", "fusion_geometry"]

MIN_THRUST_MPS2 = 0.05  # below this specific force the body z axis is the local vertical
OMEGA_MOON_RADPS = 2.0 * np.pi / (27.321661 * 86400.0)  # sidereal rotation (IAU rate, mean)


@dataclass(frozen=True)
class FusionSpec:
    """The sensors beside LCNS. ``imu`` None: the seed's constant-velocity prediction.
    ``sigma_dem_m``: the DEM's 1-sigma height error (the terrain-bias state);
    ``terrain_correlation_m``: its correlation distance (None: one DEM pixel);
    ``aiding_tolerance_m``: a moving user is "on the ground" (height aiding applies) where its
    true antenna height above the DEM is within this of ``height_aiding.height_above_terrain_m``.
    """

    imu: ImuSpec | None = None
    imu_scale_factor: bool = True
    attitude_sigma_rad: float = 1.0e-3
    altimeter: AltimeterSpec | None = None
    height_aiding: HeightAidingSpec | None = None
    sigma_dem_m: float = 100.0
    terrain_correlation_m: float | None = None
    aiding_tolerance_m: float = 0.5
    velocimeter: VelocimeterSpec | None = None
    velocimeter_max_range_m: float = 5000.0
    velocimeter_second_order: bool = False

    @property
    def aided(self) -> bool:
        return any(x is not None for x in (self.imu, self.altimeter, self.height_aiding,
                                           self.velocimeter))

    @property
    def terrain_state(self) -> bool:
        return self.altimeter is not None or self.height_aiding is not None

    def label(self) -> str:
        """'LCNS + IMU ln-200s + altimeter + DEM height' style one-liner."""
        parts = ["LCNS"]
        if self.imu is not None:
            parts.append(f"IMU {self.imu.name}")
        if self.altimeter is not None:
            parts.append("radar altimeter")
        if self.height_aiding is not None:
            parts.append("DEM height aiding")
        if self.velocimeter is not None:
            parts.append("Doppler velocimeter")
        return " + ".join(parts)


class Layout:
    """Indices of the error state: pos, vel (, att, ba, bg, (sa)), clk (2), (bias)."""

    def __init__(self, spec: FusionSpec):
        n = 6
        self.imu = spec.imu is not None
        if self.imu:
            n = 18 if spec.imu_scale_factor else 15
        self.n_nav = n
        self.clk = n
        n += 2
        self.bias = n if spec.terrain_state else None
        self.n = n + (1 if spec.terrain_state else 0)
        # the 8 states of the kinematic filter, in its order (for local variances)
        self.kin = np.r_[0:6, self.clk, self.clk + 1]


@dataclass
class FusionGeometry:
    """Per-epoch inputs of one user (T epochs), MOON_ICRF except where named."""

    specific_force: np.ndarray  # (T, 3) f = a - g, m/s^2
    body_to_icrf: np.ndarray  # (T, 3, 3)
    alt_H_r: np.ndarray  # (T, 3) altimeter ds/dr (ICRF), NaN: no return
    alt_H_b: np.ndarray  # (T,) ds/db_t
    alt_var: np.ndarray  # (T,) m^2
    alt_range_m: np.ndarray  # (T,)
    height_H_r: np.ndarray  # (T, 3) grad g (ICRF)
    height_on: np.ndarray  # (T,) bool: on the ground (height aiding applies)
    bias_phi: np.ndarray  # (T,) b_t transition into epoch k (phi[0] unused)
    pos_icrf: np.ndarray | None = None  # (T, 3) for the gravity gradient
    vel_H_v: np.ndarray | None = None  # (T, B, 3) velocimeter beams (ICRF)
    vel_H_psi: np.ndarray | None = None  # (T, B, 3)
    vel_var: np.ndarray | None = None  # (T, B)
    vel_on: np.ndarray | None = None  # (T,) bool
    alt_H_psi: np.ndarray | None = None  # (T, 3) altimeter ds/dpsi (ICRF), body boresight
    alt_dir_me: np.ndarray | None = None  # (T, 3) altimeter boresight (MOON_ME)
    height_pos_me: np.ndarray | None = None  # (T, 3) MOON_ME, the height row's linearisation
    me_to_icrf: np.ndarray | None = None  # (T, 3, 3)
    terrain: object = None  # the DEM of the height row's statistical linearisation
    height_dt_s: np.ndarray | None = None  # (T,) filter step into epoch k (the first: the next)


def altimeter_direction_me(spec: AltimeterSpec, C: np.ndarray, R: np.ndarray,
                           r_me: np.ndarray) -> np.ndarray:
    """Boresight (..., 3) in MOON_ME: the local nadir -r/|r|, or R^T C b_body (a body-fixed
    boresight turned by the attitude C, body -> ICRF; R: MOON_ME -> ICRF)."""
    if spec.boresight_body is None:
        return -r_me / np.linalg.norm(r_me, axis=-1, keepdims=True)
    d_icrf = np.einsum("...ij,j->...i", C, np.asarray(spec.boresight_body, float))
    return np.einsum("...ji,...j->...i", R, d_icrf)


def _skew_rows(v: np.ndarray) -> np.ndarray:
    """[v x] (..., 3, 3)."""
    z = np.zeros_like(v[..., 0])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def _attitude(f: np.ndarray, r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Body -> ICRF (T, 3, 3): z along f (thrust), else the local vertical; x in the plane
    of z and the velocity (else any perpendicular)."""
    up = r / np.linalg.norm(r, axis=-1, keepdims=True)
    fn = np.linalg.norm(f, axis=-1, keepdims=True)
    z = np.where(fn > MIN_THRUST_MPS2, f / np.maximum(fn, 1e-30), up)
    ref = np.where(np.linalg.norm(np.cross(z, v), axis=-1, keepdims=True) > 1e-6, v,
                   np.cross(z, [0.0, 0.0, 1.0]) + np.cross(z, [1.0, 0.0, 0.0]))
    x = ref - np.sum(ref * z, axis=-1, keepdims=True) * z
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def fusion_geometry(spec: FusionSpec, terrain, t_s, pos_icrf, vel_icrf, me_to_icrf,
                    ground_offset_m: float) -> FusionGeometry:
    """Sensor geometry of one user: nominal f and C from the trajectory (a by finite
    differences), altimeter rows along the nadir to the DEM, height-aiding rows.

    ``ground_offset_m``: the trajectory (on the 1737.4 km sphere) is lowered radially by it so
    that the user stands on the DEM (a surface user; a lander at its touchdown point)."""
    t = np.asarray(t_s, float)
    r, v = np.asarray(pos_icrf, float), np.asarray(vel_icrf, float)
    acc = np.gradient(v, t, axis=0) if len(t) > 1 else np.zeros_like(v)
    rn = np.linalg.norm(r, axis=-1, keepdims=True)
    f = acc + GM_MOON_M3S2 * r / rn**3  # f = a - g, g = -GM r / |r|^3
    C = _attitude(f, r, v)
    R = np.asarray(me_to_icrf, float)
    r_me = np.einsum("tji,tj->ti", R, r)  # R^T r
    r_me = r_me * (1.0 + ground_offset_m / np.linalg.norm(r_me, axis=-1, keepdims=True))
    down = -r_me / np.linalg.norm(r_me, axis=-1, keepdims=True)
    foot = -down  # the altimeter footprint's direction (the terrain-bias correlation)
    T = len(t)
    geo = FusionGeometry(f, C, np.full((T, 3), np.nan), np.full(T, np.nan), np.full(T, np.nan),
                         np.full(T, np.nan), np.full((T, 3), np.nan), np.zeros(T, bool),
                         np.ones(T), r)
    if spec.altimeter is not None:
        d = altimeter_direction_me(spec.altimeter, C, R, r_me)
        s = altimeter_range_m(terrain, r_me, d, spec.altimeter)
        ok = np.isfinite(s) & (s > 0)
        geo.alt_dir_me = d
        if spec.altimeter.boresight_body is not None:
            geo.alt_H_psi = np.full((T, 3), np.nan)
        if ok.any():
            H_r, H_d, _ = altimeter_jacobians(terrain, r_me[ok], d[ok], s[ok])
            geo.alt_H_r[ok] = np.einsum("ti,tji->tj", H_r, R[ok])  # H_icrf = H_me R^T
            if geo.alt_H_psi is not None:  # ds/dpsi = H_d [d x] (C^ = (I - [psi x]) C), ICRF
                H_d_icrf = np.einsum("ti,tji->tj", H_d, R[ok])
                d_icrf = np.einsum("tij,tj->ti", R[ok], d[ok])
                geo.alt_H_psi[ok] = np.einsum("ti,tij->tj", H_d_icrf, _skew_rows(d_icrf))
                hit = r_me[ok] + s[ok, None] * d[ok]
                foot[ok] = hit / np.linalg.norm(hit, axis=-1, keepdims=True)
            geo.alt_H_b[ok] = altimeter_terrain_bias_partial(terrain, r_me[ok], d[ok], s[ok])
            geo.alt_var[ok] = altimeter_variance_m2(terrain, r_me[ok], d[ok], s[ok],
                                                    spec.altimeter, include_dem=False)
            geo.alt_range_m[ok] = s[ok]
    if spec.height_aiding is not None:
        h = height_above_terrain_m(terrain, r_me)
        geo.height_on = np.abs(h - spec.height_aiding.height_above_terrain_m) \
            <= spec.aiding_tolerance_m
        geo.height_pos_me, geo.me_to_icrf, geo.terrain = r_me, R, terrain
        geo.height_dt_s = np.diff(t, prepend=t[0] - (t[1] - t[0])) if T > 1 else np.ones(T)
    if spec.velocimeter is not None:
        _velocimeter_rows(spec, terrain, geo, r, v, R, r_me)
    if spec.terrain_state:
        # grad g: the height-aiding row and the height above the true ground (on a slope a
        # horizontal error changes it too)
        geo.height_H_r = np.einsum("ti,tji->tj", height_jacobian(terrain, r_me), R)
        L = terrain.pixel_m if spec.terrain_correlation_m is None else spec.terrain_correlation_m
        u = foot
        ang = np.arccos(np.clip(np.sum(u[1:] * u[:-1], axis=-1), -1.0, 1.0))
        geo.bias_phi[1:] = np.exp(-ang * terrain.radius_m / L)
    return geo


def _velocimeter_rows(spec, terrain, geo, r, v, R, r_me) -> None:
    """Beams, Jacobians and variances of the Doppler velocimeter (see the module)."""
    w = OMEGA_MOON_RADPS * R[:, :, 2]  # ME z axis in ICRF
    v_rel = v - np.cross(w, r)
    beams = velocimeter_beams(spec.velocimeter, geo.body_to_icrf)
    geo.vel_H_v, geo.vel_H_psi = velocimeter_jacobians(beams, v_rel)
    geo.vel_var = velocimeter_variance_m2s2(spec.velocimeter, v_rel)
    h = height_above_terrain_m(terrain, r_me)
    geo.vel_on = np.isfinite(h) & (h <= spec.velocimeter_max_range_m)


def _prediction(spec: FusionSpec, lay: Layout, cfg, geo: FusionGeometry, k: int, dt: float):
    """(Phi, Q_d) from epoch k-1 to k."""
    n = lay.n
    Phi, Qd = np.eye(n), np.zeros((n, n))
    if spec.imu is None:
        i = lay.kin
        Phi[np.ix_(i, i)] = ekf.transition_matrix(dt)
        Qd[np.ix_(i, i)] = cfg.Qd(dt)
    else:
        P, Q = ins_error_transition(spec.imu, dt, geo.specific_force[k - 1],
                                    geo.body_to_icrf[k - 1], geo.pos_icrf[k - 1],
                                    spec.imu_scale_factor)
        P, Q = with_clock(P, Q, dt, cfg.process_noise.clock_m, cfg.process_noise.drift_mps)
        m = lay.clk + 2
        Phi[:m, :m], Qd[:m, :m] = P, Q
    if lay.bias is not None:
        phi = geo.bias_phi[k]
        Phi[lay.bias, lay.bias] = phi
        Qd[lay.bias, lay.bias] = spec.sigma_dem_m**2 * (1.0 - phi * phi)
    return Phi, Qd


def _initial(spec: FusionSpec, lay: Layout, cfg) -> np.ndarray:
    P0 = np.zeros((lay.n, lay.n))
    kin = cfg.P0()
    if spec.imu is None:
        P0[np.ix_(lay.kin, lay.kin)] = kin
    else:
        s = cfg.initial_sigma
        P0[:lay.n_nav, :lay.n_nav] = initial_error_covariance(
            spec.imu, s.pos_3d_m / np.sqrt(3), s.vel_3d_mps / np.sqrt(3),
            spec.attitude_sigma_rad, spec.imu_scale_factor)
        P0[lay.clk:lay.clk + 2, lay.clk:lay.clk + 2] = kin[6:8, 6:8]
    if lay.bias is not None:
        P0[lay.bias, lay.bias] = spec.sigma_dem_m**2
    return P0


def _height_row(spec: FusionSpec, geo: FusionGeometry, k: int, cov_pred):
    """(grad g (3,) ICRF, var) of the height row at epoch k, or None (not this epoch).

    ``"statistical"`` (lunanav.estimation.height_aiding): grad g and the DEM representation
    term s_lin^2 by the statistical linearisation over the predicted covariance P about the
    truth's departure D from the reference the filter is linearised about (the process
    model's random walk; none with an IMU, whose truth is the reference); var = sigma_mast^2
    + s_lin^2. s_lin is a function of the position error, so it is correlated in time over
    tau = sqrt(tr P_rr / tr P_vv): the row is used once per tau (the first on the ground at
    once), so that the rows' errors are (nearly) independent as the filter assumes.
    ``cov_pred`` (P, D, wait): wait [s] the time since the last height row (updated here).
    ``"reference"``: the reference gradient every epoch, var = sigma_mast^2 (the model before
    the representation term)."""
    if spec.height_aiding.linearisation == "reference" or cov_pred is None:
        return geo.height_H_r[k], spec.height_aiding.sigma_mast_m**2
    P, D, wait = cov_pred
    wait[0] += geo.height_dt_s[k]
    if wait[0] < representation_time_s(P[0:3, 0:3], P[3:6, 3:6]):
        return None
    wait[0] = 0.0
    R = geo.me_to_icrf[k]  # MOON_ME -> ICRF: H_icrf = R H_me, P_me = R^T P R
    D_me = None if spec.imu is not None else R.T @ D[0:3, 0:3] @ R
    H_me, var_lin = height_linearisation(geo.terrain, geo.height_pos_me[k],
                                         R.T @ P[0:3, 0:3] @ R, R.T @ geo.height_H_r[k],
                                         D_me=D_me)
    return R @ H_me, spec.height_aiding.sigma_mast_m**2 + var_lin


def _beam_second_order(spec, lay, geo, k, cov_pred):
    """Mean square of the beams' second-order term (B,), m^2/s^2, with
    ``velocimeter_second_order`` (else 0): z^ - z = b . dv - (psi x b) . v - (psi x b) . dv; the
    last, dv^T [b x] psi, is left out of H. For jointly Gaussian dv, psi (Isserlis):
    E[(x^T M y)^2] = tr(M^T P_xx M P_yy) + tr(M P_yx)^2 + tr(M P_yx M P_yx), M = [b x],
    x = dv, y = psi, over the predicted covariance (a second-order filter's noise term:
    Gelb 1974, Applied Optimal Estimation, Sec. 6.1)."""
    if not (spec.velocimeter_second_order and lay.imu) or cov_pred is None:
        return 0.0
    P = cov_pred[0]
    Pxx, Pyy, Pyx = P[3:6, 3:6], P[6:9, 6:9], P[6:9, 3:6]
    M = _skew_rows(geo.vel_H_v[k])  # (B, 3, 3)
    MPyx = M @ Pyx
    return (np.einsum("bji,jk,bkl,li->b", M, Pxx, M, Pyy)
            + np.trace(MPyx, axis1=1, axis2=2) ** 2
            + np.einsum("bij,bji->b", MPyx, MPyx))


def _rows(spec, lay, cfg, geo, k, sat_pos, sat_vel, r, v, trk, var_pr, var_rr, sise_var,
          cov_pred=None):
    """(H (m, n), var (m,), which (m,) 0 LCNS / 1 altimeter / 2 height / 3 velocimeter);
    ``cov_pred`` (P, D, wait) the predicted covariance, the truth's departure and the time
    since the last height row (its statistical linearisation, :func:`_height_row`)."""
    rows, var, which = [], [], []
    s = np.flatnonzero(trk)
    if len(s) >= cfg.min_sats or (spec.aided and len(s) > 0):
        H_pr, H_rr = design_rows(sat_pos[s], sat_vel[s], r[None], v[None])
        u = -H_pr[:, 0:3]
        for H8, vrx, vs in ((H_pr, var_pr[s], u**2 @ sise_var[0:3] + sise_var[6]),
                            (H_rr, var_rr[s], u**2 @ sise_var[3:6] + sise_var[7])):
            H = np.zeros((len(s), lay.n))
            H[:, lay.kin] = H8
            rows.append(H)
            var.append(vrx + vs)
            which.append(np.zeros(len(s), int))
    if spec.altimeter is not None and np.isfinite(geo.alt_var[k]):
        H = np.zeros((1, lay.n))
        H[0, 0:3], H[0, lay.bias] = geo.alt_H_r[k], geo.alt_H_b[k]
        if lay.imu and geo.alt_H_psi is not None:  # body boresight: the attitude error
            H[0, 6:9] = geo.alt_H_psi[k]
        rows.append(H)
        var.append([geo.alt_var[k]])
        which.append([1])
    row = _height_row(spec, geo, k, cov_pred) if (spec.height_aiding is not None
                                                 and geo.height_on[k]) else None
    if row is not None:
        H = np.zeros((1, lay.n))
        H[0, 0:3], H[0, lay.bias] = row[0], -1.0
        rows.append(H)
        var.append([row[1]])
        which.append([2])
    if spec.velocimeter is not None and geo.vel_on[k]:
        H = np.zeros((geo.vel_var.shape[1], lay.n))
        H[:, 3:6] = geo.vel_H_v[k]
        if lay.imu:
            H[:, 6:9] = geo.vel_H_psi[k]
        rows.append(H)
        var.append(geo.vel_var[k] + _beam_second_order(spec, lay, geo, k, cov_pred))
        which.append(np.full(len(H), 3))
    if not rows:
        return np.zeros((0, lay.n)), np.zeros(0), np.zeros(0, int)
    return np.concatenate(rows), np.concatenate(var), np.concatenate(which)


def _noise_sqrt(Q: np.ndarray) -> np.ndarray:
    """A square root S (S S^T = Q) of a symmetric positive semi-definite Q."""
    w, V = np.linalg.eigh(0.5 * (Q + Q.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


def fusion_covariance(spec: FusionSpec, cfg, t_s, sat_pos, sat_vel, pos, vel, axes, tracked,
                      var_pr, var_rr, sise_var, geo: FusionGeometry, n_runs: int = 0,
                      rng: np.random.Generator | None = None, record: bool = False) -> dict:
    """Covariance analysis of one user (T epochs): (T, S, 3) satellites, (T, 3) user, (T, 3, 3)
    local axes, (T, S) tracked and receiver variances, sise_var (8,), ``cfg`` a FilterConfig.

    Returns ``var`` (T, 8) local variances (ekf.LOCAL_NAMES), ``att_var`` (T,) (sum over
    the axes, rad^2), ``bias_var`` (T,), ``hag_var`` (T,) (height above the true ground,
    grad g . dr - b_t, m^2), ``no_update``, ``fixed``, ``used`` (T, 4) bool (LCNS,
    altimeter, height aiding, velocimeter updated at the epoch), ``P_end`` and with
    ``n_runs`` the Monte Carlo: ``err`` (N, T, n), ``nees`` (N, T), ``nis`` (N, T),
    ``nis_dof`` (T,). ``record``: also ``steps`` (per epoch None or (H, var, which, K, S):
    the rows in update order with their sequential gains and innovation variances), ``Phi``,
    ``Qd`` (T, n, n) into epoch k, ``P_post`` (T, n, n) and ``P0``, for the nonlinear Monte Carlo of
    :mod:`lunanav.estimation.fusion_truth`."""
    lay = Layout(spec)
    T, n = len(t_s), lay.n
    out = {"var": np.full((T, 8), np.nan), "att_var": np.full(T, np.nan),
           "bias_var": np.full(T, np.nan), "hag_var": np.full(T, np.nan),
           "no_update": np.ones(T, bool), "fixed": np.zeros(T, bool),
           "used": np.zeros((T, 4), bool), "n": n}
    n_trk = tracked.sum(axis=-1)
    start = np.flatnonzero(n_trk >= cfg.min_sats)
    if n_runs:
        out.update(err=np.full((n_runs, T, n), np.nan), nees=np.full((n_runs, T), np.nan),
                   nis=np.full((n_runs, T), np.nan), nis_dof=np.zeros(T, int))
    if record:
        out.update(steps=[None] * T, Phi=np.full((T, n, n), np.nan),
                   Qd=np.full((T, n, n), np.nan), P_post=np.full((T, n, n), np.nan))
    if not len(start):
        return out
    k0 = int(start[0])
    P, D, wait = _initial(spec, lay, cfg), np.zeros((n, n)), [np.inf]  # D: truth departure
    if record:
        out["P0"] = P.copy()
    e = _noise_sqrt(P) @ rng.standard_normal((n, n_runs)) if n_runs else None
    for k in range(k0, T):
        if k > k0:
            Phi, Qd = _prediction(spec, lay, cfg, geo, k, float(t_s[k] - t_s[k - 1]))
            P, D = Phi @ P @ Phi.T + Qd, Phi @ D @ Phi.T + Qd
            if record:
                out["Phi"][k], out["Qd"][k] = Phi, Qd
            if n_runs:  # truth x <- Phi x + w; the estimate follows Phi only: e <- Phi e - w
                e = Phi @ e - _noise_sqrt(Qd) @ rng.standard_normal((n, n_runs))
        H, var, which = _rows(spec, lay, cfg, geo, k, sat_pos[k], sat_vel[k], pos[k], vel[k],
                              tracked[k], var_pr[k], var_rr[k], sise_var, (P, D, wait))
        nis = np.zeros(n_runs) if n_runs else None
        gains, svar = [], []
        for h, r in zip(H, var):
            Ph = P @ h
            s_ = h @ Ph + r
            kk = Ph / s_
            gains.append(kk)
            svar.append(s_)
            A = np.eye(n) - np.outer(kk, h)
            P = A @ P @ A.T + r * np.outer(kk, kk)
            if n_runs:
                noise = np.sqrt(r) * rng.standard_normal(n_runs)
                nu = -(h @ e) + noise  # z - h x^-  with e = x^- - x
                nis += nu**2 / s_
                e = e + np.outer(kk, nu)
        P = 0.5 * (P + P.T)
        if record:
            out["steps"][k] = (H, var, which, np.reshape(gains, (len(var), n)), np.asarray(svar))
            out["P_post"][k] = P
        out["no_update"][k] = len(var) == 0
        out["fixed"][k] = True
        out["used"][k] = [np.any(which == i) for i in range(4)]
        out["var"][k] = ekf.local_variances(P[np.ix_(lay.kin, lay.kin)], axes[k])
        if lay.imu:
            out["att_var"][k] = np.trace(P[6:9, 6:9])
        if lay.bias is not None:
            out["bias_var"][k] = P[lay.bias, lay.bias]
            g = np.zeros(n)  # height above the true ground: grad g . dr - b_t
            g[0:3], g[lay.bias] = geo.height_H_r[k], -1.0
            out["hag_var"][k] = g @ P @ g
        if n_runs:
            out["err"][:, k] = e.T
            out["nees"][:, k] = np.einsum("in,in->n", e, np.linalg.solve(P, e))
            out["nis"][:, k] = nis if len(var) else np.nan
            out["nis_dof"][k] = len(var)
    out["P_end"] = P
    return out
