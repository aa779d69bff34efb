"""[sensors] in a run: LCNS + IMU + radar altimeter + DEM height aiding (issue 13, section 2).

`lunanav.scenario.sensors_checks` holds the one-line checks of the section (light: `lunanav
validate` imports it), `analyse_sensors` replaces the
kinematic filter's figures of the users that carry the sensors with those of
:func:`lunanav.estimation.fusion.fusion_covariance`, `annotate_precision` states the
assumptions in precision.nc, and `sensors_monte_carlo` runs the fused filter's Monte Carlo
with a nonlinear truth (:mod:`lunanav.estimation.fusion_truth`; NEES / NIS,
:mod:`lunanav.estimation.consistency`).

The trajectory of a user is given on the 1737.4 km sphere; for the DEM sensors it is lowered
radially by the DEM height under its last point (a lander touches down on the DEM, a surface
user stands at its ``height_m`` above the DEM).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from lunanav.core.frames import MOON_ME, rotation_to_icrf, xyz_to_latlon
from lunanav.estimation import ekf
from lunanav.estimation.consistency import chi2_bounds, fraction_inside
from lunanav.estimation.fusion import fusion_covariance, fusion_geometry
from lunanav.estimation.fusion_truth import nonlinear_monte_carlo
from lunanav.estimation.precision import LOCAL_KEYS, measurement_variances
from lunanav.scenario.build import (
    filter_config,
    fusion_spec,
    sensor_terrain,
    sise_model,
    tracking_loops,
)
from lunanav.scenario.schema import LoadedScenario
from lunanav.scenario.sensors_checks import sensor_user_indices

SENSOR_FLAGS = {"imu_used": "IMU drives the prediction",
                "altimeter_used": "radar altimeter update at this epoch",
                "height_aiding_used": "DEM height constraint at this epoch",
                "velocimeter_used": "Doppler velocimeter update at this epoch"}


def _ground_offset_m(terrain, pos_icrf_last, R_last) -> float:
    """DEM height under the user's last point (m above the sphere)."""
    lat, lon, _ = xyz_to_latlon(R_last.T @ pos_icrf_last, terrain.radius_m)
    return float(terrain.height_m(lat, lon))


def _fuse_users(loaded: LoadedScenario, run, n_runs: int = 0, sise=None, cfg=None) -> dict:
    """user index -> (fusion_covariance output, FusionSpec, FusionGeometry); ``sise`` /
    ``cfg`` override the scenario's (a SISE sweep), as in FilterRun.analyse."""
    s, tracked = run.states, run.arrays["tracked"]
    terrain = sensor_terrain(loaded)
    spec, cfg = fusion_spec(loaded, terrain), cfg or filter_config(loaded)
    R, _ = rotation_to_icrf(MOON_ME, s.epochs)
    var_pr, var_rr = measurement_variances(run.arrays["cn0_dbhz"], tracked,
                                           tracking_loops(loaded))
    sise_var = (sise or sise_model(loaded)).consider_variances()
    pos, vel, axes = s.user_pos_m, s.user_vel_mps, s.user_axes
    out = {}
    for j in sensor_user_indices(loaded):
        off = _ground_offset_m(terrain, pos[-1, j], R[-1])
        geo = fusion_geometry(spec, terrain, run.t_s, pos[:, j], vel[:, j], R, off)
        o = fusion_covariance(spec, cfg, run.t_s, s.sat_pos_m, s.sat_vel_mps, pos[:, j],
                              vel[:, j], axes[:, j], tracked[:, j], var_pr[:, j],
                              var_rr[:, j], sise_var, geo, record=n_runs > 0)
        if n_runs:  # the Monte Carlo: nonlinear truth, strapdown, error-state filter
            rng = np.random.default_rng(loaded.model.filter.seed + j)
            o.update(nonlinear_monte_carlo(spec, run.t_s, s.sat_pos_m, s.sat_vel_mps,
                                           pos[:, j], vel[:, j], tracked[:, j], geo, o,
                                           terrain, R, off, n_runs, rng))
        out[j] = (o, spec, geo)
    return out


def analyse_sensors(loaded: LoadedScenario, run, res: dict, sise=None, cfg=None) -> dict:
    """The kinematic results ``res`` with the sensor users' columns from the fused filter,
    plus (T, U) flags ``imu_used``, ``altimeter_used``, ``height_aiding_used`` and
    ``attitude_3sigma_deg``, ``terrain_bias_3sigma_m``, ``altimeter_range_m``."""
    T, U = res["fixed"].shape
    for key in SENSOR_FLAGS:
        res[key] = np.zeros((T, U), bool)
    for key in ("attitude_3sigma_deg", "terrain_bias_3sigma_m", "height_above_ground_3sigma_m",
                "altimeter_range_m"):
        res[key] = np.full((T, U), np.nan)
    labels = ["LCNS"] * U
    for j, (o, spec, geo) in _fuse_users(loaded, run, 0, sise, cfg).items():
        for key, col in LOCAL_KEYS.items():
            res[key][:, j] = 3.0 * np.sqrt(o["var"][:, ekf.LOCAL_NAMES.index(col)])
        res["no_update"][:, j], res["fixed"][:, j] = o["no_update"], o["fixed"]
        res["imu_used"][:, j] = o["fixed"] & (spec.imu is not None)
        res["altimeter_used"][:, j] = o["used"][:, 1]
        res["height_aiding_used"][:, j] = o["used"][:, 2]
        res["velocimeter_used"][:, j] = o["used"][:, 3]
        res["attitude_3sigma_deg"][:, j] = np.degrees(3.0 * np.sqrt(o["att_var"]))
        res["terrain_bias_3sigma_m"][:, j] = 3.0 * np.sqrt(o["bias_var"])
        res["height_above_ground_3sigma_m"][:, j] = 3.0 * np.sqrt(o["hag_var"])
        res["altimeter_range_m"][:, j] = np.where(o["used"][:, 1], geo.alt_range_m, np.nan)
        labels[j] = spec.label()
    res["_sensor_labels"] = labels
    return res


HEIGHT_STATISTICAL = (
    "DEM height row by statistical linearisation (SITAN, Hostetler & Andreas 1983): grad g "
    "and the DEM representation error s_lin^2 = E[(dg - H dr)^2] over the predicted position "
    "covariance about the truth's departure from the reference (3-D Gauss-Hermite), var = "
    "sigma_mast^2 + s_lin^2, the row once per s_lin's correlation time sqrt(tr P_rr / "
    "tr P_vv) (lunanav.estimation.height_aiding)")
HEIGHT_REFERENCE = (
    "DEM height row linearised at the reference trajectory (gradient by central differences "
    "over half a DEM pixel), var = sigma_mast^2, every epoch: no DEM representation error "
    "(consistent for the landing's touchdown row; a rover wandering over a coarse DEM needs "
    "linearisation = \"statistical\", docs/terrain_and_sensors.md)")


def annotate_precision(loaded: LoadedScenario, res: dict, prec: xr.Dataset) -> xr.Dataset:
    """The sensors per user and the assumptions behind the fused figures, in precision.nc."""
    s = loaded.model.sensors
    terrain = sensor_terrain(loaded)
    labels = res["_sensor_labels"]
    prec = prec.assign_coords(sensors=("user", labels))
    if "filter_model" in prec.coords:  # the summary's "filter: sources" column
        fused = [lab != "LCNS" for lab in labels]
        prec = prec.assign_coords(
            filter_model=("user", ["fused" if f else str(m) for f, m in
                                   zip(fused, prec["filter_model"].values)]),
            sources=("user", [lab.replace(" + ", "+").lower() if f else str(x) for f, lab, x in
                              zip(fused, labels, prec["sources"].values)]))
    for key, text in SENSOR_FLAGS.items():
        prec[key].attrs = {"long_name": text}
    prec["attitude_3sigma_deg"].attrs = {"units": "deg", "long_name": "3-sigma attitude "
                                         "error, root-sum-square of the three axes (IMU)"}
    prec["terrain_bias_3sigma_m"].attrs = {"units": "m", "long_name": "3-sigma of the "
                                           "terrain-bias state (true ground minus DEM)"}
    prec["height_above_ground_3sigma_m"].attrs = {
        "units": "m", "long_name": "3-sigma of the height above the true ground (DEM height "
        "gradient . position error minus the terrain-bias state): what the altimeter and the "
        "DEM constrain"}
    alt = s.altimeter
    body = alt is not None and alt.boresight == "body"
    pointing = (f"body-fixed boresight {alt.off_axis_deg:g} deg off -z (the thrust axis), "
                "turned by the attitude (pointing error = attitude error)" if body
                else "local nadir")
    prec["altimeter_range_m"].attrs = {"units": "m", "long_name": "nominal altimeter slant "
                                       f"range ({'body boresight' if body else 'nadir'}) to "
                                       "the DEM where it updates"}
    prec.attrs.update({
        "sensors": str(_sensors_dump(s)),
        "sensors_dem": f"{terrain.name}, sigma {terrain.sigma_m:g} m (terrain-bias state, "
                       f"Gauss-Markov over {s.terrain_correlation_m or terrain.pixel_m:.0f} m)",
        "sensors_assumptions": (
            "fused filter (lunanav.estimation.fusion): IMU error states drive the prediction "
            "(psi-angle model, Van Loan; attitude: body z along the nominal specific force); "
            + ("altimeter along the local nadir to the DEM, pointing known; " if not body else
               f"altimeter along a {pointing}; ")
            + "DEM error as a "
            "terrain-bias state; tight coupling: every tracked satellite updates once the "
            "filter has started at the first fix (>= min_sats); white SISE; the trajectory "
            "lowered radially onto the DEM at its last point"),
    })
    if s.height_aiding is not None:  # the height row's model decides the vertical figures
        prec.attrs["sensors_height_aiding"] = (HEIGHT_STATISTICAL if s.height_aiding
                                               .linearisation == "statistical"
                                               else HEIGHT_REFERENCE)
    return prec


def _sensors_dump(s) -> dict:
    """[sensors] as a dict for the attribute, the altimeter's pointing keys left out at their
    defaults (nadir, 0 deg: the attribute as before they existed)."""
    out = s.model_dump(exclude_none=True)
    alt = out.get("altimeter")
    if alt is not None and alt.get("boresight") == "nadir" and alt.get("off_axis_deg") == 0.0:
        alt.pop("boresight")
        alt.pop("off_axis_deg")
    ha = out.get("height_aiding")
    if ha is not None and ha.get("linearisation") == "reference":  # its default, as before
        ha.pop("linearisation")
    vm = out.get("velocimeter")
    if vm is not None and vm.get("second_order") is False:
        vm.pop("second_order")
    return out


def _local_errors(err, axes):
    """(N, T, 8) squared local errors [h, v, 3d] for pos and vel from (N, T, n) errors."""
    pl = np.einsum("tij,ntj->nti", axes, err[..., 0:3])
    vl = np.einsum("tij,ntj->nti", axes, err[..., 3:6])
    return {"pos_h": (pl[..., :2] ** 2).sum(-1), "pos_v": pl[..., 2] ** 2,
            "pos_3d": (pl**2).sum(-1), "vel_h": (vl[..., :2] ** 2).sum(-1),
            "vel_3d": (vl**2).sum(-1)}


def _run_mean(x: np.ndarray) -> np.ndarray:
    """Run average per epoch (N, T) -> (T,), NaN where no run has a value (before the fix)."""
    ok = np.isfinite(x)
    n = ok.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.where(ok, x, 0.0).sum(axis=0) / n, np.nan)


def sensors_monte_carlo(loaded: LoadedScenario, run, rows: list[dict], ds: xr.Dataset,
                        verdict) -> tuple[list[dict], xr.Dataset]:
    """Rows and series of the sensor users replaced by the fused filter's Monte Carlo."""
    n_runs = loaded.model.filter.monte_carlo_runs
    s = run.states
    series = {}
    for j, (o, spec, _) in _fuse_users(loaded, run, n_runs).items():
        name = s.users[j].name
        live = o["fixed"]
        lo, hi = chi2_bounds(o["n"], n_runs)
        nees, nis = _run_mean(o["nees"]), _run_mean(o["nis"])
        nis_lo, nis_hi = chi2_bounds(np.maximum(o["nis_dof"], 1), n_runs)
        sq = _local_errors(o["err"], s.user_axes[:, j])
        row = {"user": name, "filter": f"fused ({spec.label()})", "runs": n_runs,
               "status": "ok", "nees_dof": o["n"], "batch_init_s": 0.0, "joint_with": "none",
               "nees_mean": float(np.nanmean(nees[live])),
               "nees_consider_mean": float(np.nanmean(nees[live])),
               "nees_bound_lo": float(lo), "nees_bound_hi": float(hi),
               "nees_fraction_inside": fraction_inside(nees, lo, hi, live),
               "nees_consider_fraction_inside": fraction_inside(nees, lo, hi, live),
               "nees_pos_mean": np.nan, "nees_pos_bound_lo": np.nan,
               "nees_pos_bound_hi": np.nan, "nees_pos_fraction_inside": np.nan,
               "nis_fraction_inside": fraction_inside(nis, nis_lo, nis_hi,
                                                      live & (o["nis_dof"] > 0)),
               "clock_source": "lcns"}
        for key, val in sq.items():
            rms = np.sqrt(np.mean(val, axis=0))
            sigma = np.sqrt(o["var"][:, ekf.LOCAL_NAMES.index(key)])
            row[f"rms_over_sigma_{key}"] = float(np.nanmean(rms[live] / sigma[live]))
            series.setdefault(f"rms_{key}", {})[name] = rms
            series.setdefault(f"sigma_{key}", {})[name] = sigma
        row["verdict"] = verdict(row)
        for key, val in (("nees_mean", nees), ("nees_consider_mean", nees), ("nis_mean", nis),
                         ("nees_pos_mean", np.full(len(nees), np.nan))):
            series.setdefault(key, {})[name] = val
        rows = [row if r["user"] == name else r for r in rows]
    if not series:
        return rows, ds
    for key, per_user in series.items():
        if key not in ds:
            continue
        for name, val in per_user.items():
            if name in ds["user"].values:
                ds[key].loc[{"user": name}] = val
    ds.attrs["sensors"] = (
        "fused users: nonlinear Monte Carlo (lunanav.estimation.fusion_truth): true IMU "
        "outputs from the reference trajectory and its attitude (point-mass gravity), "
        "corrupted by the IMU error model, strapdown mechanisation in MOON_ICRF, LCNS / "
        "altimeter (ray march to the DEM) / DEM height / velocimeter measurements of the true "
        "state, closed-loop error-state filter; gains and covariance linearised along the "
        "reference trajectory; without an IMU the truth is the reference plus the filter's "
        "random-acceleration process; clock and terrain error from the filter's models")
    return rows, ds
