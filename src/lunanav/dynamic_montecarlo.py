"""Monte Carlo of the dynamic filter: the actual EKF (`lunanav.od.ekf_od`) of a scenario's
user in orbit on simulated measurements of every source it uses, with NEES/NIS consistency.

The scenario-level dynamic filter (`lunanav.dynamic_nav`) is a covariance analysis linearised
about the user's track. This runs the estimator itself, N times (seeded), for one user:

Truth. Orbit: the scenario track plus a deviation d_k = Phi_k d_k-1 + w_k, w_k ~ N(0,
Q_snc(dt)) (the filter's own SNC level sigma_a), d_0 = 0, Phi_k the step transitions of the
filter force model about the track (`od.step_transitions`): first order in d, whose size is
set by sigma_a (metres at most here against a 1 800 km orbit). Parameters (receiver and
spacecraft clocks, station and range biases): p_0 ~ N(0, prior), p_k = F_p p_k-1 + w_p,
w_p ~ N(0, Q_p), each source's own parameter model (a constant bias stays constant).

Measurements. z_k = h(x_true_k) + v_k, v_k ~ N(0, R_k): each source's own non-linear model
evaluated on the truth, with its own noise covariance (the visibility and light-time set-ups
of the sources were made about the track).

Filter. `od.ekf_od` from x_hat_0 = x_true_0 + N(0, P0) for the orbit and 0 for the parameters
(an error of -p_0): the filter force model, its own estimate and STM propagated numerically at
every step, the scenario's sigma_a, consider parameters and ``consider_gain``. With
``batch_s`` > 0 (ground-OD practice: an EKF started from a km-level a priori on sparse Earth
tracking linearises about a poor estimate and diverges), each run first fits the epochs t_k
<= t_0 + batch_s by iterated batch least squares from that a priori (`od.batch_least_squares`,
no process noise), maps the fit to the last of them with the SNC (`od.map_covariance`), and
starts the EKF there; the statistics then begin after the batch arc.

Consistency, on the epochs from the first update: the run average of the orbit NEES (6 dof)
with the filter's own (formal) covariance and with the actual one (consider terms included:
what the scenario reports), of the position NEES (3 dof, actual), and of the NIS (m_k dof,
S = H P^- H^T + R), each against the two-sided chi-square bounds of
`lunanav.montecarlo.chi2_bounds`. The 6-D NEES is the strictest test: an orbit's energy
(period) is determined far better than the other directions (7 um/s against metres), so the
second-order error of an EKF linearised about an estimate that is still tens of metres off
(a 1 km a priori, or unestimated range biases) shows there first (docs/validation.md). RMS errors in local axes
against the sigma the scenario reports (`od.covariance_along_truth` on the same inputs).
A crosslinked pair (a joint 12-state filter) has no single-spacecraft EKF here: not run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import od
from .ekf import LOCAL_NAMES, local_variances
from .montecarlo import chi2_bounds, local_squared_errors

__all__ = ["DynamicMonteCarloResult", "run_dynamic_monte_carlo"]

NEES_DOF = 6  # orbit position and velocity


@dataclass
class DynamicMonteCarloResult:
    """N runs on T epochs; statistics on epochs >= k0 (the first update).

    error (N, T, 8): x_hat - x_true as [r, v, clock, drift] (clock columns NaN without a
    clock state); nees / nees_formal (orbit, 6 dof) / nees_pos (position, 3 dof, actual P) /
    nis (N, T) and their run averages; nees_bounds, nees_pos_bounds (2,);
    nis_dof (T,), nis_bounds (T, 2); *_fraction_inside: share of epochs whose run average is
    inside its bounds; rms / sigma: ``ekf.LOCAL_NAMES`` -> (T,) RMS error over the runs and the
    reported 1-sigma; rms_ratio: name -> sqrt(sum rms^2 / sum sigma^2) over the epochs."""

    t_s: np.ndarray
    k0: int
    error: np.ndarray
    nees: np.ndarray
    nees_mean: np.ndarray
    nees_formal: np.ndarray
    nees_formal_mean: np.ndarray
    nees_bounds: tuple
    nees_fraction_inside: float
    nees_formal_fraction_inside: float
    nees_pos: np.ndarray
    nees_pos_mean: np.ndarray
    nees_pos_bounds: tuple
    nees_pos_fraction_inside: float
    nis: np.ndarray
    nis_dof: np.ndarray
    nis_mean: np.ndarray
    nis_bounds: np.ndarray
    nis_fraction_inside: float
    rms: dict
    sigma: dict
    rms_ratio: dict
    clock_source: str


class _Simulated(od.MeasurementModel):
    """A measurement model whose observations are its own predictions on a truth trajectory
    (pos, vel (K, 3), parameters p (K, n_p)) plus noise drawn from its covariance R_k."""

    def __init__(self, inner: od.MeasurementModel, pos_m, vel_mps, p, rng):
        self.inner, self.pos, self.vel, self.p, self.rng = inner, pos_m, vel_mps, p, rng
        self.t_s, self.n_params, self.param_names = inner.t_s, inner.n_params, inner.param_names
        self._z: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, k, pos_m, vel_mps, p):
        return self.inner(k, pos_m, vel_mps, p)

    def observed(self, k):
        if k not in self._z:  # drawn once per epoch: a batch iterates over the same data
            h = self.inner(k, self.pos[k], self.vel[k], self.p[k])[0]  # h(x_true)
            R = self.inner.observed(k)[1]
            noise = _sqrt_psd(R) @ self.rng.standard_normal(h.size) if h.size else h
            self._z[k] = (h + noise, R)
        return self._z[k]

    def param_transition(self, dt_s):
        return self.inner.param_transition(dt_s)


def _sqrt_psd(Q) -> np.ndarray:
    """L with L L^T = Q for a symmetric positive semi-definite Q (zero rows allowed)."""
    w, V = np.linalg.eigh(0.5 * (Q + Q.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


def _nees(err, P) -> np.ndarray:
    """err^T P^-1 err over leading axes; NaN where P is not positive definite."""
    out = np.full(err.shape[:-1], np.nan)
    ok = np.all(np.isfinite(P), axis=(-2, -1))
    ok[ok] = np.linalg.det(P[ok]) > 0
    if ok.any():
        out[..., ok] = np.einsum("...i,...i->...", err[..., ok, :],
                                 np.linalg.solve(P[ok], err[..., ok, :, None])[..., 0])
    return out


def _fraction_inside(mean, lo, hi) -> float:
    ok = np.isfinite(mean) & np.isfinite(lo) & np.isfinite(hi)
    return float(np.mean((mean[ok] >= lo[ok]) & (mean[ok] <= hi[ok]))) if ok.any() else np.nan


def run_dynamic_monte_carlo(gf, truth_pos_m, truth_vel_mps, axes, *, sigma_a_mps2: float,
                            consider_gain: str = "ignore", n_runs: int = 20, seed: int = 0,
                            confidence: float = 0.95, batch_s: float = 0.0,
                            progress: bool = False) -> DynamicMonteCarloResult:
    """Seeded Monte Carlo of one user's dynamic filter (module docstring).

    gf: the user's `dynamic_nav.GroupFilter` (one spacecraft); truth_pos_m, truth_vel_mps
    (T, 3) its track on the filter grid (MOON_ICRF); axes (T, 3, 3) its local axes; batch_s:
    length of the batch arc that starts each run's EKF (0: the EKF starts from the prior)."""
    if len(gf.group) != 1:
        raise ValueError("run_dynamic_monte_carlo: one spacecraft per filter (a crosslinked "
                         "pair is a joint filter)")
    if not gf.links:
        raise ValueError("run_dynamic_monte_carlo: no measurement source reaches this user")
    rng = np.random.default_rng(seed)
    model = od.Stacked([lk.model for lk in gf.links])
    dyn = gf.dynamics[0]
    t = np.asarray(model.t_s, dtype=float)
    T, N, n_p = t.size, int(n_runs), model.n_params
    n = 6 + n_p
    pos_ref = np.asarray(truth_pos_m, dtype=float)
    vel_ref = np.asarray(truth_vel_mps, dtype=float)
    phi = od.step_transitions(dyn, t, pos_ref, vel_ref)

    # truth: orbit deviation through the STM with the SNC noise, parameters through F_p, Q_p
    d = np.zeros((N, T, 6))
    p = np.zeros((N, T, n_p))
    sig_p0 = np.sqrt(np.diag(gf.P0)[6:])
    p[:, 0] = rng.standard_normal((N, n_p)) * sig_p0
    for k in range(1, T):
        dt = float(t[k] - t[k - 1])
        Fp, Qp = model.param_transition(dt)
        d[:, k] = (d[:, k - 1] @ phi[k].T
                   + rng.standard_normal((N, 6)) @ _sqrt_psd(od.snc_process_noise(dt, sigma_a_mps2)).T)
        p[:, k] = p[:, k - 1] @ Fp.T + rng.standard_normal((N, n_p)) @ _sqrt_psd(Qp).T
    pos_true = pos_ref[None] + d[..., :3]
    vel_true = vel_ref[None] + d[..., 3:]

    # the EKF, run by run (after a batch fit of the first batch_s with batch_s > 0)
    kb = int(np.searchsorted(t, t[0] + batch_s, side="right")) - 1 if batch_s > 0 else -1
    if kb >= T - 1:
        raise ValueError(f"run_dynamic_monte_carlo: batch_s = {batch_s:g} s leaves no epoch "
                         "for the filter")
    L0 = _sqrt_psd(gf.P0[:6, :6])
    xhat = np.full((N, T, n), np.nan)
    P = np.full((N, T, n, n), np.nan)
    P_orbit_formal = np.full((N, T, 6, 6), np.nan)
    nis = np.full((N, T), np.nan)
    n_meas = np.zeros(T, dtype=int)
    runs = range(N)
    if progress:
        from tqdm import tqdm

        runs = tqdm(runs, desc="dynamic Monte Carlo", unit="run", leave=False)
    for i in runs:
        x0 = np.r_[pos_true[i, 0], vel_true[i, 0]] + L0 @ rng.standard_normal(6)
        sim = _Simulated(model, pos_true[i], vel_true[i], p[i], rng)
        p0, P_start, t_start = np.zeros(n_p), gf.P0, float(t[0])
        if kb >= 0:
            bat = od.batch_least_squares(od.Window(sim, 0, kb + 1), dyn, x0[:3], x0[3:],
                                         gf.P0, p0, consider=gf.consider)
            t_start = float(t[kb])
            pos_b, vel_b, P_start = od.map_covariance(
                dyn, float(t[0]), bat.x0[:3], bat.x0[3:6], bat.P0, t_start,
                sigma_a_mps2=sigma_a_mps2, n_sub=max(1, int(np.ceil((t_start - t[0]) / 600.0))),
                param_transition=model.param_transition)
            x0 = np.r_[pos_b, vel_b]
            p0 = model.param_transition(t_start - float(t[0]))[0] @ bat.x0[6:]
        arc = od.Window(sim, kb + 1)
        res = od.ekf_od(arc, dyn, x0[:3], x0[3:], P_start, p0, sigma_a_mps2=sigma_a_mps2,
                        consider=gf.consider, consider_gain=consider_gain, t0_s=t_start,
                        snc_step_s=np.inf)
        sl = slice(kb + 1, None)
        xhat[i, sl], P[i, sl], nis[i, sl] = res.x, res.P, res.nis
        P_orbit_formal[i, sl] = res.P_formal[:, :6, :6]
        n_meas[sl] = res.n_meas
    x_true = np.concatenate([pos_true, vel_true, p], axis=-1)
    err = xhat - x_true

    upd = n_meas > 0
    if not upd.any():
        raise ValueError("run_dynamic_monte_carlo: no measurement update on the filter arc")
    k0 = int(np.flatnonzero(upd)[0])  # after the batch arc, if any
    live = np.arange(T) >= k0
    nees = _nees(err[..., :6], P[..., :6, :6])
    nees_f = _nees(err[..., :6], P_orbit_formal)
    lo, hi = chi2_bounds(NEES_DOF, N, confidence)
    nees_p = _nees(err[..., :3], P[..., :3, :3])
    plo, phi_ = chi2_bounds(3, N, confidence)
    nees_p_mean = nees_p.mean(axis=0)
    nees_mean, nees_f_mean = nees.mean(axis=0), nees_f.mean(axis=0)
    lo_t, hi_t = np.full(T, lo), np.full(T, hi)
    nis_mean = np.where(upd, nis.mean(axis=0), np.nan)
    nis_b = np.full((T, 2), np.nan)
    nis_b[upd, 0], nis_b[upd, 1] = chi2_bounds(n_meas[upd], N, confidence)

    # RMS in local axes against the reported sigma (the analysis about the truth)
    cov = od.covariance_along_truth(gf.links, gf.dynamics, pos_ref, vel_ref, gf.P0,
                                    sigma_a_mps2=sigma_a_mps2, consider=gf.consider,
                                    phi=phi[None], consider_gain=consider_gain)
    clk, clock_source = gf.clock_slot(0)
    e8 = np.full((N, T, 8), np.nan)
    e8[..., :6] = err[..., :6]
    P8 = np.full((T, 8, 8), np.nan)
    P8[:, :6, :6] = cov.P[:, :6, :6]
    if clk is not None:
        e8[..., 6:] = err[..., clk:clk + 2]
        P8[:, 6:, 6:] = cov.P[:, clk:clk + 2, clk:clk + 2]
        P8[:, :6, 6:] = cov.P[:, :6, clk:clk + 2]
        P8[:, 6:, :6] = cov.P[:, clk:clk + 2, :6]
    sq = local_squared_errors(np.where(np.isnan(err[..., :1]), np.nan, np.nan_to_num(e8)),
                              axes)
    var = local_variances(np.nan_to_num(P8), axes)
    rms, sigma, ratio = {}, {}, {}
    for q, name in enumerate(LOCAL_NAMES):
        has = clk is not None or q < 6
        rms[name] = np.sqrt(sq[..., q].mean(axis=0)) if has else np.full(T, np.nan)
        sigma[name] = np.where(live, np.sqrt(var[:, q]), np.nan) if has else np.full(T, np.nan)
        ratio[name] = (float(np.sqrt(np.sum(rms[name][live] ** 2) / np.sum(sigma[name][live] ** 2)))
                       if has else np.nan)
    return DynamicMonteCarloResult(
        t_s=t, k0=k0, error=e8, nees=nees, nees_mean=nees_mean, nees_formal=nees_f,
        nees_formal_mean=nees_f_mean, nees_bounds=(lo, hi),
        nees_fraction_inside=_fraction_inside(np.where(live, nees_mean, np.nan), lo_t, hi_t),
        nees_formal_fraction_inside=_fraction_inside(np.where(live, nees_f_mean, np.nan),
                                                     lo_t, hi_t),
        nees_pos=nees_p, nees_pos_mean=nees_p_mean, nees_pos_bounds=(plo, phi_),
        nees_pos_fraction_inside=_fraction_inside(np.where(live, nees_p_mean, np.nan),
                                                  np.full(T, plo), np.full(T, phi_)),
        nis=nis, nis_dof=n_meas, nis_mean=nis_mean, nis_bounds=nis_b,
        nis_fraction_inside=_fraction_inside(nis_mean, nis_b[:, 0], nis_b[:, 1]),
        rms=rms, sigma=sigma, rms_ratio=ratio, clock_source=clock_source)
