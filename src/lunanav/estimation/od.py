"""Dynamic orbit determination: sequential EKF and batch least squares on the numerical propagator.

State vector, SI, MOON_ICRF:  x = [r (3) m, v (3) m/s, p (n_p)], where p holds the parameters
the measurement model owns (receiver clock offset and drift in metres and m/s for LCNS, a range
bias for a ground station or crosslink, ...). Each parameter is either *estimated* or a
*consider* parameter (its uncertainty enters the covariance, its value is never updated:
Schmidt-Kalman filter in the EKF, consider covariance in the batch).

Measurement models (:mod:`lunanav.estimation.od_measurements`, the
:class:`~lunanav.estimation.od_measurements.MeasurementModel` interface) give the predicted
measurements h, their partials H_x, H_p and the observations z with covariance R at each
epoch; the dynamics (:mod:`lunanav.estimation.od_dynamics`: the numerical propagator and its
STM Phi = dx(t)/dx(t0), state-noise compensation Q_snc) are re-linearised about the current
estimate at every EKF step:

    predict:  x = f(x),  P = F P F^T + Q,   F = blockdiag(Phi, F_p),  Q = blockdiag(Q_snc, Q_p)
    update:   S = H P H^T + R,  K = P H^T S^-1 (rows of consider parameters set to 0),
              x = x + K (z - h),  P = (I - K H) P (I - K H)^T + K R K^T   (Joseph, any K)

The covariance analysis :func:`covariance_along_truth` runs the same equations linearised
about a given truth, without a state estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lunanav.estimation.od_dynamics import (
    QUIET_MPS2,
    Dynamics,
    orbit_transition,
    snc_process_noise,
    step_transitions,
)
from lunanav.estimation.od_measurements import Link, MeasurementModel

__all__ = [
    "BatchResult",
    "CovarianceResult",
    "OdResult",
    "batch_least_squares",
    "covariance_along_truth",
    "ekf_links",
    "ekf_od",
    "pos_3sigma_m",
]


def pos_3sigma_m(P) -> np.ndarray:
    """3-D position 3-sigma [m] = 3 sqrt(trace P_rr), over leading axes."""
    P = np.asarray(P)
    return 3.0 * np.sqrt(np.trace(P[..., :3, :3], axis1=-2, axis2=-1))


# ------------------------------------------------------------------------------- EKF
@dataclass
class OdResult:
    """EKF output on the model's epochs: x (K, n) and P (K, n, n) after each update (the
    actual covariance, consider terms included); n_meas (K,) measurements used; consider
    (n_p,) mask; P_formal the filter's own covariance of the estimated states."""

    t_s: np.ndarray
    x: np.ndarray
    P: np.ndarray
    n_meas: np.ndarray
    consider: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    P_formal: np.ndarray | None = None  # (K, n_e, n_e) estimated states only
    nis: np.ndarray | None = None  # (K,) r^T S^-1 r of the innovation, S from the actual P

    @property
    def pos_3sigma_m(self) -> np.ndarray:
        return pos_3sigma_m(self.P)


def _consider_mask(n_params, consider):
    mask = np.zeros(6 + n_params, dtype=bool)
    if consider is not None:
        mask[6:] = np.broadcast_to(np.asarray(consider, dtype=bool), (n_params,))
    return mask


def _state_layout(links, n_sc: int, consider, who: str):
    """The joint state of ``n_sc`` spacecraft and the links' parameters: (grid t_s, parameter
    cuts, n, n_p, consider mask (n,)); every link on the same grid."""
    t = np.asarray(links[0].model.t_s, dtype=float)
    for lk in links:
        if not np.array_equal(np.asarray(lk.model.t_s, dtype=float), t):
            raise ValueError(f"{who}: all links must share one t_s grid")
    cuts = np.cumsum([6 * n_sc] + [lk.model.n_params for lk in links])
    n = int(cuts[-1])
    n_p = n - 6 * n_sc
    cmask = np.zeros(n, dtype=bool)
    if consider is not None:
        cmask[6 * n_sc:] = np.broadcast_to(np.asarray(consider, dtype=bool), (n_p,))
    return t, cuts, n, n_p, cmask


def ekf_od(model: MeasurementModel, dynamics: Dynamics, pos0_m, vel0_mps, P0, p0=None, *,
           sigma_a_mps2: float = QUIET_MPS2, consider=None, t0_s: float | None = None,
           update_state: bool = True, consider_gain: str = "ignore",
           snc_step_s: float = 600.0) -> OdResult:
    """Sequential EKF over the model's epochs (see module docstring for the equations).

    pos0_m, vel0_mps (3,): a priori state at t0_s (default model.t_s[0]); P0 (n, n) with
    n = 6 + model.n_params; p0 (n_p,) a priori parameters (default 0). consider: bool per
    parameter (True = consider parameter: never updated). consider_gain: "ignore" (default,
    classical consider analysis, as the batch: the gain comes from the filter's formal
    covariance of the estimated states, which ignores the consider parameters; P is the actual
    covariance, carried with the Joseph form for that gain; ``P_formal`` is the filter's own)
    or "schmidt" (Schmidt-Kalman: the gain from the full P with consider rows zeroed, the
    minimum-variance filter that leaves them unchanged: P is smaller than with "ignore").
    update_state False: covariance analysis along the propagated a priori trajectory.
    snc_step_s: steps longer than this take Q through the STM on sub-steps of at most it.
    One spacecraft: :func:`ekf_links` with one :class:`Link`.
    """
    return ekf_links([Link(model)], [dynamics], np.reshape(pos0_m, (1, 3)),
                     np.reshape(vel0_mps, (1, 3)), P0, p0, sigma_a_mps2=sigma_a_mps2,
                     consider=consider, t0_s=t0_s, update_state=update_state,
                     consider_gain=consider_gain, snc_step_s=snc_step_s)


def ekf_links(links, dynamics, pos0_m, vel0_mps, P0, p0=None, *,
              sigma_a_mps2=QUIET_MPS2, consider=None, t0_s: float | None = None,
              update_state: bool = True, consider_gain: str = "ignore",
              snc_step_s: float = 600.0, P0_formal=None) -> OdResult:
    """The EKF of :func:`ekf_od` for one or several spacecraft observed by :class:`Link` s on
    one grid ``links[0].model.t_s`` (e.g. two users and the crosslink between them, each with
    its own sources), every spacecraft propagated from its own estimate with its STM.

    State [r, v per spacecraft, then the links' parameters in link order] (as
    :func:`covariance_along_truth`); dynamics: one `Dynamics` per spacecraft (or one for all);
    pos0_m, vel0_mps (N, 3) a priori; P0 (n, n), n = 6 N + n_p; sigma_a_mps2 scalar or (N,);
    P0_formal: the filter's own a priori of the estimated states where it differs from P0's
    (e.g. a batch start's noise-only covariance, the consider terms left out).
    """
    if consider_gain not in ("ignore", "schmidt"):
        raise ValueError(f"consider_gain must be 'ignore' or 'schmidt', got {consider_gain!r}")
    links = [lk if isinstance(lk, Link) else Link(lk) for lk in links]
    pos0 = np.atleast_2d(np.asarray(pos0_m, dtype=float))
    vel0 = np.atleast_2d(np.asarray(vel0_mps, dtype=float))
    n_sc = pos0.shape[0]
    dyns = list(dynamics) if isinstance(dynamics, (list, tuple)) else [dynamics] * n_sc
    sig_a = np.broadcast_to(np.asarray(sigma_a_mps2, dtype=float), (n_sc,))
    t_grid, cuts, n, n_p, cmask = _state_layout(links, n_sc, consider, "ekf_links")
    x = np.concatenate([np.column_stack([pos0, vel0]).ravel(),
                        np.zeros(n_p) if p0 is None else np.ravel(p0)]).astype(float)
    P = np.array(P0, dtype=float).reshape(n, n)
    t = float(t_grid[0] if t0_s is None else t0_s)
    K_ = t_grid.size
    xs, Ps, nm = np.empty((K_, n)), np.empty((K_, n, n)), np.zeros(K_, dtype=int)
    I = np.eye(n)
    e = ~cmask
    ix = np.ix_(e, e)
    # formal covariance of the estimated states (consider_gain="ignore")
    Pf = (P if P0_formal is None else np.array(P0_formal, dtype=float).reshape(n, n))[ix].copy()
    Pfs = np.empty((K_, e.sum(), e.sum()))
    nis = np.full(K_, np.nan)
    for k, tk in enumerate(t_grid):
        dt = float(tk) - t
        if dt != 0.0:
            F, Q = _predict_links(links, dyns, cuts, sig_a, x, t, tk, snc_step_s)  # x in place
            P = F @ P @ F.T + Q  # P = F P F^T + Q
            Pf = F[ix] @ Pf @ F[ix].T + Q[ix]
            t = float(tk)
        rows = _estimate_rows(links, k, x, n_sc, cuts)
        if rows is not None:
            H, h, z, R = rows
            S = H @ P @ H.T + R  # S = H P H^T + R: the innovation's actual covariance
            r = z - h
            nis[k] = r @ np.linalg.solve(S, r)
            if consider_gain == "schmidt":
                K = np.linalg.solve(S, H @ P).T  # K = P H^T S^-1
                K[cmask] = 0.0  # Schmidt: consider parameters are never updated
            He = H[:, e]
            Sf = He @ Pf @ He.T + R
            Kf = np.linalg.solve(Sf, He @ Pf).T  # formal gain, consider parameters ignored
            Af = np.eye(e.sum()) - Kf @ He
            Pf = Af @ Pf @ Af.T + Kf @ R @ Kf.T
            if consider_gain == "ignore":
                K = np.zeros((n, h.size))
                K[e] = Kf
            if update_state:
                x = x + K @ r
            A = I - K @ H
            P = A @ P @ A.T + K @ R @ K.T  # Joseph form: valid for any gain (formal or Schmidt)
            P = 0.5 * (P + P.T)
            nm[k] = h.size
        xs[k], Ps[k], Pfs[k] = x, P, Pf
    return OdResult(t_grid.copy(), xs, Ps, nm, cmask[6 * n_sc:], Pfs, nis)


def _predict_links(links, dyns, cuts, sig_a, x, t, tk, snc_step_s):
    """(F, Q) from t to tk of every spacecraft's orbit (its own estimate and STM) and the
    links' parameters; x is propagated in place."""
    n = int(cuts[-1])
    dt = float(tk) - t
    F, Q = np.eye(n), np.zeros((n, n))
    for i, dyn in enumerate(dyns):
        o = slice(6 * i, 6 * i + 6)
        if abs(dt) <= snc_step_s:  # short step: Q_snc(dt) directly
            pos, vel, phi = dyn.propagate_with_stm(t, x[o][:3], x[o][3:], [tk])
            pos, vel, phi, Qo = pos[0], vel[0], phi[0], snc_process_noise(dt, sig_a[i])
        else:  # long step: accumulate Q through the STM on sub-steps
            pos, vel, phi, Qo = orbit_transition(dyn, t, x[o][:3], x[o][3:], tk, sig_a[i],
                                                 int(np.ceil(abs(dt) / snc_step_s)))
        x[o] = np.r_[pos, vel]
        F[o, o], Q[o, o] = phi, Qo
    for j, lk in enumerate(links):
        q = slice(cuts[j], cuts[j + 1])
        F[q, q], Q[q, q] = lk.model.param_transition(dt)
        x[q] = F[q, q] @ x[q]
    return F, Q


def _estimate_rows(links, k, x, n_sc, cuts):
    """(H (m, n), h, z (m,), R (m, m)) of every link at epoch k about the estimate x; None
    where nothing is measured."""
    n = int(cuts[-1])
    rows, hs, zs, Rs = [], [], [], []
    for j, lk in enumerate(links):
        sc = lk.spacecraft
        st = x[:6 * n_sc].reshape(n_sc, 6)[list(sc)]
        args = (st[0, :3], st[0, 3:]) if len(sc) == 1 else (st[:, :3], st[:, 3:])
        h, Hx, Hp = lk.model(k, *args, x[cuts[j]:cuts[j + 1]])
        if not h.size:
            continue
        H = np.zeros((h.size, n))
        for a, i in enumerate(sc):
            H[:, 6 * i:6 * i + 6] = Hx[:, 6 * a:6 * a + 6]
        H[:, cuts[j]:cuts[j + 1]] = Hp
        z, R = lk.model.observed(k)
        rows.append(H)
        hs.append(h)
        zs.append(z)
        Rs.append(R)
    if not rows:
        return None
    from scipy.linalg import block_diag  # lazy: scipy.linalg is ~0.2 s of every start-up

    return np.concatenate(rows), np.concatenate(hs), np.concatenate(zs), block_diag(*Rs)


# ------------------------------------------------------------------------------- batch
@dataclass
class BatchResult:
    """Batch estimate at epoch t0_s: x0 (n,), P0 (n, n) (consider terms included),
    P0_noise (the covariance without the consider parameters' uncertainty), iterations,
    rms of the whitened residuals at the last iteration."""

    t0_s: float
    x0: np.ndarray
    P0: np.ndarray
    P0_noise: np.ndarray
    iterations: int
    rms_whitened: float


def batch_least_squares(model: MeasurementModel, dynamics: Dynamics, pos0_m, vel0_mps, P0,
                        p0=None, *, consider=None, t0_s: float | None = None,
                        max_iter: int = 10, tol_m: float = 1e-4) -> BatchResult:
    """Batch least squares for the state at t0 with a priori (x0 given, covariance P0).

    Gauss-Newton: propagate the reference x_ref(t0) with its STM to every epoch, then

        Lambda = P0^-1 + sum H_k^T R_k^-1 H_k,    H_k = [Hx_k Phi(t_k, t0), Hp_k F_p(t_k - t0)]
        N      = P0^-1 (x_apriori - x_ref) + sum H_k^T R_k^-1 (z_k - h_k)
        dx     = Lambda^-1 N (estimated rows only),  x_ref += dx, until |dx_r| < tol_m.

    Consider parameters c (``consider`` mask): P_xx = Lambda_xx^-1, S = -P_xx Lambda_xc,
    P_x,consider = P_xx + S P_cc S^T (P_cc from P0), cross P_xc = S P_cc.
    A parameter with zero a priori variance is known: held at its a priori value, neither
    estimated nor considered. No process noise (a batch over a dynamically clean arc).
    """
    n_p = model.n_params
    n = 6 + n_p
    P0 = np.array(P0, dtype=float).reshape(n, n)
    known = np.zeros(n, dtype=bool)
    known[6:] = np.diag(P0)[6:] == 0.0
    cmask = _consider_mask(n_p, consider) & ~known
    e, c = ~cmask & ~known, cmask
    xa = np.concatenate([np.ravel(pos0_m), np.ravel(vel0_mps),
                         np.zeros(n_p) if p0 is None else np.ravel(p0)]).astype(float)
    t0 = float(model.t_s[0] if t0_s is None else t0_s)
    L0 = np.zeros((n, n))  # a priori information; none on the known parameters
    L0[np.ix_(~known, ~known)] = np.linalg.inv(P0[np.ix_(~known, ~known)])
    x = xa.copy()
    it, rms = 0, np.nan
    for it in range(1, max_iter + 1):
        pos, vel, phi = dynamics.propagate_with_stm(t0, x[:3], x[3:6], model.t_s)
        Lam = L0.copy()
        N = L0 @ (xa - x)
        chi2, nobs = 0.0, 0
        for k, tk in enumerate(model.t_s):
            Fp, _ = model.param_transition(float(tk) - t0)
            h, Hx, Hp = model(k, pos[k], vel[k], Fp @ x[6:])
            if not h.size:
                continue
            z, R = model.observed(k)
            H = np.hstack([Hx @ phi[k], Hp @ Fp])
            W = np.linalg.inv(R)
            dz = z - h
            Lam += H.T @ W @ H  # accumulate H^T W H
            N += H.T @ W @ dz
            chi2 += dz @ W @ dz
            nobs += dz.size
        dx = np.zeros(n)
        dx[e] = np.linalg.solve(Lam[np.ix_(e, e)], N[e] - Lam[np.ix_(e, c)] @ (x[c] - xa[c]))
        x = x + dx
        rms = np.sqrt(chi2 / max(nobs, 1))
        if np.linalg.norm(dx[:3]) < tol_m:
            break
    Pxx = np.linalg.inv(Lam[np.ix_(e, e)])
    P = np.zeros((n, n))
    P[np.ix_(e, e)] = Pxx
    P_noise = P.copy()
    if c.any():
        Pcc = P0[np.ix_(c, c)]
        S = -Pxx @ Lam[np.ix_(e, c)]  # sensitivity dx/dc
        P[np.ix_(e, e)] = Pxx + S @ Pcc @ S.T
        P[np.ix_(e, c)] = S @ Pcc
        P[np.ix_(c, e)] = (S @ Pcc).T
        P[np.ix_(c, c)] = Pcc
        P_noise[np.ix_(c, c)] = Pcc
    return BatchResult(t0, x, P, P_noise, it, float(rms))


# ------------------------------------------------------------------------- covariance analysis
@dataclass
class CovarianceResult:
    """Covariance analysis on the model grid: P (K, n, n) actual (consider terms included),
    P_noise (K, n, n) the same with the consider parameters' uncertainty set to zero, n_meas
    (K,) measurements used. State: 6 per spacecraft (r, v in MOON_ICRF), then the links'
    parameters in link order (``param_names``); ``consider`` (n_p,) mask."""

    t_s: np.ndarray
    P: np.ndarray
    P_noise: np.ndarray
    n_meas: np.ndarray
    n_spacecraft: int
    param_names: tuple[str, ...]
    consider: np.ndarray
    n_meas_link: np.ndarray | None = None  # (K, n_links) measurements per link and epoch

    def orbit(self, i: int = 0) -> np.ndarray:
        """(K, 6, 6) position-velocity covariance of spacecraft i."""
        return self.P[:, 6 * i:6 * i + 6, 6 * i:6 * i + 6]


def covariance_along_truth(links, dynamics, truth_pos_m, truth_vel_mps, P0, *,
                           sigma_a_mps2=QUIET_MPS2, consider=None, phi=None,
                           consider_gain: str = "ignore") -> CovarianceResult:
    """Covariance-only sequential filter (the EKF equations of the module docstring, formal
    gain of the estimated states, Joseph update of the actual covariance) for one or several
    spacecraft observed by a list of :class:`Link` s on one grid ``links[0].model.t_s``.

    dynamics: one `Dynamics` per spacecraft (or one for all); truth_pos_m, truth_vel_mps
    (N, K, 3) or (K, 3) for one spacecraft; P0 (n, n) a priori, n = 6 N + n_p; sigma_a_mps2:
    SNC density per spacecraft (scalar or (N,)); consider: bool per parameter (True =
    consider, never estimated); phi: precomputed step transitions (N, K, 6, 6);
    consider_gain: "ignore" (classical consider analysis: the gain ignores the consider
    parameters, as `ekf_od`) or "schmidt" (Schmidt-Kalman: the gain from the full P with the
    consider rows zeroed; minimum variance among filters that leave them unestimated, so an
    added biased link never makes it worse).
    """
    if consider_gain not in ("ignore", "schmidt"):
        raise ValueError(f"consider_gain must be 'ignore' or 'schmidt', got {consider_gain!r}")
    links = [lk if isinstance(lk, Link) else Link(lk) for lk in links]
    pos = np.asarray(truth_pos_m, dtype=float)
    vel = np.asarray(truth_vel_mps, dtype=float)
    if pos.ndim == 2:
        pos, vel = pos[None], vel[None]
    n_sc = pos.shape[0]
    dyns = list(dynamics) if isinstance(dynamics, (list, tuple)) else [dynamics] * n_sc
    sig_a = np.broadcast_to(np.asarray(sigma_a_mps2, dtype=float), (n_sc,))
    t, cuts, n, _, cmask = _state_layout(links, n_sc, consider, "covariance_along_truth")
    if phi is None:
        phi = np.stack([step_transitions(d, t, pos[i], vel[i]) for i, d in enumerate(dyns)])
    phi = np.asarray(phi)  # (N, K, 6, 6)
    e = ~cmask
    ix = np.ix_(e, e)
    P = np.array(P0, dtype=float).reshape(n, n)
    Pn = P.copy()  # the consider parameters without uncertainty: noise-only covariance
    Pn[cmask, :] = 0.0
    Pn[:, cmask] = 0.0
    Pf = P[ix].copy()
    K_ = t.size
    Ps, Pns, nm = np.empty((K_, n, n)), np.empty((K_, n, n)), np.zeros(K_, dtype=int)
    nml = np.zeros((K_, len(links)), dtype=int)
    p_ref = [np.zeros(lk.model.n_params) for lk in links]
    for k in range(K_):
        if k:
            F, Q = _truth_transition(links, phi[:, k], sig_a, cuts, float(t[k] - t[k - 1]))
            P = F @ P @ F.T + Q  # P = F P F^T + Q
            Pn = F @ Pn @ F.T + Q
            Pf = F[ix] @ Pf @ F[ix].T + Q[ix]
        rows = _truth_rows(links, k, pos, vel, p_ref, cuts, nml)
        if rows is not None:
            H, R = rows
            He = H[:, e]
            Kf = np.linalg.solve(He @ Pf @ He.T + R, He @ Pf).T  # formal gain, consider ignored
            Af = np.eye(int(e.sum())) - Kf @ He
            Pf = Af @ Pf @ Af.T + Kf @ R @ Kf.T
            if consider_gain == "schmidt":
                Kg = np.linalg.solve(H @ P @ H.T + R, H @ P).T  # K = P H^T S^-1
                Kg[cmask] = 0.0  # consider parameters are never updated
            else:
                Kg = np.zeros((n, H.shape[0]))
                Kg[e] = Kf
            A = np.eye(n) - Kg @ H
            P = A @ P @ A.T + Kg @ R @ Kg.T  # Joseph form: valid for the formal gain
            Pn = A @ Pn @ A.T + Kg @ R @ Kg.T
            P, Pn = 0.5 * (P + P.T), 0.5 * (Pn + Pn.T)
            nm[k] = H.shape[0]
        Ps[k], Pns[k] = P, Pn
    names = tuple(f"{j}:{nm_}" for j, lk in enumerate(links) for nm_ in lk.model.param_names)
    return CovarianceResult(t, Ps, Pns, nm, n_sc, names, cmask[6 * n_sc:], nml)


def _truth_transition(links, phi_k, sig_a, cuts, dt):
    """(F, Q) over dt: the spacecraft's step transitions phi_k (N, 6, 6) about the truth with
    Q_snc, the links' parameter models."""
    n = int(cuts[-1])
    F, Q = np.eye(n), np.zeros((n, n))
    for i in range(phi_k.shape[0]):
        s = slice(6 * i, 6 * i + 6)
        F[s, s] = phi_k[i]
        Q[s, s] = snc_process_noise(dt, sig_a[i])
    for j, lk in enumerate(links):
        s = slice(cuts[j], cuts[j + 1])
        F[s, s], Q[s, s] = lk.model.param_transition(dt)
    return F, Q


def _truth_rows(links, k, pos, vel, p_ref, cuts, nml):
    """(H (m, n), R (m, m)) of every link at epoch k about the truth (None where nothing is
    measured); the links' measurement counts into nml[k]."""
    n = int(cuts[-1])
    rows, Rs = [], []
    for j, lk in enumerate(links):
        sc = lk.spacecraft
        args = (pos[sc[0], k], vel[sc[0], k]) if len(sc) == 1 else (pos[list(sc), k],
                                                                    vel[list(sc), k])
        h, Hx, Hp = lk.model(k, *args, p_ref[j])
        if not h.size:
            continue
        nml[k, j] = h.size
        H = np.zeros((h.size, n))
        for a, i in enumerate(sc):
            H[:, 6 * i:6 * i + 6] = Hx[:, 6 * a:6 * a + 6]
        H[:, cuts[j]:cuts[j + 1]] = Hp
        rows.append(H)
        Rs.append(lk.model.observed(k)[1])
    if not rows:
        return None
    from scipy.linalg import block_diag  # lazy, as above

    return np.concatenate(rows), block_diag(*Rs)
