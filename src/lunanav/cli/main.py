"""Command-line interface (typer): parses the options, calls the library, prints.

Every user-facing error (bad scenario, missing file) is printed as one line on stderr and the
process exits with code 2; no traceback. One module per command group (`run`, `coverage`,
`dynamics`, `optimise`, `trade`, `trajectory`; `common` holds what they share); each imports
the library inside its command bodies, so `lunanav --help` and `lunanav validate` start
without numpy, xarray or matplotlib. The command-group modules themselves are imported when
their command is run (`lazy_commands.LazyCommands`): `lunanav validate` builds no other
command's options.
"""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from lunanav.cli.common import (
    EXIT_BAD_INPUT,
    EXIT_IO_ERROR,
    console,
    err_console,
    max_memory_option,
    print_error,
    user_errors,
)
from lunanav.cli.lazy_commands import LazyCommands
from lunanav.core.errors import LunanavError

__all__ = ["EXIT_BAD_INPUT", "EXIT_IO_ERROR", "app", "console", "err_console", "main",
           "max_memory_option", "print_error", "user_errors"]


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


@app.command("scenarios")
def scenarios_cmd() -> None:
    """List the bundled scenarios."""
    from rich.table import Table

    from lunanav.scenario.load import bundled_scenarios, load_scenario

    table = Table(title="bundled scenarios")
    table.add_column("name")
    table.add_column("description")
    for name, path in sorted(bundled_scenarios().items()):
        try:
            desc = load_scenario(path).model.scenario.description
        except LunanavError as exc:  # a broken bundled file must still be listed
            desc = f"(invalid: {exc})"
        table.add_row(name, desc)
    console.print(table)
    from lunanav.studies.trade.load import bundled_studies, load_study

    studies = Table(title="bundled trade studies (lunanav trade NAME -o DIR)")
    studies.add_column("name")
    studies.add_column("description")
    for name, path in sorted(bundled_studies().items()):
        try:
            desc = load_study(path).model.study.description
        except LunanavError as exc:
            desc = f"(invalid: {exc})"
        studies.add_row(name, desc)
    console.print(studies)


def _is_bundled_study(name: str) -> bool:
    from lunanav.studies.trade.load import bundled_studies

    return name in bundled_studies()


@app.command("validate")
@user_errors
def validate_cmd(scenario: str = typer.Argument(
        ..., help="scenario or trade-study file, or a bundled name"),
        max_memory_gb: float | None = max_memory_option()) -> None:
    """Check a scenario (or trade-study) file; prints 'ok' or one line saying what is wrong
    (exit code 2). A study is checked as `lunanav trade` would: every architecture's scenario.
    The resource preflight (lunanav.scenario.preflight) estimates the peak memory from the sizes."""
    from lunanav.scenario.load import (
        bundled_scenarios,
        load_scenario,
        read_toml,
        validate_scenario_dict,
    )
    from lunanav.scenario.preflight import check_scenario, check_study

    path = Path(scenario)
    # parsed once (a large file was parsed three times)
    parsed = read_toml(path) if path.suffix == ".toml" and path.is_file() else None
    if parsed is not None:  # a file (a bundled name has no .toml suffix)
        is_study = "study" in parsed[1] and "scenario" not in parsed[1]
    else:
        is_study = scenario not in bundled_scenarios() and _is_bundled_study(scenario)
    if is_study:
        # the trade-study model imports the trade machinery (xarray): only for a study
        from lunanav.studies.trade.load import load_study, study_from_dict

        study = (study_from_dict(parsed[1], file=str(path), base_dir=path.parent,
                                 text=parsed[0]) if parsed is not None else load_study(scenario))
        check_study(study, max_memory_gb)
        t = study.model.time
        console.print(f"ok: {study.source}: trade study '{study.name}', "
                      f"{len(study.architectures)} architecture(s), {len(study.users)} user(s), "
                      f"{t.duration_s:g} s at {t.step_s:g} s")
        return
    loaded = (validate_scenario_dict(parsed[1], file=str(path), base_dir=path.parent,
                                     text=parsed[0]) if parsed is not None
              else load_scenario(scenario))
    check_scenario(loaded, max_memory_gb)
    m = loaded.model
    console.print(
        f"ok: {loaded.source}: '{m.scenario.name}', {len(m.users)} user(s), "
        f"{m.scenario.duration_s:g} s at {m.scenario.step_s:g} s"
    )


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point. Usage errors are one line already (`OneLineUsageErrors`);
    any other Click error is one line too, and exit codes pass through."""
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


if __name__ == "__main__":  # pragma: no cover
    main()
