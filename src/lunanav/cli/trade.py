"""`lunanav trade`: run an architecture trade study and write its datasets and report.

    lunanav trade STUDY -o DIR [--scheduler local|serial|ADDRESS] [--workers N]
        [--resume/--no-resume] [--plots/--no-plots] [--progress/--no-progress]
        [--tls-ca-file F --tls-cert F --tls-key F] [--insecure] [--dashboard] [--tdm]

STUDY is a study file (TOML, see `lunanav.studies.trade`) or the name of a bundled study
(`lunanav.studies.trade.load.bundled_studies()`). Tasks run on an in-process Dask cluster of
N worker processes by default (TLS with credentials made for the run, 127.0.0.1 only, no HTTP server
unless `--dashboard`), in this process with `--scheduler serial`, or on an existing cluster
with `--scheduler tls://host:port` and its TLS files (`--tls-ca-file/--tls-cert/--tls-key`,
or the Dask config); a plain `tcp://` address only with `--insecure`. Each finished task is
kept in DIR/store, so an interrupted study run again with the same DIR resumes where it
stopped (`--no-resume` recomputes everything); stored results are verified before reuse, and
the store is locked, so a second run into the same DIR is refused.

The work is `lunanav.api.trade`; `register(app)` adds the command to a typer app;
``python -m lunanav.cli.trade`` runs it on its own. Bad input is one line on stderr and exit code 2.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import typer
from rich.table import Table

from lunanav.cli.common import console, err_console, max_memory_option, user_errors


def max_local_workers() -> int:
    """Most worker processes of the local cluster: 4 per CPU core (the OS's count)."""
    return 4 * (os.cpu_count() or 1)


def trade_cmd(
    study: str = typer.Argument(..., help="study file or bundled study name"),
    out: Path = typer.Option(..., "-o", "--out", help="output folder (also the resumable store)"),
    scheduler: str = typer.Option(
        "local", "--scheduler",
        help="local (in-process Dask cluster), serial, or a scheduler address tls://host:port "
             "(tcp://host:port with --insecure)"),
    workers: int = typer.Option(2, "--workers", min=1, max=256,
                                 help="local cluster worker processes (1 .. 256)"),
    resume: bool = typer.Option(True, "--resume/--no-resume",
                                help="reuse finished tasks in DIR/store"),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="write PNG plots"),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="show a progress bar"),
    tls_ca_file: Path | None = typer.Option(
        None, "--tls-ca-file", help="CA certificate of an external tls:// cluster"),
    tls_cert: Path | None = typer.Option(
        None, "--tls-cert", help="this client's certificate for an external tls:// cluster"),
    tls_key: Path | None = typer.Option(
        None, "--tls-key", help="this client's private key (unless in --tls-cert)"),
    insecure: bool = typer.Option(
        False, "--insecure", help="accept a plain tcp:// scheduler (no encryption or "
                                  "authentication)"),
    dashboard: bool = typer.Option(
        False, "--dashboard", help="local cluster: serve the Dask dashboard on 127.0.0.1"),
    max_memory_gb: float | None = max_memory_option(),
    tdm: bool = typer.Option(False, "--tdm", help="also write each task's simulated "
                             "measurements as CCSDS TDM files (tdm/<architecture>/<user set>/)"),
) -> None:
    """Architecture trade study: datasets, compliance table (CSV, Markdown), maps, plots and
    a self-contained HTML report."""
    # the library on first use: `lunanav --help` stays fast
    from lunanav.api import trade
    from lunanav.studies.sweeps import ClusterOptions

    t0 = time.perf_counter()
    cluster = ClusterOptions(tls_ca_file=tls_ca_file, tls_cert=tls_cert, tls_key=tls_key,
                             insecure=insecure, dashboard=dashboard)

    def notify(line: str) -> None:
        err_console.print(line, highlight=False, soft_wrap=True)

    try:
        res = trade(study, out, scheduler=scheduler, workers=workers, resume=resume,
                    plots=plots, progress=progress and sys.stderr.isatty(), cluster=cluster,
                    max_workers=max_local_workers(), notify=notify,
                    max_memory_gb=max_memory_gb, tdm=tdm)
    except KeyboardInterrupt:
        stored = len(list((out / "store" / "tasks").glob("*"))) if (out / "store").is_dir() else 0
        console.print(f"interrupted: {stored} finished task(s) kept in {out / 'store'}; "
                      "rerun the same command to resume")
        raise typer.Exit(130) from None
    _print_results(res)
    r = res.run
    console.print(
        f"{r['tasks']} tasks ({r['computed']} computed, {r['reused']} reused) on "
        f"{r['scheduler']}; wrote {len(res.files)} files to {out} in "
        f"{time.perf_counter() - t0:.1f} s; report: {out / 'report.html'}", highlight=False)


def _print_results(res) -> None:
    """The notes and the requirements met per user and architecture (first SISE case and
    window)."""
    from lunanav.studies.trade.text import sise_model_text

    st = res.study
    for note in res.notes:
        console.print(f"note: {note}", highlight=False, soft_wrap=True)
    if res.compliance:
        case, win = st.sise_cases[0][0], st.windows[0].label
        n_cases = len(st.sise_cases) * len(st.windows)
        more = f"; {n_cases - 1} more case(s) in compliance.md" if n_cases > 1 else ""
        model = sise_model_text(st.sise_cases[0][1])
        table = Table(title=f"{st.name}: requirements met (SISE {case}, SISE model {model}, "
                      f"window {win}{more})")
        table.add_column("user")
        archs = [a.name for a in st.architectures]
        for a in archs:
            table.add_column(a)
        for user in dict.fromkeys(r["user"] for r in res.compliance):
            cells = []
            for a in archs:
                rows = [r for r in res.compliance if r["user"] == user and r["architecture"] == a
                        and r["sise"] == case and r["window"] in (win, "w0")]
                # a requirement outside the user's phase is no verdict: not counted
                rows = [r for r in rows if r["status"] != "outside its phase"]
                met = sum(r["status"] == "met" for r in rows)
                cells.append(f"{met}/{len(rows)}")
            table.add_row(user, *cells)
        console.print(table)


def register(app: typer.Typer) -> None:
    """Add `trade` to `app`."""
    app.command("trade")(user_errors(trade_cmd))


def main(argv: list[str] | None = None) -> None:
    """`python -m lunanav.cli.trade STUDY -o DIR ...` (the command on its own)."""
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    register(app)

    @app.callback()
    def _root() -> None:  # keep `trade` as a subcommand name
        pass

    app(args=["trade", *(sys.argv[1:] if argv is None else argv)], prog_name="lunanav")


if __name__ == "__main__":  # pragma: no cover
    main()
