"""`lunanav run ... --tdm` for the dynamic filter's links: the Earth ground stations' two-way
range and Doppler and the crosslinks, as CCSDS TDM segments (503.0-B-2 KVN,
`lunanav.results.tdm`), noise-free, from the true user trajectories on the filter grid.

Ground ([sources.ground], every ``step_s``; participant 1 = station, 2 = user, ``PATH = 1,2,1``,
``TIMETAG_REF = RECEIVE``): the exact two-way observables of
`lunanav.geometry.groundstations` (the same station transmits and receives):

    RANGE               rho(t_r) = c (t_r - t_t) / 2                     [km]
                        t_b = t_r - tau_d, t_t = t_b - tau_u, each leg's light time the fixed
                        point of tau = (|x_rx - x_tx(t - tau)| + Shapiro) / c in the frame
                        Moon-centred at t_r (`groundstations.two_way`)
    DOPPLER_INTEGRATED  (rho(t_r) - rho(t_r - T_c)) / T_c                [km/s]
                        ``INTEGRATION_INTERVAL = T_c`` (doppler_count_s), ``INTEGRATION_REF =
                        END`` (`groundstations.counted_doppler`); positive = range increasing

at the sample epochs t_r where the station sees the user (elevation >= elevation_mask_deg and
the Moon not blocking, at t_r and, for Doppler, at t_r - T_c) and the light paths lie inside the
filter grid. The user's state at t_b comes from a cubic Hermite interpolation of the true
positions and velocities on the filter grid (error below 1 mm for a 100 km LLO at a 60 s step:
(dt^2 (h - dt)^2 / 24) |r''''| with dt = 2.6 s). No range bias, no station position error, no
transponder delay (the values are the geometric observables; the filter's biases are
consider parameters).

Crosslink ([sources.crosslink], two-way as `estimation.links.crosslink`; participants the two
users in [sources.crosslink] order, ``PATH = 1,2,1``): RANGE |r_A - r_B| and
DOPPLER_INSTANTANEOUS (r_A - r_B).(v_A - v_B) / |r_A - r_B| at the sample epochs where the Moon
does not block the link: the filter's instantaneous model (no light time: 0.1 s at NRHO-LLO
distances; stated in a COMMENT).

Uplink ([sources.uplink], one-way Earth -> spacecraft against the spacecraft clock; participant
1 = station, 2 = user, ``PATH = 1,2``, ``TIMETAG_REF = RECEIVE`` at the spacecraft): RANGE
c (t_r - t_t) (clock offset zero) and DOPPLER_INSTANTANEOUS d rho / d t_r of the filter's model
`estimation.links.uplink.OneWayUplink` built on the true trajectory (light time solved in the
frame Moon-centred at t_r, exact rate; no Shapiro delay: ~7.5 m, absorbed by the clock offset).

Monte Carlo (`monte_carlo_segments`, [filter] monte_carlo_runs > 0): the first run's simulated
measurements of `lunanav.estimation.dynamic_montecarlo` as its EKF processed them: each
source's own model on that run's true orbit and parameters plus its noise. LCNS: one-way
pseudorange (RANGE, PATH 1,2, with the run's receiver clock) and rate; ground: the two-way
model of `estimation.links.ground` (geometric light time, with that run's range bias and
station position error, instantaneous range rate: DOPPLER_INSTANTANEOUS) at the sample epochs;
crosslink: range and rate as above; uplink: its model with that run's spacecraft clock, biases
and noise. Weak GNSS and a shared receiver clock have no Monte Carlo file (the GNSS satellites
are not named in the filter's model; the shared model stacks several sources).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lunanav.core.constants import C_MPS
from lunanav.core.epochs import Epoch
from lunanav.estimation.links.crosslink import (
    CrosslinkTracking,
    crosslink_measurement,
    moon_blocks,
)
from lunanav.estimation.links.ground import GroundTracking
from lunanav.estimation.links.uplink import OneWayUplink
from lunanav.estimation.od_measurements import LcnsMeasurements
from lunanav.geometry.groundstations import (
    GroundTrackingErrors,
    counted_doppler,
    two_way,
    visibility,
)
from lunanav.results.tdm import TdmSegment, segments_from_measurements

__all__ = ["crosslink_segments", "ground_segments", "hermite_states", "monte_carlo_segments",
           "run_link_segments", "uplink_segments"]

# the longest two-way light time Earth - Moon (~2.7 s), with margin: samples whose light path
# starts before the first grid epoch are left out (the interpolation would extrapolate)
_MAX_LIGHT_TIME_S = 3.0


def hermite_states(tdb_s, pos_m, vel_mps):
    """A callable tdb (K,) -> (pos (K, 3), vel (K, 3)): cubic Hermite interpolation of states
    (T, 3) on the grid tdb_s (T,) (position and velocity continuous; clipped to the grid)."""
    t = np.asarray(tdb_s, dtype=float)
    p, v = np.asarray(pos_m, dtype=float), np.asarray(vel_mps, dtype=float)

    def at(tq):
        tq = np.asarray(tq, dtype=float)
        i = np.clip(np.searchsorted(t, tq) - 1, 0, t.size - 2)
        h = (t[i + 1] - t[i])[:, None]
        s = ((tq - t[i]) / h[:, 0])[:, None]
        h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
        h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
        pos = h00 * p[i] + h10 * h * v[i] + h01 * p[i + 1] + h11 * h * v[i + 1]
        d00, d10 = (6 * s**2 - 6 * s) / h, 3 * s**2 - 4 * s + 1
        d01, d11 = (-6 * s**2 + 6 * s) / h, 3 * s**2 - 2 * s
        vel = d00 * p[i] + d10 * v[i] + d01 * p[i + 1] + d11 * v[i + 1]
        return pos, vel

    return at


def ground_segments(grid_tdb_s, pos_m, vel_mps, user: str, stations: Sequence[str], *,
                    stride: int = 1, elevation_mask_deg: float = 15.0, doppler: bool = True,
                    doppler_count_s: float = 60.0, ephemeris=None,
                    noise: str = "noise-free") -> list[TdmSegment]:
    """Two-way ground segments (module docstring) of one user with true states (T, 3) on the
    grid tdb_s (T,), sampled every `stride`-th grid epoch: one segment per station that sees
    the user at least once."""
    grid = np.asarray(grid_tdb_s, dtype=float)
    t_r = grid[::stride]
    ep = Epoch.from_tdb_s(t_r)
    state = hermite_states(grid, pos_m, vel_mps)
    names = tuple(stations)
    vis = visibility(ep, np.asarray(pos_m)[::stride, None, :], names, elevation_mask_deg,
                     ephemeris)[0][:, :, 0]
    ok_r = vis & (t_r - _MAX_LIGHT_TIME_S >= grid[0])[:, None]
    seen = np.flatnonzero(ok_r.any(axis=1))  # the light-time solutions only where tracked
    rng = np.full(ok_r.shape, np.nan)
    if seen.size:
        rng[seen] = two_way(ep[seen], state, names, ephemeris).range_m
    obs_sets = {"RANGE": (ok_r, rng)}
    if doppler:
        pos_c, _ = state(t_r - doppler_count_s)
        vis_c = visibility(Epoch.from_tdb_s(t_r - doppler_count_s), pos_c[:, None, :], names,
                           elevation_mask_deg, ephemeris)[0][:, :, 0]
        ok_d = ok_r & vis_c & (t_r - doppler_count_s - _MAX_LIGHT_TIME_S >= grid[0])[:, None]
        dop = np.full(ok_r.shape, np.nan)
        both = np.flatnonzero(ok_d.any(axis=1))
        if both.size:
            dop[both] = counted_doppler(ep[both], state, names, doppler_count_s, ephemeris)
        obs_sets["DOPPLER_INTEGRATED"] = (ok_d, dop)
    segments = []
    for k, st in enumerate(names):
        obs = {key: (ep[np.flatnonzero(ok[:, k])], val[ok[:, k], k])
               for key, (ok, val) in obs_sets.items() if ok[:, k].any()}
        if not obs:
            continue
        meta = ({"INTEGRATION_INTERVAL": f"{doppler_count_s:g}", "INTEGRATION_REF": "END"}
                if "DOPPLER_INTEGRATED" in obs else {})
        segments.append(TdmSegment((st, user), (1, 2, 1), obs, "UTC", meta, comments=[
            f"simulated by lunanav ({noise})",
            "two-way range c (t_r - t_t) / 2 and count-averaged Doppler (range difference over "
            "the count), light time and Shapiro delay solved; no bias, no transponder delay"]))
    return segments


def uplink_segments(epoch0: Epoch, t_s, pos_m, vel_mps, user: str, stations: Sequence[str], *,
                    stride: int = 1, elevation_mask_deg: float = 15.0, ephemeris=None,
                    noise: str = "noise-free") -> list[TdmSegment]:
    """One-way uplink segments (module docstring) of one user with true states (T, 3) at t_s
    (T,) s after epoch0, every `stride`-th epoch: one per station that ever sees the user."""
    sl = slice(None, None, stride)
    pos, vel = np.asarray(pos_m, dtype=float)[sl], np.asarray(vel_mps, dtype=float)[sl]
    model = OneWayUplink(epoch0, np.asarray(t_s, dtype=float)[sl], pos, vel, stations,
                         errors=GroundTrackingErrors(elevation_mask_deg=elevation_mask_deg),
                         ephemeris=ephemeris)
    K, N = model.visible.shape
    rng, rate = np.full((K, 1, N), np.nan), np.full((K, 1, N), np.nan)
    p0 = np.zeros(model.n_params)
    for k in np.flatnonzero(model.visible.any(axis=1)):
        h = model(k, pos[k], vel[k], p0)[0]
        cols = np.flatnonzero(model.visible[k])
        rng[k, 0, cols], rate[k, 0, cols] = h[:cols.size], h[cols.size:2 * cols.size]
    ep = Epoch.from_tdb_s(float(np.ravel(epoch0.tdb_s)[0]) + np.asarray(t_s, dtype=float)[sl])
    segs = segments_from_measurements(ep, list(stations), [user], rng, rate, path=(1, 2),
                                      time_system="UTC", noise=noise)
    for seg in segs:
        seg.comments[-1] = ("one-way uplink range c (t_r - t_t) against the spacecraft clock "
                            "(offset zero here), light time solved, no Shapiro delay")
    return segs


def crosslink_segments(tdb_s, pos_a_m, vel_a_mps, pos_b_m, vel_b_mps, users: Sequence[str],
                       *, stride: int = 1, noise: str = "noise-free") -> list[TdmSegment]:
    """The crosslink segment (module docstring) of users A, B with states (T, 3) on tdb_s (T,),
    sampled every `stride`-th epoch where the Moon does not block the link ([] if never)."""
    sl = slice(None, None, stride)
    pa, pb = np.asarray(pos_a_m)[sl], np.asarray(pos_b_m)[sl]
    ok = ~moon_blocks(pa, pb)
    if not ok.any():
        return []
    rho, rate = crosslink_measurement(pa, np.asarray(vel_a_mps)[sl], pb,
                                      np.asarray(vel_b_mps)[sl])
    ep = Epoch.from_tdb_s(np.asarray(tdb_s, dtype=float)[sl][ok])
    obs = {"RANGE": (ep, rho[ok]), "DOPPLER_INSTANTANEOUS": (ep, rate[ok])}
    return [TdmSegment(tuple(users), (1, 2, 1), obs, "UTC", comments=[
        f"simulated by lunanav ({noise})",
        "two-way crosslink: instantaneous geometric range and range rate (no light time), "
        "the dynamic filter's crosslink model"])]


def run_link_segments(loaded, run, dynamic_users: Sequence[int], user_sources,
                      ephemeris=None) -> list[TdmSegment]:
    """Ground and crosslink segments of a run's dynamic users on the FilterRun `run` (truth
    states on the filter grid); `user_sources(model, user)` names each user's sources."""
    m, s = loaded.model, run.states
    src, f = m.sources, m.filter
    if src is None:
        return []
    tdb = np.asarray(s.epochs.tdb_s, dtype=float)
    names = [u.name for u in m.users]
    out = []
    g = src.ground
    for j in dynamic_users:
        if g is not None and "ground" in user_sources(m, m.users[j]):
            out += ground_segments(tdb, s.user_pos_m[:, j], s.user_vel_mps[:, j], names[j],
                                   g.stations, stride=round(g.step_s / f.step_s),
                                   elevation_mask_deg=g.elevation_mask_deg, doppler=g.doppler,
                                   doppler_count_s=g.doppler_count_s, ephemeris=ephemeris)
    up = src.uplink
    for j in dynamic_users:
        if up is not None and "uplink" in user_sources(m, m.users[j]):
            out += uplink_segments(s.epoch0, tdb - tdb[0], s.user_pos_m[:, j],
                                   s.user_vel_mps[:, j], names[j], up.stations,
                                   stride=round(up.step_s / f.step_s),
                                   elevation_mask_deg=up.elevation_mask_deg,
                                   ephemeris=ephemeris)
    xl = src.crosslink
    if xl is not None and all(names.index(n) in dynamic_users for n in xl.users):
        a, b = (names.index(n) for n in xl.users)
        out += crosslink_segments(tdb, s.user_pos_m[:, a], s.user_vel_mps[:, a],
                                  s.user_pos_m[:, b], s.user_vel_mps[:, b], xl.users,
                                  stride=round(xl.step_s / f.step_s))
    return out


def _mc_rows(base, k: int, j: int, z: np.ndarray):
    """(columns, values at the range rows, values at the rate rows or None) of one epoch's
    simulated vector z of a source model `base` (model index j = k // stride)."""
    if isinstance(base, GroundTracking | OneWayUplink):
        cols, rate = np.flatnonzero(base.visible[j]), base.use_doppler
    elif isinstance(base, CrosslinkTracking):
        cols, rate = np.array([0]), bool(base.use[1])
    else:  # LCNS
        cols, rate = np.flatnonzero(base.tracked[k]), base.use_doppler
    n = cols.size
    return cols, z[:n], (z[n:2 * n] if rate else None)


def monte_carlo_segments(run, user_names: Sequence[str], first_links: dict, noise: str,
                         lcns_stride: int = 1) -> list[TdmSegment]:
    """The first dynamic Monte Carlo run's LCNS, ground and crosslink measurements (module
    docstring) from `first_links` (filter group -> simulated links) on the FilterRun `run`;
    LCNS at every `lcns_stride`-th filter epoch (the scenario grid, as the kinematic files)."""
    s = run.states
    T = len(s.epochs)
    out = []
    for group, links in first_links.items():
        for lk in links:
            inner = lk.model.inner
            base = getattr(inner, "inner", inner)
            stride = getattr(inner, "stride", 1)
            users = [user_names[group[a]] for a in lk.spacecraft]
            if isinstance(base, GroundTracking):
                tx, rx, path = list(base.stations), users, (1, 2, 1)
            elif isinstance(base, CrosslinkTracking):
                tx, rx, path = users[:1], users[1:], (1, 2, 1)
            elif isinstance(base, OneWayUplink):
                tx, rx, path = list(base.stations), users, (1, 2)
            elif isinstance(base, LcnsMeasurements) and base.sat_pos is s.sat_pos_m:
                tx, rx, path = list(s.sat_names), users, (1, 2)
            else:  # weak GNSS, uplink, shared clock
                continue
            rng = np.full((T, 1, len(tx)), np.nan)
            rate = np.full_like(rng, np.nan)
            keep = lcns_stride if tx == list(s.sat_names) else 1
            for k, (z, _) in lk.model.simulated.items():
                if z.size and k % keep == 0:
                    cols, r, rr = _mc_rows(base, k, k // stride, z)
                    rng[k, 0, cols] = r
                    if rr is not None:
                        rate[k, 0, cols] = rr
            segs = segments_from_measurements(s.epochs, tx, rx, rng, rate, path=path,
                                              time_system="UTC", noise=noise)
            if isinstance(base, GroundTracking):
                segs = [_receive_tagged(seg) for seg in segs]
            out += segs
    return out


def _receive_tagged(seg: TdmSegment) -> TdmSegment:
    """A ground model's values belong to the bounce epoch t_b of the sample: tag them at the
    receive epoch t_r = t_b + rho / c (the downlink light time to ~1 us: (rho_d - rho_u) / 2c
    and bias / c, i.e. mm of range at 1 km/s)."""
    ep, rho = seg.observations["RANGE"]
    shift = rho / C_MPS
    seg.observations = {k: (Epoch.from_tdb_s(np.asarray(e.tdb_s) + shift), v)
                        for k, (e, v) in seg.observations.items()}
    seg.comments.append("the ground model of the filter: geometric light time, range bias and "
                        "station error of the run, instantaneous range rate; tagged at t_b + "
                        "range / c")
    return seg
