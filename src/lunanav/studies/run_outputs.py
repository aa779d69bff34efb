"""The tables and files of one scenario run (`lunanav run`, `lunanav.api.run`).

`summarise_run` turns `lunanav.scenario.run.ScenarioResults` into the tables: the per-user
summary (summary.csv), and with a filter the precision at the report instant
(precision_summary.csv) and the requirement check (compliance.csv, compliance.md).
`write_run_outputs` writes them, the datasets (results.nc, precision.nc, montecarlo.nc) and
the plots into a folder, in this order: scenario.toml first, so new results never lie beside
an earlier run's scenario.toml.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lunanav.core.epochs import Epoch
from lunanav.results.datasets import (
    md_escape,
    precision_summary,
    rows_to_markdown,
    user_summary,
    write_csv,
    write_netcdf,
    write_text_atomic,
)
from lunanav.results.plot_jobs import draw_figures, figure_jobs, resolve_plot_mode
from lunanav.results.power_plots import plot_received_power_all
from lunanav.results.requirements import BY_ID, TIMING_IDS, precision_compliance
from lunanav.results.sensor_plots import plot_sensor_precision_all
from lunanav.results.series_file import by_user_blocks, move_into_place, open_series
from lunanav.results.terrain_plots import plot_horizons
from lunanav.scenario.run import ScenarioResults, report_index, sise_label
from lunanav.studies.tdm_export import write_run_tdm

COMPLIANCE_COLUMNS = ["user", "phase", "requirement", "limit", "unit", "achieved", "margin",
                      "status", "basis"]


@dataclass
class RunTables:
    """The per-user summary rows; with a filter, the precision summary and the compliance rows
    and the models' one-line description (SISE model, process noise, filter step)."""

    summary: list[dict]
    precision_summary: list[dict] | None = None
    compliance: list[dict] | None = None
    models: str = ""
    files: list[Path] = field(default_factory=list)


def summarise_run(loaded, res: ScenarioResults) -> RunTables:
    """The tables of a run (nothing written)."""
    tables = RunTables(user_summary(res.results))
    prec = res.precision
    if prec is not None:
        epochs = Epoch.from_utc_datetime64(prec["time"].values)
        idx = report_index(loaded, epochs)
        # by blocks of users: a streamed run's full series is read from its file (exact)
        tables.precision_summary = by_user_blocks(prec, lambda b: precision_summary(b, idx))
        # a named receiver clock (issue 14): the time-transfer targets too
        timing = TIMING_IDS if loaded.model.receiver.clock is not None else ()
        tables.compliance = precision_compliance(tables.precision_summary, timing)
        f = loaded.model.filter
        tables.models = (f"SISE model {sise_label(f)}, kinematic filter process noise "
                         f"{f.process_noise_model}, filter step {f.step_s:g} s")
    return tables


def compliance_markdown(loaded, tables: RunTables) -> str:
    """compliance.md: the requirement check with its models, the note on requirements outside
    the user's phase, and the sources of the requirements."""
    comp = tables.compliance
    outside = ("\n'outside its phase': the requirement is not one of the user's mission phase "
               "(e.g. the landing GER-018 on an orbiter); no verdict, the figure is for reading "
               "only.\n" if any(r["status"] == "outside its phase" for r in comp) else "")
    return (f"# {md_escape(loaded.model.scenario.name)}: requirement check\n\n"
            f"Achieved figures with {tables.models}.\n\n"
            + rows_to_markdown(comp, COMPLIANCE_COLUMNS) + outside + "\nSources:\n\n"
            + "".join(f"- {i}: {BY_ID[i].source}\n"
                      for i in sorted({r['requirement'] for r in comp})))


def write_run_outputs(loaded, res: ScenarioResults, out: Path, plots: bool | str = True,
                      tdm: bool = False) -> RunTables:
    """Write every file of a run into `out`; returns the tables with `files` (the paths
    written, in order). `plots`: a `--plots` mode, True (the scenario's [output] plots,
    default "auto") or False ("none"); the figures are drawn last, once the datasets are
    written (`lunanav.results.plot_jobs`: per-user and/or summary figures). `tdm`: the
    measurements as CCSDS TDM files too (tdm/)."""
    mode = resolve_plot_mode(plots, loaded.model.output.plots)
    tables = summarise_run(loaded, res)
    ds = res.results
    # the scenario first: new results never lie beside an earlier run's scenario.toml
    write_text_atomic(out / "scenario.toml", loaded.text)
    write_netcdf(ds, out / "results.nc")
    write_csv(tables.summary, out / "summary.csv")
    written = [out / "scenario.toml", out / "results.nc", out / "summary.csv"]
    if res.precision is not None:
        if res.precision_file is not None:  # streamed full series: written during the run
            res.precision.close()
            move_into_place(res.precision_file, out / "precision.nc")
            res.precision, res.precision_file = open_series(out / "precision.nc"), None
        else:
            write_netcdf(res.precision, out / "precision.nc")
        write_csv(tables.precision_summary, out / "precision_summary.csv")
        write_csv(tables.compliance, out / "compliance.csv")
        write_text_atomic(out / "compliance.md", compliance_markdown(loaded, tables))
        written += [out / "precision.nc", out / "precision_summary.csv", out / "compliance.csv",
                    out / "compliance.md"]
    if res.monte_carlo_rows is not None:
        write_csv(res.monte_carlo_rows, out / "montecarlo.csv")
        written.append(out / "montecarlo.csv")
        if res.monte_carlo is not None and res.monte_carlo.data_vars:
            write_netcdf(res.monte_carlo, out / "montecarlo.nc")
            written.append(out / "montecarlo.nc")
    if tdm:  # issue 14: CCSDS TDM, one file per satellite-user pair
        written += write_run_tdm(loaded, ds, out, res.first_run, res.filter_run,
                                 first_links=res.first_links)
    written += draw_figures(figure_jobs(ds, res.precision, out, mode))
    if mode != "none":  # the figures of optional sections, when their data is there
        written += plot_received_power_all(ds, out)  # issue 14: with a signal window only
        written += plot_horizons(ds, out)  # [terrain] runs only
        if res.precision is not None:
            written += plot_sensor_precision_all(res.precision, out)  # [sensors] phases
    tables.files = written
    return tables
