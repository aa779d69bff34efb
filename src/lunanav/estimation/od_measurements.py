"""Measurement models of orbit determination (the interface of :mod:`lunanav.estimation.od`) and
the LCNS, range-to-point, stacked, shared-clock and windowed models.

Measurement model interface (:class:`MeasurementModel`): an object over one tracking arc with

    t_s (K,)                                  epochs [s after the dynamics' epoch0]
    n_params, param_names                     parameters it owns
    __call__(k, pos_m, vel_mps, p) -> (h (m,), H_x (m, 6), H_p (m, n_p))   predicted, partials
    observed(k) -> (z (m,), R (m, m))         observations and their covariance at epoch k
    param_transition(dt_s) -> (F_p, Q_p)      parameter dynamics over dt_s

``m`` may be 0 at an epoch (nothing tracked): the filter then only predicts. A
:class:`Link` is a model and the spacecraft it observes (a crosslink observes two).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lunanav.estimation.measurements import design_rows, pseudorange, pseudorange_rate

__all__ = [
    "LcnsMeasurements",
    "Link",
    "MeasurementModel",
    "RangeToPoint",
    "SharedClock",
    "Stacked",
    "Window",
]


class MeasurementModel:
    """Base class of the measurement-model interface (see module docstring)."""

    t_s: np.ndarray
    n_params: int = 0
    param_names: tuple[str, ...] = ()
    # a one-way model's receiver clock as a named power-law clock: |dt| -> (2, 2) Q of
    # (offset m, drift m/s) in place of its random walk (`lunanav.signal.clocks`, eq. 2)
    clock_q = None

    def __call__(self, k, pos_m, vel_mps, p):
        raise NotImplementedError

    def observed(self, k):
        raise NotImplementedError

    def param_transition(self, dt_s):
        """Constant parameters by default: F_p = I, Q_p = 0."""
        return np.eye(self.n_params), np.zeros((self.n_params, self.n_params))


class LcnsMeasurements(MeasurementModel):
    """LCNS one-way pseudorange and pseudorange rate (seed eqs. 1-2, rows of eq. 9).

    t_s (K,); sat_pos_m, sat_vel_mps (K, S, 3); tracked (K, S) bool; sigma_pr_m,
    sigma_rr_mps (K, S) 1-sigma (receiver noise, plus SISE if wanted, as the caller builds it);
    z_pr_m, z_rr_mps (K, S) observations (None: covariance-only use, `observed` returns the
    predicted values of the filter's own state as z, which makes the update a no-op on x).
    Parameters [clock_m, drift_mps] (receiver clock offset and drift, estimated by default),
    random walk as in the kinematic filter (seed eqs. 18-19): F_p = [[1, dt], [0, 1]],
    Q_p = diag(clock_m^2, drift_mps^2) dt^2 with ``clock_noise`` = (clock_m, drift_mps), the
    seed's per-step convention; ``clock_walk = "continuous"`` makes it Q_p = diag(q^2) |dt|
    (densities in m/sqrt(s), m/s/sqrt(s)), independent of the step (for sampled sources).
    """

    n_params = 2
    param_names = ("clock_m", "drift_mps")

    def __init__(self, t_s, sat_pos_m, sat_vel_mps, tracked, sigma_pr_m, sigma_rr_mps,
                 z_pr_m=None, z_rr_mps=None, clock_noise=(100.0, 1.0), use_doppler=True):
        self.t_s = np.asarray(t_s, dtype=float)
        self.sat_pos = np.asarray(sat_pos_m, dtype=float)
        self.sat_vel = np.asarray(sat_vel_mps, dtype=float)
        self.tracked = np.asarray(tracked, dtype=bool)
        self.var_pr = np.asarray(sigma_pr_m, dtype=float) ** 2 * np.ones(self.tracked.shape)
        self.var_rr = np.asarray(sigma_rr_mps, dtype=float) ** 2 * np.ones(self.tracked.shape)
        self.z_pr = None if z_pr_m is None else np.asarray(z_pr_m, dtype=float)
        self.z_rr = None if z_rr_mps is None else np.asarray(z_rr_mps, dtype=float)
        self.clock_noise = np.asarray(clock_noise, dtype=float)
        self.use_doppler = bool(use_doppler)
        self.clock_walk = "per_step"  # the seed's convention (Table 4 values per filter step)
        self._last = {}

    def __call__(self, k, pos_m, vel_mps, p):
        m = self.tracked[k]
        rs, vs = self.sat_pos[k][m], self.sat_vel[k][m]
        H_pr, H_rr = design_rows(rs, vs, pos_m[None, :], vel_mps[None, :])  # (m, 8) each
        h = [pseudorange(rs, pos_m[None, :], p[0])]
        H = [H_pr]
        if self.use_doppler:
            h.append(pseudorange_rate(rs, vs, pos_m[None, :], vel_mps[None, :], p[1]))
            H.append(H_rr)
        h, H = np.concatenate(h), np.concatenate(H)
        self._last[k] = h
        return h, H[:, :6], H[:, 6:8]

    def observed(self, k):
        m = self.tracked[k]
        var = [self.var_pr[k][m]] + ([self.var_rr[k][m]] if self.use_doppler else [])
        R = np.diag(np.concatenate(var))
        if self.z_pr is None:
            return self._last.get(k, np.zeros(R.shape[0])), R
        z = [self.z_pr[k][m]] + ([self.z_rr[k][m]] if self.use_doppler else [])
        return np.concatenate(z), R

    def param_transition(self, dt_s):
        F = np.array([[1.0, dt_s], [0.0, 1.0]])  # dt += dtdot dT
        if self.clock_q is not None:  # named clock: c^2 [[qx T + qy T^3/3, qy T^2/2], [., qy T]]
            return F, self.clock_q(abs(dt_s))
        if self.clock_walk == "continuous":  # density q^2: additive over steps
            return F, np.diag(self.clock_noise**2) * abs(dt_s)
        return F, np.diag(self.clock_noise**2) * dt_s**2  # Gamma Q Gamma^T, Gamma = I dT

    def simulate(self, pos_m, vel_mps, clock_m, drift_mps, rng: np.random.Generator):
        """Noisy observations (K, S) for a true user trajectory (K, 3) and clock (K,)."""
        rs, vs = self.sat_pos, self.sat_vel
        pr = pseudorange(rs, pos_m[:, None, :], np.asarray(clock_m)[:, None])
        rr = pseudorange_rate(rs, vs, pos_m[:, None, :], vel_mps[:, None, :],
                              np.asarray(drift_mps)[:, None])
        self.z_pr = pr + rng.standard_normal(pr.shape) * np.sqrt(self.var_pr)
        self.z_rr = rr + rng.standard_normal(rr.shape) * np.sqrt(self.var_rr)
        return self.z_pr, self.z_rr


class RangeToPoint(MeasurementModel):
    """Range and range rate to known points (ground stations, a relay with a known orbit).

    t_s (K,); point_pos_m, point_vel_mps (K, P, 3) MOON_ICRF; mask (K, P) bool; sigma_range_m,
    sigma_rate_mps 1-sigma (scalars or (K, P)); z_range_m, z_rate_mps (K, P) or None (then
    `simulate` or covariance-only use). ``bias``: one range bias per point as parameters
    (``n_params`` = P), constant; else none. Instantaneous geometry, no light time.

        rho = |r - r_p| + b_p,  rhodot = u^T (v - v_p),  u = (r - r_p) / |r - r_p|
    """

    def __init__(self, t_s, point_pos_m, point_vel_mps, mask, sigma_range_m, sigma_rate_mps,
                 z_range_m=None, z_rate_mps=None, bias=False, use_rate=True):
        self.t_s = np.asarray(t_s, dtype=float)
        self.pp = np.asarray(point_pos_m, dtype=float)
        self.pv = np.asarray(point_vel_mps, dtype=float)
        self.mask = np.asarray(mask, dtype=bool)
        self.var_r = np.asarray(sigma_range_m, dtype=float) ** 2 * np.ones(self.mask.shape)
        self.var_rr = np.asarray(sigma_rate_mps, dtype=float) ** 2 * np.ones(self.mask.shape)
        self.z_r = None if z_range_m is None else np.asarray(z_range_m, dtype=float)
        self.z_rr = None if z_rate_mps is None else np.asarray(z_rate_mps, dtype=float)
        self.bias, self.use_rate = bool(bias), bool(use_rate)
        n_pts = self.mask.shape[1]
        self.n_params = n_pts if self.bias else 0
        self.param_names = tuple(f"range_bias_{j}_m" for j in range(self.n_params))
        self._last = {}

    def predict_all(self, pos_m, vel_mps, p=None):
        """(range (K, P), rate (K, P)) for a trajectory (K, 3): used by `simulate`."""
        dr = pos_m[:, None, :] - self.pp
        rho = np.linalg.norm(dr, axis=-1)
        rate = np.sum(dr * (vel_mps[:, None, :] - self.pv), axis=-1) / rho
        if self.bias and p is not None:
            rho = rho + np.asarray(p)[None, :]
        return rho, rate

    def __call__(self, k, pos_m, vel_mps, p):
        m = self.mask[k]
        idx = np.flatnonzero(m)
        dr = pos_m - self.pp[k][m]
        dv = vel_mps - self.pv[k][m]
        rho = np.linalg.norm(dr, axis=-1)
        u = dr / rho[:, None]
        rate = np.sum(u * dv, axis=-1)
        n = idx.size
        h = [rho + (np.asarray(p)[idx] if self.bias else 0.0)]
        Hx = [np.hstack([u, np.zeros((n, 3))])]  # d rho / d r = u^T
        Hp = [np.zeros((n, self.n_params))]
        if self.bias:
            Hp[0][np.arange(n), idx] = 1.0  # d rho / d b_p
        if self.use_rate:
            h.append(rate)
            dv_perp = dv - rate[:, None] * u  # d rhodot / d r = (dv - (dv.u) u)^T / rho
            Hx.append(np.hstack([dv_perp / rho[:, None], u]))
            Hp.append(np.zeros((n, self.n_params)))
        h = np.concatenate(h)
        self._last[k] = h
        return h, np.concatenate(Hx), np.concatenate(Hp)

    def observed(self, k):
        m = self.mask[k]
        var = [self.var_r[k][m]] + ([self.var_rr[k][m]] if self.use_rate else [])
        R = np.diag(np.concatenate(var))
        if self.z_r is None:
            return self._last.get(k, np.zeros(R.shape[0])), R
        z = [self.z_r[k][m]] + ([self.z_rr[k][m]] if self.use_rate else [])
        return np.concatenate(z), R

    def simulate(self, pos_m, vel_mps, rng: np.random.Generator, bias_m=None):
        rho, rate = self.predict_all(pos_m, vel_mps, bias_m if self.bias else None)
        self.z_r = rho + rng.standard_normal(rho.shape) * np.sqrt(self.var_r)
        self.z_rr = rate + rng.standard_normal(rate.shape) * np.sqrt(self.var_rr)
        return self.z_r, self.z_rr


class Stacked(MeasurementModel):
    """Several measurement models on one epoch grid (e.g. LCNS + a ground station): rows are
    concatenated, parameters are appended in model order (``param_names`` prefixed by index)."""

    def __init__(self, models):
        self.models = list(models)
        self.t_s = np.asarray(self.models[0].t_s, dtype=float)
        for mdl in self.models[1:]:
            if not np.array_equal(np.asarray(mdl.t_s, dtype=float), self.t_s):
                raise ValueError("Stacked: all models must share the same t_s grid")
        sizes = [mdl.n_params for mdl in self.models]
        self._cuts = np.cumsum([0] + sizes)
        self.n_params = int(self._cuts[-1])
        self.param_names = tuple(f"{i}:{nm}" for i, mdl in enumerate(self.models)
                                 for nm in mdl.param_names)

    def _split(self, p):
        return [np.asarray(p)[a:b] for a, b in zip(self._cuts[:-1], self._cuts[1:])]

    def __call__(self, k, pos_m, vel_mps, p):
        hs, Hxs, Hps = [], [], []
        for j, (mdl, pj) in enumerate(zip(self.models, self._split(p))):
            h, Hx, Hp = mdl(k, pos_m, vel_mps, pj)
            full = np.zeros((h.size, self.n_params))
            full[:, self._cuts[j]:self._cuts[j + 1]] = Hp
            hs.append(h)
            Hxs.append(Hx)
            Hps.append(full)
        return np.concatenate(hs), np.concatenate(Hxs), np.concatenate(Hps)

    def observed(self, k):
        from scipy.linalg import block_diag  # lazy: scipy.linalg is ~0.2 s of every start-up

        zs, Rs = zip(*(mdl.observed(k) for mdl in self.models))
        return np.concatenate(zs), block_diag(*Rs)

    def param_transition(self, dt_s):
        F = np.eye(self.n_params)
        Q = np.zeros((self.n_params, self.n_params))
        for j, mdl in enumerate(self.models):
            a, b = self._cuts[j], self._cuts[j + 1]
            F[a:b, a:b], Q[a:b, a:b] = mdl.param_transition(dt_s)
        return F, Q


class SharedClock(Stacked):
    """One-way models of one receiver with one clock (e.g. LCNS and weak GNSS tracked by the
    same receiver), on one grid. Each model's first two parameters are a clock offset and drift
    (m, m/s). The first model's are the receiver's, with its clock model; every other model j
    sees offset_j = offset + isb_j (a constant inter-system bias, estimated) and the same drift:

        p = [offset, drift, extras_0, isb_1, extras_1, ...]   (extras: a model's other parameters)

    ``isb`` names: ``param_names`` ``isb_<j>_m``. clock_noise (offset m/sqrt(s), drift
    m/s/sqrt(s)): the receiver clock as continuous random walks, Q = diag(q^2) |dt|, in place
    of the first model's clock model."""

    def __init__(self, models, clock_noise=None):
        self.models = list(models)
        self.clock_noise = None if clock_noise is None else np.asarray(clock_noise, dtype=float)
        if len(self.models) < 2:
            raise ValueError("SharedClock: two or more one-way models")
        self.t_s = np.asarray(self.models[0].t_s, dtype=float)
        for mdl in self.models:
            if mdl.n_params < 2 or tuple(mdl.param_names[:2]) != ("clock_m", "drift_mps"):
                raise ValueError("SharedClock: every model's first parameters are "
                                 "(clock_m, drift_mps)")
            if not np.array_equal(np.asarray(mdl.t_s, dtype=float), self.t_s):
                raise ValueError("SharedClock: all models must share the same t_s grid")
        # columns of each model's parameters in p: (offset column, drift column, extra columns)
        self._cols, names, c = [], [], 0
        for j, mdl in enumerate(self.models):
            if j == 0:
                cols = [0, 1] + list(range(2, mdl.n_params))
                names += list(mdl.param_names)
                c = mdl.n_params
            else:
                cols = [c, 1] + list(range(c + 1, c + mdl.n_params - 1))
                names += [f"isb_{j}_m"] + [f"{j}:{nm}" for nm in mdl.param_names[2:]]
                c += mdl.n_params - 1
            self._cols.append(np.array(cols))
        self.n_params, self.param_names = c, tuple(names)

    def _own(self, j, p):
        """Model j's parameter vector: [offset (+ isb_j), drift, extras_j]."""
        p = np.asarray(p, dtype=float)
        q = p[self._cols[j]].copy()
        if j:
            q[0] += p[0]  # offset_j = offset + isb_j
        return q

    def __call__(self, k, pos_m, vel_mps, p):
        hs, Hxs, Hps = [], [], []
        for j, mdl in enumerate(self.models):
            h, Hx, Hp = mdl(k, pos_m, vel_mps, self._own(j, p))
            full = np.zeros((h.size, self.n_params))
            full[:, self._cols[j]] += Hp  # d h / d (isb_j or offset, drift, extras)
            if j:
                full[:, 0] += Hp[:, 0]  # d offset_j / d offset = 1
            hs.append(h)
            Hxs.append(Hx)
            Hps.append(full)
        return np.concatenate(hs), np.concatenate(Hxs), np.concatenate(Hps)

    # observed: Stacked's (the models' rows in order, R block diagonal)

    def param_transition(self, dt_s):
        """The receiver clock by the first model's clock model, the biases constant, each
        model's extras by its own model."""
        F, Q = np.eye(self.n_params), np.zeros((self.n_params, self.n_params))
        for j, mdl in enumerate(self.models):
            Fj, Qj = mdl.param_transition(dt_s)
            keep = slice(0, None) if j == 0 else slice(2, None)
            cols = self._cols[j][keep]
            F[np.ix_(cols, cols)], Q[np.ix_(cols, cols)] = Fj[keep, keep], Qj[keep, keep]
        if self.clock_noise is not None:  # b += bdot dt; continuous densities
            F[:2, :2] = [[1.0, dt_s], [0.0, 1.0]]
            Q[:2, :2] = np.diag(self.clock_noise**2) * abs(dt_s)
        if self.clock_q is not None:  # a named power-law clock (MeasurementModel.clock_q)
            F[:2, :2] = [[1.0, dt_s], [0.0, 1.0]]
            Q[:2, :2] = self.clock_q(abs(dt_s))
        return F, Q


class Window(MeasurementModel):
    """Epochs ``start`` .. ``stop - 1`` of a measurement model as a model of its own (e.g. the
    batch arc that starts a filter, and the filter arc after it)."""

    def __init__(self, model: MeasurementModel, start: int = 0, stop: int | None = None):
        self.model, self.start = model, int(start)
        self.t_s = np.asarray(model.t_s)[self.start:stop]
        self.n_params, self.param_names = model.n_params, model.param_names

    def __call__(self, k, pos_m, vel_mps, p):
        return self.model(k + self.start, pos_m, vel_mps, p)

    def observed(self, k):
        return self.model.observed(k + self.start)

    def param_transition(self, dt_s):
        return self.model.param_transition(dt_s)


@dataclass(frozen=True)
class Link:
    """A measurement model and the spacecraft it observes (indices into the truth arrays).

    One spacecraft: ``model(k, pos_m (3,), vel_mps (3,), p)`` -> H_x (m, 6). Several (a
    crosslink between spacecraft i and j): ``model(k, pos_m (2, 3), vel_mps (2, 3), p)`` ->
    H_x (m, 12), the columns of spacecraft i then j."""

    model: MeasurementModel
    spacecraft: tuple[int, ...] = (0,)
