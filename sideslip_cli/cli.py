"""The ``sideslip-cli`` command group. Each sub-command lives in ``sideslip_cli/commands/``."""

from __future__ import annotations

import importlib

import click

from sideslip_cli import __version__
from sideslip_cli.console import Settings, configure_streams

# command name -> module under sideslip_cli.commands that defines ``command``
COMMANDS = {
    "run": "run",
    "batch": "batch",
    "report": "report",
    "inspect": "inspect",
    "simulate": "simulate",
    "sensitivity": "sensitivity",
    "calibrate": "calibrate",
    "init": "init",
}


class LazyGroup(click.Group):
    """Imports a sub-command's module only when it is used (keeps ``--help`` and start-up fast)."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        return self._load(name)

    @staticmethod
    def _load(name: str) -> click.Command | None:
        module = COMMANDS.get(name)
        if module is None:
            return None
        # A command module that cannot be imported is a broken install, never "not there": the
        # ImportError reaches the user (tests/test_packaging.py checks that the wheel holds them all).
        mod = importlib.import_module(f"sideslip_cli.commands.{module}")
        return getattr(mod, "command")


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="sideslip-cli")
@click.option("-v", "--verbose", is_flag=True, help="Show tracebacks and debug detail.")
@click.option("-q", "--quiet", is_flag=True, help="Only errors.")
@click.pass_context
def main(ctx: click.Context, verbose: bool, quiet: bool) -> None:
    """Tractor-semitrailer sideslip estimation from test logs (Morrison & Cebon 2016 observers)."""
    configure_streams()
    ctx.obj = Settings(verbose=verbose, quiet=quiet)
