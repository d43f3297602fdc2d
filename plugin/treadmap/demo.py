"""The embedded demo building and the ``treadmap demo`` chain.

The demo floor is drawn here (our own geometry, no third-party data): a 2 m corridor with four
offices above it, and below it a kitchen, a meeting room with a central table and one more
office, all joined to the corridor by 1 m doors. :func:`demo_building` returns the plan, its
ground-truth room raster and the rooms' names and centres, so the demo can act as the operator
who names the discovered rooms (paper §5) and then ask the world model a reachability question.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
from PIL import Image
from scipy import ndimage

from treadmap.config import Settings
from treadmap.floorplan import FloorPlan

RES = 0.05  # metres per pixel
WALL = 0.2  # wall thickness in metres


@dataclass(slots=True)
class DemoRoom:
    """A named room of the demo building (metric frame: origin bottom-left, y up)."""

    name: str
    x0: float
    y0: float
    x1: float
    y1: float

    anchor: tuple[float, float] = (0.0, 0.0)

    @property
    def centre(self) -> tuple[float, float]:
        """Centre of the room."""
        return (self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2


@dataclass(slots=True)
class DemoBuilding:
    """The demo plan (furnished), its ground truth and the named rooms."""

    plan: FloorPlan
    furnished: FloorPlan
    truth: npt.NDArray[np.int32]
    rooms: list[DemoRoom]


def _box(
    mask: npt.NDArray[np.bool_], x0: float, y0: float, x1: float, y1: float, value: bool
) -> None:
    h = mask.shape[0]
    c0, c1 = round(x0 / RES), round(x1 / RES)
    r0, r1 = h - round(y1 / RES), h - round(y0 / RES)
    mask[max(r0, 0) : max(r1, 0), max(c0, 0) : max(c1, 0)] = value


def demo_building() -> DemoBuilding:
    """Draw the demo building.

    Examples
    --------
    >>> b = demo_building()
    >>> sorted(r.name for r in b.rooms)[:3]
    ['Corridor', 'Kitchen', 'Meeting Room']
    >>> int(b.truth.max()) == len(b.rooms)
    True
    """
    width, height = 30.0, 16.0
    free = np.zeros((round(height / RES), round(width / RES)), dtype=bool)
    rooms: list[DemoRoom] = []
    w = WALL
    corridor = DemoRoom("Corridor", w, 7.0, width - w, 9.0)
    rooms.append(corridor)
    # Offices above the corridor, 4 × 7 m wide.
    top = [("Office 1", 0.0), ("Office 2", 7.5), ("Office 3", 15.0), ("Office 4", 22.5)]
    for name, x in top:
        rooms.append(DemoRoom(name, x + w, 9.0 + w, x + 7.5 - w / 2, height - w))
    bottom = [("Kitchen", 0.0, 8.0), ("Meeting Room", 8.0, 20.0), ("Office 5", 20.0, 30.0)]
    for name, x0, x1 in bottom:
        rooms.append(DemoRoom(name, x0 + w, w, x1 - w / 2, 7.0 - w))
    for r in rooms:
        _box(free, r.x0, r.y0, r.x1, r.y1, True)
    # Doors (1 m) through the walls between each room and the corridor.
    for r in rooms[1:]:
        cx = r.x0 + 1.5 if r.name != "Meeting Room" else r.centre[0]
        if r.y0 > corridor.y1 - 1e-9:
            _box(free, cx - 0.5, corridor.y1 - 0.01, cx + 0.5, r.y0 + 0.01, True)
        else:
            _box(free, cx - 0.5, r.y1 - 0.01, cx + 0.5, corridor.y0 + 0.01, True)
    truth = np.zeros(free.shape, dtype=np.int32)
    for k, r in enumerate(rooms, start=1):
        sub = np.zeros_like(free)
        _box(sub, r.x0, r.y0, r.x1, r.y1, True)
        truth[sub & free] = k
    furnished = free.copy()
    meeting = next(r for r in rooms if r.name == "Meeting Room")
    mx, my = meeting.centre
    _box(furnished, mx - 2.0, my - 0.8, mx + 2.0, my + 0.8, False)  # the meeting table
    for r in rooms:
        if r.name.startswith("Office"):
            # a desk along the wall away from the door
            far_y = r.y1 - 0.7 if r.y0 > corridor.y1 else r.y0
            _box(furnished, r.x1 - 3.2, far_y, r.x1 - 0.4, far_y + 0.7, False)
    kitchen = next(r for r in rooms if r.name == "Kitchen")
    _box(furnished, kitchen.x0, kitchen.y0, kitchen.x0 + 0.6, kitchen.y1 - 1.0, False)  # counter
    # Each room's anchor: its furnished free point farthest from any obstacle (not on a table).
    clearance = ndimage.distance_transform_edt(furnished)
    for k, r in enumerate(rooms, start=1):
        inside = np.where((truth == k) & furnished, clearance, -1.0)
        row, col = np.unravel_index(int(np.argmax(inside)), inside.shape)
        r.anchor = (float((col + 0.5) * RES), float((free.shape[0] - row - 0.5) * RES))
    return DemoBuilding(
        plan=FloorPlan(free=free, resolution=RES, name="demo"),
        furnished=FloorPlan(free=furnished, resolution=RES, name="demo_furnished"),
        truth=truth,
        rooms=rooms,
    )


def save_png(mask: npt.NDArray[np.bool_], path: Path) -> Path:
    """Write a free-space mask as an IPA-style PNG (white free, black occupied)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.where(mask, 255, 0).astype(np.uint8)).save(path)
    return path


def truth_png(building: DemoBuilding) -> npt.NDArray[np.bool_]:
    """The GT segmentation image: free space with black lines across every doorway."""
    gt = building.plan.free.copy()
    labels = building.truth
    # A pixel that is free but in no room lies in a door opening: draw it black.
    gt[(labels == 0)] = False
    return gt


def operator_points(building: DemoBuilding, topo: Any) -> dict[str, tuple[float, float]]:
    """Where the demo's operator clicks to name rooms: in each room, a point of the discovered
    region that overlaps the room most (each region named once, after its best room)."""
    from shapely.geometry import box

    best: dict[str, tuple[float, str, tuple[float, float]]] = {}
    for room in building.rooms:
        area = box(room.x0, room.y0, room.x1, room.y1)
        scored = sorted(
            ((r.polygon.intersection(area).area, r.id, r) for r in topo.regions),
            key=lambda item: (-item[0], item[1]),
        )
        if not scored or scored[0][0] <= 0:
            continue
        overlap, rid, region = scored[0]
        p = region.polygon.intersection(area).representative_point()
        if rid not in best or best[rid][0] < overlap:
            best[rid] = (overlap, room.name, (float(p.x), float(p.y)))
    return {name: point for _, name, point in best.values()}


def simulated_days(building: DemoBuilding, folder: Path, *, people: int, hours: float,
                   days: int, seed: int, console: Any) -> list[Path]:
    """The demo's simulated sightings, one Parquet file per UTC day in *folder*, as a
    positioning system exports them (and so ingest holds one day at a time, not the month).

    The files are reused when *folder* holds a run with the same parameters and simulator
    version (``params.json``, written last); otherwise the folder is simulated afresh.
    """
    import json
    import shutil

    import pyarrow.compute as pc

    from treadmap import simulate

    params = {"people": people, "hours": hours, "days": days, "seed": seed,
              "simulator_version": simulate.SIMULATOR_VERSION}
    stamp = folder / "params.json"
    if stamp.is_file() and json.loads(stamp.read_text(encoding="utf-8")) == params:
        files = sorted(folder.glob("*.parquet"))
        if files:
            return files
    if folder.exists():
        shutil.rmtree(folder)  # the demo's own output of other parameters
    console.print(f"simulating {people} people × {hours:g} h × {days} day(s) …")
    table = simulate.simulate(building.furnished, truth=truth_png(building), people=people,
                              hours=hours, days=days, seed=seed)
    day = pc.cast(pc.floor_temporal(table["t"], unit="day"), "date32")
    files = []
    for d in sorted(set(day.to_pylist())):
        path = folder / f"{d.isoformat()}.parquet"
        simulate.write_sightings(table.filter(pc.equal(day, pa.scalar(d, pa.date32()))), path)
        files.append(path)
    stamp.write_text(json.dumps(params, sort_keys=True), encoding="utf-8")
    return files


def run_demo(
    settings: Settings,
    *,
    out: Path,
    people: int,
    hours: float,
    days: int,
    seed: int,
    graph: bool,
    console: Any,
) -> dict[str, Any]:
    """Simulate the demo building, ingest, refresh, publish, name rooms and ask a question."""
    from treadmap import pipeline
    from treadmap.ingest import ingest_paths

    building = demo_building()
    out.mkdir(parents=True, exist_ok=True)
    save_png(building.plan.free, out / "demo.png")
    save_png(building.furnished.free, out / "demo_furnitures.png")
    save_png(truth_png(building), out / "demo_gt_segmentation.png")
    files = simulated_days(building, out / "demo_sightings", people=people, hours=hours,
                           days=days, seed=seed, console=console)
    report = ingest_paths(settings, files)
    console.print(f"ingested {report.accepted} sightings into {settings.state}")
    answer: dict[str, Any] = {}
    if graph:
        from treadmap import server

        server.ensure_running(settings, console=console)
    result = pipeline.refresh(settings, publish=graph)
    console.print(
        f"epoch {result.epoch}: {result.counts.get('regions', 0)} regions, "
        f"{result.counts.get('doorways', 0)} doorways, {result.counts.get('objects', 0)} objects"
    )
    from treadmap.export import write_geojson

    topo = pipeline.load_topology(settings)
    write_geojson(topo, out / "demo.geojson")
    for obj in topo.objects:
        c = obj.polygon.centroid
        console.print(f"object: {obj.kind} {obj.size_m[0]:.1f} m × {obj.size_m[1]:.1f} m "
                      f"at ({c.x:.1f}, {c.y:.1f}) in {obj.region}")
    if graph:
        from treadmap import operators, world

        named = operators.name_regions_at(settings, operator_points(building, topo))
        console.print(
            f"operator named {len(set(named.values()))} discovered spaces after the demo plan"
        )
        result = pipeline.refresh(settings, publish=True)
        # Ask about two named rooms that were discovered as distinct spaces.
        by_space: dict[str, str] = {}
        for name in ("Office 1", "Kitchen", *sorted(named)):
            if name in named and named[name] not in by_space:
                by_space[named[name]] = name
        asked = list(by_space.values())[:2]
        if len(asked) < 2:
            console.print("fewer than two rooms were discovered apart; no question to ask")
        else:
            client = world.connect(settings)
            try:
                reach = client.can_reach(asked[0], asked[1])
                walk = client.route(asked[0], asked[1])
            finally:
                client.close()
            answer = reach.to_json()
            names = reach.labels or [None] * len(reach.path)
            route = " → ".join(
                label or space for label, space in zip(names, reach.path, strict=False)
            )
            console.print(
                f"can I get to {asked[1]} from {asked[0]}? "
                + (f"yes: {route}" if reach.reachable else "no")
            )
            if walk.reachable and walk.length_m is not None:
                console.print(f"backbone route: {walk.length_m:.1f} m over "
                              f"{len(walk.waypoints)} waypoints")
    console.print(
        f"results: state {settings.state} (epochs in treadmap.duckdb), files in {out} "
        "(demo.geojson, plans, sightings); `treadmap neo4j stop` stops the graph server"
    )
    return answer
