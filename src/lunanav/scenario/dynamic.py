"""Dynamic-filter navigation of the users in orbit: a scenario's measurement sources
([sources]: LCNS, Earth ground tracking, weak GNSS, crosslinks) into one covariance analysis
that carries orbital dynamics (``[filter] model = "dynamic"``).

Which users: phase "orbit" or "nrho" (`lunanav.scenario.schema.DYNAMIC_PHASES`). Surface and landing
users keep the seed's kinematic filter (a descent is powered flight: the filter's force model
has no thrust), and so does every user when ``model = "kinematic"``.

Per user (or per crosslinked pair, estimated jointly), on the filter grid ``t_k``:

    state  x = [r, v (per spacecraft, MOON_ICRF), p (per source)],  p: LCNS receiver clock
           offset/drift (estimated), ground range bias + station position per station
           (consider, estimated or none), weak-GNSS receiver clock offset/drift (estimated:
           a second receiver, its own clock), uplink spacecraft clock offset/drift
    filter `lunanav.estimation.od.covariance_along_truth`: the EKF covariance linearised about
           the truth (the user track of the scenario), Phi over each step from the filter's
           force model, SNC unmodelled acceleration sigma_a, Joseph update with the formal gain
    output 3-sigma in the user's local axes (along-track, cross-track, radial up), as the
           kinematic filter; a solution at every epoch from the first measurement update on
           (the dynamics bridge the gaps: no minimum number of satellites per epoch).
           Each one-way source keeps its own receiver clock (separate receivers, or an
           unknown inter-system bias), or with ``receiver_clock = "shared"`` the user's
           one-way sources share one clock with an estimated inter-system bias for each
           further source (`od_measurements.SharedClock`); ``clock_3sigma_m`` is the clock of
           the one-way source with the most measurements (``clock_source``); two-way ground
           tracking and crosslinks have no clock state. A source that never delivers a
           measurement to a user is left out of its filter and of its ``sources`` label.

Filter force model: ``[filter] dynamics`` if given, else the user's own: Kepler orbit users
two-body (the truth's GM), numerical orbit users their ``force_model``, trajectory users
(e.g. the bundled NRHO) Moon point mass + Earth + Sun (the model the NRHO was corrected in).

Sources (each sampled every ``step_s``, a multiple of the filter step):
  LCNS       `od_measurements.LcnsMeasurements`: the constellation's tracked satellites (the
             same C/N0, tracking state, DLL/FLL noise and white SISE variance as the kinematic
             filter)
  ground     `ground_od.GroundTracking`: two-way range / Doppler with light time, Table 5
  weak GNSS  `gnss_nav.gnss_measurements`: GPS / Galileo, Earth occultation, side lobes
             (receiver clock: continuous random walk, `gnss_nav.CLOCK_NOISE` per sqrt(s))
  uplink     `uplink.OneWayUplink`: one-way range / Doppler from Earth stations against the
             spacecraft clock (offset and drift estimated, a second clock state)
  crosslink  `crosslink.CrosslinkTracking` between two users, the Moon blocking the link
``monte_carlo_runs`` runs the actual EKF on simulated measurements of these sources
(`lunanav.estimation.dynamic_montecarlo`; a crosslinked pair as one joint filter).
``predict_s`` maps the end-of-grid covariance that much further (`od_dynamics.map_covariance` with
``sigma_a_predict_mps2``, default sigma_a), e.g. 48 h of ground tracking to the descent start,
as the ESA seed (Section 5.1). A prediction needs a larger level than the tracking filter: the
measurements no longer pin down the unmodelled field (calibration in docs/validation.md).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from lunanav.core.constants import GM_MOON_M3S2
from lunanav.core.ephemeris import default_ephemeris
from lunanav.estimation import od, od_dynamics, od_measurements
from lunanav.estimation.ekf import LOCAL_NAMES, local_variances
from lunanav.estimation.links.crosslink import CrosslinkTracking, moon_blocks
from lunanav.estimation.links.ground import GroundTracking
from lunanav.estimation.links.uplink import OneWayUplink
from lunanav.estimation.links.weak_gnss import gnss_measurements
from lunanav.estimation.precision import LOCAL_KEYS, measurement_variances
from lunanav.geometry.groundstations import GroundTrackingErrors
from lunanav.geometry.line_of_sight import unit_and_range
from lunanav.orbits.forces import ForceModel
from lunanav.orbits.users import local_horizontal_axes
from lunanav.scenario.build import build_force_model, sise_model, tracking_loops
from lunanav.scenario.schema import (
    DYNAMIC_PHASES,
    LoadedScenario,
    OrbitUserSpec,
    TrajectoryUserSpec,
    user_sources,
)
from lunanav.scenario.standards import apply_named_clock
from lunanav.signal.earth_gnss import WeakGnssReceiver
from lunanav.signal.sise import sise_variances

__all__ = [
    "DynamicResult",
    "GroupFilter",
    "Sampled",
    "analyse_dynamic",
    "dynamic_user_indices",
    "dynamic_vel_sigma_mps",
    "filter_force_model",
    "filter_groups",
    "group_filter",
    "lcns_measurements",
    "user_labels",
]

_KEYS = LOCAL_KEYS  # output key -> column of ekf.LOCAL_NAMES, as the kinematic filter


class Sampled(od_measurements.MeasurementModel):
    """A model built on every ``stride``-th epoch of the filter grid ``t_s``, seen on the
    full grid (no measurement at the other epochs)."""

    def __init__(self, inner: od_measurements.MeasurementModel, t_s, stride: int):
        self.inner, self.t_s, self.stride = inner, np.asarray(t_s, dtype=float), int(stride)
        self.n_params, self.param_names = inner.n_params, inner.param_names
        self._n_x = None

    def _k(self, k):
        return k // self.stride if k % self.stride == 0 else None

    def __call__(self, k, pos_m, vel_mps, p):
        j = self._k(k)
        if j is None:
            n_x = 6 * (np.asarray(pos_m).size // 3)
            return np.zeros(0), np.zeros((0, n_x)), np.zeros((0, self.n_params))
        return self.inner(j, pos_m, vel_mps, p)

    def observed(self, k):
        j = self._k(k)
        return (np.zeros(0), np.zeros((0, 0))) if j is None else self.inner.observed(j)

    def param_transition(self, dt_s):
        return self.inner.param_transition(dt_s)


DYNAMIC_VEL_SIGMA_MPS = 1.0  # a priori 3-D velocity 1-sigma of an orbiter (the ESA seed's OD)


def dynamic_vel_sigma_mps(f) -> float:
    """The dynamic filter's a priori 3-D velocity sigma: [filter] initial_sigma.vel_3d_mps if
    given, else 1 m/s (the kinematic default, 100 m/s, is the seed's lander a priori, Table 4:
    on an orbit it is a km-per-minute uncertainty that an EKF cannot linearise about)."""
    isg = f.initial_sigma
    return isg.vel_3d_mps if "vel_3d_mps" in isg.model_fields_set else DYNAMIC_VEL_SIGMA_MPS


def dynamic_user_indices(loaded: LoadedScenario) -> list[int]:
    f = loaded.model.filter
    if f is None or f.model != "dynamic":
        return []
    return [j for j, u in enumerate(loaded.model.users) if u.phase in DYNAMIC_PHASES]


def filter_force_model(loaded: LoadedScenario, j: int) -> ForceModel:
    """The dynamic filter's force model for user j (module docstring)."""
    spec = loaded.model.filter.dynamics
    if spec is not None:
        return build_force_model(spec)
    u = loaded.model.users[j]
    if isinstance(u, OrbitUserSpec) and u.propagator == "numerical":
        return build_force_model(u.force_model)
    if isinstance(u, TrajectoryUserSpec):
        return ForceModel(0, third_bodies=("EARTH", "SUN"), gm_m3s2=GM_MOON_M3S2)
    return ForceModel(0, third_bodies=(), gm_m3s2=GM_MOON_M3S2)


@dataclass
class _Source:
    name: str
    model: od_measurements.MeasurementModel
    prior_sigma: np.ndarray  # (n_p,) 1-sigma a priori of its parameters
    consider: np.ndarray  # (n_p,) bool
    clock: bool = False  # its first two parameters are a receiver clock offset / drift
    count: np.ndarray | None = None  # (T,) satellites / stations in use, NaN off its samples
    extra: dict | None = None  # further (T,) series for the outputs (e.g. C/N0)


def _on_grid(values, T: int, n: int) -> np.ndarray:
    """A per-sample series (every n-th filter epoch) on the filter grid, NaN in between."""
    out = np.full(T, np.nan)
    out[::n] = values
    return out


def _lcns_source(loaded, run, j, sise) -> _Source:
    f = loaded.model.filter
    model = lcns_measurements(loaded, run, j, sise)
    isg = f.initial_sigma
    return _Source("lcns", model, np.array([isg.clock_m, isg.drift_mps]), np.zeros(2, bool),
                   clock=True, count=model.tracked.sum(-1).astype(float))


def lcns_measurements(loaded: LoadedScenario, run, j: int,
                      sise=None) -> od_measurements.LcnsMeasurements:
    """The constellation's pseudorange / Doppler for user j on the FilterRun `run`: the same
    tracking state, DLL/FLL noise (C/N0) and white SISE variance as the kinematic filter, the
    receiver clock random walk of [filter] process_noise."""
    s, f = run.states, loaded.model.filter
    var_pr, var_rr = measurement_variances(run.arrays["cn0_dbhz"][:, j:j + 1],
                                           run.arrays["tracked"][:, j:j + 1],
                                           tracking_loops(loaded))
    u, _ = unit_and_range(s.user_pos_m[:, j][:, None, :], s.sat_pos_m)
    s_pr, s_rr = sise_variances(u, sise if sise is not None else sise_model(loaded))
    pn = f.process_noise
    model = od_measurements.LcnsMeasurements(run.t_s, s.sat_pos_m, s.sat_vel_mps,
                                run.arrays["tracked"][:, j],
                                np.sqrt(np.nan_to_num(var_pr[:, 0], nan=1.0) + s_pr),
                                np.sqrt(np.nan_to_num(var_rr[:, 0], nan=1.0) + s_rr),
                                clock_noise=(pn.clock_m, pn.drift_mps))
    return model


def _stride(spec, f) -> int:
    return round(spec.step_s / f.step_s)


def _ground_source(loaded, run, j, eph) -> _Source:
    g, f, s = loaded.model.sources.ground, loaded.model.filter, run.states
    n = _stride(g, f)
    err = GroundTrackingErrors(
        station_position_bias_m=g.station_position_bias_m, range_bias_m=g.range_bias_m,
        range_noise_m=g.range_noise_m, doppler_noise_mps=g.doppler_noise_mps,
        doppler_count_s=g.doppler_count_s, elevation_mask_deg=g.elevation_mask_deg)
    inner = GroundTracking(s.epoch0, run.t_s[::n], s.user_pos_m[::n, j], s.user_vel_mps[::n, j],
                           g.stations, err, g.doppler, ephemeris=eph)
    prior = inner.consider_sigmas() if g.biases != "none" else np.zeros(inner.n_params)
    consider = np.full(inner.n_params, g.biases != "estimate")
    return _Source("ground", Sampled(inner, run.t_s, n), prior, consider,
                   count=_on_grid(inner.visible.sum(-1), run.t_s.size, n))


def _gnss_source(loaded, run, j, eph) -> _Source:
    w, f, s = loaded.model.sources.weak_gnss, loaded.model.filter, run.states
    n = _stride(w, f)
    rx = WeakGnssReceiver(threshold_dbhz=w.tracking_threshold_dbhz,
                          noise_figure_db=w.noise_figure_db,
                          antenna_noise_temperature_k=w.antenna_noise_temperature_k,
                          other_losses_db=w.other_losses_db)
    inner, vis = gnss_measurements(run.t_s[::n], s.epochs[::n], s.user_pos_m[::n, j],
                                   w.systems, receiver=rx, sise_m=w.sise_m,
                                   sise_rate_mps=w.sise_rate_mps, ephemeris=eph)
    inner.clock_walk = "continuous"  # sampled: the walk must not depend on the filter step
    isg = f.initial_sigma
    cn0 = np.where(vis.tracked[:, 0], vis.cn0_dbhz[:, 0], np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN epochs: nothing tracked
        cn0_p50 = np.nanmedian(cn0, axis=-1)
    T = run.t_s.size
    return _Source("weak_gnss", Sampled(inner, run.t_s, n),
                   np.array([isg.clock_m, isg.drift_mps]), np.zeros(2, bool), clock=True,
                   count=_on_grid(inner.tracked.sum(-1), T, n),
                   extra={"weak_gnss_cn0_p50_dbhz": _on_grid(cn0_p50, T, n)})


def _uplink_source(loaded, run, j, eph) -> _Source:
    up, f, s = loaded.model.sources.uplink, loaded.model.filter, run.states
    n = _stride(up, f)
    err = GroundTrackingErrors(elevation_mask_deg=up.elevation_mask_deg,
                               range_bias_m=up.range_bias_m or 0.0,
                               station_position_bias_m=up.station_position_bias_m or 0.0)
    inner = OneWayUplink(s.epoch0, run.t_s[::n], s.user_pos_m[::n, j], s.user_vel_mps[::n, j],
                         up.stations, errors=err, sigma_range_m=up.range_noise_m,
                         sigma_rate_mps=up.doppler_noise_mps,
                         clock_noise=(up.clock_walk_m, up.drift_walk_mps),
                         range_bias=up.range_bias_m is not None,
                         station_bias=up.station_position_bias_m is not None, ephemeris=eph)
    isg = f.initial_sigma
    consider = inner.consider if up.biases == "consider" else np.zeros(inner.n_params, bool)
    return _Source("uplink", Sampled(inner, run.t_s, n),
                   inner.param_sigmas(isg.clock_m, isg.drift_mps), consider, clock=True,
                   count=_on_grid(inner.visible.sum(-1), run.t_s.size, n))


def _sources(loaded, run, j, eph, sise) -> list[_Source]:
    build = {"lcns": lambda: _lcns_source(loaded, run, j, sise),
             "ground": lambda: _ground_source(loaded, run, j, eph),
             "weak_gnss": lambda: _gnss_source(loaded, run, j, eph),
             "uplink": lambda: _uplink_source(loaded, run, j, eph)}
    return [build[n]() for n in user_sources(loaded.model, loaded.model.users[j])]


@dataclass
class DynamicResult:
    """(T, U_dyn) series of the dynamic users (columns ``users``, scenario indices), the
    measurement count per epoch, and per-user figures mapped ``predict_s`` past the end."""

    users: list[int]
    series: dict[str, np.ndarray]
    sources: list[str]  # the sources that delivered measurements to each user
    predicted: dict[str, np.ndarray]
    predict_s: float
    clock_sources: list[str]  # whose receiver clock clock_3sigma_m is ("none": no clock state)


def _local_3sigma(P_orbit, P_clock, axes) -> dict[str, np.ndarray]:
    """3-sigma in local axes from (K, 6, 6) orbit and (K, 2, 2) clock covariances."""
    P8 = np.zeros(P_orbit.shape[:-2] + (8, 8))
    P8[..., :6, :6] = P_orbit
    P8[..., 6:, 6:] = P_clock
    var = local_variances(P8, axes)
    return {k: 3.0 * np.sqrt(np.maximum(var[..., LOCAL_NAMES.index(c)], 0.0))
            for k, c in _KEYS.items()}


def filter_groups(loaded) -> list[tuple[int, ...]]:
    """Dynamic users as filter groups: a crosslinked pair together, the others alone."""
    users = dynamic_user_indices(loaded)
    src = loaded.model.sources
    names = [u.name for u in loaded.model.users]
    pair = ()
    if src is not None and src.crosslink is not None:
        pair = tuple(names.index(n) for n in src.crosslink.users)
    groups = [pair] if pair else []
    return groups + [(j,) for j in users if j not in pair]


def _share_clock(used_sources, isb_sigma_m: float, clock_noise):
    """[filter] receiver_clock = "shared": the one-way sources of a user as one
    `od_measurements.SharedClock` source (one receiver clock, random walk ``clock_noise``, an
    inter-system bias per further source); [(source, measurements)] in, the clock sources merged."""
    one_way = [(src, n) for src, n in used_sources if src.clock]
    if len(one_way) < 2:
        return used_sources
    srcs = [src for src, _ in one_way]
    model = od_measurements.SharedClock([src.model for src in srcs], clock_noise=clock_noise)
    prior = np.concatenate([srcs[0].prior_sigma] + [np.r_[isb_sigma_m, src.prior_sigma[2:]]
                                                    for src in srcs[1:]])
    consider = np.concatenate([srcs[0].consider] + [np.r_[False, src.consider[2:]]
                                                    for src in srcs[1:]])
    merged = _Source("shared", model, prior, consider, clock=True)
    return [(merged, sum(n for _, n in one_way))] + [(src, n) for src, n in used_sources
                                                     if not src.clock]


@dataclass
class GroupFilter:
    """The dynamic filter of one group (a user, or a crosslinked pair estimated jointly): the
    inputs of `od.covariance_along_truth` and what the outputs need to label them."""

    group: tuple[int, ...]  # scenario user indices (spacecraft 0, 1 of the filter)
    links: list  # od_measurements.Link per source that delivers measurements
    dynamics: list  # od_dynamics.Dynamics per spacecraft
    P0: np.ndarray  # (n, n) a priori: orbit(s), then the links' parameters
    consider: np.ndarray | None  # (n_p,) bool
    labels: dict  # user -> names of the sources used
    clocks: list  # (spacecraft, state index, measurements, source name) of one-way sources
    series: dict  # per-source (T,) series per user: {user: {key: values}}

    def clock_slot(self, a: int) -> tuple[int | None, str]:
        """State index of spacecraft a's reported clock (the one-way source with the most
        measurements) and that source's name; (None, "none") without a clock state."""
        own = sorted((cl for cl in self.clocks if cl[0] == a), key=lambda cl: -cl[2])
        return (own[0][1], own[0][3]) if own else (None, "none")


def group_filter(loaded: LoadedScenario, run, group: tuple[int, ...], eph,
                 sise=None) -> GroupFilter:
    """Build the dynamic filter of `group` on the FilterRun `run` (module docstring)."""
    f, s = loaded.model.filter, run.states
    T = run.t_s.size
    isg = f.initial_sigma
    orbit_prior = np.r_[np.full(3, isg.pos_3d_m**2 / 3),
                        np.full(3, dynamic_vel_sigma_mps(f)**2 / 3)]
    links, prior, consider, clocks, dyns = [], [], [], [], []
    labels = {j: [] for j in group}
    series = {j: {} for j in group}
    for a, j in enumerate(group):
        dyns.append(od_dynamics.Dynamics(float(np.ravel(s.epoch0.tdb_s)[0]),
                                         filter_force_model(loaded, j)))
        used_sources = []
        for src in _sources(loaded, run, j, eph, sise):
            for key, val in [(f"n_{src.name}", src.count), *(src.extra or {}).items()]:
                if val is not None:
                    series[j][key] = val
            used = float(np.nansum(src.count)) if src.count is not None else 1.0
            if used == 0:  # never delivers a measurement to this user: left out
                continue
            labels[j].append(src.name)
            used_sources.append((src, used))
        if f.receiver_clock == "shared":
            cn = f.shared_clock_noise
            used_sources = _share_clock(used_sources, f.inter_system_bias_m,
                                        (cn.clock_m, cn.drift_mps))
        # [receiver] clock (issue 14): the named clock's Q for every one-way receiver clock
        apply_named_clock(loaded, [src.model for src, _ in used_sources if src.clock])
        for src, used in used_sources:
            if src.clock:
                clocks.append((a, 6 * len(group) + sum(p.size for p in prior), used, src.name))
            links.append(od_measurements.Link(src.model, (a,)))
            prior.append(src.prior_sigma)
            consider.append(src.consider)
    if len(group) == 2:
        xl = loaded.model.sources.crosslink
        n = _stride(xl, f)
        vis = np.zeros(T, dtype=bool)
        vis[::n] = ~moon_blocks(s.user_pos_m[::n, group[0]], s.user_pos_m[::n, group[1]])
        links.append(od_measurements.Link(CrosslinkTracking(run.t_s, vis, xl.range_noise_m,
                                               xl.rate_noise_mps), (0, 1)))
        cnt = np.full(T, np.nan)
        cnt[::n] = vis[::n]
        for j in group:
            series[j]["n_crosslink"] = cnt
            if vis.any():  # the label names what delivered measurements
                labels[j].append("crosslink")
    P0 = np.diag(np.concatenate([np.tile(orbit_prior, len(group)), *[p**2 for p in prior]]))
    return GroupFilter(tuple(group), links, dyns, P0,
                       np.concatenate(consider) if consider else None, labels, clocks, series)


def analyse_dynamic(loaded: LoadedScenario, run, sise=None) -> DynamicResult:
    """Covariance analysis of every dynamic user on the FilterRun `run` (module docstring);
    sise: the LCNS `SiseModel` (default: the scenario's [sise])."""
    f, s = loaded.model.filter, run.states
    users = dynamic_user_indices(loaded)
    T = run.t_s.size
    series = {k: np.full((T, len(users)), np.nan) for k in _KEYS}
    series["n_meas"] = np.zeros((T, len(users)), dtype=int)
    series["fixed"] = np.zeros((T, len(users)), dtype=bool)
    predicted = {k: np.full(len(users), np.nan) for k in
                 ("pos_3d_3sigma_m", "vel_3d_3sigma_mps", "pos_3d_3sigma_noise_m",
                  "vel_3d_3sigma_noise_mps", "pos_h_3sigma_m", "pos_v_3sigma_m")}
    eph = default_ephemeris()
    labels = {j: [] for j in users}
    clock_source: dict[int, str] = {}
    for group in filter_groups(loaded):
        gf = group_filter(loaded, run, group, eph, sise)
        for j in group:
            labels[j] = gf.labels[j]
            for key, val in gf.series[j].items():
                series.setdefault(key, np.full((T, len(users)), np.nan))[:, users.index(j)] = val
        if not gf.links:  # no source reaches this user: no solution
            continue
        res = od.covariance_along_truth(
            gf.links, gf.dynamics, np.stack([s.user_pos_m[:, j] for j in group]),
            np.stack([s.user_vel_mps[:, j] for j in group]), gf.P0,
            sigma_a_mps2=f.sigma_a_mps2, consider=gf.consider, consider_gain=f.consider_gain)
        for a, j in enumerate(group):
            c = users.index(j)
            mine = [i for i, lk in enumerate(gf.links) if a in lk.spacecraft]
            n_user = res.n_meas_link[:, mine].sum(axis=1)  # this user's measurements
            first = np.flatnonzero(n_user > 0)
            clk, clock_source[j] = gf.clock_slot(a)
            P_clk = (res.P[:, clk:clk + 2, clk:clk + 2] if clk is not None
                     else np.full((T, 2, 2), np.nan))
            loc = _local_3sigma(res.orbit(a), P_clk, s.user_axes[:, j])
            fixed = np.zeros(T, dtype=bool)
            if first.size:
                fixed[first[0]:] = True
            for k, v in loc.items():
                series[k][:, c] = np.where(fixed, v, np.nan)
            series["n_meas"][:, c] = n_user
            series["fixed"][:, c] = fixed
            if f.predict_s > 0 and first.size:  # nothing to map without any update
                _predict(predicted, c, gf.dynamics[a], run.t_s[-1], s.user_pos_m[-1, j],
                         s.user_vel_mps[-1, j], res.P[-1][6 * a:6 * a + 6, 6 * a:6 * a + 6],
                         res.P_noise[-1][6 * a:6 * a + 6, 6 * a:6 * a + 6], f)
    return DynamicResult(users, series, ["+".join(labels[j]) or "none" for j in users],
                         predicted, float(f.predict_s),
                         [clock_source.get(j, "none") for j in users])


def _predict(out, c, dyn, t_end, pos, vel, P, P_noise, f):
    n_sub = max(1, int(np.ceil(f.predict_s / 300.0)))
    sa = f.sigma_a_mps2 if f.sigma_a_predict_mps2 is None else f.sigma_a_predict_mps2
    pos2, vel2, P2 = od_dynamics.map_covariance(dyn, t_end, pos, vel, P, t_end + f.predict_s,
                                       sigma_a_mps2=sa, n_sub=n_sub)
    _, _, Pn2 = od_dynamics.map_covariance(dyn, t_end, pos, vel, P_noise, t_end + f.predict_s,
                                  sigma_a_mps2=sa, n_sub=n_sub)
    out["pos_3d_3sigma_m"][c] = od.pos_3sigma_m(P2)
    out["vel_3d_3sigma_mps"][c] = 3.0 * np.sqrt(np.trace(P2[3:6, 3:6]))
    out["pos_3d_3sigma_noise_m"][c] = od.pos_3sigma_m(Pn2)
    out["vel_3d_3sigma_noise_mps"][c] = 3.0 * np.sqrt(np.trace(Pn2[3:6, 3:6]))
    axes = local_horizontal_axes(pos2, vel2)
    Pl = axes @ P2[:3, :3] @ axes.T
    out["pos_h_3sigma_m"][c] = 3.0 * np.sqrt(Pl[0, 0] + Pl[1, 1])
    out["pos_v_3sigma_m"][c] = 3.0 * np.sqrt(Pl[2, 2])


def merge_into(res: dict, dyn: DynamicResult) -> dict:
    """Replace the dynamic users' columns of a kinematic `covariance_analysis` result: the
    precision keys, ``fixed``, and ``no_update`` (False from the first update on: the
    dynamic filter navigates through the gaps); adds ``n_meas`` and ``_dynamic``."""
    T, U = res["fixed"].shape
    res["n_meas"] = np.zeros((T, U), dtype=int)
    for c, j in enumerate(dyn.users):
        for k in _KEYS:
            if k in res:
                res[k][:, j] = dyn.series[k][:, c]
        res["fixed"][:, j] = dyn.series["fixed"][:, c]
        if "lcns" not in dyn.sources[c].split("+"):  # LCNS counts only where LCNS is used
            res["n_tracked"][:, j] = 0
        res["no_update"][:, j] = ~dyn.series["fixed"][:, c]
        res["n_meas"][:, j] = dyn.series["n_meas"][:, c]
    for key, val in dyn.series.items():  # per-source counts and extras: NaN for the others
        if key.startswith("n_") and key != "n_meas" or key.endswith("_dbhz"):
            full = np.full((T, U), np.nan)
            full[:, dyn.users] = val
            res[key] = full
    res["_dynamic"] = dyn
    return res


def user_labels(loaded: LoadedScenario, res: dict, n_users: int):
    """Per scenario user: (filter model, sources, clock source) of an analysis result `res`
    (`FilterRun.analyse`): dynamic users from its ``_dynamic`` part; the others "kinematic" /
    "lcns", or "none" where the scenario does not use LCNS."""
    dyn = res.get("_dynamic")
    src = loaded.model.sources
    other = ("none", "none") if src is not None and not src.lcns else ("kinematic", "lcns")
    models, sources, clocks = [], [], []
    for j in range(n_users):
        if dyn is not None and j in dyn.users:
            c = dyn.users.index(j)
            models.append("dynamic")
            sources.append(dyn.sources[c])
            clocks.append(dyn.clock_sources[c])
        else:
            models.append(other[0])
            sources.append(other[1])
            clocks.append(other[1])
    return models, sources, clocks
