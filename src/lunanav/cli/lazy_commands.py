"""The top-level command group of `lunanav`, loading each command group's module on first use.

`lunanav validate x.toml` then imports `lunanav.cli.main` and `common` only, not the modules
(and their option blocks, typer's parameter adapters, rich tables) of `run`, `coverage`,
`trade`...: typer builds a command's parameters when its group is built, so a command that is
never built costs nothing. `lunanav --help` (every command's one-line help) and an unknown
command (the "did you mean" hint) load them all.
"""

from __future__ import annotations

import importlib

import typer
from typer._click import Command, Context

from lunanav.cli.common import OneLineUsageErrors


class LazyCommands(OneLineUsageErrors):
    """A TyperGroup whose `lazy` commands (name -> module under `lunanav.cli` whose
    `register(app)` adds it) are built when asked for; they list after the eager ones, in the
    order of `lazy`."""

    lazy: dict[str, str] = {}

    def list_commands(self, ctx: Context) -> list[str]:
        return [*(n for n in self.commands if n not in self.lazy), *self.lazy]

    def get_command(self, ctx: Context, cmd_name: str) -> Command | None:
        if cmd_name not in self.commands and cmd_name in self.lazy:
            self.load(self.lazy[cmd_name])
        return self.commands.get(cmd_name)

    def resolve_command(self, ctx: Context, args: list[str]):
        if args and args[0] not in self.commands and args[0] not in self.lazy:
            for module in dict.fromkeys(self.lazy.values()):  # "did you mean" sees them all
                self.load(module)
        return super().resolve_command(ctx, args)

    def load(self, module: str) -> None:
        """Build the commands that `lunanav.cli.<module>.register` adds."""
        sub = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
        importlib.import_module(f"lunanav.cli.{module}").register(sub)
        for name, cmd in typer.main.get_group(sub).commands.items():
            self.commands.setdefault(name, cmd)
