"""One-way forward link (uplink) from Earth stations to a lunar spacecraft: one-way range and
range rate measured against the spacecraft clock, as a
`lunanav.estimation.od_measurements.MeasurementModel`.

The model epochs ``t_s`` are the spacecraft receive epochs t_r (TDB, s after ``epoch0``). For
each station the transmit epoch t_t = t_r - tau is solved once on the reference trajectory.
Unlike two-way tracking (`lunanav.estimation.links.ground.GroundTracking`, where the frame motion
over the light time cancels to first order between the up and down legs), a one-way leg must be
solved in an inertial frame: MOON_ICRF is Moon-centred, and the Moon moves ~30 km/s about the SSB,
i.e. up to ~40 km over the ~1.3 s light time. The leg is therefore solved in the frame parallel to
MOON_ICRF and Moon-centred *at t_r* (BCRS coordinates shifted by the Moon at t_r, as
`lunanav.geometry.groundstations.two_way`), with the Moon's barycentric velocity v_M and
acceleration a_M (`moon_barycentric_motion`, at t_r):

    x'_st = x_st(t_t) - v_M tau + a_M tau^2 / 2,    v'_st = v_st(t_t) + v_M - a_M tau
    c tau = |r(t_r) - x'_st|                              (fixed point, to 1e-13 s)

x_st, v_st from `lunanav.geometry.groundstations.station_states` (MOON_ICRF) at t_t. Then, with
``d = r - x'_st``, ``rho_g = |d|``, ``u = d / rho_g``, the spacecraft's BCRS velocity
``v' = v + v_M`` and ``D = 1 - u . v'_st / c``:

    range       rho    = rho_g + b                      b = c dt_sc, spacecraft clock offset, m
    range rate  rhodot = u . (v' - v'_st) / D + bdot    bdot = c d(dt_sc)/dt, clock drift, m/s

``rhodot`` is d rho_g / d t_r exactly (differentiate c (t_r - t_t) = |r(t_r) - x'_st(t_t)|:
dt_t/dt_r = (c - u.v') / (c - u.v'_st)); the 1/D factor is ~1e-4 of the relative velocity
(up to ~0.1 m/s), not negligible for one-way Doppler. The partials are exact for h at the
fixed (reference) light time: d rho/d r = u^T, d rhodot/d r = (dv_perp + rhodot w_perp / c)^T
/ (D rho_g) with dv_perp, w_perp the components of v' - v'_st and v'_st normal to u,
d rhodot/d v = u^T / D;
the dependence of the light time on the state (~v/c) is left out, as in GroundTracking.
Left out of the observable (documented, none matters for a covariance): Shapiro delay (Sun
~7.5 m, nearly constant over days: absorbed by the clock offset; Earth < 0.1 m), troposphere
and ionosphere (uplink at X/Ka band, elevation >= 15 deg: calibrated to dm), the
topocentric TT - TDB term of the station's time tags (~2 us diurnal, deterministic, applied
by any real processing), relativistic clock rates (a near-constant drift).

Parameters, in order: ``clock_m``, ``drift_mps`` (spacecraft clock offset and drift as range
and range rate, estimated), then optionally (``range_bias=True``) one range bias per station,
m (transmit time-tag / delay calibration error of the station: consider, a priori
``errors.range_bias_m``, Table 5's 10 m taken over from two-way ranging; the
common part is inseparable from the clock offset), then optionally (``station_bias=True``)
each station's ITRS position offset x y z, m (Table 5: 0.30 m per axis, consider: see ``consider``)
with d rho/d dx_itrs = -u^T R(t_t) and d rhodot/d dx_itrs from v'_st = ... + dR dx_itrs.
Clock model as `lunanav.estimation.od_measurements.LcnsMeasurements` (random walk of offset and
drift): F_p = [[1, dt], [0, 1]], Q_p = diag(clock_noise)^2 dt^2.

Defaults (assumptions, 1-sigma): range 1 m (an assumption: PN / code ranging on a strong
uplink tracked by the spacecraft receiver, the same order as Table 5's two-way 2 m), range rate 0.3
mm/s at a 60 s count (Table 5 Doppler figure, thermal noise; an ultra-stable oscillator of Allan
deviation ~1e-13 at 1-100 s adds c sigma_y = 0.03 mm/s), clock_noise (1e-4 m/s, 1e-6 m/s^2): offset
change 6 mm and drift change 0.06 mm/s per 60 s step (a fractional frequency random walk of 2e-13
per minute, 2-3 times a USO's 1e-13, conservative; the dt^2 form is more conservative still at
longer steps). Tracking only where visible: elevation >= the mask (15 deg) and the Moon not
blocking, evaluated exactly as GroundTracking (`lunanav.geometry.groundstations.visibility` at t_r
on the reference trajectory).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lunanav.core.constants import C_MPS
from lunanav.core.earth_orientation import itrs_to_gcrs
from lunanav.core.ephemeris import Ephemeris, default_ephemeris
from lunanav.core.epochs import Epoch
from lunanav.estimation import od_measurements
from lunanav.estimation.links.ground import ESTRACK, GroundTracking
from lunanav.geometry.groundstations import (
    TABLE5,
    GroundTrackingErrors,
    moon_barycentric_motion,
    station_states,
    visibility,
)

__all__ = ["OneWayUplink"]

_LIGHT_TIME_TOL_S = 1e-13
_MAX_ITER = 8


class OneWayUplink(od_measurements.MeasurementModel):
    """One-way range and range rate of Earth-station uplinks received by one spacecraft.

    epoch0: time origin of ``t_s``; t_s (K,) receive epochs, s after epoch0; ref_pos_m,
    ref_vel_mps (K, 3) the reference trajectory (MOON_ICRF) for visibility and light time;
    stations: names in `lunanav.geometry.groundstations.STATIONS`; errors: elevation mask and
    station position bias (Table 5); sigma_range_m, sigma_rate_mps: 1-sigma noise (module
    docstring); clock_noise: (clock, drift) random-walk densities as
    `lunanav.estimation.od_measurements.LcnsMeasurements`; range_bias: add one range bias per
    station as a parameter; station_bias: add the stations' ITRS offsets (3 per station) as
    parameters; z_range_m, z_rate_mps (K, N) observations or None (covariance-only use: `observed`
    returns the predicted values). Attributes: ``visible`` (K, N), ``tau_s`` (K, N) light time,
    ``consider`` (n_params,) default consider mask (clock estimated, station terms consider).
    """

    def __init__(self, epoch0: Epoch, t_s, ref_pos_m, ref_vel_mps,
                 stations: Sequence[str] = ESTRACK, *, errors: GroundTrackingErrors = TABLE5,
                 sigma_range_m: float = 1.0, sigma_rate_mps: float = 0.3e-3,
                 clock_noise=(1e-4, 1e-6), range_bias: bool = False,
                 station_bias: bool = False,
                 use_doppler: bool = True, z_range_m=None, z_rate_mps=None,
                 ephemeris: Ephemeris | None = None):
        self.t_s = np.asarray(t_s, dtype=float)
        self.stations = tuple(stations)
        self.errors = errors
        self.use_doppler = bool(use_doppler)
        self.range_bias = bool(range_bias)
        self.station_bias = bool(station_bias)
        self.clock_noise = np.asarray(clock_noise, dtype=float)
        eph = ephemeris if ephemeris is not None else default_ephemeris()
        tdb0 = float(np.ravel(epoch0.tdb_s)[0])
        ref_pos = np.asarray(ref_pos_m, dtype=float)
        n_st = len(self.stations)
        self._ix = 2 + (n_st if self.range_bias else 0)  # first station-offset column
        self.n_params = self._ix + (3 * n_st if self.station_bias else 0)
        self.param_names = ("clock_m", "drift_mps") + (
            tuple(f"range_bias_{s}_m" for s in self.stations) if self.range_bias else ()) + (
            tuple(f"station_{s}_{a}_m" for s in self.stations for a in "xyz")
            if self.station_bias else ())
        self.consider = np.r_[False, False, np.ones(self.n_params - 2, dtype=bool)]
        tr = tdb0 + self.t_s
        ep_r = Epoch(tr)
        vis, el, blocked = visibility(ep_r, ref_pos[:, None, :], self.stations,
                                      errors.elevation_mask_deg, eph)
        self.visible, self.elevation_rad = vis[:, :, 0], el[:, :, 0]
        self.moon_blocked = blocked[:, :, 0]
        v_m, a_m = moon_barycentric_motion(ep_r, eph)
        self.v_moon = v_m
        K = self.t_s.size
        self.tau_s = np.zeros((K, n_st))
        self.st_pos = np.zeros((K, n_st, 3))  # x'_st: station at t_t, frame Moon-centred at t_r
        self.st_vel = np.zeros((K, n_st, 3))  # v'_st: BCRS-parallel velocity
        self.rot = np.zeros((K, n_st, 3, 3))
        self.drot = np.zeros((K, n_st, 3, 3))
        for j, name in enumerate(self.stations):
            tau = np.zeros(K)
            for _ in range(_MAX_ITER):  # c tau = |r(t_r) - x'_st(t_r - tau)|, contraction ~1e-4
                x, _v = self._station(Epoch(tr - tau), name, eph, tau, v_m, a_m)
                new = np.linalg.norm(ref_pos - x, axis=-1) / C_MPS
                done = np.max(np.abs(new - tau)) < _LIGHT_TIME_TOL_S
                tau = new
                if done:
                    break
            ep_t = Epoch(tr - tau)
            self.tau_s[:, j] = tau
            self.st_pos[:, j], self.st_vel[:, j] = self._station(ep_t, name, eph, tau, v_m, a_m)
            self.rot[:, j], self.drot[:, j] = itrs_to_gcrs(ep_t)
        self.var_r = float(sigma_range_m) ** 2
        self.var_rr = float(sigma_rate_mps) ** 2
        self.z_r = None if z_range_m is None else np.asarray(z_range_m, dtype=float)
        self.z_rr = None if z_rate_mps is None else np.asarray(z_rate_mps, dtype=float)
        self._last: dict[int, np.ndarray] = {}

    @staticmethod
    def _station(ep_t: Epoch, name, eph, tau, v_m, a_m):
        """(x'_st, v'_st) (K, 3): station at t_t in the frame Moon-centred at t_r (module doc)."""
        p, v = station_states(ep_t, name, eph)
        tc = np.asarray(tau)[:, None]
        return p[:, 0] - v_m * tc + 0.5 * a_m * tc**2, v[:, 0] + v_m - a_m * tc

    def param_sigmas(self, clock_m: float = 1e3, drift_mps: float = 1.0) -> np.ndarray:
        """A priori 1-sigma of the parameters: the clock's (given), then range biases and
        station offsets (``errors``: Table 5 by default)."""
        return np.r_[clock_m, drift_mps, np.full(self._ix - 2, self.errors.range_bias_m),
                     np.full(self.n_params - self._ix, self.errors.station_position_bias_m)]

    def __call__(self, k, pos_m, vel_mps, p):
        idx = np.flatnonzero(self.visible[k])
        n, rows = idx.size, np.arange(idx.size)
        p = np.asarray(p, dtype=float)
        xs, ws = self.st_pos[k, idx], self.st_vel[k, idx]
        if self.station_bias:  # station ITRS offsets: x'_st += R dx, v'_st += dR dx
            R, dR = self.rot[k, idx], self.drot[k, idx]
            dx = p[self._ix:].reshape(-1, 3)[idx]
            xs = xs + np.einsum("nij,nj->ni", R, dx)
            ws = ws + np.einsum("nij,nj->ni", dR, dx)
        d = pos_m - xs
        dv = vel_mps + self.v_moon[k] - ws
        rho = np.linalg.norm(d, axis=-1)
        u = d / rho[:, None]
        D = 1.0 - np.sum(u * ws, axis=-1) / C_MPS
        rate = np.sum(u * dv, axis=-1) / D  # rhodot = u.(v' - v'_st) / D

        def perp(a):
            return a - np.sum(a * u, axis=-1)[:, None] * u

        g_r = (perp(dv) + rate[:, None] * perp(ws) / C_MPS) / (D * rho)[:, None]  # d rhodot/d r
        g_w = -(1.0 - rate / C_MPS)[:, None] * u / D[:, None]  # d rhodot / d v'_st
        h = [rho + p[0] + (p[2 + idx] if self.range_bias else 0.0)]
        Hx = [np.hstack([u, np.zeros((n, 3))])]
        Hp = [np.zeros((n, self.n_params))]
        Hp[0][:, 0] = 1.0
        if self.range_bias:
            Hp[0][rows, 2 + idx] = 1.0
        if self.station_bias:
            cols = self._ix + 3 * idx[:, None] + np.arange(3)
            Hp[0][rows[:, None], cols] = -np.einsum("ni,nij->nj", u, R)  # -u^T R
        if self.use_doppler:
            h.append(rate + p[1])
            Hx.append(np.hstack([g_r, u / D[:, None]]))
            Hp.append(np.zeros((n, self.n_params)))
            Hp[1][:, 1] = 1.0
            if self.station_bias:
                Hp[1][rows[:, None], cols] = (-np.einsum("ni,nij->nj", g_r, R)
                                              + np.einsum("ni,nij->nj", g_w, dR))
        h = np.concatenate(h)
        self._last[k] = h
        return h, np.concatenate(Hx), np.concatenate(Hp)

    # same rows and attributes as the two-way model: range per visible station, then rate
    observed = GroundTracking.observed

    def param_transition(self, dt_s):
        """Clock offset and drift as continuous random walks of density clock_noise^2
        (m/sqrt(s), m/s/sqrt(s)): Q = diag(q^2) |dt|, additive over steps, so the same over a
        sample interval whatever the filter step; station offsets constant."""
        F = np.eye(self.n_params)
        F[0, 1] = dt_s  # b += bdot dt
        Q = np.zeros((self.n_params, self.n_params))
        Q[:2, :2] = (self.clock_q(abs(dt_s)) if self.clock_q is not None  # a named clock
                     else np.diag(self.clock_noise**2) * abs(dt_s))
        return F, Q
