"""Orchestration: a validated scenario -> an xarray dataset of geometry, signal and DOP.

scenario -> epochs -> satellite and user states in MOON_ICRF -> visibility and C/N0 ->
tracking -> DOP in each user's local frame -> dataset. The heavy lifting lives in the
numeric modules and the objects come from `lunanav.scenario.build`; this module wires the
stages together and writes the datasets.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
import xarray as xr
from tqdm import tqdm

from lunanav.core.constants import GM_MOON_M3S2
from lunanav.core.epochs import Epoch
from lunanav.core.frames import transform_states
from lunanav.core.version import __version__
from lunanav.estimation.precision import FilterConfig, covariance_analysis
from lunanav.geometry.dop import compute_dop
from lunanav.orbits.users import UserTrack
from lunanav.results.series_file import SeriesWriter, WriterThread, open_series
from lunanav.scenario.build import (
    build_payload,
    build_propagator,
    build_receiver,
    build_user_tracks,
    filter_config,
    sise_model,
    tracking_loops,
)
from lunanav.scenario.constellation import build_constellation, elements_frame_attributes
from lunanav.scenario.dynamic import (
    analyse_dynamic,
    dynamic_user_indices,
    merge_into,
    user_labels,
)
from lunanav.scenario.run_monte_carlo import consistency_verdict, monte_carlo
from lunanav.scenario.schema import LoadedScenario
from lunanav.scenario.sensors import analyse_sensors, annotate_precision, sensors_monte_carlo
from lunanav.scenario.standards import (
    add_filter_outputs,
    add_received_power,
    add_satellite_clock_relativity,
    signal_attrs,
)
from lunanav.scenario.stream import precision_series, run_streamed, stream_threads, streamable
from lunanav.scenario.terrain import (
    apply_terrain,
    occultation_radius,
    run_attrs_terrain,
    surface_horizons,
    terrain_outputs,
)
from lunanav.scenario.terrain_moving import apply_moving_terrain
from lunanav.signal.linkbudget import Payload, Receiver, assumption_attributes
from lunanav.signal.sise import SiseModel
from lunanav.signal.tracking import tracked_mask
from lunanav.signal.visibility import evaluate, pair_arrays


@dataclass
class States:
    """Everything upstream of the signal stage, on the scenario time grid (MOON_ICRF)."""

    epochs: Epoch
    epoch0: Epoch
    sat_names: list[str]
    sat_pos_m: np.ndarray  # (T,S,3)
    sat_vel_mps: np.ndarray  # (T,S,3)
    users: list[UserTrack]
    elevation_mask_rad: np.ndarray  # (U,)

    @property
    def user_pos_m(self) -> np.ndarray:
        return np.stack([u.pos_m for u in self.users], axis=1)

    @property
    def user_vel_mps(self) -> np.ndarray:
        return np.stack([u.vel_mps for u in self.users], axis=1)

    @property
    def user_axes(self) -> np.ndarray:
        return np.stack([u.axes for u in self.users], axis=1)


def compute_states(loaded: LoadedScenario, epochs: Epoch | None = None) -> States:
    sc = loaded.model.scenario
    epoch0 = Epoch.from_string(sc.start)
    if epochs is None:
        epochs = Epoch.grid(epoch0, sc.duration_s, sc.step_s)
    const = build_constellation(loaded)
    pos0, vel0 = const.initial_states(GM_MOON_M3S2)
    c = loaded.model.constellation
    # Elements hold at their own epoch (default: the scenario start); MOON_ME_AT_EPOCH freezes
    # the ME axes at that epoch.
    el_epoch = Epoch.from_string(c.epoch) if c.epoch else epoch0
    propagator = build_propagator(c.propagator, c.force_model, el_epoch, const.frame)
    pos, vel = propagator.propagate(pos0, vel0, epochs.elapsed_s(el_epoch))
    pos, vel = transform_states(pos, vel, const.frame, "MOON_ICRF", epochs, el_epoch)
    tracks, masks = build_user_tracks(loaded, epochs, epoch0)
    return States(epochs, epoch0, list(const.names), pos, vel, tracks, masks)


# ---------------------------------------------------------------------------------------------
# signal and DOP, chunked over time (bounded memory, progress bar)


def _signal_chunk(states: States, sl: slice, payload: Payload, receiver: Receiver,
                  horizons=None, loaded=None) -> dict:
    ax = states.user_axes[sl]
    vis = evaluate(
        states.sat_pos_m[sl], states.sat_vel_mps[sl], states.user_pos_m[sl],
        states.user_vel_mps[sl], ax, states.elevation_mask_rad, payload, receiver,
        occultation_radius(horizons, states.user_pos_m[sl]),
    )
    terrain = apply_terrain(horizons, vis.visible, vis.los_unit, ax)  # {} without [terrain]
    if loaded is not None:  # [terrain] for the orbit and trajectory users (terrain_moving)
        terrain = apply_moving_terrain(loaded, states.epochs[sl], terrain, vis.visible,
                                       vis.los_unit, states.user_pos_m[sl])
    return {**pair_arrays(vis, ax), **terrain}


def signal_arrays(
    loaded: LoadedScenario, states: States, progress: bool = False, chunk_epochs: int = 4096,
) -> dict:
    """Visibility, C/N0 and tracking (T,U,S) and DOP (T,U) for the states' time grid."""
    payload, receiver = build_payload(loaded), build_receiver(loaded)
    T = len(states.epochs)
    chunks = [slice(i, min(i + chunk_epochs, T)) for i in range(0, T, chunk_epochs)]
    iterator = chunks
    if progress and len(chunks) > 1:
        iterator = tqdm(chunks, desc="geometry", unit="chunk")
    horizons = surface_horizons(loaded)
    parts = [_signal_chunk(states, sl, payload, receiver, horizons, loaded) for sl in iterator]
    arrays = {k: np.concatenate([p[k] for p in parts], axis=0) for k in parts[0]}
    arrays["tracked"] = tracked_mask(
        arrays["cn0_dbhz"], arrays["visible"], receiver.tracking_threshold_dbhz,
        receiver.acquisition_threshold_dbhz,
    )
    arrays["dop"] = compute_dop(arrays.pop("los_local"), arrays["tracked"])
    return arrays


def _subsample(states: States, arrays: dict, stride: int) -> tuple[States, dict]:
    """Every `stride`-th epoch of a finer grid (the scenario grid inside the filter grid)."""
    if stride == 1:
        return states, arrays
    sl = slice(None, None, stride)
    coarse = States(
        states.epochs[sl], states.epoch0, states.sat_names, states.sat_pos_m[sl],
        states.sat_vel_mps[sl],
        [UserTrack(u.name, u.kind, u.pos_m[sl], u.vel_mps[sl], u.axes[sl], u.is_surface)
         for u in states.users],
        states.elevation_mask_rad,
    )
    out = {k: v[sl] for k, v in arrays.items() if k != "dop"}
    dop = arrays["dop"]
    out["dop"] = replace(dop, **{f.name: getattr(dop, f.name)[sl] for f in fields(dop)})
    return coarse, out


def run_geometry(loaded: LoadedScenario, states: States | None = None,
                 progress: bool = False) -> xr.Dataset:
    """Visibility, C/N0, tracking and DOP for every user and satellite over the time grid."""
    states = states or compute_states(loaded)
    arrays = signal_arrays(loaded, states, progress)
    return _dataset(loaded, states, arrays)


def _dataset(loaded, states: States, cat: dict) -> xr.Dataset:
    tracked, dop = cat["tracked"], cat["dop"]
    receiver = loaded.model.receiver
    users = [u.name for u in states.users]
    tus = ("time", "user", "satellite")
    tu = ("time", "user")
    cn0 = np.where(cat["visible"], cat["cn0_dbhz"], np.nan)
    ds = xr.Dataset(
        data_vars={
            "visible": (tus, cat["visible"],
                        {"long_name": "geometrically visible (Moon, mask, beam)"}),
            "tracked": (tus, tracked,
                        {"long_name": "visible and C/N0 at/above tracking threshold"}),
            "elevation_deg": (tus, cat["elevation_deg"], {
                "units": "deg", "long_name": "elevation above the user's local horizontal"}),
            "range_m": (tus, cat["range_m"], {"units": "m"}),
            "range_rate_mps": (tus, cat["range_rate_mps"], {"units": "m/s"}),
            "cn0_dbhz": (tus, cn0, {
                "units": "dB-Hz", "long_name": "carrier-to-noise density (NaN where not visible)"}),
            "n_visible": (tu, cat["visible"].sum(axis=-1).astype(np.int16)),
            "n_tracked": (tu, tracked.sum(axis=-1).astype(np.int16)),
            "fix": (tu, np.isfinite(dop.gdop),
                    {"long_name": "DOP solution available (>= 4 tracked, non-degenerate)"}),
            "gdop": (tu, dop.gdop), "pdop": (tu, dop.pdop), "hdop": (tu, dop.hdop),
            "vdop": (tu, dop.vdop), "tdop": (tu, dop.tdop),
            "sat_pos_m": (("time", "satellite", "xyz"), states.sat_pos_m,
                          {"units": "m", "frame": "MOON_ICRF"}),
            "sat_vel_mps": (("time", "satellite", "xyz"), states.sat_vel_mps,
                            {"units": "m/s", "frame": "MOON_ICRF"}),
            "user_pos_m": (("time", "user", "xyz"), states.user_pos_m,
                           {"units": "m", "frame": "MOON_ICRF"}),
            "user_vel_mps": (("time", "user", "xyz"), states.user_vel_mps,
                             {"units": "m/s", "frame": "MOON_ICRF"}),
        },
        coords={
            "time": ("time", states.epochs.utc_datetime64(), {"long_name": "UTC"}),
            "tdb_s": ("time", states.epochs.tdb_s,
                      {"units": "s", "long_name": "TDB seconds past J2000 (SPICE ET)"}),
            "user": ("user", users),
            "user_kind": ("user", [u.kind for u in states.users]),
            "user_phase": ("user", [u.phase for u in loaded.model.users]),
            "dop_frame": ("user", ["ENU" if u.is_surface
                                   else "local-horizontal (along, cross, radial-up)"
                                   for u in states.users]),
            "satellite": ("satellite", states.sat_names),
            "xyz": ("xyz", ["x", "y", "z"]),
        },
        attrs={
            "title": f"lunanav results: {loaded.model.scenario.name}",
            "scenario_name": loaded.model.scenario.name,
            "scenario_source": loaded.source,
            "scenario_toml": loaded.text,
            "lunanav_version": __version__,
            "start": loaded.model.scenario.start,
            "step_s": float(loaded.model.scenario.step_s),
            "tracking_threshold_dbhz": receiver.tracking_threshold_dbhz,
            "acquisition_threshold_dbhz": receiver.acquisition_threshold_dbhz,
            "frames": "positions in MOON_ICRF (Moon-centred, ICRF axes); DOP in each user's "
                      "local frame",
            "conventions": "HDOP/VDOP: surface users in East-North-Up; orbit/trajectory users in "
                           "the local horizontal plane (along-track, cross-track) and radial-up",
        },
    )
    # link-budget terms the seeds do not give (lunanav's assumptions), with their values
    ds.attrs.update(assumption_attributes(build_receiver(loaded), receiver.antenna_pattern is None))
    ds.attrs.update(elements_frame_attributes(loaded))  # MOON_OP elements only
    ds.attrs.update(signal_attrs(loaded))  # issue 14: time scale, signal preset, channel
    add_received_power(loaded, ds, build_receiver(loaded).t_sys_k)
    add_satellite_clock_relativity(loaded, ds)
    return terrain_outputs(loaded, ds, cat)


# ---------------------------------------------------------------------------------------------
# navigation precision (covariance issue): [filter] + [sise]


def sise_label(f) -> str:
    """One-line name of the SISE time model of a [filter] section (tables, captions, attrs):
    "white", "bias (age of data 3600 s)" or "gauss-markov (tau 3600 s)"."""
    if f.error_model == "bias":
        return f"bias (age of data {float(f.aod_s):g} s)"
    if f.error_model == "gauss-markov":
        return f"gauss-markov (tau {float(f.tau_s):g} s)"
    return "white"


@dataclass
class FilterRun:
    """Geometry on the filter grid, ready for one or many covariance analyses."""

    states: States
    arrays: dict

    @property
    def t_s(self) -> np.ndarray:
        return self.states.epochs.elapsed_s(self.states.epoch0)

    def analyse(self, loaded: LoadedScenario, sise: SiseModel | None = None,
                cfg: FilterConfig | None = None) -> dict:
        s = self.states
        res = covariance_analysis(
            self.t_s, s.sat_pos_m, s.sat_vel_mps, s.user_pos_m, s.user_vel_mps, s.user_axes,
            self.arrays["tracked"], self.arrays["cn0_dbhz"], cfg or filter_config(loaded),
            sise or sise_model(loaded), tracking_loops(loaded),
        )
        src = loaded.model.sources
        if src is not None and not src.lcns:  # no LCNS: the kinematic users have no source
            dyn_users = dynamic_user_indices(loaded)
            for j in (j for j in range(res["fixed"].shape[1]) if j not in dyn_users):
                for val in res.values():
                    if val.dtype.kind == "f":
                        val[:, j] = np.nan
                res["fixed"][:, j], res["no_update"][:, j] = False, True
                res["n_tracked"][:, j] = 0
        if dynamic_user_indices(loaded):  # [filter] model = "dynamic": users in orbit
            res = merge_into(res, analyse_dynamic(loaded, self, sise))
        if loaded.model.sensors is not None:  # [sensors]: LCNS + IMU + altimeter + DEM height
            res = analyse_sensors(loaded, self, res, sise, cfg)
        return res


def prepare_filter_run(loaded: LoadedScenario, progress: bool = False) -> FilterRun:
    sc, f = loaded.model.scenario, loaded.model.filter
    epoch0 = Epoch.from_string(sc.start)
    epochs = Epoch.grid(epoch0, sc.duration_s, f.step_s)
    states = compute_states(loaded, epochs)
    return FilterRun(states, signal_arrays(loaded, states, progress))


def precision_dataset(loaded: LoadedScenario, run: FilterRun, res: dict) -> xr.Dataset:
    """Precision time series at the filter rate, (time, user)."""
    units = {"_m": "m", "_mps": "m/s"}
    data = {}
    for key, val in res.items():
        if key in ("P", "P_formal") or key.startswith("_"):
            continue
        unit = next((u for suf, u in units.items() if key.endswith(suf)), None)
        attrs = {"units": unit} if unit else {}
        if key.startswith("formal_"):
            attrs["long_name"] = "what the white-SISE filter claims (seed-style)"
        data[key] = (("time", "user"), val, attrs)
    ds = xr.Dataset(
        data,
        coords={
            "time": ("time", run.states.epochs.utc_datetime64(), {"long_name": "UTC"}),
            "user": ("user", [u.name for u in run.states.users]),
            "user_phase": ("user", [u.phase for u in loaded.model.users]),
        },
        attrs={
            "title": f"lunanav precision: {loaded.model.scenario.name}",
            "error_model": loaded.model.filter.error_model,
            "sise_model": sise_label(loaded.model.filter),
            "process_noise_model": loaded.model.filter.process_noise_model,
            "filter_step_s": float(loaded.model.filter.step_s),
            "settle_s": float(loaded.model.filter.settle_s),
            "conventions": "3-sigma; local axes: East-North-Up for surface users, along-track "
                           "horizontal / cross-track / radial up for orbit and trajectory users; "
                           "horizontal = first two local axes, vertical = local up; "
                           "NaN before the first fix",
            "lunanav_version": __version__,
        },
    )
    ds.attrs.update(run_attrs_terrain(loaded))  # [terrain] runs: the DEM behind the tracking
    if "no_update" in ds:  # which epochs had a measurement update (plots draw gaps there)
        ds["no_update"].attrs = {"long_name": "no measurement update at this epoch: kinematic "
                                 "filter < min_sats tracked, dynamic filter before its first "
                                 "update; the figures are the propagated covariance"}
    if "fixed" in ds:
        ds["fixed"].attrs = {"long_name": "filter initialised (from the first fix on)"}
    add_filter_outputs(loaded, ds)  # issue 14: time transfer, SISE preset, clock model
    return _add_dynamic(loaded, run, res, ds)


def _add_dynamic(loaded, run, res: dict, ds: xr.Dataset) -> xr.Dataset:
    """Filter model and sources per user; the figures mapped [filter] predict_s past the end."""
    f = loaded.model.filter
    dyn = res.get("_dynamic")
    users = dyn.users if dyn is not None else []
    model, srcs, clocks = user_labels(loaded, res, ds.sizes["user"])
    ds = ds.assign_coords(filter_model=("user", model), sources=("user", srcs),
                          clock_source=("user", clocks))
    if "n_meas" in ds:
        ds["n_meas"].attrs = {"long_name": "measurements used per epoch (dynamic filter)"}
    for key in ds.data_vars:
        if key.startswith("n_") and key not in ("n_meas", "n_tracked"):
            ds[key].attrs = {"long_name": f"{key[2:]}: satellites / stations / links in use "
                             "(dynamic filter; NaN between the source's samples)"}
    if "weak_gnss_cn0_p50_dbhz" in ds:
        ds["weak_gnss_cn0_p50_dbhz"].attrs = {"units": "dB-Hz", "long_name": "median C/N0 "
                                              "of the tracked GPS/Galileo signals"}
    ds.attrs["filter_models"] = (
        "kinematic: the seed's EKF (position/velocity random walk, >= 4 satellites per update); "
        "dynamic: orbital dynamics + SNC (lunanav.scenario.dynamic), a solution from the first "
        "update on")
    if dyn is not None:
        ds.attrs["sigma_a_mps2"] = float(f.sigma_a_mps2)
        ds.attrs["consider_gain"] = f.consider_gain
        if f.sigma_a_predict_mps2 is not None:
            ds.attrs["sigma_a_predict_mps2"] = float(f.sigma_a_predict_mps2)
        ds.attrs["filter_dynamics"] = ("[filter] dynamics: " + str(f.dynamics.model_dump())
                                       if f.dynamics is not None else
                                       "each user's own force model (dynamic_nav)")
    if dyn is not None and dyn.predict_s > 0:
        when = run.states.epochs[-1].offset(dyn.predict_s).utc_iso(3)[0].removesuffix(" UTC")
        for key, val in dyn.predicted.items():
            full = np.full(len(model), np.nan)
            full[users] = val
            unit = "m/s" if key.endswith("_mps") else "m"
            name = key.replace("_3sigma", "_3sigma_predicted")
            ds[name] = (("user",), full, {
                "units": unit, "long_name": f"3-sigma mapped {dyn.predict_s:g} s past the end "
                f"({when} UTC) with the filter dynamics and SNC" + (
                    "; without the consider biases" if "noise" in key else "")})
        ds.attrs["predicted_utc"] = when
        ds.attrs["predict_s"] = dyn.predict_s
    return ds


PRECISION_OUTPUTS = (
    "pos_h_3sigma_m", "pos_v_3sigma_m", "pos_3d_3sigma_m", "vel_h_3sigma_mps",
    "vel_v_3sigma_mps", "clock_3sigma_m",
)


def report_index(loaded: LoadedScenario, epochs: Epoch) -> int:
    """Grid index of the summary instant: [filter] report_at, else the last epoch."""
    at = loaded.model.filter.report_at
    if at is None:
        return len(epochs) - 1
    t = Epoch.from_string(at).elapsed_s(epochs[0])[0]
    return int(np.argmin(np.abs(epochs.elapsed_s(epochs[0]) - t)))


@dataclass
class ScenarioResults:
    results: xr.Dataset
    precision: xr.Dataset | None = None
    monte_carlo_rows: list[dict] | None = None
    monte_carlo: xr.Dataset | None = None
    # user index -> (pseudorange m, rate m/s) (T, S) of the first kinematic Monte Carlo run on
    # the results grid (`keep_first_run`, for `lunanav run --tdm`)
    first_run: dict | None = None
    # the filter grid's geometry and true states (`keep_first_run`: the --tdm of the links)
    filter_run: FilterRun | None = None
    # filter group -> the first dynamic Monte Carlo run's simulated links (`keep_first_run`)
    first_links: dict | None = None
    # the full 1 Hz precision.nc already written by the streamed chain (`precision_path`),
    # under its temporary name until `lunanav.studies.run_outputs` moves it into place;
    # `precision` is then that file, opened lazily
    precision_file: Path | None = None


def run_scenario(loaded: LoadedScenario, progress: bool = False,
                 keep_first_run: bool = False,
                 precision_path: Path | None = None) -> ScenarioResults:
    """The main job: everything `lunanav run` computes for a scenario. `precision_path`
    (the run's precision.nc): a streamed run's full series is written there as it advances
    (`ScenarioResults.precision_file`) instead of being held in memory."""
    if loaded.model.filter is None:
        return ScenarioResults(run_geometry(loaded, progress=progress))
    if streamable(loaded):  # kinematic users only: chunked over time (lunanav.scenario.stream)
        return _run_streamed(loaded, progress, precision_path=precision_path)
    run = prepare_filter_run(loaded, progress)
    res = run.analyse(loaded)
    prec = precision_dataset(loaded, run, res)
    if loaded.model.sensors is not None:
        prec = annotate_precision(loaded, res, prec)
    stride = round(loaded.model.scenario.step_s / loaded.model.filter.step_s)
    states, arrays = _subsample(run.states, run.arrays, stride)
    ds = _dataset(loaded, states, arrays)
    for key in PRECISION_OUTPUTS:
        ds[key] = (("time", "user"), prec[key].values[::stride], prec[key].attrs)
    out = ScenarioResults(ds, prec, filter_run=run if keep_first_run else None)
    if loaded.model.filter.monte_carlo_runs > 0:
        first = {} if keep_first_run else None
        out.first_links = {} if keep_first_run else None
        out.monte_carlo_rows, out.monte_carlo = monte_carlo(loaded, run, progress, first,
                                                            out.first_links)
        if first:
            out.first_run = {j: (pr[::stride], rr[::stride]) for j, (pr, rr) in first.items()}
        if loaded.model.sensors is not None:
            out.monte_carlo_rows, out.monte_carlo = sensors_monte_carlo(
                loaded, run, out.monte_carlo_rows, out.monte_carlo, consistency_verdict)
    return out


def _run_streamed(loaded: LoadedScenario, progress: bool, chunk_epochs: int | None = None,
                  precision_path: Path | None = None) -> ScenarioResults:
    """run_scenario's kinematic path, streamed: the same datasets in bounded memory."""
    if precision_path is not None and precision_series(loaded) == "full":
        return _run_streamed_to_file(loaded, progress, chunk_epochs, Path(precision_path))
    sr = run_streamed(loaded, progress, chunk_epochs)
    epoch0 = Epoch.from_string(loaded.model.scenario.start)
    coarse = States(sr.coarse_epochs, epoch0, sr.sat_names, sr.sat_pos_m, sr.sat_vel_mps,
                    sr.users, sr.elevation_mask_rad)
    prec = precision_dataset(loaded, FilterRun(replace(coarse, epochs=sr.precision_epochs), {}),
                             sr.res)
    prec.attrs["precision_series"] = precision_series(loaded)
    if precision_series(loaded) == "decimated":  # the filter ran at step_s, kept at this step
        prec.attrs["precision_step_s"] = float(loaded.model.scenario.step_s)
    ds = _dataset(loaded, coarse, sr.arrays)
    stride = round(loaded.model.scenario.step_s / loaded.model.filter.step_s)
    step = stride if precision_series(loaded) == "full" else 1
    for key in PRECISION_OUTPUTS:
        ds[key] = (("time", "user"), prec[key].values[::step], prec[key].attrs)
    return ScenarioResults(ds, prec)


def _series_sink(loaded: LoadedScenario, path: Path):
    """A SeriesWriter for precision.nc and the stream's sink feeding it: each chunk's rows
    become the dataset `precision_dataset` builds for those epochs (same variables and
    attributes as the whole series'), written in time order, on one writer thread when the
    run has more than one (`series_file.WriterThread`: built and deflated there, overlapping
    the next chunk), inline with one."""
    sc, f = loaded.model.scenario, loaded.model.filter
    epoch0 = Epoch.from_string(sc.start)
    writer = SeriesWriter(path, Epoch.grid(epoch0, sc.duration_s, f.step_s).utc_datetime64())
    jobs = WriterThread(inline=stream_threads() == 1)

    def write(epochs: Epoch, tracks: list[UserTrack], res: dict) -> None:
        chunk = precision_dataset(
            loaded, FilterRun(States(epochs, epoch0, [], None, None, tracks, None), {}), res)
        chunk.attrs["precision_series"] = "full"
        writer.write(chunk)

    def sink(epochs: Epoch, tracks: list[UserTrack], res: dict) -> None:
        jobs.submit(write, epochs, tracks, res)

    return writer, jobs, sink


def _run_streamed_to_file(loaded: LoadedScenario, progress: bool, chunk_epochs: int | None,
                          path: Path) -> ScenarioResults:
    """The streamed run with the full series written to a temporary precision.nc as the
    stream advances (lunanav.results.series_file); removed if anything fails."""
    writer, jobs, sink = _series_sink(loaded, path)
    try:
        sr = run_streamed(loaded, progress, chunk_epochs, sink)
        jobs.close()
        tmp = writer.finish()
    except BaseException:
        try:
            jobs.close()  # the writer thread stopped before the file is removed
        except BaseException:  # noqa: S110 - the stream's own exception is re-raised
            pass
        writer.abort()
        raise
    epoch0 = Epoch.from_string(loaded.model.scenario.start)
    coarse = States(sr.coarse_epochs, epoch0, sr.sat_names, sr.sat_pos_m, sr.sat_vel_mps,
                    sr.users, sr.elevation_mask_rad)
    on_grid = precision_dataset(loaded, FilterRun(coarse, {}), sr.res)  # the results grid
    ds = _dataset(loaded, coarse, sr.arrays)
    for key in PRECISION_OUTPUTS:
        ds[key] = (("time", "user"), on_grid[key].values, on_grid[key].attrs)
    return ScenarioResults(ds, open_series(tmp), precision_file=tmp)
