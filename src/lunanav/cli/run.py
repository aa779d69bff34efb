"""`lunanav run` and `lunanav sweep`: a scenario's analysis (`lunanav.api.run`) and its SISE
sensitivity study (`lunanav.studies.sise_sweep`), with their tables printed.

`lunanav run SCENARIO -o DIR --scheduler local|serial|ADDRESS [--workers N] [--chunks N |
--chunk-users N]` splits the users into chunks run as sweep tasks on Dask
(lunanav.studies.run_chunks; kept in DIR/store, resumable) and writes the same files; it is
refused in one line where users are coupled (Monte Carlo seeds by user index, the dynamic
filter, other sources, sensors, terrain, --tdm).

`register(app)` adds the commands to a typer app; bad input is one line on stderr, exit 2.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import typer
from rich.table import Table

from lunanav.cli import chunk_options as co
from lunanav.cli.common import console, err_console, max_memory_option, user_errors
from lunanav.core.errors import LunanavError


def run_cmd(
    scenario: str = typer.Argument(..., help="scenario file or bundled name"),
    out: Path = typer.Option(..., "-o", "--out", help="output folder"),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show progress bars"),
    plots: str | None = typer.Option(
        None, "--plots", metavar="MODE",
        help="figures: auto (per-user up to 5 users, else one summary figure per quantity), "
             "per-user, summary or none (default: the scenario's output.plots key, else auto)"),
    no_plots: bool = typer.Option(False, "--no-plots", help="no figures (= --plots none)"),
    max_memory_gb: float | None = max_memory_option(),
    tdm: bool = typer.Option(False, "--tdm", help="also write the simulated measurements as "
                             "CCSDS TDM files (tdm/, one per satellite-user, station-user "
                             "or crosslink pair)"),
    scheduler: str | None = co.scheduler_option(),
    workers: int = co.workers_option(),
    chunks: int | None = co.chunks_option(),
    chunk_users: int | None = typer.Option(
        None, "--chunk-users", min=1, help="--scheduler: users per chunk"),
    worker_memory_gb: float | None = co.worker_memory_option(),
    resume: bool = co.resume_option(),
    tls_ca_file: Path | None = co.tls_ca_option(),
    tls_cert: Path | None = co.tls_cert_option(),
    tls_key: Path | None = co.tls_key_option(),
    insecure: bool = co.insecure_option(),
) -> None:
    """Run a scenario: results.nc, summary.csv and plots, plus the precision analysis when the
    scenario has filter and sise sections. The folder ends with manifest.json \
(lunanav.core.output_folder)."""  # (one line in `lunanav --help`, as before)
    # the library on first use: `lunanav --help` stays fast
    from lunanav.api import run

    if no_plots and plots not in (None, "none"):
        raise LunanavError(f"--no-plots and --plots {plots}: give one of them")
    t0 = time.perf_counter()
    split = co.Split(scheduler, workers, chunks, chunk_users, worker_memory_gb, resume,
                     tls_ca_file, tls_cert, tls_key, insecure).check("--chunk-users")
    extra = {} if scheduler is None else {**split.keywords(), "chunk_users": chunk_users,
                                          "notify": _notify}
    with co.interrupted(console, out, scheduler):
        res = run(scenario, out, progress=progress and sys.stderr.isatty(),
                  plots="none" if no_plots else True if plots is None else plots,
                  max_memory_gb=max_memory_gb, tdm=tdm, **extra)
    co.print_counts(console, res.chunks)
    _print_summary(res)
    _print_received_power(res)
    if res.precision is not None:
        _print_precision(res)
    if res.monte_carlo_rows is not None:
        _print_monte_carlo(res)
    _print_figures(res)
    console.print(f"wrote {len(res.files)} files to {out} in {time.perf_counter() - t0:.1f} s")


def _notify(line: str) -> None:
    err_console.print(line, highlight=False, soft_wrap=True)


def _print_figures(res) -> None:
    """One line when the figures are the multi-user summaries (lunanav.results.plot_jobs)."""
    names = [p.name for p in res.files if p.suffix == ".png"]
    summary = [n for n in names if n.startswith("summary_")]
    if summary:
        per_user = len(names) - len(summary)
        console.print(f"figures: {len(summary)} summary figures (summary_*.png, one per quantity "
                      f"over {len(res.summary)} users)"
                      + (f" and {per_user} per-user figures" if per_user
                         else "; per-user figures with --plots per-user"))


def _print_summary(res) -> None:
    table = Table(title=f"{res.scenario.model.scenario.name}: per-user summary")
    for col in ("user", "fix", "tracked", "PDOP p50", "PDOP p95", "C/N0 min", "C/N0 max"):
        table.add_column(col, no_wrap=(col == "user"))
    for r in res.summary:
        table.add_row(
            r["user"], f"{r['availability']:.1%}", f"{r['mean_tracked']:.2f}",
            f"{r['pdop_p50']:.2f}", f"{r['pdop_p95']:.2f}",
            f"{r['cn0_min_dbhz']:.1f}", f"{r['cn0_max_dbhz']:.1f}",
        )
    console.print(table)


def _print_received_power(res) -> None:
    """The received-power check of a signal preset with a window (issue 14), one line."""
    a = res.results.attrs
    if "received_power_window_dbw" not in a:
        return
    console.print(f"received power ({a['signal']}, window {a['received_power_window_dbw']} dBW "
                  f"at 0 dBic): {a['received_power_fraction_below']:.1%} of the visible "
                  f"(time, user, satellite) below, {a['received_power_fraction_above']:.1%} "
                  "above (results.nc received_power_*)")


def _print_monte_carlo(res) -> None:
    runs = res.scenario.model.filter.monte_carlo_runs
    mc = Table(title=f"Monte Carlo ({runs} runs): consistency",
               caption="NEES run average with the filter's own covariance / with the consider "
               "terms; inside: share of epochs within the 95 % chi-square bounds; RMS/σ: "
               "3-D position error over the reported sigma (montecarlo.csv)")
    for col in ("user", "NEES own / cons. (bounds)", "inside", "NIS in", "RMS/σ",
                "verdict"):
        mc.add_column(col, overflow="fold")
    for r in res.monte_carlo_rows:
        if r["status"] != "ok":
            mc.add_row(r["user"], r["status"], "", "", "", "")
            continue
        mc.add_row(r["user"], f"{r['nees_mean']:.3g} / {r['nees_consider_mean']:.3g} "
                   f"({r['nees_bound_lo']:.3g}-{r['nees_bound_hi']:.3g})",
                   f"{r['nees_fraction_inside']:.0%} / {r['nees_consider_fraction_inside']:.0%}",
                   f"{r['nis_fraction_inside']:.0%}", f"{r['rms_over_sigma_pos_3d']:.2f}",
                   r["verdict"].split(":")[0])
    console.print(mc)


def _print_precision(res) -> None:
    """The precision at the report instant (3-sigma) with the GER-018 verdict, and the
    dynamic filter's prediction."""
    summary, comp, models = res.precision_summary, res.compliance, res.models
    table = Table(title=f"precision (3-sigma) at {summary[0]['at_utc']} UTC ({models})")
    for col in ("user", "filter: sources", "pos_h m", "pos_v m", "vel_h m/s", "pos_h m p50*",
                "GER-018 90 m"):
        table.add_column(col, no_wrap=(col == "user"))
    for r in summary:
        c = next(x for x in comp if x["user"] == r["user"] and x["requirement"] == "ISECG-GER-018")
        table.add_row(r["user"], f"{r.get('filter', 'kinematic')}: {r.get('sources', 'lcns')}",
                      f"{r['pos_h_3sigma_m']:.1f}", f"{r['pos_v_3sigma_m']:.1f}",
                      f"{r['vel_h_3sigma_mps']:.4g}", f"{r['pos_h_3sigma_m_p50_updating']:.1f}",
                      # outside its phase (the landing GER-018 on an orbiter): no verdict, so
                      # the figure it was read on, not a margin that reads like one
                      f"outside its phase ({c['achieved']:.1f} m)"
                      if c["status"] == "outside its phase"
                      else f"{c['status']}, margin {c['margin']:.1f}")
    console.print(table)
    console.print("* median over the epochs with a solution: kinematic filter, a measurement "
                  "update (>= 4 satellites tracked); dynamic filter, from its first update on; "
                  "compliance: landings at the report instant, other phases at the 95th "
                  "percentile "
                  "of those epochs (compliance.md)")
    pred = [r for r in summary if r.get("filter") == "dynamic" and "predicted_utc" in r]
    if pred:
        t2 = Table(title=f"mapped to {pred[0]['predicted_utc']} UTC (3-sigma, 3-D)")
        for col in ("user", "position m", "velocity m/s", "position m (no biases)"):
            t2.add_column(col, no_wrap=(col == "user"))
        for r in pred:
            t2.add_row(r["user"], f"{r['pos_3d_3sigma_predicted_m']:.1f}",
                       f"{r['vel_3d_3sigma_predicted_mps']:.3f}",
                       f"{r['pos_3d_3sigma_predicted_noise_m']:.1f}")
        console.print(t2)


def _float_list(text: str, option: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise LunanavError(f"{option}: {text[:60]!r} is not a list of numbers (allowed: "
                           "comma-separated numbers, e.g. 5,10,15)") from None
    if not values or any(not (math.isfinite(v) and 0 <= v <= 1e6) for v in values):
        raise LunanavError(f"{option}: {text[:60]!r} is out of range (allowed: comma-separated "
                           "finite numbers 0 .. 1e6 m)")
    return values


def sweep_cmd(
    scenario: str = typer.Argument(
        ..., help="scenario with filter and sise sections (file or bundled name)"),
    out: Path = typer.Option(..., "-o", "--out", help="output folder"),
    orbit_m: str = typer.Option("5,10,15,20,30,40,50",
                                help="SISE orbit errors, 1-sigma per axis (m)"),
    clock_m: str = typer.Option("5,10,20", help="SISE clock errors, 1-sigma (m)"),
    progress: bool = typer.Option(True, "--progress/--no-progress"),
    max_memory_gb: float | None = max_memory_option(),
) -> None:
    """SISE sensitivity study: precision at the report instant against orbit x clock error
    (the seed's Figure 10)."""
    # the library on first use: `lunanav --help` stays fast
    from lunanav.studies.sise_sweep import sise_sweep

    orbits, clocks = _float_list(orbit_m, "--orbit-m"), _float_list(clock_m, "--clock-m")
    ds = sise_sweep(scenario, out, orbits, clocks, progress, max_memory_gb)
    users = [str(u) for u in ds["user"].values]
    table = Table(title=f"horizontal precision (3-sigma, m) at {ds.attrs['report_at']}")
    table.add_column("user / orbit_m \\ clock_m")
    for c in clocks:
        table.add_column(f"{c:g}")
    pos_h = ds["pos_h_3sigma_m"]
    for u in users:
        for o in orbits:
            table.add_row(f"{u} / {o:g}",
                          *(f"{pos_h.sel(orbit_m=o, clock_m=c, user=u):.1f}" for c in clocks))
    console.print(table)
    console.print(f"wrote sweep.nc, sweep.csv and {len(users)} plot(s) to {out}")


def register(app: typer.Typer) -> None:
    """Add `run` and `sweep` to `app`."""
    app.command("run")(user_errors(run_cmd))
    app.command("sweep")(user_errors(sweep_cmd))
