"""The Monte Carlo of a scenario run ([filter] monte_carlo_runs > 0): the kinematic users' and
the dynamic users' filters on simulated measurements, with their consistency verdicts.
`run` is the `lunanav.scenario.run.FilterRun` of the scenario (states, filter grid, arrays)."""

from __future__ import annotations

import numpy as np
import xarray as xr

from lunanav.core.ephemeris import default_ephemeris
from lunanav.estimation.dynamic_montecarlo import run_dynamic_monte_carlo
from lunanav.estimation.montecarlo import run_monte_carlo
from lunanav.scenario.build import (
    filter_config,
    sise_model,
    tracking_loops,
)
from lunanav.scenario.dynamic import (
    dynamic_user_indices,
    filter_groups,
    group_filter,
)
from lunanav.scenario.schema import LoadedScenario
from lunanav.scenario.standards import (
    OUTPUT_TIME_SCALE,
)


def monte_carlo(loaded: LoadedScenario, run, progress: bool = False,
                first_runs: dict | None = None,
                first_links: dict | None = None) -> tuple[list[dict], xr.Dataset]:
    """[filter] monte_carlo_runs > 0: the actual EKF on simulated noisy measurements (seeded),
    per user: RMS error against the predicted sigma and NEES/NIS chi-square consistency.
    Kinematic users: `lunanav.estimation.montecarlo` (LCNS, the seed's filter); dynamic users:
    `lunanav.estimation.dynamic_montecarlo` (every source of the user, the orbit EKF).
    `first_runs` (a dict) receives user index -> (pseudorange m, rate m/s) (T, S) of the
    first kinematic run, on the filter grid (the TDM export); `first_links` (a dict) receives
    filter group -> the first dynamic run's simulated links (`run_dynamic_monte_carlo`)."""
    f, s = loaded.model.filter, run.states
    rows, series = [], {}
    dynamic = dynamic_user_indices(loaded)
    no_lcns = loaded.model.sources is not None and not loaded.model.sources.lcns
    dyn_mc = _dynamic_monte_carlo(loaded, run, progress, first_links) if dynamic else {}
    for j, user in enumerate(s.users):
        if j in dynamic:
            row, mc = dyn_mc[j]
            rows.append(row)
            if mc is None:
                continue
        elif no_lcns:
            rows.append({"user": user.name, "filter": "kinematic", "runs": 0,
                         "status": "not run: no measurement source (lcns = false)"})
            continue
        elif not (run.arrays["tracked"][:, j].sum(axis=-1) >= 4).any():
            rows.append({"user": user.name, "filter": "kinematic", "runs": f.monte_carlo_runs,
                         "status": "no fix"})
            continue
        else:
            mc = run_monte_carlo(
                run.t_s, s.sat_pos_m, s.sat_vel_mps, s.user_pos_m, s.user_vel_mps, s.user_axes,
                run.arrays["tracked"], run.arrays["cn0_dbhz"], filter_config(loaded),
                sise_model(loaded), tracking_loops(loaded), n_runs=f.monte_carlo_runs,
                seed=f.seed + j, user=j,
            )
            if first_runs is not None:
                first_runs[j] = (mc.first_run_pr_m, mc.first_run_rr_mps)
            row = {"user": user.name, "filter": "kinematic", "runs": f.monte_carlo_runs,
                   "status": "ok", "nees_dof": 8, "batch_init_s": 0.0, "joint_with": "none",
                   "nees_mean": float(np.nanmean(mc.nees_mean[mc.k0:])),
                   "nees_consider_mean": float(np.nanmean(mc.nees_consider_mean[mc.k0:])),
                   "nees_bound_lo": float(mc.nees_bounds[0]),
                   "nees_bound_hi": float(mc.nees_bounds[1]),
                   "nees_fraction_inside": mc.nees_fraction_inside,
                   "nees_consider_fraction_inside": mc.nees_consider_fraction_inside,
                   "nees_pos_mean": np.nan, "nees_pos_bound_lo": np.nan,
                   "nees_pos_bound_hi": np.nan, "nees_pos_fraction_inside": np.nan,
                   "nis_fraction_inside": mc.nis_fraction_inside, "clock_source": "lcns"}
            row.update({f"rms_over_sigma_{k}": float(v) for k, v in mc.rms_ratio.items()})
            row["verdict"] = consistency_verdict(row)
            rows.append(row)
        # run-average series; "own" and "consider" covariances as in the rows
        dyn = j in dynamic
        for name in ("pos_h", "pos_v", "pos_3d", "vel_h", "vel_3d"):
            series.setdefault(f"rms_{name}", {})[user.name] = mc.rms[name]
            series.setdefault(f"sigma_{name}", {})[user.name] = mc.sigma[name]
        for key, val in (("nees_mean", mc.nees_formal_mean if dyn else mc.nees_mean),
                         ("nees_consider_mean", mc.nees_mean if dyn else mc.nees_consider_mean),
                         ("nees_pos_mean",
                          mc.nees_pos_mean if dyn else np.full(len(mc.t_s), np.nan)),
                         ("nis_mean", mc.nis_mean)):
            series.setdefault(key, {})[user.name] = val
    users = [u for u in (x.name for x in s.users) if u in series.get("nees_mean", {})]
    ds = xr.Dataset(
        {k: (("time", "user"), np.stack([v[u] for u in users], axis=1)) for k, v in series.items()},
        coords={"time": s.epochs.utc_datetime64(), "user": users},
        attrs={"runs": f.monte_carlo_runs, "seed": f.seed, "error_model": f.error_model,
               "time_scale": OUTPUT_TIME_SCALE,
               "conventions": "run averages: rms_* the RMS error over the runs, sigma_* the "
                              "predicted 1-sigma (consider terms included), local axes; "
                              "nees_mean with the filter's own covariance, nees_consider_mean "
                              "with the one carrying the consider terms (kinematic: 8 states, "
                              "dynamic: the 6 orbit states), nees_pos_mean the dynamic "
                              "filter's 3-D position, nis_mean the innovations'; dynamic users: "
                              "NaN outside the statistics' epochs (first update, settle_s)"},
    ) if users else xr.Dataset()
    return rows, ds


INSIDE_MIN = 0.8  # share of epochs inside the 95 % chi-square bounds for "consistent"


def consistency_verdict(row: dict) -> str:
    """'consistent' when the NEES with the covariance carrying the consider terms (the
    kinematic analysis's reported one; each dynamic run's own, consider terms included) and the
    NIS are inside their bounds on at least INSIDE_MIN of the epochs; 'not tested' without
    epochs for one of them."""
    keys = (("NEES", "nees_consider_fraction_inside"), ("NIS", "nis_fraction_inside"))
    untested = [name for name, key in keys if not np.isfinite(row[key])]
    if untested:
        return f"not tested: no {' or '.join(untested)} epoch"
    bad = [name for name, key in keys if not row[key] >= INSIDE_MIN]
    if not bad:
        return "consistent"
    return (f"inconsistent: {' and '.join(bad)} inside the chi-square bounds on fewer than "
            f"{INSIDE_MIN:.0%} of the epochs")


def _dynamic_monte_carlo(loaded: LoadedScenario, run, progress: bool,
                         first_links: dict | None = None) -> dict:
    """user index -> (row, DynamicMonteCarloResult or None) for the dynamic users (a
    crosslinked pair: one joint filter, a row per user)."""
    f, s = loaded.model.filter, run.states
    eph = default_ephemeris()
    out = {}
    for group in filter_groups(loaded):
        gf = group_filter(loaded, run, group, eph)
        if not gf.links:
            for j in group:
                out[j] = ({"user": s.users[j].name, "filter": "dynamic", "runs": 0,
                           "status": "not run: no measurement source reaches this user"}, None)
            continue
        g = list(group)
        keep = [] if first_links is not None else None
        try:
            results = run_dynamic_monte_carlo(
                gf, np.swapaxes(s.user_pos_m[:, g], 0, 1),
                np.swapaxes(s.user_vel_mps[:, g], 0, 1), np.swapaxes(s.user_axes[:, g], 0, 1),
                sigma_a_mps2=f.sigma_a_mps2, consider_gain=f.consider_gain,
                n_runs=f.monte_carlo_runs, seed=f.seed + group[0], batch_s=f.batch_init_s,
                settle_s=f.settle_s, progress=progress, first_run=keep)
        except ValueError as exc:  # e.g. the batch arc holds every measurement
            reason = str(exc)
            reason = (reason.removeprefix("run_dynamic_monte_carlo: ")
                      if reason.startswith("run_dynamic_monte_carlo: ")
                      else f"numerical failure ({type(exc).__name__}: {reason})")
            for j in group:
                out[j] = ({"user": s.users[j].name, "filter": "dynamic", "runs": 0,
                           "status": f"not run: {reason}"}, None)
            continue
        if keep:
            first_links[tuple(group)] = keep
        for j, mc in zip(group, results):
            live = slice(mc.k0, None)
            row = {"user": s.users[j].name, "filter": "dynamic", "runs": f.monte_carlo_runs,
                   "status": "ok", "nees_dof": 6, "batch_init_s": f.batch_init_s,
                   "joint_with": "+".join(s.users[i].name for i in group if i != j) or "none",
                   "nees_mean": float(np.nanmean(mc.nees_formal_mean[live])),
                   "nees_consider_mean": float(np.nanmean(mc.nees_mean[live])),
                   "nees_bound_lo": float(mc.nees_bounds[0]),
                   "nees_bound_hi": float(mc.nees_bounds[1]),
                   "nees_fraction_inside": mc.nees_formal_fraction_inside,
                   "nees_consider_fraction_inside": mc.nees_fraction_inside,
                   "nees_pos_mean": float(np.nanmean(mc.nees_pos_mean[live])),
                   "nees_pos_bound_lo": float(mc.nees_pos_bounds[0]),
                   "nees_pos_bound_hi": float(mc.nees_pos_bounds[1]),
                   "nees_pos_fraction_inside": mc.nees_pos_fraction_inside,
                   "nis_fraction_inside": mc.nis_fraction_inside,
                   "clock_source": mc.clock_source}
            row.update({f"rms_over_sigma_{k}": float(v) for k, v in mc.rms_ratio.items()})
            row["verdict"] = consistency_verdict(row)
            out[j] = (row, mc)
    return out
