"""CLI commands of the evaluation area."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Register this area's commands on *app*."""
