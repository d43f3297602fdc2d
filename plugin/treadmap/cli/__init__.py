"""The ``treadmap`` command line (typer + rich).

Each area registers its commands from its own module; this module assembles them, holds the
global options (``--config``, ``--state``) and turns any :class:`~treadmap.errors.TreadmapError`
into a one-line message and its exit code.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from treadmap.config import Settings, load_settings
from treadmap.errors import TreadmapError

err_console = Console(stderr=True)

app = typer.Typer(
    name="treadmap",
    help=(
        "Discover a building's rooms, doorways and objects from personnel sightings "
        "(Harle & Hopper, PerCom 2003).\n\n"
        "Example: treadmap ingest sightings.csv && treadmap refresh"
    ),
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)


@app.callback()
def _main(
    ctx: typer.Context,
    config: Annotated[
        Path | None, typer.Option("--config", help="Configuration file (default ./treadmap.toml).")
    ] = None,
    state: Annotated[
        Path | None,
        typer.Option("--state", help="State directory (default ./.treadmap, or TREADMAP_STATE)."),
    ] = None,
) -> None:
    """Global options shared by every command."""
    ctx.obj = load_settings(config if config is not None else "treadmap.toml", state=state)


def settings_of(ctx: typer.Context) -> Settings:
    """Return the :class:`Settings` loaded by the global callback."""
    obj = ctx.find_root().obj
    if not isinstance(obj, Settings):  # called without the callback, e.g. from tests
        obj = load_settings()
    return obj


def _register() -> None:
    from treadmap.cli import archive, evaluation, linkage, ops, simulate, topology, world

    for module in (archive, linkage, simulate, evaluation, topology, world, ops):
        module.register(app)


_register()


def main() -> None:
    """Entry point of the ``treadmap`` script."""
    try:
        app()
    except TreadmapError as exc:
        err_console.print(f"[bold red]error:[/] {exc}", highlight=False)
        sys.exit(exc.exit_code)
