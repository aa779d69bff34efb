"""Monte Carlo of the dynamic filter: the actual EKF (`lunanav.estimation.od.ekf_links`) of a
scenario's users in orbit on simulated measurements of every source they use, with NEES/NIS
consistency.

The scenario-level dynamic filter (`lunanav.scenario.dynamic`) is a covariance analysis linearised
about the user's track. This runs the estimator itself, N times (seeded), for one user:

Truth. Orbit: the scenario track plus a deviation d_k = Phi_k d_k-1 + w_k, w_k ~ N(0,
Q_snc(dt)) (the filter's own SNC level sigma_a), d_0 = 0, Phi_k the step transitions of the
filter force model about the track (`od_dynamics.step_transitions`): first order in d, whose size is
set by sigma_a (metres at most here against a 1 800 km orbit). Parameters (receiver and
spacecraft clocks, station and range biases): p_0 ~ N(0, prior), p_k = F_p p_k-1 + w_p,
w_p ~ N(0, Q_p), each source's own parameter model (a constant bias stays constant).

Measurements. z_k = h(x_true_k) + v_k, v_k ~ N(0, R_k): each source's own non-linear model
evaluated on the truth, with its own noise covariance (the visibility and light-time set-ups
of the sources were made about the track).

Filter. `od.ekf_links` from x_hat_0 = x_true_0 + N(0, P0) for the orbit and 0 for the parameters
(an error of -p_0): the filter force model, its own estimate and STM propagated numerically at
every step, the scenario's sigma_a, consider parameters and ``consider_gain``. With
``batch_s`` > 0 (ground-OD practice: an EKF started from a km-level a priori on sparse Earth
tracking linearises about a poor estimate and diverges), each run first fits the epochs t_k
<= t_0 + batch_s by iterated batch least squares from that a priori (`od.batch_least_squares`,
no process noise), maps the fit to the last of them with the SNC (`od_dynamics.map_covariance`), and
starts the EKF there; the statistics then begin after the batch arc.

Consistency, on the epochs from the first update: the run average of the orbit NEES (6 dof)
with the filter's own covariance (the classical gain's formal one; with the Schmidt gain the
filter's own is the actual one) and with the actual one (consider terms included: what the
scenario reports), of the position NEES (3 dof, actual), and of the NIS (m_k dof,
S = H P^- H^T + R), each against the two-sided chi-square bounds of
`lunanav.estimation.consistency.chi2_bounds`. The 6-D NEES is the strictest test: an orbit's energy
(period) is determined far better than the other directions (7 um/s against metres), so the
second-order error of an EKF linearised about an estimate that is still tens of metres off
(a 1 km a priori, or unestimated range biases) shows there first (docs/validation.md). RMS errors in
local axes against the sigma the scenario reports (`od.covariance_along_truth` on the same inputs).
A crosslinked pair runs as it is analysed: one joint EKF (`od.ekf_links`) of both orbits and every
source of both users, the crosslink simulated between the two truths; one result per spacecraft (its
NEES, RMS and clock), the NIS of the joint filter in both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from lunanav.estimation import od, od_dynamics, od_measurements
from lunanav.estimation.consistency import chi2_bounds, fraction_inside, nees
from lunanav.estimation.ekf import LOCAL_NAMES, local_variances
from lunanav.estimation.montecarlo import local_squared_errors

__all__ = ["DynamicMonteCarloResult", "run_dynamic_monte_carlo"]

NEES_DOF = 6  # orbit position and velocity


@dataclass
class DynamicMonteCarloResult:
    """N runs on T epochs; statistics on the epochs from the first update k0 and settle_s on
    (NaN before them).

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


class _Simulated(od_measurements.MeasurementModel):
    """A measurement model whose observations are its own predictions on a truth trajectory
    (pos, vel (K, 3), or (K, 2, 3) for a link between two spacecraft; parameters p (K, n_p))
    plus noise drawn from its covariance R_k, once per epoch (a batch iterates on them)."""

    def __init__(self, inner: od_measurements.MeasurementModel, pos_m, vel_mps, p, rng):
        self.inner, self.pos, self.vel, self.p, self.rng = inner, pos_m, vel_mps, p, rng
        self.t_s, self.n_params, self.param_names = inner.t_s, inner.n_params, inner.param_names
        self._z: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def __call__(self, k, pos_m, vel_mps, p):
        return self.inner(k, pos_m, vel_mps, p)

    def observed(self, k):
        if k not in self._z:
            h = self.inner(k, self.pos[k], self.vel[k], self.p[k])[0]  # h(x_true)
            R = self.inner.observed(k)[1]
            noise = _sqrt_psd(R) @ self.rng.standard_normal(h.size) if h.size else h
            self._z[k] = (h + noise, R)
        return self._z[k]

    def param_transition(self, dt_s):
        return self.inner.param_transition(dt_s)

    @property
    def simulated(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """{epoch index: (z, R)} drawn so far (the epochs the filter processed)."""
        return self._z


def _sqrt_psd(Q) -> np.ndarray:
    """L with L L^T = Q for a symmetric positive semi-definite Q (zero rows allowed)."""
    w, V = np.linalg.eigh(0.5 * (Q + Q.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


def run_dynamic_monte_carlo(gf, truth_pos_m, truth_vel_mps, axes, *, sigma_a_mps2: float,
                            consider_gain: str = "ignore", n_runs: int = 20, seed: int = 0,
                            confidence: float = 0.95, batch_s: float = 0.0,
                            settle_s: float = 0.0, progress: bool = False,
                            first_run: list | None = None) -> list[DynamicMonteCarloResult]:
    """Seeded Monte Carlo of one dynamic filter (module docstring): one result per spacecraft.

    gf: a `dynamic_nav.GroupFilter` (one user, or a crosslinked pair estimated jointly);
    truth_pos_m, truth_vel_mps (S, T, 3) (or (T, 3) for one) the tracks on the filter grid
    (MOON_ICRF); axes (S, T, 3, 3) (or (T, 3, 3)) their local axes; batch_s: length of the
    batch arc that starts each run's EKF (0: the EKF starts from the prior; one spacecraft);
    settle_s: the statistics leave out the first settle_s of the grid (convergence), as the
    scenario's summary does; they start at the first update after it. `first_run` (a list)
    receives the first run's simulated links (`od_measurements.Link` of models whose
    ``simulated`` is {epoch index: (z, R)} of the epochs the filter processed; ``inner`` the
    source's model: the TDM export)."""
    if not gf.links:
        raise ValueError("run_dynamic_monte_carlo: no measurement source reaches this filter")
    pos_ref = np.asarray(truth_pos_m, dtype=float).reshape(-1, *np.shape(truth_pos_m)[-2:])
    vel_ref = np.asarray(truth_vel_mps, dtype=float).reshape(pos_ref.shape)
    axes = np.asarray(axes, dtype=float).reshape(pos_ref.shape[:2] + (3, 3))
    n_sc = pos_ref.shape[0]
    if batch_s > 0 and n_sc > 1:
        raise ValueError("run_dynamic_monte_carlo: the batch start fits one spacecraft")
    rng = np.random.default_rng(seed)
    links, dyns = gf.links, gf.dynamics
    t = np.asarray(links[0].model.t_s, dtype=float)
    T, N = t.size, int(n_runs)
    cuts = np.cumsum([6 * n_sc] + [lk.model.n_params for lk in links])
    n = int(cuts[-1])
    n_p = n - 6 * n_sc
    phi = np.stack([od_dynamics.step_transitions(dyns[i], t, pos_ref[i], vel_ref[i])
                    for i in range(n_sc)])
    param_transition = _parameter_model(links, cuts, n_sc)
    pos_true, vel_true, p = _truth(rng, gf, t, phi, pos_ref, vel_ref, sigma_a_mps2, N, n_p,
                                   param_transition)

    # the filter, run by run (after a batch fit of the first batch_s with batch_s > 0)
    tol = 1e-3 * float(np.median(np.diff(t))) if T > 1 else 0.0  # the TDB grid's jitter
    kb = _batch_arc_end(t, batch_s, tol, links, pos_ref, vel_ref, n_p)
    xhat, P_orbit, P_formal_orbit, nis, n_meas = _run_filters(
        rng, gf, t, kb, cuts, pos_true, vel_true, p, sigma_a_mps2, consider_gain,
        param_transition, progress, first_run)

    upd = n_meas > 0
    if not upd.any():
        raise ValueError("run_dynamic_monte_carlo: no measurement update on the filter arc")
    k0 = int(np.flatnonzero(upd)[0])  # after the batch arc, if any
    live = (np.arange(T) >= k0) & (t - t[0] >= settle_s - tol)  # the statistics' epochs
    if not (upd & live).any():
        raise ValueError(f"run_dynamic_monte_carlo: no measurement update after settle_s = "
                         f"{settle_s:g} s")
    nis_mean = np.where(upd & live, nis.mean(axis=0), np.nan)
    nis_b = np.full((T, 2), np.nan)
    nis_b[upd, 0], nis_b[upd, 1] = chi2_bounds(n_meas[upd], N, confidence)
    cov = od.covariance_along_truth(links, dyns, pos_ref, vel_ref, gf.P0,
                                    sigma_a_mps2=sigma_a_mps2, consider=gf.consider, phi=phi,
                                    consider_gain=consider_gain)
    common = {"t_s": t, "k0": k0, "nis": nis, "nis_dof": n_meas, "nis_mean": nis_mean,
              "nis_bounds": nis_b,
              "nis_fraction_inside": fraction_inside(nis_mean, nis_b[:, 0], nis_b[:, 1],
                                                     upd & live)}
    return [_spacecraft_result(gf, a, xhat, pos_true, vel_true, p, P_orbit, P_formal_orbit,
                               cov, axes[a], live, consider_gain, confidence, common)
            for a in range(n_sc)]


def _parameter_model(links, cuts, n_sc):
    """dt -> (F_p, Q_p): the links' parameter models, block diagonal."""
    n_p = int(cuts[-1]) - 6 * n_sc

    def param_transition(dt):
        F, Q = np.eye(n_p), np.zeros((n_p, n_p))
        for j, lk in enumerate(links):
            q = slice(cuts[j] - 6 * n_sc, cuts[j + 1] - 6 * n_sc)
            F[q, q], Q[q, q] = lk.model.param_transition(dt)
        return F, Q

    return param_transition


def _truth(rng, gf, t, phi, pos_ref, vel_ref, sigma_a_mps2, N, n_p, param_transition):
    """(pos_true, vel_true (N, S, T, 3), p (N, T, n_p)): orbit deviations through the STM with
    the SNC noise, parameters through F_p, Q_p from a draw of their prior."""
    n_sc, T = pos_ref.shape[:2]
    d = np.zeros((N, n_sc, T, 6))
    p = np.zeros((N, T, n_p))
    p[:, 0] = rng.standard_normal((N, n_p)) * np.sqrt(np.diag(gf.P0)[6 * n_sc:])
    for k in range(1, T):
        dt = float(t[k] - t[k - 1])
        Lq = _sqrt_psd(od_dynamics.snc_process_noise(dt, sigma_a_mps2))
        for i in range(n_sc):
            d[:, i, k] = d[:, i, k - 1] @ phi[i, k].T + rng.standard_normal((N, 6)) @ Lq.T
        Fp, Qp = param_transition(dt)
        p[:, k] = p[:, k - 1] @ Fp.T + rng.standard_normal((N, n_p)) @ _sqrt_psd(Qp).T
    return pos_ref[None] + d[..., :3], vel_ref[None] + d[..., 3:], p


def _batch_arc_end(t, batch_s, tol, links, pos_ref, vel_ref, n_p) -> int:
    """Last epoch of the batch arc (-1: none), checked to hold a measurement and to leave
    epochs for the filter."""
    T = t.size
    kb = int(np.searchsorted(t, t[0] + batch_s + tol, side="right")) - 1 if batch_s > 0 else -1
    if kb >= T - 1:
        raise ValueError(f"run_dynamic_monte_carlo: batch_s = {batch_s:g} s leaves no epoch "
                         "for the filter")
    if kb >= 0:  # the measurement sets are the truth's in every run: check them once
        batch_arc = od_measurements.Stacked([lk.model for lk in links])
        if not any(batch_arc(k, pos_ref[0, k], vel_ref[0, k], np.zeros(n_p))[0].size
                   for k in range(kb + 1)):
            raise ValueError(f"run_dynamic_monte_carlo: no measurement in the batch arc "
                             f"(batch_s = {batch_s:g} s)")
    return kb


def _run_filters(rng, gf, t, kb, cuts, pos_true, vel_true, p, sigma_a_mps2, consider_gain,
                 param_transition, progress, keep=None):
    """Every run's filter on its own simulated measurements: (x_hat (N, T, n), P_orbit and
    P_formal_orbit (N, T, S, 6, 6), NIS (N, T), measurements per epoch (T,))."""
    links = gf.links
    N, n_sc, T = pos_true.shape[:3]
    n = int(cuts[-1])
    n_p = n - 6 * n_sc
    L0 = [_sqrt_psd(gf.P0[6 * i:6 * i + 6, 6 * i:6 * i + 6]) for i in range(n_sc)]
    xhat = np.full((N, T, n), np.nan)
    P_orbit = np.full((N, T, n_sc, 6, 6), np.nan)  # per spacecraft: what the statistics use
    P_formal_orbit = np.full((N, T, n_sc, 6, 6), np.nan)
    nis = np.full((N, T), np.nan)
    n_meas = np.zeros(T, dtype=int)
    runs = range(N)
    if progress:
        runs = tqdm(runs, desc="dynamic Monte Carlo", unit="run", leave=False)
    for i in runs:
        x0 = np.stack([np.r_[pos_true[i, a, 0], vel_true[i, a, 0]] + L0[a] @ rng.standard_normal(6)
                       for a in range(n_sc)])
        sims = []
        for j, lk in enumerate(links):
            sc = list(lk.spacecraft)
            tp = pos_true[i, sc[0]] if len(sc) == 1 else np.swapaxes(pos_true[i, sc], 0, 1)
            tv = vel_true[i, sc[0]] if len(sc) == 1 else np.swapaxes(vel_true[i, sc], 0, 1)
            sims.append(od_measurements.Link(_Simulated(lk.model, tp, tv,
                                           p[i][:, cuts[j] - 6 * n_sc:cuts[j + 1] - 6 * n_sc],
                                           rng), lk.spacecraft))
        res = _filter_run(gf, sims, t, kb, x0, n_p, sigma_a_mps2, consider_gain,
                          param_transition)
        sl = slice(kb + 1, None)
        xhat[i, sl], nis[i, sl] = res.x, res.nis
        for a in range(n_sc):  # the orbits are estimated: their rows lead the formal P
            o = slice(6 * a, 6 * a + 6)
            P_orbit[i, sl, a] = res.P[:, o, o]
            P_formal_orbit[i, sl, a] = res.P_formal[:, o, o]
        n_meas[sl] = res.n_meas
        if i == 0 and keep is not None:  # only read afterwards: no extra random draws
            keep.extend(sims)
    return xhat, P_orbit, P_formal_orbit, nis, n_meas


def _filter_run(gf, sims, t, kb, x0, n_p, sigma_a_mps2, consider_gain, param_transition):
    """One run's EKF on the simulated links (after the batch fit of epochs 0..kb, kb >= 0)."""
    dyns = gf.dynamics
    p0, P_start, P_formal_start, t_start = np.zeros(n_p), gf.P0, None, float(t[0])
    if kb >= 0:
        model = od_measurements.Stacked([lk.model for lk in sims])
        bat = od.batch_least_squares(od_measurements.Window(model, 0, kb + 1), dyns[0], x0[0, :3],
                                     x0[0, 3:], gf.P0, p0, consider=gf.consider)
        t_start = float(t[kb])
        kw = {"sigma_a_mps2": sigma_a_mps2, "param_transition": param_transition,
              "n_sub": max(1, int(np.ceil((t_start - t[0]) / 600.0)))}
        pos_b, vel_b, P_start = od_dynamics.map_covariance(dyns[0], float(t[0]), bat.x0[:3],
                                                  bat.x0[3:6], bat.P0, t_start, **kw)
        P_formal_start = od_dynamics.map_covariance(dyns[0], float(t[0]), bat.x0[:3], bat.x0[3:6],
                                           bat.P0_noise, t_start, **kw)[2]
        x0 = np.r_[pos_b, vel_b][None]
        p0 = param_transition(t_start - float(t[0]))[0] @ bat.x0[6:]
    filter_links = [od_measurements.Link(od_measurements.Window(lk.model, kb + 1), lk.spacecraft)
                    for lk in sims]
    return od.ekf_links(filter_links,
                        dyns, x0[:, :3], x0[:, 3:], P_start, p0, sigma_a_mps2=sigma_a_mps2,
                        consider=gf.consider, consider_gain=consider_gain, t0_s=t_start,
                        snc_step_s=np.inf, P0_formal=P_formal_start)


def _spacecraft_result(gf, a, xhat, pos_true, vel_true, p, P_orbit, P_formal_orbit, cov, axes,
                       live, consider_gain, confidence, common) -> DynamicMonteCarloResult:
    """Spacecraft a's NEES (orbit, formal, position), RMS against the reported sigma, clock."""
    N, T = xhat.shape[:2]
    n_sc = pos_true.shape[1]
    lo, hi = chi2_bounds(NEES_DOF, N, confidence)
    plo, phi_ = chi2_bounds(3, N, confidence)
    o = slice(6 * a, 6 * a + 6)
    err = xhat[..., o] - np.concatenate([pos_true[:, a], vel_true[:, a]], axis=-1)
    nees_a = nees(err, P_orbit[:, :, a])
    # the filter's own covariance: the formal one of the classical ("ignore") gain; a
    # Schmidt-Kalman filter carries the consider terms itself, its own is P
    nees_f = nees_a if consider_gain == "schmidt" else nees(err, P_formal_orbit[:, :, a])
    nees_p = nees(err[..., :3], P_orbit[:, :, a, :3, :3])
    clk, clock_source = gf.clock_slot(a)
    e8 = np.zeros((N, T, 8))
    e8[..., :6] = err
    P8 = np.zeros((T, 8, 8))
    P8[:, :6, :6] = cov.P[:, o, o]
    if clk is not None:
        c = slice(clk, clk + 2)
        e8[..., 6:] = xhat[..., c] - p[..., clk - 6 * n_sc:clk - 6 * n_sc + 2]  # true clock
        P8[:, 6:, 6:] = cov.P[:, c, c]
        P8[:, :6, 6:], P8[:, 6:, :6] = cov.P[:, o, c], cov.P[:, c, o]
    sq = local_squared_errors(e8, axes)  # NaN before the filter arc
    var = local_variances(P8, axes)
    rms, sigma, ratio = {}, {}, {}
    for q, name in enumerate(LOCAL_NAMES):
        if q >= 6 and clk is None:
            rms[name] = sigma[name] = np.full(T, np.nan)
            ratio[name] = np.nan
            continue
        rms[name] = np.where(live, np.sqrt(sq[..., q].mean(axis=0)), np.nan)
        sigma[name] = np.where(live, np.sqrt(var[:, q]), np.nan)
        ratio[name] = float(np.sqrt(np.sum(rms[name][live] ** 2)
                                    / np.sum(sigma[name][live] ** 2)))
    e8[..., 6:] = e8[..., 6:] if clk is not None else np.nan
    means = [np.where(live, v.mean(axis=0), np.nan) for v in (nees_a, nees_f, nees_p)]
    return DynamicMonteCarloResult(
        error=e8, nees=nees_a, nees_mean=means[0], nees_formal=nees_f,
        nees_formal_mean=means[1], nees_bounds=(lo, hi),
        nees_fraction_inside=fraction_inside(means[0], lo, hi, live),
        nees_formal_fraction_inside=fraction_inside(means[1], lo, hi, live),
        nees_pos=nees_p, nees_pos_mean=means[2], nees_pos_bounds=(plo, phi_),
        nees_pos_fraction_inside=fraction_inside(means[2], plo, phi_, live),
        rms=rms, sigma=sigma, rms_ratio=ratio, clock_source=clock_source, **common)
