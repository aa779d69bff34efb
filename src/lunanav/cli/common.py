"""What every command of the command line shares: the consoles (no markup, full-width tables
into a file or pipe), one-line errors with their exit codes (`user_errors`: LunanavError and
a full output folder exit 2, any other OSError 1; usage errors are one line too) and the
`--max-memory-gb` option. Light on purpose: `lunanav --help` imports this and typer only (the
consoles and the error lines live in `output`, re-exported here).
"""

from __future__ import annotations

import functools

import typer
from typer._click.exceptions import NoArgsIsHelpError, UsageError

from lunanav.cli.output import (
    EXIT_BAD_INPUT,
    EXIT_IO_ERROR,
    console,
    err_console,
    print_error,
    report_error,
)
from lunanav.core.errors import LunanavError

__all__ = ["EXIT_BAD_INPUT", "EXIT_IO_ERROR", "OneLineUsageErrors", "console", "err_console",
           "max_memory_option", "print_error", "user_errors"]


class OneLineUsageErrors(typer.core.TyperGroup):
    """A usage error (`--grid-deg abc`, a missing argument, an unknown option) is one line on
    stderr, `error: lunanav coverage: Invalid value for '--grid-deg': 'abc' is not a valid
    float.`, exit code 2,
    instead of Click's usage, hint and boxed message (six lines)."""

    def make_context(self, *args, **kwargs):
        with _one_line_usage():
            return super().make_context(*args, **kwargs)

    def invoke(self, ctx):  # the subcommands' options are parsed here
        with _one_line_usage():
            return super().invoke(ctx)


class _one_line_usage:
    def __enter__(self):
        return self

    def __exit__(self, typ, exc, tb):
        if typ is None or not issubclass(typ, UsageError) or issubclass(typ, NoArgsIsHelpError):
            return False
        where = f"{exc.ctx.command_path}: " if exc.ctx is not None else ""
        print_error(where + " ".join(exc.format_message().split()))
        raise typer.Exit(exc.exit_code) from None


def user_errors(func):
    """Turn LunanavError into one line on stderr and exit code 2, as is an operating-system
    error that says the output folder cannot take a file (disk full, quota, read-only, no
    permission: `out/: no space left on device while writing results.nc`); any other
    OSError is one line and exit code 1."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except (LunanavError, OSError) as exc:
            raise typer.Exit(report_error(exc)) from None

    return wrapper


def max_memory_option():
    """The --max-memory-gb option of every command that allocates (lunanav.scenario.preflight)."""
    return typer.Option(None, "--max-memory-gb",
                        help="refuse inputs whose estimated peak memory exceeds this many GB "
                             "(default: half the memory available now)")
