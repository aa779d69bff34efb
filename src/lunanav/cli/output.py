"""The consoles of the command line and its one-line errors, without typer: what
`lunanav validate`'s quick path (`lunanav.cli.main`) needs when it prints an error.

User text (file names, keys, values) goes through these consoles: no markup, no emoji codes, no
highlighting, so "[filter]" or ":100:" print as typed. `common` re-exports all of it.
"""

from __future__ import annotations

import os

from rich.console import Console, ConsoleDimensions
from rich.text import Text

from lunanav.core.atomic import WRITE_ERRNOS
from lunanav.core.errors import LunanavError

EXIT_BAD_INPUT = 2
EXIT_IO_ERROR = 1


class _Console(Console):
    """Width read at each print (rich fixes COLUMNS at construction): COLUMNS if set, else a
    terminal's own width, else 160 - into a file or pipe rich would cut tables at 80 columns
    ("lcn…"), there they get their full rows."""

    @property
    def size(self):
        height = super().size.height
        columns = os.environ.get("COLUMNS", "")
        if columns.isdigit() and 20 <= int(columns) <= 1000:
            return ConsoleDimensions(int(columns), height)
        if self.is_terminal:
            return super().size
        return ConsoleDimensions(160, height)


console = _Console(markup=False, emoji=False, highlight=False, soft_wrap=True)
err_console = Console(stderr=True, markup=False, emoji=False, highlight=False, soft_wrap=True)


def print_error(message: str) -> None:
    err_console.print(Text("error: ", style="bold red") + Text(message))


def report_error(exc: BaseException) -> int | None:
    """Print a user-facing error as one line and return its exit code: LunanavError 2; an
    operating-system error 2 where the output folder cannot take a file (disk full, quota,
    read-only, no permission: `out/: no space left on device while writing results.nc`), any
    other OSError 1. None (nothing printed) for any other exception."""
    if isinstance(exc, LunanavError):
        print_error(str(exc))
        return EXIT_BAD_INPUT
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print_error(f"{where}{exc.strerror or exc}")
        # full disk, quota, read-only, no permission (writes through lunanav.core.atomic are
        # OutputWriteError above, naming the folder and the file): exit code 2
        return EXIT_BAD_INPUT if exc.errno in WRITE_ERRNOS else EXIT_IO_ERROR
    return None
