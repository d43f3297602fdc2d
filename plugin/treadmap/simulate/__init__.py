"""Simulated office sightings on a real floor plan (issue 3).

People follow office routines (:class:`~treadmap.simulate.engine.Routine`) and walk with
JuPedSim through the walkable geometry of the (furnished) plan; a Bat-like sensor model
(:class:`~treadmap.simulate.sensor.SensorModel`) turns their true tracks into sightings in the
sightings contract: ``person`` (string), ``t`` (timestamp[us, UTC]), ``x``, ``y``, ``z``
(float64, metres, project frame: origin at the image's bottom-left, x right, y up).

Scenario hook: :func:`simulate` takes a :class:`~treadmap.floorplan.FloorPlan`; edit its
``free`` mask (close a doorway, move a table) and simulate the modified building.

Examples
--------
>>> from treadmap.floorplan import load_plan                      # doctest: +SKIP
>>> plan = load_plan("lab_ipa_furnitures.png")                    # doctest: +SKIP
>>> table = simulate(plan, truth=None, people=5, hours=1, seed=1) # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from treadmap.errors import InputError
from treadmap.floorplan import FREE_THRESHOLD, FloorPlan
from treadmap.simulate.engine import DAY_S, Engine, Layout, Routine, build_layout
from treadmap.simulate.geometry import (
    Rooms,
    Walkable,
    build_walkable,
    rooms_from_free,
    rooms_from_truth,
)
from treadmap.simulate.sensor import SensorModel, dead_zones, observe

__all__ = [
    "DEFAULT_START",
    "Routine",
    "SensorModel",
    "SimulationResult",
    "run",
    "simulate",
    "write_sightings",
]

#: Default start of day 0: Monday 2026-01-05, 08:00 UTC.
DEFAULT_START = dt.datetime(2026, 1, 5, 8, 0, tzinfo=dt.UTC)
#: Default (immutable) sensor model and routine.
DEFAULT_SENSOR = SensorModel()
DEFAULT_ROUTINE = Routine()
#: Version of the simulator's behaviour, recorded in the sidecar (4: places stay when the plan
#: is edited elsewhere, each kind of place picked independently; 5: meeting seats beside the
#: meeting room's furniture).
SIMULATOR_VERSION = "5"

SCHEMA = pa.schema(
    [
        pa.field("person", pa.string(), nullable=False),
        pa.field("t", pa.timestamp("us", tz="UTC"), nullable=False),
        pa.field("x", pa.float64(), nullable=False),
        pa.field("y", pa.float64(), nullable=False),
        pa.field("z", pa.float64()),
    ]
)


@dataclass(slots=True)
class SimulationResult:
    """Sightings plus what was simulated (for the sidecar and for tests).

    Attributes
    ----------
    table : pyarrow.Table
        Sightings, sorted by (person, t).
    outlier : ndarray of bool
        Per row of ``table``: True for a simulated reflection outlier.
    seated : ndarray of bool
        Per row: True when the person was seated.
    layout, rooms, walkable
        The places, room layout and walkable geometry used.
    stats : dict
        Counters (trips, stuck agents, walking seconds, rooms visited ...).
    """

    table: pa.Table
    outlier: npt.NDArray[np.bool_]
    seated: npt.NDArray[np.bool_]
    layout: Layout
    rooms: Rooms
    walkable: Walkable
    stats: dict[str, Any] = field(default_factory=dict)


def _truth_mask(truth: npt.NDArray[Any] | None) -> npt.NDArray[np.bool_] | None:
    if truth is None:
        return None
    a = np.asarray(truth)
    if a.dtype == bool:
        return a
    return np.asarray(a >= FREE_THRESHOLD)


def run(
    plan: FloorPlan,
    *,
    truth: npt.NDArray[Any] | None = None,
    people: int,
    hours: float,
    days: int = 1,
    seed: int,
    sensor: SensorModel = DEFAULT_SENSOR,
    routine: Routine = DEFAULT_ROUTINE,
    start: dt.datetime = DEFAULT_START,
    person_prefix: str = "sim-",
    site_seed: int | None = None,
) -> SimulationResult:
    """Simulate ``people`` office workers for ``days`` days of ``hours`` hours each.

    Parameters
    ----------
    plan : FloorPlan
        The (furnished) plan people walk in; edit ``plan.free`` for scenarios.
    truth : ndarray, optional
        GT segmentation of the same plan (grey image or boolean free mask): its white
        4-connected components are the rooms (desks, meeting rooms, doorways); without it,
        rooms are derived by cutting the plan at narrow openings.
    people, hours, days, seed : keyword-only
        Size and length of the run; ``seed`` makes it reproducible (byte-identical output).
    site_seed : int, keyword-only, optional
        Seed of what belongs to the building rather than the day: who sits at which desk, the
        visit points and entrance, the positioning system's dead spots, each person's walking
        speed and tag height. Default: *seed*. Runs that share it (say one per day, or before
        and after a change to the plan) simulate the same staff in the same building.
    sensor, routine : keyword-only
        The sensor model and the routine / walking-model parameters.
    start : datetime, keyword-only
        Start of day 0 (each day starts 24 h after the previous one).

    Raises
    ------
    InputError
        When the plan has no usable walkable area or the options are out of range.
    """
    if people < 1:
        raise InputError(f"--people must be at least 1, got {people}")
    if not (0 < hours <= 24):
        raise InputError(f"--hours must be in (0, 24], got {hours}")
    if days < 1:
        raise InputError(f"--days must be at least 1, got {days}")
    if start.tzinfo is None:
        raise InputError("--start needs a time zone (e.g. 2026-01-05T08:00Z)")
    try:
        sensor.validate()
    except ValueError as exc:
        raise InputError(str(exc)) from None
    t_wall = time.perf_counter()
    res = plan.resolution
    tmask = _truth_mask(truth)
    walk = build_walkable(
        plan.free,
        res,
        clearance_m=routine.clearance_m,
        passage_m=routine.passage_m,
        simplify_px=routine.simplify_px,
        route_inset_m=routine.route_inset_m,
        route_open_m=routine.route_open_m,
    )
    if tmask is not None:
        rooms = rooms_from_truth(tmask, plan.free, res)
    else:
        rooms = rooms_from_free(plan.free, res)
    site = seed if site_seed is None else site_seed
    layout_rng = np.random.default_rng([site, 1])
    layout = build_layout(walk, rooms, plan.free, people=people, routine=routine, rng=layout_rng)
    doors_xy = [(d[0], d[1]) for d in rooms.doors]
    dead = dead_zones(
        plan.free, res, sensor=sensor, rng=np.random.default_rng([site, 2]), doors=doors_xy
    )
    prng = np.random.default_rng([site, 3])
    speeds = [float(v) for v in prng.uniform(routine.speed_min, routine.speed_max, people)]
    z_off = prng.standard_normal(people) * sensor.z_person_sd_m
    engine = Engine(walk, layout, routine)
    duration = hours * 3600.0
    start_us = int(start.timestamp()) * 1_000_000 + start.microsecond
    cols: dict[str, list[np.ndarray]] = {
        "t": [],
        "x": [],
        "y": [],
        "z": [],
        "o": [],
        "s": [],
        "p": [],
    }
    per_person: list[list[tuple[np.ndarray, ...]]] = [[] for _ in range(people)]
    totals = {"trips": 0, "stuck": 0, "walking_s": 0.0, "retries": 0, "stalls": 0, "recoveries": 0}
    rooms_seen: set[int] = set()
    for day in range(days):
        rngs = [np.random.default_rng([seed, 10, day, i]) for i in range(people)]
        tracks, visited, st = engine.run_day(
            people, duration, np.random.default_rng([seed, 4, day]), rngs, speeds
        )
        totals["trips"] += st.trips
        totals["stuck"] += st.stuck
        totals["walking_s"] += st.walking_s
        totals["retries"] += st.retries
        totals["stalls"] += st.stalls
        totals["recoveries"] += st.recoveries
        for v in visited:
            rooms_seen |= v
        for i, tr in enumerate(tracks):
            obs = observe(
                tr,
                sensor=sensor,
                rng=np.random.default_rng([seed, 20, day, i]),
                z_offset=float(z_off[i]),
                window=(0.0, duration),
                dead=dead,
                resolution=res,
            )
            t_us = start_us + day * int(DAY_S) * 1_000_000 + np.round(obs.t * 1e6).astype(np.int64)
            per_person[i].append((t_us, obs.x, obs.y, obs.z, obs.outlier, obs.seated))
    for i in range(people):
        for t_us, x, y, z, o, s in per_person[i]:
            cols["t"].append(t_us)
            cols["x"].append(x)
            cols["y"].append(y)
            cols["z"].append(z)
            cols["o"].append(o)
            cols["s"].append(s)
            cols["p"].append(np.full(len(t_us), i, dtype=np.int64))
    t_all = np.concatenate(cols["t"]) if cols["t"] else np.zeros(0, np.int64)
    pid = np.concatenate(cols["p"]) if cols["p"] else np.zeros(0, np.int64)
    width = max(3, len(str(people - 1)))
    names = np.array([f"{person_prefix}{i:0{width}d}" for i in range(people)], dtype=object)
    table = pa.table(
        {
            "person": pa.array(names[pid].tolist() if len(pid) else [], type=pa.string()),
            "t": pa.array(t_all, type=pa.timestamp("us", tz="UTC")),
            "x": pa.array(np.concatenate(cols["x"]) if cols["x"] else np.zeros(0)),
            "y": pa.array(np.concatenate(cols["y"]) if cols["y"] else np.zeros(0)),
            "z": pa.array(np.concatenate(cols["z"]) if cols["z"] else np.zeros(0)),
        },
        schema=SCHEMA,
    )
    outlier = np.concatenate(cols["o"]) if cols["o"] else np.zeros(0, bool)
    seated = np.concatenate(cols["s"]) if cols["s"] else np.zeros(0, bool)
    stats: dict[str, Any] = {
        "sightings": table.num_rows,
        "outliers": int(outlier.sum()),
        "seated_share": round(float(seated.mean()), 4) if len(seated) else 0.0,
        "trips": totals["trips"],
        "stuck": totals["stuck"],
        "add_retries": totals["retries"],
        "stalls": totals["stalls"],
        "recoveries": totals["recoveries"],
        "walking_agent_free_time_s": round(totals["walking_s"], 1),
        "rooms": int(len([i for i in np.unique(rooms.labels) if i > 0])),
        "rooms_visited": len(rooms_seen),
        "room_source": rooms.source,
        "doorways": len(rooms.doors),
        "dead_area_m2": round(float(dead.sum()) * res * res, 2),
        "walkable_area_m2": round(float(walk.polygon.area), 2),
        "walkable_vertices": len(walk.polygon.exterior.coords)
        + sum(len(h.coords) for h in walk.polygon.interiors),
    }
    result = SimulationResult(table, outlier, seated, layout, rooms, walk, stats)
    result.stats["_wall_s"] = time.perf_counter() - t_wall
    return result


def simulate(
    plan: FloorPlan,
    *,
    truth: npt.NDArray[Any] | None,
    people: int,
    hours: float,
    days: int = 1,
    seed: int,
    sensor: SensorModel = DEFAULT_SENSOR,
    start: dt.datetime = DEFAULT_START,
    routine: Routine = DEFAULT_ROUTINE,
    site_seed: int | None = None,
) -> pa.Table:
    """Sightings of simulated office workers (see :func:`run`); a pyarrow Table in the contract."""
    return run(
        plan,
        truth=truth,
        people=people,
        hours=hours,
        days=days,
        seed=seed,
        sensor=sensor,
        start=start,
        routine=routine,
        site_seed=site_seed,
    ).table


def write_sightings(table: pa.Table, out: Path) -> None:
    """Write sightings to ``out``: Parquet (``.parquet``/``.pq``) or CSV (``.csv``), by extension.

    CSV times are ISO-8601 with zone (``2026-01-05T08:00:01.234567Z``). Output is a pure
    function of the table (byte-identical on re-run).
    """
    suffix = out.suffix.lower()
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix in (".parquet", ".pq"):
        pq.write_table(table, out, compression="zstd")
    elif suffix == ".csv":
        t_us = table["t"].cast(pa.int64()).to_numpy()
        iso = np.char.add(np.datetime_as_string(t_us.astype("datetime64[us]"), unit="us"), "Z")
        csv_table = table.set_column(
            table.schema.get_field_index("t"), "t", pa.array(iso.tolist(), type=pa.string())
        )
        pacsv.write_csv(csv_table, out)
    else:
        raise InputError(f"{out}: unknown output format {suffix!r} (use .parquet or .csv)")


def sidecar(
    *,
    plan_path: Path | None,
    truth_path: Path | None,
    plan: FloorPlan,
    people: int,
    hours: float,
    days: int,
    seed: int,
    start: dt.datetime,
    sensor: SensorModel,
    routine: Routine,
    stats: dict[str, Any],
    site_seed: int | None = None,
) -> dict[str, Any]:
    """Every parameter of a run (for ``FILE.json``); deterministic, no wall-clock values."""
    from importlib.metadata import PackageNotFoundError, version

    import jupedsim

    try:
        tv = version("treadmap")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        tv = "unknown"

    return {
        "generator": "treadmap simulate",
        "simulator_version": SIMULATOR_VERSION,
        "treadmap_version": tv,
        "jupedsim_version": jupedsim.__version__,
        "seed": seed,
        "site_seed": seed if site_seed is None else site_seed,
        "plan": str(plan_path) if plan_path else plan.name,
        "plan_sha256": hashlib.sha256(np.packbits(plan.free).tobytes()).hexdigest(),
        "plan_resolution_m": plan.resolution,
        "truth": str(truth_path) if truth_path else None,
        "people": people,
        "hours": hours,
        "days": days,
        "start": start.isoformat().replace("+00:00", "Z"),
        "frame": "metres; origin at the plan image's bottom-left corner, x right, y up",
        "sensor": dataclasses.asdict(sensor),
        "routine": dataclasses.asdict(routine),
        "stats": {k: v for k, v in stats.items() if not k.startswith("_")},
    }


def write_sidecar(out: Path, meta: dict[str, Any]) -> Path:
    """Write ``OUT.json`` next to the sightings file ``OUT`` and return its path."""
    path = out.with_name(out.name + ".json")
    path.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path
