"""The fused filter's nonlinear Monte Carlo figures of docs/validation.md ("Lander and rover
sensor fusion", "Nonlinear Monte Carlo"): the bundled descent with [sensors] replaced row by
row, the predicted 3-sigma at touchdown beside the Monte Carlo's (3 x RMS over the runs of the
nonlinear truth, lunanav.estimation.fusion_truth), NEES / NIS over the descent.

    python bench/sensor_fusion_mc.py [runs]     # default 100 runs (several minutes on 2 cores)
"""

from __future__ import annotations

import sys
import tomllib

import numpy as np

from lunanav.estimation import ekf
from lunanav.estimation.consistency import chi2_bounds, fraction_inside
from lunanav.scenario.load import resolve_scenario_path, validate_scenario_dict
from lunanav.scenario.run import prepare_filter_run
from lunanav.scenario.sensors import _fuse_users, _local_errors, _run_mean

IMU = {"imu": "ln-200s"}
ALT = {**IMU, "altimeter": {}}
ALL = {**ALT, "height_aiding": {}}
CASES = {
    "LCNS + IMU (no altimeter)": ("lcns-landing", IMU),
    "LCNS + IMU + altimeter (DEM 100 m)": ("lcns-landing", ALT),
    "LCNS + IMU + altimeter + DEM height (DEM 100 m; lcns-landing-fusion)": ("lcns-landing", ALL),
    "same, DEM 3 m": ("lcns-landing", {**ALL, "sigma_dem_m": 3.0}),
    "same (DEM 100 m), altimeter body-fixed along the thrust axis": (
        "lcns-landing", {**ALL, "altimeter": {"boresight": "body"}}),
    "same, body-fixed 15 deg off the thrust axis": (
        "lcns-landing", {**ALL, "altimeter": {"boresight": "body", "off_axis_deg": 15.0}}),
    "LCNS + altimeter + DEM height, constant velocity, DEM 3 m": (
        "lcns-landing", {"altimeter": {}, "height_aiding": {}, "sigma_dem_m": 3.0}),
    "4 satellites: LCNS + IMU": ("lcns-landing-4sat", IMU),
    "4 satellites: LCNS + IMU + altimeter + DEM height (DEM 100 m)": ("lcns-landing-4sat", ALL),
}


def case(name: str, sensors: dict, runs: int) -> str:
    path = resolve_scenario_path(name)
    d = tomllib.loads(path.read_text())
    d["sensors"] = sensors
    loaded = validate_scenario_dict(d, str(path), path.parent)
    run = prepare_filter_run(loaded, False)
    o, _, geo = _fuse_users(loaded, run, runs)[0]
    axes = run.states.user_axes[:, 0]
    sq = _local_errors(o["err"], axes)
    sig = {k: 3.0 * np.sqrt(o["var"][-1, ekf.LOCAL_NAMES.index(k)]) for k in ("pos_h", "pos_v")}
    mc = {k: 3.0 * np.sqrt(np.mean(sq[k][:, -1])) for k in ("pos_h", "pos_v")}
    hag = ""
    if "bias_var" in o and np.isfinite(o["bias_var"][-1]):
        b = o["err"][:, -1, -1]
        e_hag = o["err"][:, -1, 0:3] @ geo.height_H_r[-1] - b
        hag = f"{3 * np.sqrt(o['hag_var'][-1]):.2f} / {3 * np.sqrt(np.mean(e_hag**2)):.2f} m"
    live = o["fixed"]
    lo, hi = chi2_bounds(o["n"], runs)
    nees, nis = _run_mean(o["nees"]), _run_mean(o["nis"])
    nlo, nhi = chi2_bounds(np.maximum(o["nis_dof"], 1), runs)
    return (f"{sig['pos_h']:.1f} / {mc['pos_h']:.1f} m | {sig['pos_v']:.1f} / {mc['pos_v']:.1f} m"
            f" | {hag or '-'} | {np.nanmean(nees[live]):.1f} ({o['n']} states, {lo:.1f}-{hi:.1f})"
            f", {100 * fraction_inside(nees, lo, hi, live):.0f} % | "
            f"{100 * fraction_inside(nis, nlo, nhi, live & (o['nis_dof'] > 0)):.0f} %")


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    print(f"{runs} runs; predicted / Monte Carlo 3-sigma at touchdown")
    print("| case | horizontal | vertical | height above ground | NEES mean (bounds), inside "
          "| NIS inside |")
    for label, (name, sensors) in CASES.items():
        print(f"| {label} | {case(name, sensors, runs)} |", flush=True)


if __name__ == "__main__":
    main()
