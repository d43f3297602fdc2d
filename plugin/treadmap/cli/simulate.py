"""CLI commands of the simulate area: ``treadmap simulate`` and ``treadmap convert``."""

from __future__ import annotations

import datetime as dt
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

from treadmap.errors import InputError

console = Console()


def _parse_start(value: str) -> dt.datetime:
    try:
        start = dt.datetime.fromisoformat(value)
    except ValueError:
        raise InputError(
            f"--start {value!r}: not an ISO-8601 time (e.g. 2026-01-05T08:00Z)"
        ) from None
    if start.tzinfo is None:
        raise InputError(f"--start {value!r}: needs a time zone (e.g. 2026-01-05T08:00Z)")
    return start.astimezone(dt.UTC)


#: Help of the ``--sensor-*`` options, one per field of :class:`treadmap.simulate.SensorModel`.
_SENSOR_HELP = {
    "--sensor-rate": "Sightings per second per person.",
    "--sensor-jitter": "Interval jitter (fraction).",
    "--sensor-error": "95 %% horizontal error radius, metres.",
    "--sensor-outliers": "Share of reflection outliers.",
    "--sensor-gaps": "Obstruction gaps per person-hour.",
    "--sensor-dead-walls": "Share of near-wall space that is dead.",
    "--sensor-dead-doors": "Share of doorways that are dead spots.",
}


def _sensor_option(flag: str) -> Any:
    """The ``typer.Option`` of sensor-model option *flag*, with its help from the table above."""
    return typer.Option(flag, help=_SENSOR_HELP[flag])


def simulate_cmd(
    floorplan: Annotated[
        Path, typer.Option("--floorplan", help="Floor-plan PNG (furnished or not).")
    ],
    people: Annotated[int, typer.Option("--people", help="Number of simulated people.")],
    hours: Annotated[float, typer.Option("--hours", help="Length of each simulated day, hours.")],
    out: Annotated[Path, typer.Option("--out", help="Output sightings: .parquet or .csv.")],
    truth: Annotated[
        Path | None, typer.Option("--truth", help="GT segmentation PNG (rooms = white components).")
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Random seed (same seed, same bytes).")] = 0,
    days: Annotated[int, typer.Option("--days", help="Number of consecutive days.")] = 1,
    site_seed: Annotated[
        int | None,
        typer.Option("--site-seed", help="Seed of the building's staff and dead spots (desks, "
                     "entrance, speeds); default --seed. Share it across runs for the same "
                     "people in the same building on other days."),
    ] = None,
    start: Annotated[
        str, typer.Option("--start", help="Start of day 0, ISO-8601 with zone.")
    ] = "2026-01-05T08:00Z",
    resolution: Annotated[float, typer.Option("--resolution", help="Metres per pixel.")] = 0.05,
    sensor_rate: Annotated[float, _sensor_option("--sensor-rate")] = 1.0,
    sensor_jitter: Annotated[float, _sensor_option("--sensor-jitter")] = 0.2,
    sensor_error: Annotated[float, _sensor_option("--sensor-error")] = 0.03,
    sensor_outliers: Annotated[float, _sensor_option("--sensor-outliers")] = 0.002,
    sensor_gaps: Annotated[float, _sensor_option("--sensor-gaps")] = 6.0,
    sensor_dead_walls: Annotated[float, _sensor_option("--sensor-dead-walls")] = 0.25,
    sensor_dead_doors: Annotated[float, _sensor_option("--sensor-dead-doors")] = 0.25,
    model: Annotated[
        str, typer.Option("--model", help="JuPedSim model: cfsm, avm, sfm or gcfm.")
    ] = "cfsm",
    dt_s: Annotated[float, typer.Option("--dt", help="JuPedSim time step, seconds.")] = 0.1,
) -> None:
    """Simulate office workers walking a floor plan (JuPedSim) seen by a Bat-like sensor.

    Writes sightings in the ingest contract (person, t, x, y, z; metres, origin at the image's
    bottom-left, y up) and a sidecar OUT.json with every parameter.

    Example: treadmap simulate --floorplan lab_ipa_furnitures.png --truth
    lab_ipa_gt_segmentation.png --people 10 --hours 8 --seed 1 --out day.parquet
    """
    from treadmap.floorplan import load_plan, read_grey
    from treadmap.simulate import (
        Routine,
        SensorModel,
        run,
        sidecar,
        write_sidecar,
        write_sightings,
    )

    if out.suffix.lower() not in (".parquet", ".pq", ".csv"):
        raise InputError(f"--out {out}: use a .parquet or .csv file name")
    t0 = time.perf_counter()
    plan = load_plan(floorplan, resolution=resolution)
    gt = read_grey(truth) if truth is not None else None
    sensor = SensorModel(
        rate_hz=sensor_rate,
        jitter=sensor_jitter,
        error_r95_m=sensor_error,
        outlier_rate=sensor_outliers,
        gap_rate_per_hour=sensor_gaps,
        wall_dead_fraction=sensor_dead_walls,
        doorway_dead_fraction=sensor_dead_doors,
    )
    routine = Routine(model=model, dt=dt_s)
    start_dt = _parse_start(start)
    with console.status(
        f"simulating {people} people × {days} day(s) × {hours:g} h on {plan.name} ..."
    ):
        result = run(
            plan,
            truth=gt,
            people=people,
            hours=hours,
            days=days,
            seed=seed,
            sensor=sensor,
            routine=routine,
            start=start_dt,
            site_seed=site_seed,
        )
    write_sightings(result.table, out)
    meta = sidecar(
        plan_path=floorplan,
        truth_path=truth,
        plan=plan,
        people=people,
        hours=hours,
        days=days,
        seed=seed,
        start=start_dt,
        sensor=sensor,
        routine=routine,
        stats=result.stats,
        site_seed=site_seed,
    )
    side = write_sidecar(out, meta)
    s = result.stats
    console.print(
        f"{s['sightings']:,} sightings of {people} people ({s['trips']} walks, "
        f"{s['rooms_visited']}/{s['rooms']} rooms visited, {s['stuck']} stuck) → {out} "
        f"(+ {side.name}) in {time.perf_counter() - t0:.1f} s",
        highlight=False,
    )


def convert_cmd(
    path: Annotated[Path, typer.Argument(help="Input file or directory of the data set.")],
    format: Annotated[str, typer.Option("--format", help="juelich, edinburgh, thor or ms-indoor.")],
    out: Annotated[Path, typer.Option("--out", help="Output .parquet (or .csv) file.")],
) -> None:
    """Convert a real pedestrian data set to the sightings contract (without archiving it).

    Units become metres, every track one person id (prefixed by data set and file), times
    real UTC timestamps (a documented synthetic epoch where the data has only frames).

    Example: treadmap convert --format edinburgh ../shared/data/trajectories/edinburgh
    --out forum.parquet
    """
    from treadmap.datasets import load
    from treadmap.simulate import write_sightings

    table = load(format, path)
    write_sightings(table, out)
    persons = len(set(table.column("person").to_pylist()))
    console.print(f"{table.num_rows:,} sightings of {persons:,} tracks → {out}", highlight=False)


def register(app: typer.Typer) -> None:
    """Register this area's commands on *app*."""
    app.command("simulate")(simulate_cmd)
    app.command("convert")(convert_cmd)
