"""Kinematic EKF (seed Section 4.3): covariance analysis and the state-estimate filter.

State (eq. 5): x = [r (3), v (3), dt, dtdot] in m, m/s, m, m/s (MOON_ICRF).

    F = [[I, I dT, 0, 0], [0, I, 0, 0], [0, 0, 1, dT], [0, 0, 0, 1]]                     (17)
    Q = diag(sigma_p^2 I, sigma_v^2 I, sigma_dt^2, sigma_dtdot^2)                       (18)
    Gamma = I dT                                                                        (19)
    P-  = F P F^T + Q_d  (Q_d = Gamma Q Gamma^T for "seed"; Van Loan for "continuous") (14)
    K   = P- H^T (H P- H^T + Sigma)^-1                                                  (15)
    P   = (I - K H) P- (I - K H)^T + K Sigma K^T     (Joseph / Bucy-Joseph form)        (16)

Process noise (``process_noise_model``, :func:`process_noise`). Table 4 gives the noise in
m/sqrt(s), m/s/sqrt(s), m/sqrt(s), m/s/sqrt(s): white-noise densities of a continuous model.
``"seed"`` takes eqs. 18-19 literally: Gamma Q Gamma^T = dT^2 Q, which has the units of a
variance only at the seed's 1 Hz and makes the injected noise grow as dT^2 (at 60 s: 0.6 m/s
of velocity and 6 km of clock per step). ``"continuous"`` (the default) is the exact
discretisation of the continuous model (Van Loan) -- see :func:`process_noise` -- so that
two predictions over dT equal one over 2 dT.

Covariance analysis (:func:`covariance_filter`). H is evaluated on the nominal (true)
trajectory. The diagonal Sigma (eq. 12) is processed as 2m sequential scalar updates, each
in Joseph form ``P = (I - k h) P (I - k h)^T + k r k^T`` -- exactly the batch update (15-16)
for a diagonal Sigma (tested against the batch numpy reference
:func:`covariance_filter_numpy`). Epochs with fewer than ``min_sats`` tracked satellites
propagate without update (flag ``no_update``). The filter starts at the first epoch with at
least ``min_sats`` tracked (the first fix): ``init="initial_sigma"`` sets P = P0 there and
updates with that epoch's measurements; ``init="wls"`` sets P to the snapshot WLS covariance
of that epoch (its measurements are then used). Before the first fix outputs are NaN.

Correlated SISE (consider parameters). Per satellite s the SISE is c_s = [dr, drdot, ddt,
ddtdot] (8 values, variances ``sise_var``), entering pseudorange and rate as
``eps = m^T c`` with m from T_cor (eq. 11): pr: -u on dr, +1 on ddt; rate: -u on drdot, +1 on
ddtdot. With ``phi=None`` the SISE is white: the filter's measurement variance is
r = r_rx + m^T diag(sise_var) m and that is the whole story (the seed's model). With a
per-epoch transition ``phi`` (T,) (see :func:`lunanav.signal.sise.consider_transition`) the SISE
follows c_k = phi_k c_{k-1} + w_k, stationary. The *filter* still assumes white SISE (its gains
K come from its own covariance P_f, the seed's filter), and we propagate, beside P_f, the
exact covariance of the actual estimation error e = xhat - x jointly with c:

    predict:  P_ee = F P_ee F^T + Q_d,   P_ec = phi_k F P_ec,   P_cc = const
    update (scalar, gain k from P_f, A = I - k h, a = P_ec m):
              P_ee = A P_ee A^T + k r k^T + A a k^T + k a^T A^T
              P_ec = A P_ec + k (P_cc m)^T

(e = A e + k (v + m^T c) with v the receiver noise; the k r k^T term uses r = r_rx + m^T
P_cc m.) WLS init: P_ee = P_f, P_ec = G M P_cc with G = P_f H^T W. P_ee is the honest
precision reported; P_f is the white assumption's (formal) claim. For white SISE the two
coincide. Everything is vectorised across users (batch axis), with the time loop compiled
by numba (:mod:`lunanav.estimation.ekf_kernels`).

State-estimate EKF (:func:`ekf_estimate`): the same filter on actual measurements (used by
Monte Carlo), linearised at the predicted state, with a known control input u_k added to the
prediction (the nominal trajectory's increment, standing in for the IMU-aided prediction the
seed assumes), NIS from the sequential innovations and NEES against a given truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lunanav.estimation.ekf_kernels import covariance_kernel, ekf_state_kernel
from lunanav.estimation.measurements import N_STATE, design_rows, pair_axes

__all__ = [
    "LOCAL_NAMES",
    "CovarianceHistory",
    "EkfEstimate",
    "covariance_filter",
    "covariance_filter_numpy",
    "ekf_estimate",
    "initial_covariance",
    "joseph_update",
    "kalman_gain",
    "local_variances",
    "PROCESS_NOISE_MODELS",
    "process_noise",
    "process_noise_van_loan",
    "standard_update",
    "transition_matrix",
]

# Columns of the (T, U, 8) local-variance outputs.
LOCAL_NAMES = ("pos_h", "pos_v", "pos_3d", "vel_h", "vel_v", "vel_3d", "clock", "drift")
_INIT = {"initial_sigma": 0, "wls": 1}


# ----------------------------------------------------------------------------- matrices
def transition_matrix(dt_s: float) -> np.ndarray:
    """F (8, 8) of eq. 17: constant velocity, clock offset driven by drift."""
    F = np.eye(N_STATE)
    F[0:3, 3:6] = np.eye(3) * dt_s  # r += v dT
    F[6, 7] = dt_s  # dt += dtdot dT
    return F


PROCESS_NOISE_MODELS = ("continuous", "seed")


def _continuous_model(pos_m, vel_mps, clock_m, drift_mps):
    """Continuous model x' = A x + w, E[w w^T] = W delta(t): A (8, 8) and W (8, 8)."""
    A = transition_matrix(1.0) - np.eye(N_STATE)  # r' = v, dt' = dtdot
    W = np.diag(np.array([pos_m] * 3 + [vel_mps] * 3 + [clock_m, drift_mps], float) ** 2)
    return A, W


def process_noise(dt_s: float, pos_m: float = 0.01, vel_mps: float = 0.01,
                  clock_m: float = 100.0, drift_mps: float = 1.0,
                  model: str = "continuous") -> np.ndarray:
    """Discrete process noise Q_d (8, 8) over one step dt_s (Table 4 defaults, per axis).

    ``model="seed"``: eqs. 18-19 literally, Q_d = Gamma Q Gamma^T = dT^2 diag(q) (diagonal).

    ``model="continuous"``: the Table 4 values as white-noise densities (their units) driving
    *both* the position and the velocity state of the constant-velocity model, and both the
    clock offset and the drift, per axis (T = dt_s):

        r' = v + w_r, v' = w_v, dt' = dtdot + w_c, dtdot' = w_d,
        E[w w^T] = diag(sigma_p^2, sigma_v^2, sigma_dt^2, sigma_dtdot^2) delta(t)   (eq. 18)

        Q_d = int_0^T e^{A s} W e^{A^T s} ds, e^{A s} = [[1, s], [0, 1]] per pair:
        Q_d[r, r] = sigma_p^2 T + sigma_v^2 T^3 / 3,  Q_d[r, v] = sigma_v^2 T^2 / 2,
        Q_d[v, v] = sigma_v^2 T   (same with sigma_dt, sigma_dtdot for [dt, dtdot])

    i.e. a random walk on position (sigma_p) plus integrated random walk via velocity
    (sigma_v), with the position-velocity and clock-drift cross terms. It is the exact (Van
    Loan) discretisation (:func:`process_noise_van_loan`), so Q_d(2T) = F(T) Q_d(T) F(T)^T +
    Q_d(T). At T = 1 s the diagonal is the seed's plus sigma_v^2 / 3 (position) and
    sigma_dtdot^2 / 3 (clock), with cross terms sigma^2 / 2.
    """
    if model not in PROCESS_NOISE_MODELS:
        raise ValueError(f"process_noise model must be one of {PROCESS_NOISE_MODELS}, "
                         f"got {model!r}")
    q = np.array([pos_m] * 3 + [vel_mps] * 3 + [clock_m, drift_mps], dtype=float) ** 2
    T = float(dt_s)
    if model == "seed":
        Gamma = np.eye(N_STATE) * T  # eq. 19
        return Gamma @ np.diag(q) @ Gamma.T  # eq. 14 term Gamma Q Gamma^T
    Qd = np.diag(q * T)  # sigma^2 T on every state (position, velocity, clock, drift)
    for i, j in ((0, 3), (1, 4), (2, 5), (6, 7)):  # (position, velocity), (clock, drift)
        Qd[i, i] += q[j] * T**3 / 3.0
        Qd[i, j] = Qd[j, i] = q[j] * T**2 / 2.0
    return Qd


def process_noise_van_loan(dt_s: float, pos_m: float = 0.01, vel_mps: float = 0.01,
                           clock_m: float = 100.0, drift_mps: float = 1.0) -> np.ndarray:
    """Q_d of the continuous model by Van Loan (1978) with scipy.linalg.expm (the reference).

    expm([[-A, W], [0, A^T]] T) = [[., G12], [0, G22]]:  F = G22^T, Q_d = F G12.
    """
    A, W = _continuous_model(pos_m, vel_mps, clock_m, drift_mps)
    n = N_STATE
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, W, A.T
    from scipy.linalg import expm  # lazy: the reference path only (scipy.linalg ~0.2 s)

    E = expm(M * float(dt_s))
    F = E[n:, n:].T
    Qd = F @ E[:n, n:]
    return 0.5 * (Qd + Qd.T)


def initial_covariance(pos_3d_m: float = 1000.0, vel_3d_mps: float = 100.0,
                       clock_m: float = 100.0, drift_mps: float = 1.0) -> np.ndarray:
    """P0 (8, 8) from Table 4: 3-D 1-sigma split equally over axes (sigma/sqrt(3) each)."""
    s = np.array([pos_3d_m / np.sqrt(3)] * 3 + [vel_3d_mps / np.sqrt(3)] * 3
                 + [clock_m, drift_mps], dtype=float)
    return np.diag(s**2)


def kalman_gain(P, H, R):
    """K = P H^T (H P H^T + R)^-1 (eq. 15); broadcasts over leading axes, R full (n, n)."""
    S = H @ P @ np.swapaxes(H, -1, -2) + R
    return np.swapaxes(np.linalg.solve(S, H @ P), -1, -2)  # (S^-1 H P)^T = P H^T S^-1


def joseph_update(P, H, R, K):
    """P = (I - K H) P (I - K H)^T + K R K^T (eq. 16): valid for any gain K."""
    A = np.eye(P.shape[-1]) - K @ H
    return A @ P @ np.swapaxes(A, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)


def standard_update(P, H, K):
    """P = (I - K H) P: equals the Joseph form only for the optimal gain."""
    return (np.eye(P.shape[-1]) - K @ H) @ P


# ----------------------------------------------------------------------------- public API
@dataclass
class CovarianceHistory:
    """Output of :func:`covariance_filter` (T epochs, U users).

    var:        (T, U, 8) actual-error variances in local axes, columns ``LOCAL_NAMES``
                (pos_h = sum of the two horizontal variances, pos_v = up, pos_3d = trace,
                same for velocity, then clock and drift); NaN before the first fix.
    var_formal: (T, U, 8) the filter's own (white-SISE) variances; ``var`` itself for white.
    no_update:  (T, U) True where no measurement update was made (< min_sats tracked).
    fixed:      (T, U) True from the first fix on.
    P, P_formal: (T, U, 8, 8) full covariances (actual / filter) when ``store_full``.
    """

    var: np.ndarray
    var_formal: np.ndarray
    no_update: np.ndarray
    fixed: np.ndarray
    P: np.ndarray | None = None
    P_formal: np.ndarray | None = None


@dataclass
class FilterState:
    """What one kinematic covariance filter carries from one time chunk to the next, per user:
    the filter's covariance Pf (U, 8, 8), the actual (consider) one Pee (U, 8, 8), the
    error/SISE cross covariance Pec (U, 8, 8 S, or (U, 8, 1) for white SISE) and whether it
    has been initialised (U,)."""

    Pf: np.ndarray
    Pee: np.ndarray
    Pec: np.ndarray
    fixed: np.ndarray

    @classmethod
    def fresh(cls, n_users: int, n_sats: int, consider: bool) -> FilterState:
        nc = 8 * n_sats if consider else 1
        return cls(np.zeros((n_users, 8, 8)), np.zeros((n_users, 8, 8)),
                   np.zeros((n_users, 8, nc)), np.zeros(n_users, dtype=np.bool_))

    def arrays(self) -> tuple:
        return self.Pf, self.Pee, self.Pec, self.fixed


def _ro(a, dtype=np.float64):
    """C-contiguous read-only view (one numba signature whatever the caller passes)."""
    v = np.ascontiguousarray(a, dtype=dtype).view()
    v.flags.writeable = False
    return v


def _check_qd(Qd) -> np.ndarray:
    """Q_d as a symmetric finite (8, 8) array (either process_noise model)."""
    Qd = np.asarray(Qd, dtype=float)
    if Qd.shape != (N_STATE, N_STATE) or not np.all(np.isfinite(Qd)):
        raise ValueError(f"Qd must be a finite (8, 8) array, got shape {Qd.shape}")
    if not np.allclose(Qd, Qd.T, rtol=1e-12, atol=0.0):
        raise ValueError("Qd must be symmetric (see ekf.process_noise)")
    return Qd


def _prepare(sat_pos, sat_vel, user_pos, user_vel, user_axes, tracked, var_pr_rx, var_rr_rx,
             sise_var, P0):
    f = _ro
    sat_pos, sat_vel, user_pos, user_vel = f(sat_pos), f(sat_vel), f(user_pos), f(user_vel)
    T, S = sat_pos.shape[:2]
    U = user_pos.shape[1]
    if sat_pos.shape != (T, S, 3) or sat_vel.shape != (T, S, 3):
        raise ValueError(f"sat_pos/sat_vel must be (T, S, 3), got {sat_pos.shape}, {sat_vel.shape}")
    if user_pos.shape != (T, U, 3) or user_vel.shape != (T, U, 3):
        raise ValueError(f"user_pos/user_vel must be (T, U, 3), got {user_pos.shape}, "
                         f"{user_vel.shape}")
    user_axes = f(np.broadcast_to(user_axes, (T, U, 3, 3)))
    tracked = _ro(np.broadcast_to(tracked, (T, U, S)), np.bool_)
    var_pr_rx = f(np.broadcast_to(var_pr_rx, (T, U, S)))
    var_rr_rx = f(np.broadcast_to(var_rr_rx, (T, U, S)))
    bad = tracked & ~(np.isfinite(var_pr_rx) & np.isfinite(var_rr_rx))
    if np.any(bad):
        raise ValueError("tracked measurements need finite receiver variances (C/N0)")
    sise_var = f(np.broadcast_to(sise_var, (S, 8)))
    P0 = f(np.broadcast_to(P0, (U, 8, 8)))
    return (sat_pos, sat_vel, user_pos, user_vel, user_axes, tracked, var_pr_rx, var_rr_rx,
            sise_var, P0)


def covariance_filter(dt_s, sat_pos, sat_vel, user_pos, user_vel, user_axes, tracked,
                      var_pr_rx_m2, var_rr_rx_m2s2, sise_var, Qd, P0, *,
                      init: str = "initial_sigma", phi=None, min_sats: int = 4,
                      store_full: bool = False,
                      state: FilterState | None = None) -> CovarianceHistory:
    """EKF covariance analysis, compiled time loop, vectorised across users.

    dt_s: step [s]; sat_pos/sat_vel (T, S, 3); user_pos/user_vel (T, U, 3); user_axes
    (T, U, 3, 3) rows = local triad (last = up); tracked (T, U, S) bool;
    var_pr_rx_m2 / var_rr_rx_m2s2 (T, U, S) receiver noise variances (DLL^2, FLL^2);
    sise_var (8,) or (S, 8) SISE consider variances [dr(3), drdot(3), ddt, ddtdot]
    (:meth:`lunanav.signal.sise.SiseModel.consider_variances`); Qd (8, 8) symmetric discrete process
    noise per step (:func:`process_noise`, either model); P0 (8, 8) or (U, 8, 8) prior; init
    "initial_sigma" | "wls"; phi None (white SISE) or (T,) consider transition; store_full keeps P
    (T,U,8,8); state: a :class:`FilterState` to continue (updated in place: pass the same one
    with the next time chunk, ``phi`` sliced from the whole grid), or None for a fresh filter.
    """
    if init not in _INIT:
        raise ValueError(f"init must be one of {tuple(_INIT)}, got {init!r}")
    (sat_pos, sat_vel, user_pos, user_vel, user_axes, tracked, var_pr_rx, var_rr_rx,
     sise_var, P0) = _prepare(sat_pos, sat_vel, user_pos, user_vel, user_axes, tracked,
                              var_pr_rx_m2, var_rr_rx_m2s2, sise_var, P0)
    qd = _ro(_check_qd(Qd))
    T = sat_pos.shape[0]
    U = user_pos.shape[1]
    consider = phi is not None
    phi = _ro(np.zeros(T) if phi is None else np.broadcast_to(phi, (T,)))
    var_f = np.empty((T, U, 8))
    var = np.empty((T, U, 8)) if consider else var_f
    no_update = np.empty((T, U), dtype=np.bool_)
    fixed = np.empty((T, U), dtype=np.bool_)
    shp = (T, U, 8, 8) if store_full else (1, 1, 8, 8)
    Pf_out = np.empty(shp)
    P_out = np.empty(shp) if consider else Pf_out
    covariance_kernel(float(dt_s), sat_pos, sat_vel, user_pos, user_vel, user_axes, tracked,
                      var_pr_rx, var_rr_rx, sise_var, phi, consider, qd, P0,
                      _INIT[init] == 1, int(min_sats), bool(store_full), var, var_f,
                      no_update, fixed, P_out, Pf_out,
                      *(state or FilterState.fresh(U, sat_pos.shape[1], consider)).arrays())
    return CovarianceHistory(var=var, var_formal=var_f, no_update=no_update, fixed=fixed,
                             P=P_out if store_full else None,
                             P_formal=Pf_out if store_full else None)


def local_variances(P, axes):
    """(..., 8) variances in local axes (columns LOCAL_NAMES): P (..., 8, 8), axes (..., 3, 3)."""
    out = np.empty(P.shape[:-2] + (8,))
    for blk in range(2):
        o = 3 * blk
        Pl = axes @ P[..., o : o + 3, o : o + 3] @ np.swapaxes(axes, -1, -2)
        out[..., o] = Pl[..., 0, 0] + Pl[..., 1, 1]
        out[..., o + 1] = Pl[..., 2, 2]
        out[..., o + 2] = np.trace(P[..., o : o + 3, o : o + 3], axis1=-2, axis2=-1)
    out[..., 6] = P[..., 6, 6]
    out[..., 7] = P[..., 7, 7]
    return out


def covariance_filter_numpy(dt_s, sat_pos, sat_vel, user_pos, user_vel, user_axes, tracked,
                            var_pr_rx_m2, var_rr_rx_m2s2, sise_var, Qd, P0, *,
                            init: str = "initial_sigma", phi=None, min_sats: int = 4,
                            store_full: bool = False) -> CovarianceHistory:
    """Reference: a plain per-epoch numpy loop with batch matrices (same API and results).

    Batch Joseph update (eqs. 15-16) with full (2S, 2S) Sigma, vectorised across users;
    untracked rows are zeroed. With ``phi`` the actual error is propagated through the
    augmented state [e; c] (8 + 8S): e = (I - K H) e + K (v + M c), c_k = phi_k c_{k-1} + w_k.
    Used as the test oracle and as the benchmark baseline.
    """
    if init not in _INIT:
        raise ValueError(f"init must be one of {tuple(_INIT)}, got {init!r}")
    (sat_pos, sat_vel, user_pos, user_vel, user_axes, tracked, var_pr_rx, var_rr_rx,
     sise_var, P0) = _prepare(sat_pos, sat_vel, user_pos, user_vel, user_axes, tracked,
                              var_pr_rx_m2, var_rr_rx_m2s2, sise_var, P0)
    T, S = sat_pos.shape[:2]
    U = user_pos.shape[1]
    n = N_STATE
    consider = phi is not None
    nc = 8 * S if consider else 0
    F = transition_matrix(dt_s)
    Qd = np.asarray(Qd, dtype=float)
    Pcc = np.diag(sise_var.reshape(-1)) if consider else np.zeros((0, 0))
    Fa = np.zeros((n + nc, n + nc))
    Fa[:n, :n] = F
    Pf = np.zeros((U, n, n))
    Pa = np.zeros((U, n + nc, n + nc))
    fixed = np.zeros(U, dtype=bool)
    var_f = np.full((T, U, 8), np.nan)
    var = np.full((T, U, 8), np.nan) if consider else var_f
    no_update = np.ones((T, U), dtype=bool)
    fixed_out = np.zeros((T, U), dtype=bool)
    P_out = np.full((T, U, n, n), np.nan) if store_full else None
    Pf_out = (np.full((T, U, n, n), np.nan) if consider else P_out) if store_full else None
    for k in range(T):
        if np.any(fixed):  # eq. 14
            Pf[fixed] = F @ Pf[fixed] @ F.T + Qd
            if consider:
                ph = phi[k]
                Fa[n:, n:] = ph * np.eye(nc)
                Qa = np.zeros((n + nc, n + nc))
                Qa[:n, :n] = Qd
                Qa[n:, n:] = (1.0 - ph**2) * Pcc
                Pa[fixed] = Fa @ Pa[fixed] @ Fa.T + Qa
        H, Rrx, Rtot, M, trk = _epoch_rows_numpy(sat_pos[k], sat_vel[k], user_pos[k],
                                                 user_vel[k], tracked[k], var_pr_rx[k],
                                                 var_rr_rx[k], sise_var, consider)
        can = trk.sum(axis=1) >= min_sats
        new = can & ~fixed
        just_wls = np.zeros(U, dtype=bool)
        if np.any(new):
            _start_numpy(init, new, H, Rtot, M, Pcc, P0, Pf, Pa, fixed, just_wls, consider)
        upd = can & fixed & ~just_wls
        if np.any(upd):
            _update_numpy(upd, H, Rrx, Rtot, M, Pf, Pa, consider)
        no_update[k] = ~(upd | just_wls)
        fixed_out[k] = fixed
        if np.any(fixed):
            var_f[k, fixed] = local_variances(Pf[fixed], user_axes[k, fixed])
            if consider:
                var[k, fixed] = local_variances(Pa[fixed, :n, :n], user_axes[k, fixed])
            if store_full:
                P_out[k, fixed] = Pa[fixed, :n, :n] if consider else Pf[fixed]
                if consider:
                    Pf_out[k, fixed] = Pf[fixed]
    return CovarianceHistory(var=var, var_formal=var_f, no_update=no_update, fixed=fixed_out,
                             P=P_out, P_formal=Pf_out)


def _epoch_rows_numpy(sat_pos, sat_vel, user_pos, user_vel, trk, var_pr_rx, var_rr_rx,
                      sise_var, consider):
    """One epoch's design matrix H (U, 2S, 8) (untracked rows zeroed), receiver and total
    (eq. 12) variances (U, 2S) (1 where untracked), SISE map M (U, 2S, nc) (consider only)."""
    S = sat_pos.shape[0]
    U = user_pos.shape[0]
    rs, ru = pair_axes(sat_pos, user_pos)
    vs, vu = pair_axes(sat_vel, user_vel)
    H_pr, H_rr = design_rows(rs, vs, ru, vu)  # (U, S, 8)
    u = -H_pr[..., 0:3]
    H = np.concatenate([H_pr, H_rr], axis=1) * np.concatenate([trk, trk], axis=1)[..., None]
    u2 = u * u
    sise_pr = np.einsum("usl,sl->us", u2, sise_var[:, 0:3]) + sise_var[:, 6]
    sise_rr = np.einsum("usl,sl->us", u2, sise_var[:, 3:6]) + sise_var[:, 7]
    Rrx = np.concatenate([var_pr_rx, var_rr_rx], axis=1)
    Rtot = Rrx + np.concatenate([sise_pr, sise_rr], axis=1)
    m2 = np.concatenate([trk, trk], axis=1)
    Rrx = np.where(m2, Rrx, 1.0)
    Rtot = np.where(m2, Rtot, 1.0)
    M = None
    if consider:
        nc = 8 * S
        M = np.zeros((U, 2 * S, nc))
        for s in range(S):
            M[:, s, 8 * s : 8 * s + 3] = -u[:, s] * trk[:, s, None]
            M[:, s, 8 * s + 6] = trk[:, s]
            M[:, S + s, 8 * s + 3 : 8 * s + 6] = -u[:, s] * trk[:, s, None]
            M[:, S + s, 8 * s + 7] = trk[:, s]
    return H, Rrx, Rtot, M, trk


def _start_numpy(init, new, H, Rtot, M, Pcc, P0, Pf, Pa, fixed, just_wls, consider):
    """In place: the first fix of the users ``new`` (WLS covariance or the prior P0)."""
    n = N_STATE
    if init == "wls":
        W = 1.0 / Rtot[new]
        Nm = np.einsum("uki,uk,ukj->uij", H[new], W, H[new])
        Pw = np.linalg.inv(Nm)
        good = np.all(np.isfinite(Pw), axis=(1, 2)) & (np.linalg.eigvalsh(Nm)[:, 0] > 0)
        idx = np.flatnonzero(new)[good]
        Pf[idx] = Pw[good]
        if consider:
            G = Pw[good] @ np.swapaxes(H[idx], 1, 2) * W[good][:, None, :]
            Pa[idx] = 0.0
            Pa[idx, :n, :n] = Pw[good]
            Pa[idx, :n, n:] = G @ M[idx] @ Pcc
            Pa[idx, n:, :n] = np.swapaxes(Pa[idx, :n, n:], 1, 2)
            Pa[idx, n:, n:] = Pcc
        fixed[idx] = True
        just_wls[idx] = True
    else:
        Pf[new] = P0[new]
        if consider:
            Pa[new] = 0.0
            Pa[new, :n, :n] = P0[new]
            Pa[new, n:, n:] = Pcc
        fixed[new] = True


def _update_numpy(upd, H, Rrx, Rtot, M, Pf, Pa, consider):
    """In place: the batch Joseph update (eqs. 15-16) of the users ``upd`` (and, with
    consider SISE, of the augmented actual-error covariance)."""
    n = N_STATE
    S2 = H.shape[1]
    nc = Pa.shape[-1] - n
    Hu, Pu = H[upd], Pf[upd]
    R = Rtot[upd][:, :, None] * np.eye(S2)
    K = kalman_gain(Pu, Hu, R)  # eq. 15
    Pf[upd] = joseph_update(Pu, Hu, R, K)  # eq. 16
    if consider:
        A = np.eye(n) - K @ Hu
        Aa = np.zeros((Hu.shape[0], n + nc, n + nc))
        Aa[:, :n, :n] = A
        Aa[:, :n, n:] = K @ M[upd]
        Aa[:, n:, n:] = np.eye(nc)
        Ka = np.zeros((Hu.shape[0], n + nc, S2))
        Ka[:, :n] = K
        Rr = Rrx[upd][:, :, None] * np.eye(S2)
        Pa[upd] = Aa @ Pa[upd] @ np.swapaxes(Aa, 1, 2) + Ka @ Rr @ np.swapaxes(Ka, 1, 2)


@dataclass
class EkfEstimate:
    """Output of :func:`ekf_estimate` for B runs over T epochs.

    x (B, T, 8) estimates, P_diag (B, T, 8) filter variances, nees (B, T) against x_true,
    nis (B, T) normalised innovation squared (NaN without update), nis_dof (B, T) number of
    scalar measurements, updated (B, T) bool.
    """

    x: np.ndarray
    P_diag: np.ndarray
    nees: np.ndarray
    nis: np.ndarray
    nis_dof: np.ndarray
    updated: np.ndarray


def ekf_estimate(dt_s, sat_pos, sat_vel, z_pr, z_rr, var_pr_m2, var_rr_m2s2, u_ctrl, Qd, k0,
                 x0, P0, x_true, *, update_at_k0: bool = True, min_sats: int = 4) -> EkfEstimate:
    """State-estimate EKF on measurements (batch of B runs, compiled).

    sat_pos, sat_vel: (B, T, S, 3) ephemeris the receiver uses; z_pr, z_rr: (B, T, S), NaN
    where not tracked; var_*: (B, T, S) the filter's measurement variances; u_ctrl (T, 8)
    known prediction input (x- = F x + u_k); Qd (8, 8) symmetric (:func:`process_noise`); k0 start
    epoch; x0 (B, 8), P0 (8, 8) or (B, 8, 8) at k0 (updated with epoch k0 data if ``update_at_k0``,
    i.e. a prior; not for a WLS initialisation); x_true (B, T, 8) for NEES.
    """
    f = _ro
    z_pr = f(z_pr)
    B, T, S = z_pr.shape
    sat_pos = f(np.broadcast_to(sat_pos, (B, T, S, 3)))
    sat_vel = f(np.broadcast_to(sat_vel, (B, T, S, 3)))
    z_rr = f(np.broadcast_to(z_rr, (B, T, S)))
    var_pr = f(np.broadcast_to(var_pr_m2, (B, T, S)))
    var_rr = f(np.broadcast_to(var_rr_m2s2, (B, T, S)))
    u_ctrl = f(np.broadcast_to(u_ctrl, (T, 8)))
    qd = f(_check_qd(Qd))
    x0 = f(np.broadcast_to(x0, (B, 8)))
    P0 = f(np.broadcast_to(P0, (B, 8, 8)))
    x_true = f(np.broadcast_to(x_true, (B, T, 8)))
    out_x = np.empty((B, T, 8))
    out_Pd = np.empty((B, T, 8))
    nees = np.empty((B, T))
    nis = np.empty((B, T))
    dof = np.empty((B, T), dtype=np.int64)
    upd = np.empty((B, T), dtype=np.bool_)
    ekf_state_kernel(float(dt_s), sat_pos, sat_vel, z_pr, z_rr, var_pr, var_rr, u_ctrl, qd,
                     int(k0), x0, P0, bool(update_at_k0), int(min_sats), x_true, out_x,
                     out_Pd, nees, nis, dof, upd)
    return EkfEstimate(x=out_x, P_diag=out_Pd, nees=nees, nis=nis, nis_dof=dof, updated=upd)
