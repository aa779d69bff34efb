"""Command-line interface (typer): parses the options, calls the library, prints.

Every user-facing error (bad scenario, missing file) is printed as one line on stderr and the
process exits with code 2; no traceback. `main` is the console script's entry point: a plain
`lunanav validate SCENARIO [--max-memory-gb X]` runs straight away (`lunanav.cli.validate`,
no typer, rich only to print an error: about a quarter of the command's start-up); anything
else builds the typer app (`lunanav.cli.app`, where each command group's module is imported
when its command runs). `app` is available here too, imported on first use.
"""

from __future__ import annotations

import sys

__all__ = ["main"]  # and `app`, the typer app, imported on first use (`__getattr__`)


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point; exits with the command's code (0, 1 or 2)."""
    from lunanav.cli.validate import quick_args

    args = sys.argv[1:] if argv is None else list(argv)
    quick = quick_args(args)
    if quick is not None:
        sys.exit(_quick_validate(*quick))
    from lunanav.cli.app import run_app

    run_app(args)


def _quick_validate(scenario: str, max_memory_gb: float | None) -> int:
    """`lunanav validate` as the typer command runs it: the ok line on stdout, exit 0, or one
    error line on stderr, exit 2 (1 for an unreadable file that is no input error, 1 and
    'aborted' on Ctrl-C)."""
    from lunanav.cli.validate import validate

    try:
        line = validate(scenario, max_memory_gb)
    except KeyboardInterrupt:
        from lunanav.cli.output import print_error

        print_error("aborted")
        return 1
    except Exception as exc:
        from lunanav.cli.output import report_error

        code = report_error(exc)  # LunanavError and OSError, as `user_errors`
        if code is None:
            raise
        return code
    if line.isprintable():  # what rich prints for plain text (no markup), without importing it
        sys.stdout.write(line + "\n")
    else:
        from lunanav.cli.output import console

        console.print(line)
    return 0


def __getattr__(name: str):
    """`lunanav.cli.main.app` (the typer app, for typer's test runner), imported on first use."""
    if name == "app":
        from lunanav.cli.app import app

        return app
    raise AttributeError(f"module 'lunanav.cli.main' has no attribute {name!r}")


if __name__ == "__main__":  # pragma: no cover
    main()
