"""CLI commands of the archive area: ``ingest``, ``quarantine``, ``refresh``, ``demo``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn
from rich.table import Table

from treadmap.errors import InputError

console = Console()


def _progress() -> tuple[Progress, object]:
    bar = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    )
    tasks: dict[str, TaskID] = {}

    def update(stage: str, done: int, total: int) -> None:
        if stage not in tasks:
            tasks[stage] = bar.add_task(stage, total=max(total, 1))
        bar.update(tasks[stage], completed=done, total=max(total, 1))

    return bar, update


def ingest(
    ctx: typer.Context,
    paths: Annotated[
        list[Path], typer.Argument(help="Sightings files (CSV, Parquet, JSON Lines).")
    ],
    fmt: Annotated[
        str | None,
        typer.Option(
            "--format",
            help="csv|parquet|jsonl, or a real data set: juelich|edinburgh|thor|ms-indoor.",
        ),
    ] = None,
) -> None:
    """Archive sightings: validate, quarantine bad rows, pseudonymise, partition by UTC day.

    Example: treadmap ingest day1.csv day2.parquet ; treadmap ingest --format juelich traj.txt
    """
    from treadmap.cli import settings_of
    from treadmap.ingest import ingest_paths

    settings = settings_of(ctx)
    contract = {"csv", "parquet", "jsonl"}
    report = ingest_paths(
        settings,
        paths,
        fmt=fmt if fmt in contract else None,
        dataset=fmt if fmt is not None and fmt not in contract else None,
    )
    for message in report.failed_files.values():
        console.print(f"[red]error:[/] {message}", highlight=False)
    for file in report.skipped_files:
        console.print(
            f"{file}: already ingested (identical content), nothing added", highlight=False
        )
    console.print(
        f"read {report.rows_read} rows from {report.files} file(s); archived {report.accepted} "
        f"sightings into {len(report.days)} day(s) under {settings.state / 'archive'}",
        highlight=False,
    )
    if report.reasons:
        table = Table("reason", "rows", title="quarantined (see `treadmap quarantine`)")
        for reason, n in sorted(report.reasons.items()):
            table.add_row(reason, str(n))
        console.print(table)
    nothing = report.accepted == 0 and report.rows_read == 0 and not report.skipped_files
    if nothing:
        raise InputError("nothing could be read from the given file(s)")


def quarantine(
    ctx: typer.Context,
    limit: Annotated[int, typer.Option(help="Rows to show (0 = all).")] = 50,
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """Show quarantined input rows with file, row and reason.

    Example: treadmap quarantine --limit 20
    """
    from treadmap.cli import settings_of
    from treadmap.ingest import quarantine_table

    rows = quarantine_table(settings_of(ctx).state).drop_columns(["ingested_at"]).to_pylist()
    shown = rows if limit == 0 else rows[:limit]
    if as_json:
        typer.echo(json.dumps(shown))
        return
    table = Table("file", "row", "reason", "detail", title=f"{len(rows)} quarantined row(s)")
    for r in shown:
        table.add_row(str(r["file"]), str(r["row"]), str(r["reason"]), str(r["detail"]))
    console.print(table)


def refresh(
    ctx: typer.Context,
    epoch_days: Annotated[
        int | None, typer.Option("--epoch-days", help="Epoch window W in days.")
    ] = None,
    until: Annotated[
        str | None, typer.Option("--until", help="Last day of the window (YYYY-MM-DD).")
    ] = None,
    no_publish: Annotated[
        bool, typer.Option("--no-publish", help="Do not publish to Neo4j.")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
    wait: Annotated[
        bool, typer.Option("--wait", help="Wait for a refresh that holds the lock to finish.")
    ] = False,
) -> None:
    """Run the nightly job now: daily votes → epoch → topology → drift → (publish).

    Example: treadmap refresh --epoch-days 27 --no-publish
    """
    from treadmap import pipeline
    from treadmap.cli import settings_of

    settings = settings_of(ctx)
    if wait:
        settings.schedule.lock_timeout = -1
    bar, update = _progress()
    with bar:
        result = pipeline.refresh(
            settings,
            until=until,
            epoch_days=epoch_days,
            publish=not no_publish,
            progress=update,  # type: ignore[arg-type]
        )
    for note in result.notes:
        console.print(f"note: {note}", highlight=False)
    for problem in result.problems:
        console.print(f"[yellow]warning:[/] {problem}", highlight=False)
    summary = pipeline.summary(result)
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        c = result.counts
        console.print(
            f"epoch {result.epoch}: {len(result.days_in_epoch)} day(s), "
            f"{len(result.days_processed)} newly voted ({result.sightings} sightings); "
            f"{c.get('regions', 0)} regions, {c.get('doorways', 0)} doorways, "
            f"{c.get('objects', 0)} objects; "
            + (
                "published"
                if result.published
                else ("not published (--no-publish)" if no_publish else "publish pending")
            ),
            highlight=False,
        )


def demo(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option(help="Directory for the demo's files.")] = Path("demo-out"),
    people: Annotated[int, typer.Option(help="Simulated people.")] = 20,
    hours: Annotated[float, typer.Option(help="Hours per simulated day.")] = 8.0,
    days: Annotated[int, typer.Option(help="Simulated days.")] = 20,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 7,
    no_graph: Annotated[bool, typer.Option("--no-graph", help="Skip Neo4j.")] = False,
) -> None:
    """Run the whole chain on the embedded demo building and print where the results are.

    Example: treadmap demo --out demo-out
    """
    from treadmap import demo as demo_mod
    from treadmap.cli import settings_of

    demo_mod.run_demo(
        settings_of(ctx),
        out=out,
        people=people,
        hours=hours,
        days=days,
        seed=seed,
        graph=not no_graph,
        console=console,
    )


def register(app: typer.Typer) -> None:
    """Register this area's commands on *app*."""
    app.command()(ingest)
    app.command()(quarantine)
    app.command()(refresh)
    app.command()(demo)
