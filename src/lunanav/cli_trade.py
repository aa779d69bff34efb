"""`lunanav trade`: run an architecture trade study and write its datasets and report.

    lunanav trade STUDY -o DIR [--scheduler local|serial|ADDRESS] [--workers N]
                               [--resume/--no-resume] [--plots/--no-plots] [--progress/--no-progress]

STUDY is a study file (TOML, see `lunanav.trade`) or the name of a bundled study
(`lunanav.trade.bundled_studies()`). Tasks run on an in-process Dask cluster of N worker
processes by default, in this process with `--scheduler serial`, or on an existing cluster
with `--scheduler tcp://host:port`. Each finished task is kept in DIR/store, so an
interrupted study run again with the same DIR resumes where it stopped (`--no-resume`
recomputes everything).

`register(app)` adds the command to a typer app; ``python -m lunanav.cli_trade`` runs it on
its own. Bad input is one line on stderr and exit code 2.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add `trade` to `app`."""
    from .cli import console, max_memory_option, user_errors

    @app.command("trade")
    @user_errors
    def trade_cmd(
        study: str = typer.Argument(..., help="study file or bundled study name"),
        out: Path = typer.Option(..., "-o", "--out", help="output folder (also the resumable store)"),
        scheduler: str = typer.Option(
            "local", "--scheduler",
            help="local (in-process Dask cluster), serial, or a scheduler address tcp://host:port"),
        workers: int = typer.Option(2, "--workers", min=1, help="local cluster worker processes"),
        resume: bool = typer.Option(True, "--resume/--no-resume",
                                    help="reuse finished tasks in DIR/store"),
        plots: bool = typer.Option(True, "--plots/--no-plots", help="write PNG plots"),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="show a progress bar"),
        max_memory_gb: float | None = max_memory_option(),
    ) -> None:
        """Architecture trade study: datasets, compliance table (CSV, Markdown), maps, plots and
        a self-contained HTML report."""
        from rich.table import Table

        from .trade import load_study, run_study

        t0 = time.perf_counter()
        st = load_study(study)
        from .preflight import check_study

        # the workers run one task each at once (serial: one)
        check_study(st, max_memory_gb, workers=workers if scheduler == "local" else 1)
        try:
            res = run_study(st, out, scheduler=scheduler, n_workers=workers, resume=resume,
                            progress=progress and sys.stderr.isatty(), plots=plots)
        except KeyboardInterrupt:
            stored = len(list((out / "store" / "tasks").glob("*"))) if (out / "store").is_dir() else 0
            console.print(f"interrupted: {stored} finished task(s) kept in {out / 'store'}; "
                          "rerun the same command to resume")
            raise typer.Exit(130) from None
        for note in res.notes:
            console.print(f"note: {note}", highlight=False, soft_wrap=True)
        if res.compliance:
            case, win = st.sise_cases[0][0], st.windows[0].label
            n_cases = len(st.sise_cases) * len(st.windows)
            more = f"; {n_cases - 1} more case(s) in compliance.md" if n_cases > 1 else ""
            table = Table(title=f"{st.name}: requirements met (SISE {case}, window {win}{more})")
            table.add_column("user")
            archs = [a.name for a in st.architectures]
            for a in archs:
                table.add_column(a)
            for user in dict.fromkeys(r["user"] for r in res.compliance):
                cells = []
                for a in archs:
                    rows = [r for r in res.compliance if r["user"] == user and r["architecture"] == a
                            and r["sise"] == case and r["window"] in (win, "w0")]
                    met = sum(r["status"] == "met" for r in rows)
                    cells.append(f"{met}/{len(rows)}")
                table.add_row(user, *cells)
            console.print(table)
        r = res.run
        console.print(
            f"{r['tasks']} tasks ({r['computed']} computed, {r['reused']} reused) on "
            f"{r['scheduler']}; wrote {len(res.files)} files to {out} in "
            f"{time.perf_counter() - t0:.1f} s; report: {out / 'report.html'}", highlight=False)


def main(argv: list[str] | None = None) -> None:
    """`python -m lunanav.cli_trade STUDY -o DIR ...` (the command on its own)."""
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    register(app)

    @app.callback()
    def _root() -> None:  # keep `trade` as a subcommand name
        pass

    app(args=["trade", *(sys.argv[1:] if argv is None else argv)], prog_name="lunanav")


if __name__ == "__main__":  # pragma: no cover
    main()
