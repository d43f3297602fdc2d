"""CLI commands of the ops area: ``serve`` (the scheduler) and ``status`` (runs, epoch, lock)."""

from __future__ import annotations

import json
import logging
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.table import Table

if TYPE_CHECKING:
    from treadmap.config import Settings

console = Console()


def _setup_logging(level: str) -> None:
    """Structured-ish logs on stderr: time (UTC), level, logger, message."""
    import time

    handler = logging.StreamHandler()
    fmt = logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s",
                            "%Y-%m-%dT%H:%M:%SZ")
    fmt.converter = time.gmtime
    handler.setFormatter(fmt)
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())
    logging.getLogger("apscheduler").setLevel(max(root.level, logging.INFO))


def serve(
    ctx: typer.Context,
    now: Annotated[bool, typer.Option("--now", help="Also refresh once right away.")] = False,
    max_runs: Annotated[
        int | None, typer.Option("--max-runs", help="Exit after this many runs (demo, tests).")
    ] = None,
    cron: Annotated[
        str | None,
        typer.Option("--cron", help="Cron expression (UTC) instead of \\[schedule] cron."),
    ] = None,
    log_level: Annotated[str, typer.Option("--log-level", help="Logging level.")] = "info",
) -> None:
    """Run the refresh scheduler in the foreground (APScheduler, UTC, default nightly 02:00).

    Every run is a `treadmap refresh` subprocess holding the refresh lock; runs are recorded
    and shown by `treadmap status`. Stop with Ctrl-C or SIGTERM.

    Example: treadmap serve --now --max-runs 1 ; treadmap serve --cron "*/30 * * * *"
    """
    from treadmap import schedule
    from treadmap.cli import settings_of

    settings = settings_of(ctx)
    if cron is not None:
        settings.schedule.cron = cron
    _setup_logging(log_level)
    nxt = schedule.next_fire(settings)
    console.print(f"scheduler: cron {settings.schedule.cron!r} (UTC), next refresh {nxt}; "
                  f"state {settings.state}", highlight=False)
    n = schedule.serve(settings, run_now=now, max_runs=max_runs)
    runs = schedule.last_runs(settings, limit=1)
    last = f"; last run {runs[0].status} (epoch {runs[0].epoch})" if runs else ""
    console.print(f"scheduler stopped after {n} run(s){last}", highlight=False)


def status(
    ctx: typer.Context,
    limit: Annotated[int, typer.Option(help="Runs to show.")] = 10,
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """Show the last refresh runs, the current epoch, the refresh lock and the next run.

    Example: treadmap status --limit 5
    """
    from treadmap import schedule, state
    from treadmap.cli import settings_of

    settings = settings_of(ctx)
    runs = schedule.last_runs(settings, limit=limit)
    holder = schedule.lock_holder(settings)
    epochs: list[state.EpochRecord] = []
    if holder is None and state.db_path(settings.state).exists():
        # never open the epoch state while a refresh writes it (DuckDB: one writing process)
        with state.connect(settings.state) as con:
            epochs = state.epochs(con)
    current = epochs[-1] if epochs else None
    nxt = schedule.next_fire(settings)
    cells = _cells_line(settings)
    if as_json:
        typer.echo(json.dumps({
            "gridAngleDeg": settings.linkage.angle_deg,
            "runs": [r.to_json() for r in runs],
            "epoch": None if current is None else {
                "epoch": current.epoch, "validFrom": current.valid_from,
                "validTo": current.valid_to, "published": current.published,
                "digest": current.digest},
            "pendingEpochs": [e.epoch for e in epochs if not e.published],
            "lock": holder,
            "nextRun": None if nxt is None else nxt.isoformat(),
        }, sort_keys=True))
        return
    table = Table("started (UTC)", "took", "status", "trigger", "days", "sightings", "epoch",
                  "rooms/doors/objects", "changes", "error", title=f"last {len(runs)} run(s)")
    for r in runs:
        took = "" if r.ended is None else f"{(r.ended - r.started).total_seconds():.1f}s"
        colour = {"ok": "green", "failed": "red", "interrupted": "yellow"}.get(r.status, "cyan")
        c = r.counts
        model = (f"{c['regions']}/{c.get('doorways', 0)}/{c.get('objects', 0)}"
                 if "regions" in c else "")
        table.add_row(
            r.started.strftime("%m-%d %H:%M:%S"), took, f"[{colour}]{r.status}[/]", r.trigger,
            "" if r.days is None else str(r.days),
            "" if r.sightings is None else str(r.sightings), r.epoch or "", model,
            str(c.get("changes", "")), (r.error or "")[:80],
        )
    console.print(table)
    if current is None and holder is not None:
        last = next((r.epoch for r in runs if r.status == "ok" and r.epoch), None)
        console.print(f"current epoch: {last or 'none yet'} (as of the last run; a refresh is "
                      "running)", highlight=False)
    elif current is None:
        console.print("current epoch: none yet (run `treadmap refresh`)")
    else:
        pub = "published" if current.published else "[yellow]not published (pending)[/]"
        console.print(f"current epoch: {current.epoch} ({current.valid_from} … "
                      f"{current.valid_to}), {pub}", highlight=False)
    console.print("refresh lock: " + ("free" if holder is None
                                      else f"held by {schedule.describe_holder(holder)}"),
                  highlight=False)
    console.print(f"next scheduled refresh: {nxt}", highlight=False)
    console.print(cells, highlight=False)


def _cells_line(settings: Settings) -> str:
    """Where the cells lie: the configured angle, the one a refresh pinned, or the axes."""
    from treadmap.alignment import GRID_FILE, MIN_WALKED_M, read_pinned

    lk = settings.linkage
    pinned = read_pinned(settings.state) if lk.auto_angle else None
    where = (f"at {lk.angle_deg:g}° to the positioning frame" if lk.angle_deg
             else "on the positioning frame's axes")
    if pinned is not None and pinned.angle_deg == lk.angle_deg:
        return (f"cells: {where}, judged by linkage.auto_angle on days {pinned.days[0]}.."
                f"{pinned.days[1]} ({GRID_FILE})")
    if lk.angle_deg:
        return f"cells: {where} (linkage.angle_deg)"
    if lk.auto_angle:
        return (f"cells: {where} until linkage.auto_angle judges them, at the first refresh "
                f"with {MIN_WALKED_M / 1000:g} km of walking")
    return f"cells: {where}"


def register(app: typer.Typer) -> None:
    """Register this area's commands on *app*."""
    app.command("serve")(serve)
    app.command("status")(status)
