"""Running a trade study: its tasks into a resumable store (`DIR/store`), then the assembly
of the outputs: per-architecture datasets, ``summary.nc``, ``geometry_summary.csv``, the
compliance table (``compliance.csv``/``.md``), the coverage datasets, the figures
(:mod:`lunanav.studies.trade.figures`) and the HTML report (:mod:`lunanav.studies.trade.report`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import xarray as xr

from lunanav.results.datasets import user_summary, write_csv, write_netcdf, write_text_atomic
from lunanav.studies.service_volume import write_volume_outputs
from lunanav.studies.store import TaskStore
from lunanav.studies.sweeps import ClusterOptions, run_tasks
from lunanav.studies.trade.figures import plot_study
from lunanav.studies.trade.model import SISE_KEYS, Study
from lunanav.studies.trade.report import write_report
from lunanav.studies.trade.summary import add_coverage_figures, compliance_table, summary_dataset
from lunanav.studies.trade.tasks import StudyTasks, study_tasks
from lunanav.studies.trade.text import (
    architecture_parameters,
    architecture_settings_markdown,
    compliance_markdown,
)
from lunanav.studies.trade_tdm import write_trade_tdm


@dataclass
class TradeResults:
    """Everything the plots and the report use; numbers come from these datasets."""

    study: Study
    geometry: dict[tuple[str, str], xr.Dataset]
    precision: dict[tuple[str, str, str], xr.Dataset]  # (arch, set, window), dim sise
    coverage: dict[str, xr.Dataset]
    summary: xr.Dataset
    compliance: list[dict]
    architectures: list[dict]  # parameters for the report
    notes: list[str]
    run: dict
    out_dir: Path
    files: list[Path] = field(default_factory=list)
    plots: dict[str, Path] = field(default_factory=dict)
    # [coverage] shells_km: the coverage requirements per architecture, requirement and shell
    service_volume: list[dict] = field(default_factory=list)


def _precision_by_window(study: Study, tasks: StudyTasks, store) -> dict:
    """(arch, set, window) -> dataset with a `sise` dimension (cases in study order)."""
    out = {}
    groups: dict[tuple, list] = {}
    for (a, s, case, w), task in tasks.precision.items():
        groups.setdefault((a, s, w), []).append((case, task))
    for key, items in groups.items():
        order = [c for c, _ in study.sise_cases]
        items.sort(key=lambda ct: order.index(ct[0]))
        parts = [store.load(t.id) for _, t in items]
        ds = xr.concat(parts, dim="sise", data_vars="all", coords="minimal",
                       compat="override", join="exact", combine_attrs="drop_conflicts")
        ds = ds.assign_coords(sise=[c for c, _ in items])
        for k in SISE_KEYS:
            ds = ds.assign_coords({f"sise_{k}": ("sise", [p.attrs[f"sise_{k}"] for p in parts])})
            ds.attrs.pop(f"sise_{k}", None)
        ds = ds.assign_coords(sise_model=("sise", [p.attrs["sise_model"] for p in parts]))
        ds.attrs.pop("sise_model", None)
        out[key] = ds
    return out


def assemble(study: Study, tasks: StudyTasks, store, out_dir: Path, run_info: dict,
             plots: bool = True, tdm: bool = False) -> TradeResults:
    """Datasets, summary, compliance table (and plots) from the stored task results; `tdm`:
    each task's measurements as CCSDS TDM files (`lunanav.studies.trade_tdm`)."""
    out_dir = Path(out_dir)
    files: list[Path] = []
    geometry = {k: store.load(t.id) for k, t in tasks.geometry.items()}
    precision = _precision_by_window(study, tasks, store)
    coverage = {a: store.load(t.id) for a, t in tasks.coverage.items()}
    volumes = {a: ds for a, ds in coverage.items() if "shell_km" in ds.dims}
    coverage = {a: ds for a, ds in coverage.items() if a not in volumes}
    volume_rows: list[dict] = []
    if volumes:  # [coverage] shells_km: the service volume and its requirements
        vfiles, volume_rows = write_volume_outputs(volumes, study.model.coverage.requirements,
                                                   out_dir, plots)
        files += vfiles
    for (a, s), ds in geometry.items():
        p = out_dir / a / f"results_{s}.nc"
        write_netcdf(ds, p)
        files.append(p)
    for (a, s, w), ds in precision.items():
        p = out_dir / a / f"precision_{s}_{w}.nc"
        write_netcdf(ds, p)
        files.append(p)
    for a, ds in coverage.items():
        p = out_dir / a / "coverage.nc"
        write_netcdf(ds, p)
        files.append(p)
    summary = summary_dataset(study, geometry, precision)
    if coverage:
        summary = add_coverage_figures(summary, coverage)
    write_netcdf(summary, out_dir / "summary.nc")
    files.append(out_dir / "summary.nc")
    geo_rows = [{"architecture": a, **row} for (a, _), ds in geometry.items()
                for row in user_summary(ds)]
    write_csv(geo_rows, out_dir / "geometry_summary.csv")
    files.append(out_dir / "geometry_summary.csv")
    comp = compliance_table(study, summary)
    node_notes = sorted({
        f"{a}: the users' SISE orbit error is the nodes' own OD ({ds.attrs['node_od_nodes']} "
        f"nodes, node-to-node links, Earth-tracked anchors {ds.attrs['node_od_anchors']}): "
        f"{float(ds.attrs['node_od_orbit_m']):.3g} m, "
        f"{float(ds.attrs['node_od_orbit_rate_mps']):.3g} m/s per axis"
        for (a, _, _), ds in precision.items() if "node_od_orbit_m" in ds.attrs})
    if comp:
        write_csv(comp, out_dir / "compliance.csv")
        md = compliance_markdown(study, comp) + architecture_settings_markdown(study, node_notes)
        write_text_atomic(out_dir / "compliance.md", md)
        files += [out_dir / "compliance.csv", out_dir / "compliance.md"]
    write_text_atomic(out_dir / "study.toml", study.text)
    files.append(out_dir / "study.toml")
    if tdm:  # issue 14: per source in trades, OUT/tdm/<architecture>/<user set>/...
        files += write_trade_tdm(tasks, geometry, out_dir)
    res = TradeResults(study, geometry, precision, coverage, summary, comp,
                       architecture_parameters(study),
                       [*study.notes, *tasks.notes, *node_notes], run_info,
                       out_dir, files, service_volume=volume_rows)
    if plots:
        res.plots = plot_study(res)
        files += list(res.plots.values())
    return res


def run_study(study: Study, out_dir: Path, scheduler: str = "local", n_workers: int | None = None,
              resume: bool = True, progress: bool = False, plots: bool = True,
              report: bool = True, cluster: ClusterOptions | None = None,
              notify: Callable[[str], None] | None = None, tdm: bool = False) -> TradeResults:
    """Run a study's tasks (resumable store in out_dir/store) and assemble the outputs.
    `cluster`/`notify`: see :func:`lunanav.studies.sweeps.run_tasks`. The store is locked for the
    whole run (tasks and outputs): a second run into the same folder raises SweepError."""
    out_dir = Path(out_dir)
    with TaskStore(out_dir / "store").lock():
        return _run_study_locked(study, out_dir, scheduler, n_workers, resume, progress, plots,
                                 report, cluster, notify, tdm)


def _run_study_locked(study, out_dir, scheduler, n_workers, resume, progress, plots, report,
                      cluster, notify, tdm=False) -> TradeResults:
    tasks = study_tasks(study)
    rep = run_tasks(tasks.all(), out_dir / "store", scheduler=scheduler, n_workers=n_workers,
                    resume=resume, progress=progress, name=study.name, desc=study.name,
                    cluster=cluster, notify=notify)
    run_info = {"tasks": len(rep.tasks), "computed": len(rep.computed),
                "reused": len(rep.reused), "wall_s": rep.wall_s, "scheduler": rep.scheduler,
                "workers": rep.n_workers, "task_compute_s": rep.compute_s}
    res = assemble(study, tasks, rep.store, out_dir, run_info, plots=plots, tdm=tdm)
    if report:
        path = write_report(res, out_dir / "report.html")
        res.files.append(path)
    return res
