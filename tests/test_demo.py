"""The demo chain on its embedded defaults (issue 4's "Done when"): ``treadmap demo --no-graph``
simulates the demo building, ingests one file per day and refreshes; the stored epoch holds the
rooms, the doorways between them, a route, and the meeting room's table.

One run of the defaults (20 people × 20 days, about a minute here) is shared by the tests.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from shapely.geometry import box
from typer.testing import CliRunner

from treadmap.cli import app
from treadmap.config import load_settings
from treadmap.demo import demo_building
from treadmap.pipeline import load_topology

#: The meeting table of :func:`treadmap.demo.demo_building`: 4 m × 1.6 m at the room's centre.
TABLE_HALF = (2.0, 0.8)


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, str]:
    root = tmp_path_factory.mktemp("demo")
    state, out = root / "state", root / "out"
    res = CliRunner().invoke(app, ["--state", str(state), "demo", "--no-graph",
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    return state, out, res.output


def test_demo_sightings_are_one_file_per_day_and_reused(demo_run) -> None:
    state, out, _ = demo_run
    folder = out / "demo_sightings"
    files = sorted(folder.glob("*.parquet"))
    assert [f.stem for f in files][:2] == ["2026-01-05", "2026-01-06"]
    assert len(files) == 20
    params = json.loads((folder / "params.json").read_text(encoding="utf-8"))
    assert (params["people"], params["days"]) == (20, 20)
    # a second run reuses the month (no "simulating" line) and ingests nothing new
    before = {f: f.stat().st_mtime_ns for f in files}
    again = CliRunner().invoke(app, ["--state", str(state), "demo", "--no-graph",
                                     "--out", str(out)])
    assert again.exit_code == 0, again.output
    assert "simulating" not in again.output
    assert {f: f.stat().st_mtime_ns for f in files} == before


def test_demo_finds_rooms_doorways_and_the_meeting_table(demo_run) -> None:
    state, _, output = demo_run
    topo = load_topology(load_settings(None, state=str(state)))
    building = demo_building()
    # every room of the plan holds most of one discovered region
    for room in building.rooms:
        area = box(room.x0, room.y0, room.x1, room.y1)
        best = max(r.polygon.intersection(area).area / r.polygon.area for r in topo.regions)
        assert best > 0.8, room.name
    # each of the seven doors to the corridor is a doorway within 1 m
    corridor = next(r for r in building.rooms if r.name == "Corridor")
    doors = [d.midpoint for d in topo.doorways]
    for room in building.rooms[1:]:
        cx = room.x0 + 1.5 if room.name != "Meeting Room" else room.centre[0]
        cy = corridor.y1 if room.y0 > corridor.y1 else corridor.y0
        assert min(((x - cx) ** 2 + (y - cy) ** 2) ** 0.5 for x, y in doors) < 1.0, room.name
    # the meeting table: a `table` covering its footprint, people seated round it
    meeting = next(r for r in building.rooms if r.name == "Meeting Room")
    mx, my = meeting.centre
    table = box(mx - TABLE_HALF[0], my - TABLE_HALF[1], mx + TABLE_HALF[0], my + TABLE_HALF[1])
    found = [o for o in topo.objects if o.polygon.intersection(table).area > 0.8 * table.area]
    assert len(found) == 1, topo.objects
    assert found[0].kind == "table"
    assert found[0].mean_height_m is not None and found[0].mean_height_m < 1.0
    assert "object: table" in output


def test_demo_topology_routes_from_office_to_kitchen(demo_run) -> None:
    """Routes (paper §5) between two rooms of the stored epoch: through the doorways via the
    corridor, and along the backbone."""
    import networkx as nx

    state, _, _ = demo_run
    topo = load_topology(load_settings(None, state=str(state)))
    building = demo_building()
    g = nx.Graph()
    for d in topo.doorways:
        g.add_edge(*d.connects)

    def region_at(name: str) -> str:
        room = next(r for r in building.rooms if r.name == name)
        area = box(room.x0, room.y0, room.x1, room.y1)
        return max(topo.regions, key=lambda r: r.polygon.intersection(area).area).id

    path = nx.shortest_path(g, region_at("Office 1"), region_at("Kitchen"))
    corridor = next(r for r in building.rooms if r.name == "Corridor")
    hall = box(corridor.x0, corridor.y0, corridor.x1, corridor.y1)
    by_id = {r.id: r for r in topo.regions}
    assert len(path) >= 3
    assert all(by_id[r].polygon.intersection(hall).area > 0.5 * by_id[r].polygon.area
               for r in path[1:-1])
    # and the backbone (Fig. 10) leads from one room to the other, through the doorways even
    # where the skeleton stops short of one (a door in a dead spot)
    backbone = nx.Graph()
    for w in topo.waypoints:
        backbone.add_node(w.id, xy=(w.x, w.y), region=w.region)
    for p in topo.paths:
        backbone.add_edge(p.source, p.target, length=p.length_m)
    start = [w for w, d in backbone.nodes(data=True) if d["region"] == path[0]]
    goal = [w for w, d in backbone.nodes(data=True) if d["region"] == path[-1]]
    length = nx.shortest_path_length(backbone, start[0], goal[0], weight="length")
    (x0, y0), (x1, y1) = backbone.nodes[start[0]]["xy"], backbone.nodes[goal[0]]["xy"]
    assert length >= ((x1 - x0) ** 2 + (y1 - y0) ** 2) ** 0.5
