"""Strapdown IMU error model for an INS-driven landing filter (error states, Van Loan).

The IMU measures specific force f_b and angular rate w_b in the body frame; the navigation
integrates them in MOON_ICRF (Moon-centred inertial, the frame of lunanav's filters), so the
prediction of the landing filter follows the IMU instead of the seed's constant-velocity model
(ESA seed, Section 4.3: "a complete LCNS/IMU fusion ... as part of future studies").

Sensor errors (per axis, body frame):

    accelerometer  f~ = (I + diag(s_a)) f_b + b_a + w_a,  E[w_a w_a^T] = VRW^2 I delta(t)
    gyro           w~ = w_b + b_g + w_g,                  E[w_g w_g^T] = ARW^2 I delta(t)
    biases         b' = -b / tau + w_b,  E[w_b^2] = 2 sigma_b^2 / tau  (first-order Gauss-
                   Markov, stationary sigma_b; tau = inf: a random constant, the turn-on bias)
    scale factor   s_a' = 0 (random constant, sigma = scale_factor_ppm)

Error state (estimate minus truth) and the psi-angle model in an inertial frame (Titterton &
Weston, *Strapdown Inertial Navigation Technology*, 2nd ed. 2004, Section 12.3.1; Groves,
*Principles of GNSS, Inertial and Multisensor Integrated Navigation*, 2nd ed. 2013, eq. 14.48),
computed attitude C^ = (I - [psi x]) C (C: body to inertial):

    x = [dr (3), dv (3), psi (3), b_a (3), b_g (3), (s_a (3))]       m, m/s, rad, m/s^2, rad/s
    dr'  = dv
    dv'  = G dr + [f x] psi + C b_a + C diag(f_b) s_a + C w_a   (f = C f_b, inertial)
    psi' = -C b_g - C w_g
    G    = GM / r^3 (3 r^ r^T - I)   (gravity gradient of the point-mass Moon)

The discrete Phi = e^{F T} and Q_d = int_0^T e^{F s} L W L^T e^{F^T s} ds are computed
together by Van Loan (1978) for the inputs held over the step (f, C, r constant across T).
Closed forms checked in the tests: velocity random walk sigma_v^2 = VRW^2 t, sigma_r^2 =
VRW^2 t^3 / 3; angle random walk sigma_psi^2 = ARW^2 t, and through [f x] psi a horizontal
velocity variance f^2 ARW^2 t^3 / 3; a constant bias sigma_v = sigma_b t, sigma_r = sigma_b t^2/2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lunanav.core.constants import DEG, G0_MPS2, GM_MOON_M3S2
from lunanav.core.errors import LunanavError

#: Unit conversions of datasheet numbers to SI.
DEG_PER_H = DEG / 3600.0  # deg/h -> rad/s
DEG_PER_SQRT_H = DEG / 60.0  # deg/sqrt(h) -> rad/sqrt(s)
MICRO_G = 1e-6 * G0_MPS2  # micro-g -> m/s^2
MICRO_G_PER_SQRT_HZ = 1e-6 * G0_MPS2  # micro-g/sqrt(Hz) -> m/s/sqrt(s)
M_PER_S_PER_SQRT_H = 1.0 / 60.0  # m/s/sqrt(h) -> m/s/sqrt(s)

#: Indices of the error state.
POS, VEL, ATT, BA, BG, SA = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12),
                             slice(12, 15), slice(15, 18))


@dataclass(frozen=True)
class ImuSpec:
    """IMU error parameters (1 sigma, per axis, SI). ``*_tau_s = inf``: random constant."""

    name: str
    accel_bias_mps2: float
    accel_scale_factor_ppm: float
    vrw_mps_per_sqrt_s: float
    gyro_bias_radps: float
    arw_rad_per_sqrt_s: float
    accel_bias_tau_s: float = np.inf
    gyro_bias_tau_s: float = np.inf
    source: str = ""

    def __post_init__(self) -> None:
        for field in ("accel_bias_mps2", "accel_scale_factor_ppm", "vrw_mps_per_sqrt_s",
                      "gyro_bias_radps", "arw_rad_per_sqrt_s"):
            if not getattr(self, field) >= 0.0:
                raise LunanavError(f"IMU {self.name}: {field} must be >= 0, "
                                   f"got {getattr(self, field)}")
        for field in ("accel_bias_tau_s", "gyro_bias_tau_s"):
            if not getattr(self, field) > 0.0:
                raise LunanavError(f"IMU {self.name}: {field} must be > 0 (inf: constant)")


#: Named product classes. Values are datasheet-level 1-sigma numbers; the datasheets are not
#: available offline, so each is marked with where it comes from (docs/terrain_and_sensors.md).
IMU_PRESETS = {
    # Northrop Grumman LN-200S (FOG, tactical/space; named by the ESA seed, Section 4.1,
    # citing Northrop Grumman 2021): gyro bias repeatability 1 deg/h, ARW 0.07 deg/sqrt(h);
    # accelerometer bias repeatability 300 micro-g, scale factor 300 ppm, white noise
    # 50 micro-g/sqrt(Hz) -- the LN-200 family datasheet values as commonly quoted (assumed,
    # not re-checked offline). Biases taken as turn-on constants over a landing.
    "ln-200s": ImuSpec("ln-200s", 300 * MICRO_G, 300.0, 50 * MICRO_G_PER_SQRT_HZ,
                       1.0 * DEG_PER_H, 0.07 * DEG_PER_SQRT_H,
                       source="Northrop Grumman LN-200S datasheet class (ESA seed ref.)"),
    # Tactical MEMS (Safran Sensonor STIM300 class): gyro bias instability 0.5 deg/h, ARW
    # 0.15 deg/sqrt(h); accelerometer bias instability 0.05 mg, VRW 0.07 m/s/sqrt(h); bias
    # correlation time 300 s and scale factor 500 ppm are assumptions.
    "tactical-mems": ImuSpec("tactical-mems", 50 * MICRO_G, 500.0, 0.07 * M_PER_S_PER_SQRT_H,
                             0.5 * DEG_PER_H, 0.15 * DEG_PER_SQRT_H, 300.0, 300.0,
                             source="STIM300-class datasheet values (assumed)"),
    # Navigation grade (ring-laser gyro, Honeywell HG9900 class): gyro bias 0.003 deg/h, ARW
    # 0.002 deg/sqrt(h); accelerometer bias 25 micro-g, scale 100 ppm, noise 10
    # micro-g/sqrt(Hz) (assumed, HG9900-class brochure values).
    "navigation-grade": ImuSpec("navigation-grade", 25 * MICRO_G, 100.0,
                                10 * MICRO_G_PER_SQRT_HZ, 0.003 * DEG_PER_H,
                                0.002 * DEG_PER_SQRT_H,
                                source="HG9900-class brochure values (assumed)"),
}


def imu_preset(name: str) -> ImuSpec:
    """A named IMU class of :data:`IMU_PRESETS`, or a one-line LunanavError."""
    try:
        return IMU_PRESETS[name]
    except KeyError:
        raise LunanavError(f"unknown IMU '{name}' (allowed: {', '.join(IMU_PRESETS)})") from None


def n_error_states(scale_factor: bool) -> int:
    """15 (position, velocity, attitude, accelerometer and gyro bias) or 18 with s_a."""
    return 18 if scale_factor else 15


def _skew(v: np.ndarray) -> np.ndarray:
    """[v x] with [v x] w = v x w."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def gravity_gradient(pos_m: np.ndarray | None, gm_m3s2: float = GM_MOON_M3S2) -> np.ndarray:
    """G = d(-GM r / r^3)/dr = GM / r^3 (3 r^ r^T - I), 1/s^2; zeros when pos_m is None."""
    if pos_m is None:
        return np.zeros((3, 3))
    r = np.asarray(pos_m, dtype=float)
    n = np.linalg.norm(r)
    u = r / n
    return gm_m3s2 / n**3 * (3.0 * np.outer(u, u) - np.eye(3))


def _bias_rate(tau_s: float) -> float:
    return 0.0 if np.isinf(tau_s) else 1.0 / tau_s


def error_dynamics(spec: ImuSpec, specific_force_icrf: np.ndarray, body_to_icrf: np.ndarray,
                   pos_m: np.ndarray | None = None, scale_factor: bool = False):
    """Continuous error model x' = F x + L w, E[w w^T] = W delta(t): (F, L, W).

    ``specific_force_icrf`` (3,) m/s^2 (f = C f_b, what the accelerometers sense: thrust and
    contact forces, not gravity); ``body_to_icrf`` C (3, 3); ``pos_m`` (3,) for the gravity
    gradient (None: G = 0). w = [w_a (3), w_g (3), w_ba (3), w_bg (3)].
    """
    C = np.asarray(body_to_icrf, dtype=float)
    f = np.asarray(specific_force_icrf, dtype=float)
    n = n_error_states(scale_factor)
    F = np.zeros((n, n))
    F[POS, VEL] = np.eye(3)
    F[VEL, POS] = gravity_gradient(pos_m)
    F[VEL, ATT] = _skew(f)  # [f x] psi
    F[VEL, BA] = C
    F[ATT, BG] = -C
    F[BA, BA] = -_bias_rate(spec.accel_bias_tau_s) * np.eye(3)
    F[BG, BG] = -_bias_rate(spec.gyro_bias_tau_s) * np.eye(3)
    if scale_factor:
        F[VEL, SA] = C @ np.diag(C.T @ f)  # C diag(f_b) s_a
    L = np.zeros((n, 12))
    L[VEL, 0:3] = C
    L[ATT, 3:6] = -C
    L[BA, 6:9] = np.eye(3)
    L[BG, 9:12] = np.eye(3)
    q_ba = 2.0 * spec.accel_bias_mps2**2 * _bias_rate(spec.accel_bias_tau_s)
    q_bg = 2.0 * spec.gyro_bias_radps**2 * _bias_rate(spec.gyro_bias_tau_s)
    W = np.diag([spec.vrw_mps_per_sqrt_s**2] * 3 + [spec.arw_rad_per_sqrt_s**2] * 3
                + [q_ba] * 3 + [q_bg] * 3)
    return F, L, W


def ins_error_transition(spec: ImuSpec, dt_s: float, specific_force_icrf: np.ndarray,
                         body_to_icrf: np.ndarray, pos_m: np.ndarray | None = None,
                         scale_factor: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Discrete (Phi, Q_d) of the error state over dt_s, inputs held over the step.

    Van Loan: expm([[-F, L W L^T], [0, F^T]] T) = [[., B12], [0, B22]], Phi = B22^T,
    Q_d = Phi B12 (exact for constant F over T). Predict P <- Phi P Phi^T + Q_d.
    """
    if not dt_s > 0.0:
        raise LunanavError(f"INS transition: dt_s must be > 0, got {dt_s}")
    F, L, W = error_dynamics(spec, specific_force_icrf, body_to_icrf, pos_m, scale_factor)
    n = F.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -F, L @ W @ L.T, F.T
    from scipy.linalg import expm  # lazy: INS fusion runs only (scipy.linalg ~0.2 s at import)

    B = expm(M * float(dt_s))
    Phi = B[n:, n:].T
    Qd = Phi @ B[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T)


def initial_error_covariance(spec: ImuSpec, pos_m: float, vel_mps: float, att_rad: float,
                             scale_factor: bool = False) -> np.ndarray:
    """Diagonal P0: given per-axis position, velocity, attitude sigmas; sensor errors at their
    specification (bias sigma, scale factor ppm)."""
    sig = ([pos_m] * 3 + [vel_mps] * 3 + [att_rad] * 3 + [spec.accel_bias_mps2] * 3
           + [spec.gyro_bias_radps] * 3)
    if scale_factor:
        sig += [spec.accel_scale_factor_ppm * 1e-6] * 3
    return np.diag(np.asarray(sig, dtype=float) ** 2)


def with_clock(Phi: np.ndarray, Qd: np.ndarray, dt_s: float, clock_m: float = 100.0,
               drift_mps: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Append the receiver clock [dt, dtdot] (m, m/s) of the LCNS filter: random walk
    densities ``clock_m``, ``drift_mps`` (seed Table 4 defaults), exact discretisation
    Q = [[q_c T + q_d T^3/3, q_d T^2/2], [q_d T^2/2, q_d T]] (as lunanav.estimation.ekf)."""
    n, T = Phi.shape[0], float(dt_s)
    P2, Q2 = np.zeros((n + 2, n + 2)), np.zeros((n + 2, n + 2))
    P2[:n, :n], Q2[:n, :n] = Phi, Qd
    P2[n:, n:] = [[1.0, T], [0.0, 1.0]]
    qc, qd = clock_m**2, drift_mps**2
    Q2[n:, n:] = [[qc * T + qd * T**3 / 3, qd * T**2 / 2], [qd * T**2 / 2, qd * T]]
    return P2, Q2


def simulate_imu(spec: ImuSpec, specific_force_body: np.ndarray, rate_body: np.ndarray,
                 dt_s: float, rng: np.random.Generator):
    """IMU outputs averaged over each dt_s sample from true body specific force and rate
    (..., K, 3), leading axes = independent runs: f~ = (I + diag(s_a)) f + b_a + w_a / sqrt(dt),
    w~ = w + b_g + w_g / sqrt(dt); biases drawn at their sigma and evolved as Gauss-Markov,
    scale factors drawn once per run. Returns (f~, w~, b_a, b_g, s_a (..., 1, 3))."""
    f = np.asarray(specific_force_body, dtype=float)
    w = np.asarray(rate_body, dtype=float)
    lead, K = f.shape[:-2], f.shape[-2]
    s_a = rng.normal(0.0, spec.accel_scale_factor_ppm * 1e-6, lead + (1, 3))
    b_a = _gauss_markov(rng, lead, K, dt_s, spec.accel_bias_mps2, spec.accel_bias_tau_s)
    b_g = _gauss_markov(rng, lead, K, dt_s, spec.gyro_bias_radps, spec.gyro_bias_tau_s)
    f_meas = f * (1.0 + s_a) + b_a + rng.normal(0.0, spec.vrw_mps_per_sqrt_s / np.sqrt(dt_s),
                                                f.shape)
    w_meas = w + b_g + rng.normal(0.0, spec.arw_rad_per_sqrt_s / np.sqrt(dt_s), w.shape)
    return f_meas, w_meas, b_a, b_g, s_a


def _gauss_markov(rng, lead, K, dt_s, sigma, tau_s):
    """Stationary first-order Gauss-Markov samples (..., K, 3):
    b_k+1 = a b_k + sqrt(1 - a^2) sigma n_k, a = exp(-dt / tau)."""
    b = np.empty(lead + (K, 3))
    b[..., 0, :] = rng.normal(0.0, sigma, lead + (3,))
    a = np.exp(-dt_s * _bias_rate(tau_s))
    noise = rng.normal(0.0, sigma * np.sqrt(max(0.0, 1.0 - a * a)), lead + (K, 3))
    for k in range(1, K):
        b[..., k, :] = a * b[..., k - 1, :] + noise[..., k, :]
    return b
