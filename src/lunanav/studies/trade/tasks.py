"""A trade study's tasks: pure functions of small JSON specs, run in worker processes by
:mod:`lunanav.studies.sweeps`, and `study_tasks`, which expands a study into them:

- geometry:  architecture x user set                        -> visibility/DOP dataset
- precision: architecture x user set x SISE case x window   -> 3-sigma series + statistics
- coverage:  architecture (with `[coverage]`)               -> `studies.coverage.run_coverage`

Statistics of a precision task (over its own filter-rate series): ``<q>_at_report`` at the
report instant and ``<q>_p50``/``<q>_p95`` over the epochs with a solution (a measurement
update, >= 4 tracked, filter initialised) at or after ``settle_s`` from the window start;
``share_solution`` is the share of those epochs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import xarray as xr

from lunanav.core.constants import C_MPS
from lunanav.core.version import __version__
from lunanav.estimation.node_od import node_od_sise
from lunanav.scenario.build import sise_model
from lunanav.scenario.dynamic import user_labels
from lunanav.scenario.load import validate_scenario_dict
from lunanav.scenario.run import prepare_filter_run, run_geometry
from lunanav.studies.coverage import run_coverage
from lunanav.studies.service_volume import run_service_volume
from lunanav.studies.task import Task, TaskCache, make_task
from lunanav.studies.trade.model import (
    FIGURES,
    PREDICTED,
    SERIES,
    SISE_KEYS,
    Study,
    case_runs_for,
    unit_of,
)
from lunanav.studies.trade.text import sise_model_text

_FILTER_RUNS = TaskCache(3)


def _loaded(spec: dict):
    return validate_scenario_dict(spec["scenario"], file=spec.get("source", "<study task>"))


def geometry_task(spec: dict) -> xr.Dataset:
    """Visibility, C/N0, tracking and DOP of one architecture for one user set."""
    ds = run_geometry(_loaded(spec))
    ds.attrs["scenario_toml"] = ""
    ds.attrs.update(architecture=spec["architecture"], user_set=spec["user_set"])
    return ds


def _filter_run(loaded, spec: dict):
    """Geometry on the filter grid; cached per process (the SISE does not change it)."""
    sc = {k: v for k, v in spec["scenario"].items() if k not in ("sise", "filter")}
    key = {"scenario": sc, "step": spec["scenario"]["filter"].get("step_s", 1.0),
           "files": spec.get("files", {})}
    return _FILTER_RUNS.get(key, lambda: _prepared_filter_run(loaded))


def _prepared_filter_run(loaded):
    run = prepare_filter_run(loaded)
    run.time_utc = run.states.epochs.utc_datetime64()
    return run


def _statistics(series: dict, solution: np.ndarray, k_report: int, k_settle: int) -> dict:
    """Per-user statistics of (T, U) series: at the report index and over solution epochs."""
    out = {}
    sel = solution.copy()
    sel[:k_settle] = False
    for q in FIGURES:
        v = series[q]
        out[f"{q}_at_report"] = v[k_report].astype(float)
        p50, p95 = np.full(v.shape[1], np.nan), np.full(v.shape[1], np.nan)
        for j in range(v.shape[1]):
            x = v[sel[:, j], j]
            x = x[np.isfinite(x)]
            if x.size:
                p50[j], p95[j] = np.percentile(x, 50), np.percentile(x, 95)
        out[f"{q}_p50"], out[f"{q}_p95"] = p50, p95
    n = max(solution.shape[0] - k_settle, 1)
    out["share_solution"] = sel.sum(axis=0) / n
    return out


def precision_task(spec: dict) -> xr.Dataset:
    """Covariance analysis of one architecture, user set, SISE case and window: 3-sigma
    series (every `series_stride`-th filter epoch) and statistics per user."""
    node_attrs = {}
    if spec.get("node_od"):  # the nodes' own OD: its ephemeris error is the users' SISE orbit
        node = node_od_sise(spec["node_od"])
        node_attrs = node.summary()
        spec = {**spec, "scenario": {**spec["scenario"], "sise": {
            **spec["scenario"]["sise"], "orbit_m": node.orbit_m,
            "orbit_rate_mps": node.orbit_rate_mps}}}
    loaded = _loaded(spec)
    run = _filter_run(loaded, spec)
    res = run.analyse(loaded, sise=sise_model(loaded))
    f = loaded.model.filter
    step = float(f.step_s)
    T = len(run.states.epochs)
    series = {q: res[q] for q in SERIES}
    series["clock_3sigma_s"] = res["clock_3sigma_m"] / C_MPS
    solution = res["fixed"] & ~res["no_update"]
    k_report = min(T - 1, round(spec["report_offset_s"] / step))
    k_settle = min(T, math.ceil(spec["settle_s"] / step - 1e-9))
    stats = _statistics(series, solution, k_report, k_settle)
    stride = int(spec.get("series_stride", 1))
    sl = slice(None, None, stride)
    users = [u.name for u in run.states.users]
    data = {}
    for q in SERIES:
        data[q] = (("time", "user"), series[q][sl], {"units": unit_of(q),
                                                      "long_name": f"{q} (3-sigma)"})
    data["n_tracked"] = (("time", "user"), res["n_tracked"][sl].astype(np.int16))
    data["solution"] = (("time", "user"), solution[sl],
                        {"long_name": "measurement update (>= 4 tracked, filter initialised)"})
    for key, val in stats.items():
        data[key] = (("user",), val, {"units": unit_of(key)} if key != "share_solution" else
                     {"long_name": "share of epochs from settle_s on with a solution"})
    dyn = res.get("_dynamic")
    models, sources, clocks = user_labels(loaded, res, len(users))
    for key in PREDICTED:
        val = np.full(len(users), np.nan)
        if dyn is not None and dyn.predict_s > 0:
            val[dyn.users] = dyn.predicted[key.removesuffix("_predicted")]
        data[key] = (("user",), val, {"units": unit_of(key), "long_name": f"{key} (3-sigma) "
                                      "mapped filter.predict_s past the window's end"})
    sise = loaded.model.sise
    ds = xr.Dataset(
        data,
        coords={"time": ("time", run.time_utc[sl], {"long_name": "UTC"}),
                "user": ("user", users),
                "user_phase": ("user", [u.phase for u in loaded.model.users]),
                "filter_model": ("user", models), "sources": ("user", sources),
                "clock_source": ("user", clocks)},
        attrs={
            "architecture": spec["architecture"], "user_set": spec["user_set"],
            "window": spec["window"], "sise_case": spec["sise_case"],
            "window_start_utc": str(run.time_utc[0])[:23],
            "report_utc": str(run.time_utc[k_report])[:23],
            "report_offset_s": float(k_report * step), "settle_s": float(spec["settle_s"]),
            "filter_step_s": step, "series_stride": stride, "error_model": f.error_model,
            "sise_model": sise_model_text(f.model_dump()),
            "process_noise_model": f.process_noise_model,
            "filter_model": f.model, "predict_s": float(f.predict_s),
            "init": f.init, **{f"sise_{k}": float(getattr(sise, k)) for k in SISE_KEYS},
            **node_attrs,
            "statistics": "<q>_at_report: at report_utc; <q>_p50/_p95: over epochs with a "
                          "solution (measurement update) at or after settle_s",
            "conventions": "3-sigma; horizontal = first two local axes, vertical = local up",
            "lunanav_version": __version__,
        },
    )
    return ds


def coverage_task(spec: dict) -> xr.Dataset:
    """Surface coverage of one architecture over the study grid (coverage_study)."""
    loaded = _loaded(spec)
    if spec.get("shells_km"):  # a 3-D service volume (studies.service_volume)
        ds = run_service_volume(loaded, spec["shells_km"], spec["grid_deg"], spec["lat_min_deg"],
                                spec["lat_max_deg"], pdop_max=spec["pdop_max"])
    else:
        ds = run_coverage(loaded, spec["grid_deg"], spec["pdop_max"])
    ds.attrs.update(architecture=spec["architecture"], grid_deg=float(spec["grid_deg"]),
                    pdop_max=float(spec["pdop_max"]))
    return ds


@dataclass(frozen=True)
class StudyTasks:
    geometry: dict[tuple[str, str], Task]
    precision: dict[tuple[str, str, str, str], Task]  # (arch, set, sise label, window)
    coverage: dict[str, Task]
    notes: list[str]

    def all(self) -> list[Task]:
        return [*self.geometry.values(), *self.precision.values(), *self.coverage.values()]


def study_tasks(study: Study, series_stride: int = 1) -> StudyTasks:
    """Expand a study into tasks: architecture x user set (x SISE case x window)."""
    m = study.model
    geo, prec, cov, notes = {}, {}, {}, []
    for arch in study.architectures:
        src = f"study '{study.name}', architecture '{arch.name}'"
        for us in study.user_sets:
            files = {u["file"]: study.file_hashes[u["file"]]
                     for u in (study.user(n) for n in us.users) if u.get("kind") == "trajectory"}
            spec = {"scenario": study.scenario_dict(arch, us.users, None, us.offset_s,
                                                    us.duration_s),
                    "files": files, "source": src, "architecture": arch.name,
                    "user_set": us.name}
            if arch.uses_lcns:  # no constellation geometry where it is not a source
                geo[(arch.name, us.name)] = make_task(geometry_task, spec,
                                                      f"geometry {arch.name} {us.name}")
            if study.filter is None or not study.has_sources(arch, us.users):
                continue  # e.g. a crosslink-only architecture for a set without its users
            own, settle = study.windows_for(arch.name)
            windows = [us.window] if us.window is not None else own
            node = None
            if arch.node_od is not None:
                node = {"preset": arch.constellation["preset"],
                        "epoch": arch.constellation.get("epoch", m.time.start),
                        **arch.node_od.model_dump()}
            for label, sise in study.sise_cases:
                if not case_runs_for(arch, sise, study.filter):
                    continue
                for w in windows:
                    spec = {"scenario": study.scenario_dict(arch, us.users, sise, w.offset_s,
                                                            w.duration_s),
                            "files": files, "source": src, "architecture": arch.name,
                            "user_set": us.name, "sise_case": label, "window": w.label,
                            "report_offset_s": w.report_offset_s, "settle_s": settle,
                            "series_stride": series_stride}
                    if node is not None:
                        spec["node_od"] = node
                    prec[(arch.name, us.name, label, w.label)] = make_task(
                        precision_task, spec, f"precision {arch.name} {us.name} {label} {w.label}")
        if m.coverage is not None and arch.uses_lcns:
            spec = {"scenario": study.reference_scenario(arch),
                    "grid_deg": m.coverage.grid_deg, "pdop_max": m.coverage.pdop_max,
                    "source": src, "architecture": arch.name}
            if m.coverage.shells_km is not None:  # only then: other studies' task ids stay
                spec.update(shells_km=list(m.coverage.shells_km),
                            lat_min_deg=m.coverage.lat_min_deg, lat_max_deg=m.coverage.lat_max_deg)
            cov[arch.name] = make_task(coverage_task, spec, f"coverage {arch.name}")
    skipped = sorted({a.name for a in study.architectures for _, c in study.sise_cases
                      if not case_runs_for(a, c, study.filter)})
    if skipped:
        notes.append("correlated SISE cases (error_model other than white) are computed for the "
                     "kinematic LCNS architectures only; not for " + ", ".join(skipped) +
                     " (the dynamic filter and the other sources carry the LCNS SISE as white "
                     "noise or do not use it)")
    return StudyTasks(geo, prec, cov, notes)


# ---------------------------------------------------------------------------------------------
# assembly
