"""Consensus of the topologies of one week at several cell phases (topology.consensus)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import shapely
from shapely.geometry import LineString, box

from test_topology import corridor_plan, walk_sightings
from treadmap import pipeline
from treadmap.config import LinkageSettings, load_settings
from treadmap.errors import ConfigError, TopologyError
from treadmap.export import dumps, to_geojson
from treadmap.ingest import day_file, ingest_paths
from treadmap.linkage import votes_of_table
from treadmap.model import Doorway, Region, Topology
from treadmap.topology import build_consensus_topology, build_topology, consensus_topology


def _phase(walls: list[float], doors: list[tuple[int, float]], *, cut: float | None = None,
           tag: str = "") -> Topology:
    """Rooms side by side along x between *walls* (0 … 12 m, 4 m deep); doorways
    ``(wall index, y)`` in those walls; *cut*: a stray cut across the first room at that y."""
    xs = [0.0, *walls, 12.0]
    rooms = [box(a, 0, b, 4) for a, b in zip(xs[:-1], xs[1:], strict=True)]
    if cut is not None:
        rooms = [box(0, 0, xs[1], cut), box(0, cut, xs[1], 4), *rooms[1:]]
    regions = [Region(id=f"R{k}{tag}", polygon=g, area_m2=g.area) for k, g in enumerate(rooms)]
    ids = [f"R{k}{tag}" for k in range(len(xs) - 1)] if cut is None else \
        [f"R0{tag}", *(f"R{k + 1}{tag}" for k in range(1, len(xs) - 1))]
    doorways = [Doorway(id=f"D{w}{y:g}{tag}", line=LineString([(walls[w], y - 0.4),
                                                              (walls[w], y + 0.4)]),
                        width_m=0.8, clearance_m=0.4, connects=(ids[w], ids[w + 1]),
                        confidence=0.6, found_by="wall")
                for w, y in doors]
    return Topology(regions=regions, doorways=doorways)


def test_consensus_keeps_what_most_phases_agree_on() -> None:
    phases = [
        _phase([4.0, 8.0], [(0, 2.0), (1, 1.0)]),
        _phase([4.1, 8.0], [(0, 2.1), (1, 1.0)], tag="b"),
        # a stray cut through the first room, a second doorway in the first wall
        _phase([4.0, 7.9], [(0, 2.0), (0, 3.5), (1, 1.1)], cut=2.5, tag="c"),
        _phase([4.0, 8.0], [(0, 1.9)], tag="d"),  # misses the second wall's doorway
    ]
    topo = consensus_topology(phases)
    # the base phase's three rooms, their ids kept; the stray cut (one phase) is gone
    assert sorted((r.id, round(r.area_m2)) for r in topo.regions) == \
        [("R0", 16), ("R1", 16), ("R2", 16)]
    # one doorway per opening two phases or more found; the one-phase doorway is dropped
    assert [(d.id, d.connects) for d in topo.doorways] == [("D02", ("R0", "R1")),
                                                           ("D11", ("R1", "R2"))]
    conf = {d.id: d.confidence for d in topo.doorways}
    assert conf == {"D02": pytest.approx(0.6), "D11": pytest.approx(0.45)}
    assert topo.meta["phases"] == 4
    agreement = {r.id: r.stats["phase_agreement"] for r in topo.regions}
    assert agreement["R2"] > agreement["R0"] > 0.8  # the stray cut halves R0 in one phase


def test_a_cut_three_phases_of_four_make_stays() -> None:
    phases = [_phase([4.0], [(0, 2.0)], cut=2.0), _phase([4.0], [(0, 2.0)], cut=2.05, tag="b"),
              _phase([4.0], [(0, 2.0)], cut=1.95, tag="c"), _phase([4.0], [(0, 2.0)], tag="d")]
    topo = consensus_topology(phases)
    assert sorted(round(r.area_m2) for r in topo.regions) == [8, 8, 32]


def test_a_pair_only_one_phase_joins_keeps_its_doorway() -> None:
    # rooms the phases agree on, joined by a doorway only one phase found: the rooms must not
    # fall apart, so the pair keeps its best-supported doorway
    phases = [_phase([4.0], [(0, 2.0)]), _phase([4.0], [], tag="b"), _phase([4.0], [], tag="c")]
    topo = consensus_topology(phases)
    assert [(d.id, d.connects) for d in topo.doorways] == [("D02", ("R0", "R1"))]
    assert topo.doorways[0].confidence == pytest.approx(0.2)


def test_consensus_of_one_phase_is_that_phase_and_of_none_an_error() -> None:
    one = _phase([4.0], [(0, 2.0)])
    assert consensus_topology([one]) is one
    assert consensus_topology([Topology(), one]) is one
    empty = Topology(meta={"mode": "movement"})
    assert consensus_topology([empty, Topology()]) is empty
    with pytest.raises(TopologyError, match="no phase given"):
        consensus_topology([])


def _diagrams(table: pa.Table, lk: LinkageSettings) -> list:
    return [votes_of_table(table, grid=lk.phase_grid(k), lt=5.0, ll=0.4, keep=0.6)
            for k in range(lk.phases)]


@pytest.fixture(scope="module")
def corridor_week() -> pa.Table:
    return walk_sightings(corridor_plan(), people=6, trips=60, seed=5)


def test_corridor_building_at_four_phases(corridor_week: pa.Table) -> None:
    import networkx as nx

    lds = _diagrams(corridor_week, LinkageSettings(phases=4))
    topo = build_consensus_topology(lds)
    # the three 4 m x 4 m rooms below the corridor (y < 4.25 m), one region each
    rooms = sorted((r for r in topo.regions if r.polygon.centroid.y < 4.25 and r.area_m2 >= 8),
                   key=lambda r: r.polygon.centroid.x)
    assert [int(r.polygon.centroid.x // 5.75) for r in rooms] == [0, 1, 2], \
        [(r.id, round(r.area_m2, 1)) for r in topo.regions]
    ids = {r.id for r in topo.regions}
    assert all(set(d.connects) <= ids for d in topo.doorways)
    # every region reached from every other through the doorways
    g = nx.Graph([d.connects for d in topo.doorways])
    g.add_nodes_from(ids)
    assert nx.is_connected(g)
    assert all(w.region is None or w.region in ids for w in topo.waypoints)
    # byte for byte the same on the same diagrams
    again = build_consensus_topology(_diagrams(corridor_week, LinkageSettings(phases=4)))
    assert dumps(to_geojson(topo)) == dumps(to_geojson(again))


def test_turned_cells_give_the_same_rooms_in_the_positioning_frame(
        corridor_week: pa.Table) -> None:
    x, y = corridor_week.column("x").to_numpy(), corridor_week.column("y").to_numpy()
    turned = corridor_week.set_column(2, "x", pa.array(-y)).set_column(3, "y", pa.array(x))
    plain = build_consensus_topology(_diagrams(corridor_week, LinkageSettings(phases=4)))
    lds = _diagrams(turned, LinkageSettings(phases=4, angle_deg=90.0))
    topo = build_consensus_topology(lds)
    assert topo.meta["phases"] == 4 and topo.meta["grid_angle_deg"] == 90.0
    back = shapely.union_all([shapely.affinity.rotate(r.polygon, -90.0, origin=(0, 0))
                              for r in topo.regions])
    ref = shapely.union_all([r.polygon for r in plain.regions])
    assert back.intersection(ref).area / back.union(ref).area > 0.97
    assert sorted(round(r.area_m2) for r in topo.regions if r.area_m2 >= 8.0) == \
        sorted(round(r.area_m2) for r in plain.regions if r.area_m2 >= 8.0)


def test_diagrams_of_other_cells_are_refused(corridor_week: pa.Table) -> None:
    a = votes_of_table(corridor_week, grid=LinkageSettings().grid, lt=5.0, ll=0.4, keep=0.6)
    b = votes_of_table(corridor_week, grid=LinkageSettings(cell=0.25).grid, lt=5.0, ll=0.4,
                       keep=0.6)
    with pytest.raises(TopologyError, match="differ in size or angle"):
        build_consensus_topology([a, b])
    assert dumps(to_geojson(build_consensus_topology([a]))) == \
        dumps(to_geojson(build_topology(a)))


def _week_file(table: pa.Table, path: Path) -> Path:
    import pyarrow.parquet as pq

    pq.write_table(table, path)
    return path


def test_refresh_votes_every_phase_and_builds_their_consensus(corridor_week: pa.Table,
                                                              tmp_path: Path) -> None:
    s = load_settings(None, env={}, state=tmp_path / "state")
    assert s.linkage.phases == 4
    week = _week_file(corridor_week, tmp_path / "week.parquet")
    ingest_paths(s, [week])
    pipeline.compute_daily_votes(s)
    days = pipeline.vote_days(s)
    meta = json.loads((pipeline.votes_dir(s.state, days[0]) / "meta.json").read_text())
    assert meta["params"]["phases"] == 4
    for k in range(1, 4):
        assert (pipeline.votes_dir(s.state, days[0], k) / "edges.parquet").is_file()
    lds = [pipeline.window_diagram(s, days, k) for k in range(4)]
    assert [ld.grid.ox for ld in lds] == pytest.approx([0.0, 0.075, 0.15, 0.225])
    assert len({int(ld.linked.sum()) for ld in lds}) > 1  # other cells, other votes
    topo = pipeline.build_epoch(s, days)
    assert topo.meta["phases"] == 4 and len(topo.regions) >= 4
    same = build_consensus_topology(lds)
    assert [r.id for r in topo.regions] == [r.id for r in same.regions]
    # days voted at one phase whose raw sightings are gone: the epoch uses what all days have
    one = load_settings(None, env={"TREADMAP_LINKAGE_PHASES": "1"}, state=tmp_path / "one")
    ingest_paths(one, [week])
    pipeline.compute_daily_votes(one)
    assert not pipeline.votes_dir(one.state, days[0], 1).exists()
    for day in days:
        day_file(one.state, day).unlink()
    one.linkage.phases = 4
    assert pipeline.window_phases(one, days) == [0]
    lone = pipeline.build_epoch(one, days)
    assert "phases" not in lone.meta
    assert to_geojson(lone)["features"] == to_geojson(build_topology(lds[0]))["features"]


def test_phases_below_one_are_a_clear_error(corridor_week: pa.Table, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"\[linkage\] phases: expected at least 1, got 0"):
        load_settings(None, env={"TREADMAP_LINKAGE_PHASES": "0"}, state=tmp_path / "state")
    s = load_settings(None, env={}, state=tmp_path / "state")
    ingest_paths(s, [_week_file(corridor_week, tmp_path / "week.parquet")])
    s.linkage.phases = 0  # set after loading: refused before anything is written
    with pytest.raises(ConfigError, match=r"\[linkage\] phases: expected at least 1, got 0"):
        pipeline.compute_daily_votes(s)
    assert pipeline.vote_days(s) == []


def test_scanline_fill_takes_the_pixels_whose_centre_is_inside() -> None:
    from shapely.geometry import MultiPolygon, Polygon

    from treadmap.topology.consensus import _fill, _Frame

    ring = Polygon([(0.3, 0.2), (5.1, 0.9), (4.2, 4.7), (1.0, 3.3)],
                   holes=[[(1.5, 1.5), (3.0, 1.6), (2.2, 3.0)]])
    geom = MultiPolygon([ring, box(6.0, 0.5, 8.0, 2.0)])
    frame = _Frame(x0=0.0125, y0=-0.0125, res=0.05, shape=(110, 180))
    out = np.zeros(frame.shape, dtype=np.int32)
    _fill(out, geom, 7, frame)
    jj, ii = np.mgrid[0:frame.shape[0], 0:frame.shape[1]]
    inside = shapely.contains_xy(geom, frame.x0 + (ii + 0.5) * 0.05, frame.y0 + (jj + 0.5) * 0.05)
    assert (out == 7).sum() > 5000 and np.array_equal(out == 7, inside)
    assert set(np.unique(out)) == {0, 7}


def test_a_tie_goes_the_base_phases_way() -> None:
    # two phases (the base among them) put the wall at 4.5 m, two at 4.0 m: the strip between
    # follows the base phase rather than becoming a region of its own
    phases = [_phase([4.5], [(0, 2.0)]), _phase([4.5], [(0, 2.0)], tag="b"),
              _phase([4.0], [(0, 2.0)], tag="c"), _phase([4.0], [(0, 2.0)], tag="d")]
    topo = consensus_topology(phases)
    assert sorted(round(r.area_m2) for r in topo.regions) == [18, 30]
    # with the base on the other side, the strip goes the other way
    topo = consensus_topology(phases[2:] + phases[:2])
    assert sorted(round(r.area_m2) for r in topo.regions) == [16, 32]


def test_an_object_keeps_the_region_around_it() -> None:
    # the table of test_topology's table room: a hole in linked space, so its region is the
    # consensus region its base region became, not the (empty) pixel under it
    from test_topology import table_room_plan, table_seats

    plan = table_room_plan()
    week = walk_sightings(plan, people=8, trips=200, seed=5, seated_z=True,
                          goals=table_seats(plan), dwell_s=(30, 120))
    topo = build_consensus_topology(_diagrams(week, LinkageSettings(phases=4)))
    assert topo.objects, "the table was not found"
    ids = {r.id for r in topo.regions}
    for o in topo.objects:
        assert o.region in ids
        region = next(r for r in topo.regions if r.id == o.region)
        assert region.polygon.buffer(0.5).intersects(o.polygon)
