"""The typer app of the command line: `scenarios`, `validate` and the command groups' modules.

Every user-facing error (bad scenario, missing file) is printed as one line on stderr and the
process exits with code 2; no traceback. One module per command group (`run`, `coverage`,
`dynamics`, `optimise`, `trade`, `trajectory`; `common` holds what they share); each imports
the library inside its command bodies, so `lunanav --help` and `lunanav validate` start
without numpy, xarray or matplotlib. The command-group modules themselves are imported when
their command is run (`lazy_commands.LazyCommands`): `lunanav validate` builds no other
command's options. `lunanav.cli.main` is the entry point: it runs a plain
`lunanav validate NAME` without building this app.
"""

from __future__ import annotations

import sys

import typer

from lunanav.cli.common import console, max_memory_option, print_error, user_errors
from lunanav.cli.lazy_commands import LazyCommands
from lunanav.cli.validate import validate
from lunanav.core.errors import LunanavError

__all__ = ["app", "run_app"]


class _Commands(LazyCommands):
    # the commands of the modules' register(app), in the order `lunanav --help` lists them
    # (after `scenarios` and `validate`, defined here; groups after commands, as typer lists
    # them); test_cli_startup checks the table against the modules
    lazy = {"run": "run", "sweep": "run", "propagate": "dynamics", "coverage": "coverage",
            "optimise": "optimise", "trade": "trade", "trajectory": "trajectory",
            "time": "timescales"}


app = typer.Typer(
    cls=_Commands,
    add_completion=False,
    no_args_is_help=True,
    help="lunanav: lunar positioning, navigation and timing analysis.",
    pretty_exceptions_enable=False,
)


def _bundled_table(title: str, files: dict, description):
    """A rich table (name, description) of bundled files; a broken one is still listed."""
    from rich.table import Table

    table = Table(title=title)
    table.add_column("name")
    table.add_column("description")
    for name, path in sorted(files.items()):
        try:
            desc = description(path)
        except LunanavError as exc:  # a broken bundled file must still be listed
            desc = f"(invalid: {exc})"
        table.add_row(name, desc)
    return table


@app.command("scenarios")
def scenarios_cmd() -> None:
    """List the bundled scenarios."""
    from lunanav.scenario.load import bundled_scenarios, load_scenario

    console.print(_bundled_table("bundled scenarios", bundled_scenarios(),
                                 lambda p: load_scenario(p).model.scenario.description))
    from lunanav.studies.trade.load import bundled_studies, load_study

    console.print(_bundled_table("bundled trade studies (lunanav trade NAME -o DIR)",
                                 bundled_studies(),
                                 lambda p: load_study(p).model.study.description))


@app.command("validate")
@user_errors
def validate_cmd(scenario: str = typer.Argument(
        ..., help="scenario or trade-study file, or a bundled name"),
        max_memory_gb: float | None = max_memory_option()) -> None:
    """Check a scenario (or trade-study) file; prints 'ok' or one line saying what is wrong
    (exit code 2). A study is checked as `lunanav trade` would: every architecture's scenario.
    The resource preflight (lunanav.scenario.preflight) estimates the peak memory from the sizes."""
    console.print(validate(scenario, max_memory_gb))


def run_app(argv: list[str] | None = None) -> None:
    """Run the typer app (`lunanav.cli.main.main` calls it for all but the quick validate).
    Usage errors are one line already (`OneLineUsageErrors`); any other Click error is one
    line too, and exit codes pass through."""
    from typer import _click

    try:
        code = app(args=argv, prog_name="lunanav", standalone_mode=False)
    except _click.exceptions.NoArgsIsHelpError as exc:  # `lunanav trajectory`: help printed
        sys.exit(exc.exit_code)
    except _click.exceptions.ClickException as exc:
        print_error(" ".join(exc.format_message().split()))
        sys.exit(exc.exit_code)
    except typer.Abort:
        print_error("aborted")
        sys.exit(1)
    sys.exit(code if isinstance(code, int) else 0)
