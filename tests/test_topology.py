"""Topology stage (issue 4): synthetic canonical fixtures, determinism, graph operations, routes."""

from __future__ import annotations

from dataclasses import replace

import networkx as nx
import numpy as np
import pyarrow as pa
import pytest
from shapely.geometry import Point
from skimage.graph import MCP_Geometric

from treadmap.floorplan import FloorPlan
from treadmap.linkage import votes_of_table
from treadmap.model import Grid, LinkageDiagram
from treadmap.topology import (
    analyse_diagram,
    analyse_plan,
    backbone_route,
    build_topology,
    linked_space,
    segment_plan,
    shortest_cell_route,
)
from treadmap.topology.graph import prune, refine, simplify, skeleton_graph
from treadmap.topology.objects import find_objects
from treadmap.topology.skeleton import Skeleton, clearance_field, skeleton_of
from treadmap.topology.space import Space

RES = 0.05


# ----------------------------------------------------------------------------------------------
# Synthetic plans (image orientation: row 0 at the top), 0.05 m / px


def two_rooms_plan() -> FloorPlan:
    """Two 4 m × 4 m rooms side by side, a 0.9 m door in the 0.15 m wall between them."""
    free = np.zeros((90, 175), dtype=bool)
    free[5:85, 5:85] = True  # left room 4 × 4 m
    free[5:85, 88:168] = True  # right room
    free[36:54, 85:88] = True  # door, 18 px = 0.9 m
    return FloorPlan(free=free, resolution=RES, name="two_rooms")


def corridor_plan() -> FloorPlan:
    """A 1.6 m × 18 m corridor with three 4 m × 4 m rooms off it, one 0.9 m door each."""
    free = np.zeros((125, 370), dtype=bool)
    free[5:37, 5:365] = True  # corridor (top), 32 px = 1.6 m high
    for k in range(3):
        c0 = 20 + k * 115
        free[40:120, c0:c0 + 80] = True  # room below, wall rows 37..39
        free[37:40, c0 + 31:c0 + 49] = True  # door 0.9 m
    return FloorPlan(free=free, resolution=RES, name="corridor")


def table_room_plan() -> FloorPlan:
    """A 6 m × 5 m room with a 1.6 m × 0.8 m table in its middle."""
    free = np.zeros((110, 130), dtype=bool)
    free[5:105, 5:125] = True
    free[47:63, 49:81] = False  # table 16 × 32 px
    return FloorPlan(free=free, resolution=RES, name="table_room")


# ----------------------------------------------------------------------------------------------
# Synthetic sightings: people walking between random points of a plan (geodesic paths), 1 Hz


def walk_sightings(plan: FloorPlan, *, people: int, trips: int, seed: int,
                   seated_z: bool = False, margin_m: float = 0.3,
                   goals: np.ndarray | None = None,
                   dwell_s: tuple[int, int] = (5, 30)) -> pa.Table:
    """Deterministic sightings of people walking shortest paths between random free points."""
    rng = np.random.default_rng(seed)
    free = plan.free
    from scipy import ndimage as ndi

    dist = ndi.distance_transform_edt(free) * plan.resolution
    ok = dist >= margin_m
    cost = np.where(ok, 1.0, np.inf)
    rows, cols = np.nonzero(ok)
    persons, ts, xs, ys, zs = [], [], [], [], []
    for p in range(people):
        t = 0.0
        k = int(rng.integers(len(rows)))
        here = (int(rows[k]), int(cols[k]))
        for _ in range(trips):
            if goals is not None:
                g = goals[int(rng.integers(len(goals)))]
                goal = (int(g[0]), int(g[1]))
            else:
                k = int(rng.integers(len(rows)))
                goal = (int(rows[k]), int(cols[k]))
            mcp = MCP_Geometric(cost, fully_connected=True)
            mcp.find_costs([here], [goal])
            path = np.asarray(mcp.traceback(goal), dtype=np.float64)
            x, y = plan.to_metres(path[:, 0], path[:, 1])
            seg = np.hypot(np.diff(x), np.diff(y))
            s = np.concatenate([[0.0], np.cumsum(seg)])
            speed = 1.2
            n = max(int(s[-1] / speed), 1)
            at = np.linspace(0.0, s[-1], n + 1)
            px = np.interp(at, s, x) + rng.normal(0, 0.015, n + 1)
            py = np.interp(at, s, y) + rng.normal(0, 0.015, n + 1)
            # dwell a while at the goal
            dwell = int(rng.integers(*dwell_s))
            px = np.concatenate([px, px[-1] + rng.normal(0, 0.015, dwell)])
            py = np.concatenate([py, py[-1] + rng.normal(0, 0.015, dwell)])
            z = np.full(len(px), 1.2)
            if seated_z:
                z[-dwell:] = 0.85
            tt = t + np.arange(len(px), dtype=np.float64)
            persons += [f"p{p:02d}"] * len(px)
            ts.append(tt)
            xs.append(px)
            ys.append(py)
            zs.append(z)
            t = float(tt[-1]) + 1.0
            here = goal
    return pa.table({
        "person": pa.array(persons),
        "t": pa.array(np.concatenate(ts) + 1.7e9),
        "x": pa.array(np.concatenate(xs)),
        "y": pa.array(np.concatenate(ys)),
        "z": pa.array(np.concatenate(zs)),
    })


def diagram_of(plan: FloorPlan, *, people: int = 8, trips: int = 80, seed: int = 1,
               seated_z: bool = False, goals: np.ndarray | None = None,
               dwell_s: tuple[int, int] = (5, 30)) -> LinkageDiagram:
    table = walk_sightings(plan, people=people, trips=trips, seed=seed, seated_z=seated_z,
                           goals=goals, dwell_s=dwell_s)
    return votes_of_table(table, grid=Grid(0.3), lt=5.0, ll=0.4, keep=0.6)


# ----------------------------------------------------------------------------------------------
# Map mode on the canonical fixtures


def test_two_rooms_and_a_door_map_mode() -> None:
    topo = segment_plan(two_rooms_plan())
    assert len(topo.regions) == 2
    assert len(topo.doorways) == 1
    d = topo.doorways[0]
    mx, my = d.midpoint
    assert abs(mx - 4.32) < 0.3 and abs(my - 2.25) < 0.3  # door centre: x 85..88 px, rows 36..54
    assert 0.7 <= d.width_m <= 1.1
    assert d.clearance_m <= 0.75
    assert set(d.connects) == {r.id for r in topo.regions}
    assert d.found_by == "clearance"  # the paper's critical point: a clearance minimum
    for r in topo.regions:
        assert r.area_m2 == pytest.approx(16.0, rel=0.08)
        assert r.kind == "room"


def test_critical_point_on_the_door() -> None:
    res = analyse_plan(two_rooms_plan())
    assert res.critical, "no critical point found"
    best = min(res.critical, key=lambda c: c.clearance)
    x, y = res.space.to_xy(*best.p)
    assert abs(float(x) - 4.32) < 0.25 and abs(float(y) - 2.25) < 0.25
    assert best.clearance <= 0.5


def test_corridor_with_rooms_map_mode() -> None:
    topo = segment_plan(corridor_plan())
    kinds = sorted(r.kind for r in topo.regions)
    assert kinds == ["corridor", "room", "room", "room"]
    corridor = next(r for r in topo.regions if r.kind == "corridor")
    assert len(topo.doorways) == 3
    for d in topo.doorways:
        assert corridor.id in d.connects
        assert 0.7 <= d.width_m <= 1.1


def test_room_with_a_table_is_one_region_with_an_object() -> None:
    topo = segment_plan(table_room_plan())
    assert len(topo.regions) == 1
    assert topo.doorways == []
    assert len(topo.objects) == 1
    o = topo.objects[0]
    assert o.size_m[0] == pytest.approx(1.6, abs=0.1)
    assert o.size_m[1] == pytest.approx(0.8, abs=0.1)
    assert o.orientation_deg == pytest.approx(0.0, abs=1.0) or o.orientation_deg == pytest.approx(
        180.0, abs=1.0)
    assert o.kind == "obstacle"  # no heights in map mode
    assert o.region == topo.regions[0].id


def test_map_mode_is_deterministic() -> None:
    from treadmap.export import dumps, to_geojson

    a = dumps(to_geojson(segment_plan(corridor_plan())))
    b = dumps(to_geojson(segment_plan(corridor_plan())))
    assert a == b


# ----------------------------------------------------------------------------------------------
# Prune and refine on known graphs (paper §5, Fig. 10)


def _g(edges: list[tuple[int, int]]) -> nx.MultiGraph:
    g = nx.MultiGraph()
    for u, v in edges:
        g.add_edge(u, v, length=1.0, min_clearance=float(u + v))
    return g


def test_prune_removes_end_points_only() -> None:
    # a square 0-1-2-3 with spurs 4 (at 0) and 5-6 (at 2)
    g = _g([(0, 1), (1, 2), (2, 3), (3, 0), (0, 4), (2, 5), (5, 6)])
    h = prune(g)
    assert sorted(h.nodes) == [0, 1, 2, 3, 5]
    assert h.number_of_edges() == 5


def test_refine_replaces_conduit_vertices_and_keeps_parallel_edges() -> None:
    # two junctions 0 and 9 joined by two paths (a loop around a table): 0-1-2-9 and 0-3-9
    g = _g([(0, 1), (1, 2), (2, 9), (0, 3), (3, 9), (0, 10), (0, 11), (9, 12), (9, 13)])
    h = refine(g)
    assert h.number_of_edges(0, 9) == 2
    lengths = sorted(d["length"] for u, v, d in h.edges(data=True) if {u, v} == {0, 9})
    assert lengths == [2.0, 3.0]
    assert min(d["min_clearance"] for u, v, d in h.edges(data=True) if {u, v} == {0, 9}) == 1.0


def test_simplify_is_refine_prune_refine() -> None:
    # a path 0-1-2-3-4 with a branch 2-5-6: refine leaves 0-2, 2-4, 2-6; prune drops the ends;
    # the lone junction 2 remains
    g = _g([(0, 1), (1, 2), (2, 3), (3, 4), (2, 5), (5, 6)])
    h = simplify(g)
    assert sorted(h.nodes) == [2]
    assert h.number_of_edges() == 0


def test_skeleton_graph_of_a_ring_has_a_loop() -> None:
    free = np.zeros((60, 60), dtype=bool)
    free[5:55, 5:55] = True
    free[20:40, 20:40] = False
    sp = Space(free=free, res=0.1)
    g = skeleton_graph(skeleton_of(sp), sp.res)
    h = simplify(g)
    assert nx.cycle_basis(nx.Graph(g)) or any(u == v for u, v in h.edges())
    total = sum(d["length"] for _, _, d in g.edges(data=True))
    assert total > 4 * 3.0  # the ring around the hole is ~ 4 × 3.5 m long


def _skeleton(mask: np.ndarray, peak: tuple[int, int] | None = None) -> Skeleton:
    clearance = np.where(mask, 0.5, 0.0)
    if peak is not None:
        clearance[peak] = 0.6  # the node's representative pixel: the clearest of its cluster
    return Skeleton(mask=mask, clearance=clearance,
                    nearest=np.zeros((2, *mask.shape), dtype=np.int64))


def test_skeleton_graph_of_a_t_has_three_edges_covering_every_pixel() -> None:
    m = np.zeros((12, 15), dtype=bool)
    m[2, 2:13] = True   # the bar, end points (2, 2) and (2, 12)
    m[3:10, 7] = True   # the stem, from the junction at (2, 7) down to (9, 7)
    g = skeleton_graph(_skeleton(m, peak=(2, 7)), 0.1)
    kinds = sorted(d["kind"] for _, d in g.nodes(data=True))
    assert kinds == ["end", "end", "end", "junction"]
    nx_ = m.shape[1]
    assert 2 * nx_ + 7 in g  # the junction's pixels (2, 6..8) and (3, 7) are one node
    assert g.number_of_edges() == 3
    lengths = sorted(round(d["length"], 6) for _, _, d in g.edges(data=True))
    assert lengths == [0.5, 0.5, 0.7]
    # each path runs between its two nodes, and together they hold every skeleton pixel
    for u, v, d in g.edges(data=True):
        assert {int(d["pixels"][0]), int(d["pixels"][-1])} == {u, v}
    held = set().union(*(d["pixels"].tolist() for _, _, d in g.edges(data=True)))
    assert held == set(np.flatnonzero(m.ravel()).tolist())


def test_skeleton_graph_of_a_lone_ring_is_one_loop_node() -> None:
    m = np.zeros((10, 10), dtype=bool)
    m[2, 3:7] = m[7, 3:7] = True
    m[3:7, 2] = m[3:7, 7] = True   # an 8-connected ring of 16 pixels: no junction, no end
    g = skeleton_graph(_skeleton(m), 0.1)
    assert [d["kind"] for _, d in g.nodes(data=True)] == ["loop"]
    (u, v, d), = g.edges(data=True)
    assert u == v == 2 * 10 + 3   # its first pixel in raster order
    assert len(d["pixels"]) == 17  # round the ring and back to the start
    assert abs(d["length"] - (12 + 4 * np.sqrt(2.0)) * 0.1) < 1e-9
    assert simplify(g).number_of_edges() == 1  # a loop is neither pruned nor refined away


# ----------------------------------------------------------------------------------------------
# Movement mode


def test_movement_two_rooms_and_a_door() -> None:
    plan = two_rooms_plan()
    ld = diagram_of(plan)
    topo = build_topology(ld)
    rooms = [r for r in topo.regions if r.area_m2 >= 4.0]
    assert len(rooms) == 2, [(r.id, r.area_m2) for r in topo.regions]
    assert len(topo.doorways) >= 1
    door = min(topo.doorways, key=lambda d: abs(d.midpoint[0] - 4.32))
    assert abs(door.midpoint[0] - 4.32) < 0.5 and abs(door.midpoint[1] - 2.25) < 0.6
    assert door.found_by == "bridge"  # the lane through the door cuts the second room off
    # movement mode: the confidence is the measured share of such doorways at a real door
    from treadmap.topology.pipeline import DOOR_CONFIDENCE

    assert door.confidence == DOOR_CONFIDENCE["bridge"]
    assert max(DOOR_CONFIDENCE, key=DOOR_CONFIDENCE.__getitem__) == "wall"


def test_movement_is_byte_identical() -> None:
    from treadmap.export import dumps, to_geojson

    ld = diagram_of(corridor_plan(), people=4, trips=12, seed=3)
    a = dumps(to_geojson(build_topology(ld)))
    b = dumps(to_geojson(build_topology(ld)))
    assert a == b


def test_linked_space_wall_between_visited_cells_is_an_obstacle() -> None:
    # cells (0,0) and (1,0) both linked vertically, but the edge between them is not (Fig. 5)
    ld = LinkageDiagram(
        grid=Grid(0.3),
        ix=np.array([0, 1, 0], np.int32), iy=np.array([0, 0, 0], np.int32),
        dir=np.array([1, 1, 0], np.uint8), votes=np.array([5, 5, 0], np.int64),
        persons=np.array([2, 2, 0], np.int64), linked=np.array([True, True, False]),
    )
    sp = linked_space(ld)
    j, i = sp.to_ji(0.15, 0.15)
    j2, i2 = sp.to_ji(0.45, 0.15)
    assert sp.free[j, i] and sp.free[j2, i2]
    jm, im = sp.to_ji(0.30, 0.15)  # the edge pixel between them
    assert not sp.free[jm, im]


def table_seats(plan: FloorPlan) -> np.ndarray:
    """Pixels ``(row, col)`` of 28 chairs all around the table of :func:`table_room_plan`
    (0.35–0.5 m from its edge, about every 0.3 m), where people sit down."""
    from scipy import ndimage as ndi

    table = ~plan.free
    table[:5] = table[-5:] = False
    table[:, :5] = table[:, -5:] = False
    d = ndi.distance_transform_edt(~table) * plan.resolution
    ring = np.argwhere((d >= 0.35) & (d <= 0.5) & plan.free)
    centre = ring.mean(axis=0)
    ang = np.arctan2(ring[:, 0] - centre[0], ring[:, 1] - centre[1])
    return np.array([ring[np.argmin(np.abs(np.angle(np.exp(1j * (ang - a)))))]
                     for a in np.linspace(-np.pi, np.pi, 28, endpoint=False)])


def test_table_from_low_sighting_heights() -> None:
    plan = table_room_plan()
    seats = table_seats(plan)
    res = analyse_diagram(diagram_of(plan, people=8, trips=200, seed=5, seated_z=True,
                                     goals=seats, dwell_s=(30, 120)))
    assert res.objects, "the table was not found"
    o = min(res.objects, key=lambda o: np.hypot(o.centre[0] - 3.25, o.centre[1] - 2.75))
    assert abs(o.centre[0] - 3.25) < 0.4 and abs(o.centre[1] - 2.75) < 0.4
    assert o.kind == "table"
    assert o.mean_height_m is not None and o.mean_height_m < 1.0


# ----------------------------------------------------------------------------------------------
# Routes


def test_backbone_route_avoids_obstacles() -> None:
    res = analyse_plan(table_room_plan())
    start, goal = (1.0, 2.75), (5.5, 2.75)  # either side of the table
    route = backbone_route(res, start, goal)
    sp = res.space
    for x, y in route.coords[1:-1]:
        j, i = sp.to_ji(x, y)
        assert sp.free[j, i]
    assert route.length_m > 4.5  # cannot go straight through the table
    assert route.length_m < 9.0


def test_shortest_cell_route_follows_links() -> None:
    ld = diagram_of(two_rooms_plan())
    route = shortest_cell_route(ld, (1.0, 2.25), (7.5, 2.25))
    assert route.length_m >= 6.0
    linked = set()
    for ix, iy, d, k in zip(ld.ix, ld.iy, ld.dir, ld.linked, strict=True):
        if k:
            linked.add(((int(ix), int(iy)), (int(ix) + (d == 0), int(iy) + (d == 1))))
    cells = [ld.grid.cell_of(x, y) for x, y in route.coords]
    for a, b in zip(cells[:-1], cells[1:], strict=True):
        assert (a, b) in linked or (b, a) in linked


def test_routes_on_cells_turned_against_the_frame_take_and_give_frame_points() -> None:
    """The two rooms' walks turned by 30° about the origin, the cells turned with them
    (``linkage.angle_deg``): both routes start and end at the points asked for, in the
    positioning frame, run through free space there (the turned rooms) and are as long as on
    the straight rooms."""
    from treadmap.model import Grid
    from treadmap.topology import analyse_diagram

    table = walk_sightings(two_rooms_plan(), people=8, trips=80, seed=1)
    t = np.radians(30.0)
    x, y = table.column("x").to_numpy(), table.column("y").to_numpy()
    turned = table.set_column(table.schema.get_field_index("x"), "x",
                              pa.array(np.cos(t) * x - np.sin(t) * y))
    turned = turned.set_column(turned.schema.get_field_index("y"), "y",
                               pa.array(np.sin(t) * x + np.cos(t) * y))

    def frame(p: tuple[float, float]) -> tuple[float, float]:
        return (float(np.cos(t) * p[0] - np.sin(t) * p[1]),
                float(np.sin(t) * p[0] + np.cos(t) * p[1]))

    straight = votes_of_table(table, grid=Grid(0.3), lt=5.0, ll=0.4, keep=0.6)
    askew = votes_of_table(turned, grid=Grid(0.3, 0.0, 0.0, 30.0), lt=5.0, ll=0.4, keep=0.6)
    start, goal = (1.0, 2.25), (7.5, 2.25)
    a, b = shortest_cell_route(straight, start, goal), shortest_cell_route(
        askew, frame(start), frame(goal))
    assert abs(a.length_m - b.length_m) < 0.05
    ra, rb = analyse_diagram(straight), analyse_diagram(askew)
    c, d = backbone_route(ra, start, goal), backbone_route(rb, frame(start), frame(goal))
    assert d.coords[0] == frame(start) and d.coords[-1] == frame(goal)
    assert abs(c.length_m - d.length_m) < 0.05
    rooms = two_rooms_plan()
    for u, v in d.coords[1:-1]:  # back on the straight plan, every point is on its floor
        bx, by = np.cos(t) * u + np.sin(t) * v, -np.sin(t) * u + np.cos(t) * v
        assert rooms.free[rooms.free.shape[0] - 1 - int(by / RES), int(bx / RES)], (bx, by)


def test_merge_wide_openings_merges_only_wider_than_a_door() -> None:
    from treadmap.topology.movement import merge_wide_openings

    rooms = np.zeros((40, 60), dtype=np.int32)
    rooms[5:35, 5:30] = 1
    rooms[5:35, 30:55] = 2  # touches region 1 along 30 px = 3 m at 0.1 m
    rooms[36:39, 5:55] = 3  # separated from both by a row of obstacle
    rooms[35, 10:15] = 3  # a 0.5 m doorway from region 1 to region 3
    assert merge_wide_openings(rooms, 0.1, max_door_m=1.5) == [(1, 2)]
    assert merge_wide_openings(rooms, 0.1, max_door_m=3.5) == []
    # a wall known between two regions (a walled doorway joins them) keeps them apart
    assert merge_wide_openings(rooms, 0.1, max_door_m=1.5, apart={(1, 2)}) == []
    assert merge_wide_openings(rooms, 0.1, max_door_m=1.5, apart={(1, 3)}) == [(1, 2)]


def test_merge_overlapping_rooms_joins_lanes_of_one_room_but_not_rooms_or_hubs() -> None:
    from treadmap.topology.movement import merge_overlapping_rooms

    # at 0.2 m: region 1 a room's lanes along two walls (6 m x 6 m box), 2 and 3 lanes forking
    # off them across the room, 4 a room beside it whose box touches 1's along a wall, 5 a
    # lane in a large hall's box (region 6: 10 m x 10 m)
    rooms = np.zeros((80, 120), dtype=np.int32)
    rooms[5:7, 5:35] = 1
    rooms[5:35, 5:7] = 1
    rooms[20:22, 10:30] = 2
    rooms[10:20, 28:30] = 2
    rooms[12:18, 15:17] = 3
    rooms[5:35, 35:37] = 4
    rooms[5:7, 37:65] = 4
    rooms[30:80, 70:72] = 6
    rooms[30:32, 70:120] = 6
    rooms[40:42, 75:100] = 5
    doors = [(1, 2), (1, 3), (1, 4), (6, 5), (4, 6)]
    # the forked lanes go into the room (the lowest label); the room beside it and the hall
    # with a lane in its box (larger than a room) stay apart
    assert merge_overlapping_rooms(rooms, doors, 0.2) == [(1, 2), (1, 3)]
    assert merge_overlapping_rooms(rooms, doors, 0.2, max_box_m2=120.0) == [
        (1, 2), (1, 3), (5, 6)]
    # a share the crossing lane's box does not reach
    assert merge_overlapping_rooms(rooms, [(1, 3)], 0.2, min_share=1.0) == []
    # a way through (doorways on two sides, to the room beside, whose box only touches 1's) is
    # no lane off the room's lanes
    assert merge_overlapping_rooms(rooms, [(1, 3), (3, 4)], 0.2) == []
    # but a lane forking again further in, its branch inside the room's box, is one
    forked = rooms.copy()
    forked[25:30, 20:22] = 10
    assert merge_overlapping_rooms(forked, [(1, 3), (3, 10)], 0.2) == [(1, 3)]
    # a corridor's piece below the room, 1.2 m wide, that the room's lanes reach 0.4 m into
    # through its door: most of the piece's box, but no deeper than a door
    piece = rooms.copy()
    piece[33:39, 8:35] = 9
    assert merge_overlapping_rooms(piece, [(1, 9)], 0.2) == []
    assert merge_overlapping_rooms(piece, [(1, 9)], 0.2, min_depth=0.3) == [(1, 9)]
    # a hub: the room's lanes with three doorways to other regions keep their pieces apart
    hub = [*doors, (1, 7), (1, 8)]
    assert merge_overlapping_rooms(rooms, hub, 0.2) == []
    assert merge_overlapping_rooms(rooms, hub, 0.2, max_doors=3) == [(1, 2), (1, 3)]


def test_movement_space_keeps_every_seen_and_linked_cell() -> None:
    from treadmap.topology import free_space_estimate, movement_space

    plan = two_rooms_plan()
    ld = diagram_of(plan)
    loose = movement_space(ld)
    strict = free_space_estimate(ld)
    assert loose.free.shape == strict.free.shape
    # on this walk, single sightings and weak links only add free space
    assert int(loose.free.sum()) >= int(strict.free.sum())


def test_table_is_where_people_sit_not_where_most_lanes_are() -> None:
    # a 1 m × 0.6 m obstacle in a 4 m × 3 m room; every free pixel has one standing sighting
    # (1.2 m) except two seats beside it where people sat for an hour (0.85 m, 3600 each)
    free = np.ones((30, 40), dtype=bool)
    free[12:18, 15:25] = False
    z = np.full(free.shape, 1.2)
    dwell = np.ones(free.shape)
    for j, i in ((11, 20), (18, 20)):
        z[j, i] = 0.85
        dwell[j, i] = 3600.0
    rooms = free.astype(np.int32)
    space = Space(free=free, res=0.1, dwell=dwell, z=z)
    [table] = find_objects(space, rooms, min_area_m2=0.1)
    assert table.kind == "table" and table.mean_height_m is not None
    assert table.mean_height_m < 0.9
    # the same lanes with nobody seated: an obstacle people walk around
    [thing] = find_objects(replace(space, z=np.full(free.shape, 1.2), dwell=np.ones(free.shape)),
                           rooms, min_area_m2=0.1)
    assert thing.kind == "obstacle"


def test_gaps_between_lanes_are_no_objects() -> None:
    # a walked 8 m × 5 m room: a table's hole (a 1.6 m × 0.8 m top and the 0.25 m people keep
    # from it), a 5 m × 0.4 m sliver between two parallel lanes and a right triangle of floor
    # (3 m × 1.4 m) where lanes cross at a corner — all larger than the smallest table's
    # hole; only the table is an object
    from treadmap.topology.pipeline import (
        MIN_OBJECT_AREA_M2,
        MIN_OBJECT_FILL,
        MIN_OBJECT_WIDTH_M,
    )

    free = np.ones((50, 80), dtype=bool)
    free[8:21, 8:29] = False  # 2.1 m x 1.3 m
    free[30:34, 10:60] = False  # 5.0 m x 0.4 m
    jj, ii = np.mgrid[0:14, 0:30]
    free[8:22, 45:75] &= ~(ii * 14 >= jj * 30)  # half of a 3.0 m x 1.4 m box
    space = Space(free=free, res=0.1, dwell=np.ones(free.shape))
    rooms = free.astype(np.int32)
    assert len(find_objects(space, rooms, min_area_m2=0.5)) == 3
    found = find_objects(space, rooms, min_area_m2=MIN_OBJECT_AREA_M2,
                         min_width_m=MIN_OBJECT_WIDTH_M, min_fill=MIN_OBJECT_FILL)
    assert [tuple(round(v, 1) for v in o.size_m) for o in found] == [(2.1, 1.3)]


def test_doorway_carries_the_traffic_through_it() -> None:
    # three people walk between both rooms; five more stay in the left room (same frame)
    plan = two_rooms_plan()
    left = plan.free.copy()
    left[:, 85:] = False
    both = walk_sightings(plan, people=3, trips=80, seed=4)
    stay = walk_sightings(FloorPlan(free=left, resolution=RES, name="left"), people=5,
                          trips=80, seed=5)
    stay = stay.set_column(0, "person", pa.array(
        [f"q{p.as_py()}" for p in stay.column("person")]))
    table = pa.concat_tables([both, stay])
    ld = votes_of_table(table, grid=Grid(0.3), lt=5.0, ll=0.4, keep=0.6)
    door = min(build_topology(ld).doorways, key=lambda d: abs(d.midpoint[0] - 4.32))
    # passes through the door: consecutive sightings of one person on both sides of the wall
    x = both.column("x").to_numpy()
    who = both.column("person").to_numpy(zero_copy_only=False)
    wall = 4.32
    passes = int((((x[:-1] < wall) != (x[1:] < wall)) & (who[:-1] == who[1:])).sum())
    assert 0 < door.flow <= passes  # only passes: nobody who stayed left adds to it
    assert door.flow >= passes / 3  # one lane through a 0.9 m door carries most of them


def _lanes_off_a_corridor(*, door_lane_px: int = 2,
                          speck: tuple[int, int] | None = None) -> Space:
    """Walking lanes (2 px at 0.15 m) of three rooms, each a net of loops 3.6 m across, hanging
    by a spur (*door_lane_px* wide) off one straight corridor lane between the outer two — a
    single-lane corridor. *speck*: one pixel of the space never linked (a positioning blip)."""
    free = np.zeros((50, 170), dtype=bool)
    free[8:10, 27:149] = True  # the corridor lane, ending 0.75 m past the outer spurs
    for c in (20, 75, 130):
        w0 = c + 13 - (door_lane_px + 1) // 2
        free[9:22, w0:w0 + door_lane_px] = True  # the lane through the door
        for k in range(0, 25, 6):
            free[22 + k:24 + k, c:c + 26] = True  # the room's lanes: a grid
        for k in range(0, 27, 6):
            free[22:46, c + k:c + k + 2] = True
    if speck is not None:
        free[speck] = False
    return Space(free=free, res=0.15, dwell=free.astype(np.float64))


def test_single_lane_corridor_is_one_region_with_the_rooms_off_it() -> None:
    from treadmap.topology.pipeline import analyse

    res = analyse(_lanes_off_a_corridor(), mode="movement")
    topo = res.topology
    kinds = sorted(r.kind for r in topo.regions)
    assert kinds == ["corridor", "room", "room", "room"], [(r.id, r.area_m2) for r in topo.regions]
    corridor = next(r for r in topo.regions if r.kind == "corridor")
    assert len(topo.doorways) == 3
    # one door per room, on its spur between the corridor lane and the room's lanes
    for door, x in zip(sorted(topo.doorways, key=lambda d: d.midpoint[0]), (4.95, 13.2, 21.45),
                       strict=True):
        assert corridor.id in door.connects
        assert abs(door.midpoint[0] - x) < 0.3 and 1.4 < door.midpoint[1] < 3.4


def test_a_speck_in_the_lane_through_a_door_leaves_the_room_apart() -> None:
    from treadmap.topology.pipeline import analyse

    # one never-linked cell anywhere in a 0.9 m door lane: the doorway line must still part
    # the room from the corridor, not end on the speck with the way going round it
    for j in range(12, 20):
        for i in range(86, 90):
            topo = analyse(_lanes_off_a_corridor(door_lane_px=6, speck=(j, i)),
                           mode="movement").topology
            kinds = sorted(r.kind for r in topo.regions)
            assert kinds == ["corridor", "room", "room", "room"], (j, i, kinds)
            assert len(topo.doorways) == 3, (j, i)


def test_a_door_lane_widened_by_positioning_noise_still_parts_the_room() -> None:
    from treadmap.topology.pipeline import analyse

    # lanes 1.5 m wide through each door: their doorway lines (1.65 m) are wider than a door
    # (1.5 m), so from a precise sensor these are no doors; sighted with 0.1 m error per axis,
    # lanes through a door are that much wider on each side, and the rooms are cut off
    space = _lanes_off_a_corridor(door_lane_px=10)
    assert len(analyse(space, mode="movement").topology.regions) == 1
    topo = analyse(replace(space, noise=0.1), mode="movement").topology
    assert sorted(r.kind for r in topo.regions) == ["corridor", "room", "room", "room"]
    assert len(topo.doorways) == 3 and all(d.width_m <= 1.5 + 2 * 0.1 for d in topo.doorways)


def test_a_lane_narrower_than_the_noise_spreads_it_is_no_door() -> None:
    from treadmap.topology.pipeline import analyse

    # three rooms walked as grids of lanes 1.05 m apart (too far apart to close into floor at
    # this noise: no wall is seen), each off the corridor lane by a lane two pixels wide (its
    # line 0.45 m)
    free = np.zeros((56, 170), dtype=bool)
    free[8:10, 27:149] = True
    for c in (20, 75, 130):
        free[9:22, c + 12:c + 14] = True
        for k in range(0, 29, 7):
            free[22 + k:24 + k, c:c + 30] = True
            free[22:52, c + k:c + k + 2] = True
    space = Space(free=free, res=0.15, dwell=free.astype(np.float64))
    # at 0.1 m error per axis (lanes spread ±0.2 m) they are doors
    seen = analyse(replace(space, noise=0.1), mode="movement").topology
    assert sorted(r.kind for r in seen.regions) == ["corridor", "room", "room", "room"]
    assert [round(d.width_m, 2) for d in seen.doorways] == [0.45] * 3
    # at 0.12 m a lane that thin is thinner than the error alone makes one (0.48 m): nobody
    # walked a door there, it is a thread of stray links
    assert analyse(replace(space, noise=0.12), mode="movement").topology.doorways == []


# Linked space round a doorway line of office_c (simulated week, seed 1): the lane passes a
# wall of blips; the line q1 (8, 9) – p (7, 10) – q2 (5, 10) runs bent along the lane.
_BENT_LINE_PATCH = """\
.....................
.........###.#####...
.....................
.......#####.........
.....................
#######..###..#######
########.....########
#########...#########
##########.##########
##########..#########
##########...########
#########.....#######
########.............
#######......#..#####
######.......#.######"""


def test_a_bent_line_that_parts_space_is_a_cut() -> None:
    from treadmap.topology.critical import CriticalPoint
    from treadmap.topology.regions import cut_regions

    free = np.array([[ch == "." for ch in row] for row in _BENT_LINE_PATCH.splitlines()])
    line = CriticalPoint(p=(7, 10), q1=(8, 9), q2=(5, 10), clearance=0.14, width=0.47,
                         prominence=0.0, edge=(-1, -1, -1))
    labels, cuts = cut_regions(Space(free=free, res=0.15), [line])
    # no piece lies along the line's normal within reach, yet it parts two: they are its sides
    assert len(cuts) == 1 and labels.max() == 2
    assert {cuts[0].a, cuts[0].b} == {int(labels[2, 10]), int(labels[12, 10])}
    assert labels[2, 10] != labels[12, 10]


def _small_building_with_a_busy_room() -> Space:
    """A corridor walked on both sides (two lanes 0.6 m apart, 14 m) with a room at each end:
    A, a net of lanes 6 m × 5.7 m, holds most of the building's lanes; B is 4.2 m × 3.9 m."""
    free = np.zeros((70, 140), dtype=bool)
    free[4:6, 22:114] = True  # the corridor's two lanes, joined at both ends
    free[8:10, 22:114] = True
    free[4:10, 22:24] = True
    free[4:10, 112:114] = True
    for c0, n, door in ((4, 7, 22), (100, 5, 112)):  # room A, room B
        free[9:22, door:door + 2] = True  # the lane through its door
        for k in range(0, 6 * n - 5, 6):
            free[22 + k:24 + k, c0:c0 + 6 * n - 2] = True
        for k in range(0, 6 * n - 1, 6):
            free[22:22 + 6 * n - 4, c0 + k:c0 + k + 2] = True
    return Space(free=free, res=0.15, dwell=free.astype(np.float64))


def test_the_busiest_room_of_a_small_building_is_no_corridor() -> None:
    from treadmap.topology.pipeline import analyse

    # A holds more than half the lanes, so the bridge tree centres on it, not the corridor;
    # every other room is beyond the corridor: A is a room with its door to the corridor
    topo = analyse(_small_building_with_a_busy_room(), mode="movement").topology
    kinds = sorted(r.kind for r in topo.regions)
    assert kinds == ["corridor", "room", "room"], [(r.id, r.area_m2) for r in topo.regions]
    corridor = next(r for r in topo.regions if r.kind == "corridor")
    doors = sorted(topo.doorways, key=lambda d: d.midpoint[0])
    assert len(doors) == 2 and all(corridor.id in d.connects for d in doors)
    for door, x in zip(doors, (3.45, 16.95), strict=True):
        assert abs(door.midpoint[0] - x) < 0.3 and 1.4 < door.midpoint[1] < 3.4, door.midpoint


def test_the_busiest_room_is_no_corridor_with_a_room_straight_off_it() -> None:
    from treadmap.topology.pipeline import analyse

    # as above, and a room C opens straight off A (a 2.4 m lane from A's far side to a net of
    # lanes 3.6 m across): two subtrees of A hold rooms, so the rule for "every room beyond
    # one corridor" did not hold and A merged with the corridor. A is walked like a room
    # (compact, dense) and one lane leading on to rooms leaves it: A's door is on that lane
    space = _small_building_with_a_busy_room()
    free = np.zeros((110, 140), dtype=bool)
    free[:70] = space.free
    free[59:75, 22:24] = True
    for k in range(0, 20, 6):
        free[75 + k:77 + k, 10:36] = True
    for k in range(0, 26, 6):
        free[75:95, 10 + k:12 + k] = True
    topo = analyse(Space(free=free, res=0.15, dwell=free.astype(np.float64)),
                   mode="movement").topology
    kinds = sorted(r.kind for r in topo.regions)
    assert kinds == ["corridor", "room", "room", "room"], [(r.id, r.area_m2) for r in topo.regions]
    doors = sorted(d.midpoint for d in topo.doorways)
    assert len(doors) == 3, doors
    for (x, y), want in zip(doors, ((3.45, 2.3), (3.45, 9.8), (16.95, 2.3)), strict=True):
        assert abs(x - want[0]) < 0.3, doors  # A-corridor, A-C, B
        if want[1] > 5.0:
            # A-C lies on the lane between A's net (to y = 8.8 m) and C's (from 11.25 m): the
            # bridge puts it 1 m from A, the straight edge of C's walked floor at C's end
            assert 8.8 < y < 11.3, doors
        else:
            # on the lane between the corridor's walked floor (to y = 1.5 m) and the room's
            # net (from 3.3 m); a wall crossing at either straight edge may hold it
            assert 1.5 < y < 3.3, doors


def test_a_room_seen_only_where_people_sit_is_a_region_of_its_own() -> None:
    from treadmap.topology.pipeline import analyse

    # a corridor lane and, 2 m behind its wall, three desks people sit at (entered briskly,
    # so no lane is linked into the room); a speck 0.45 m off the lane is no room
    free = np.zeros((50, 140), dtype=bool)
    free[8:10, 10:130] = True
    dwell = free * 5.0
    for j, i in ((22, 60), (22, 66), (26, 63), (12, 100)):
        free[j, i] = True
        dwell[j, i] = 3000.0
    topo = analyse(Space(free=free, res=0.15, dwell=dwell), mode="movement").topology
    assert sorted(r.kind for r in topo.regions) == ["corridor", "room"]
    room = next(r for r in topo.regions if r.kind == "room")
    # its way in was never seen: no doorway, and the region says it has no walked lane
    assert room.stats["walked_share"] == 0.0 and not topo.doorways
    assert room.polygon.geom_type == "Polygon" and room.polygon.contains(Point(9.5, 3.5))
    assert 1.0 < room.area_m2 < 2.5  # the desks, half a metre round each
    corridor = next(r for r in topo.regions if r.kind == "corridor")
    assert corridor.stats["walked_share"] == 1.0


def _rooms_with_a_looped_door() -> Space:
    """Two rooms walked as grids of lanes 0.6 m apart (2 px at 0.15 m), 1.2 m of unwalked
    floor and wall between them, joined by two parallel lanes through one 1 m door: the lanes
    close a loop through the door, so no bridge and no pair of openings cuts them apart."""
    free = np.zeros((44, 86), dtype=bool)
    for c0, c1 in ((4, 38), (46, 80)):
        for k in range(4, 40, 4):
            free[k:k + 2, c0:c1] = True
        for k in range(c0, c1, 4):
            free[4:38, k:k + 2] = True
    free[18:20, 36:48] = True
    free[22:24, 36:48] = True
    return Space(free=free, res=0.15, dwell=free.astype(np.float64))


def test_rooms_joined_by_a_looped_door_are_split_where_the_walked_floor_narrows() -> None:
    from treadmap.topology.movement import bridge_doors, triple_doors
    from treadmap.topology.pipeline import analyse

    space = _rooms_with_a_looped_door()
    skel = skeleton_of(space)
    g = skeleton_graph(skel, space.res)
    # the lane structure shows no door here (the case the walked floor is for)
    assert [c.p for c in bridge_doors(g, skel, space, max_width=1.5)
            if 36 <= c.p[1] <= 48] == []
    assert [c.p for c in triple_doors(g, skel, space, max_width=1.5)
            if 36 <= c.p[1] <= 48] == []
    topo = analyse(space, mode="movement").topology
    assert len(topo.regions) == 2, [(r.id, r.area_m2) for r in topo.regions]
    assert len(topo.doorways) == 1
    door = topo.doorways[0]
    assert set(door.connects) == {r.id for r in topo.regions}
    # the door: between the rooms (x 5.7–7.2 m), at the lanes' height (y 2.7–3.6 m)
    x, y = door.midpoint
    assert 5.6 < x < 7.3 and 2.6 < y < 3.7, door.midpoint


def test_a_walked_narrowing_narrower_than_the_noise_spreads_a_lane_is_no_door() -> None:
    from treadmap.topology.pipeline import analyse

    # the two rooms joined by two one-pixel lanes with a pixel between: walked floor 0.45 m
    # wide through the door, its line 0.6 m
    space = _rooms_with_a_looped_door()
    free = space.free.copy()
    free[18:24, 38:46] = False
    free[18, 36:48] = free[20, 36:48] = True
    space = replace(space, free=free, dwell=free.astype(np.float64))
    exact = analyse(space, mode="movement").topology
    assert len(exact.regions) == 2 and [round(d.width_m, 2) for d in exact.doorways] == [0.6]
    # seen with σ = 0.16 m error every lane spreads over ±0.32 m: so narrow a passage of walked
    # floor is the error's ragged edge, not a door people walked through
    noisy = analyse(replace(space, noise=0.16), mode="movement").topology
    assert len(noisy.regions) == 1 and noisy.doorways == []


def _room_with_three_doors(*, seat: bool) -> Space:
    """A corridor lane (19.5 m) with desks across it, and a room walked as a ring of lanes
    round its table (11.1 m × 3 m) entered through three doors 5.4 m apart: no bridge nor
    2-edge cut cuts the room off, three lanes do. *seat*: someone sits at the room's far side."""
    free = np.zeros((60, 140), dtype=bool)
    free[15:17, 5:135] = True
    for c in (10, 30, 50, 90, 110, 125):
        free[1:15, c:c + 2] = True
    for c in (30, 66, 102):
        free[17:26, c:c + 2] = True
    free[26:28, 30:104] = free[44:46, 30:104] = True
    free[26:46, 30:32] = free[26:46, 102:104] = True
    dwell = free.astype(np.float64)
    if seat:
        dwell[45, 60] = 1e4
    return Space(free=free, res=0.15, dwell=dwell)


def test_a_room_with_three_doors_someone_sits_in_is_cut_off_by_its_three_lanes() -> None:
    from treadmap.topology.movement import triple_doors

    space = _room_with_three_doors(seat=True)
    skel = skeleton_of(space)
    g = skeleton_graph(skel, space.res)
    doors = triple_doors(g, skel, space, max_width=1.5)
    # one doorway on each lane between the corridor (rows 15-16) and the room (from row 26)
    assert [c.p[1] for c in doors] == [30, 66, 102], [c.p for c in doors]
    assert all(17 <= c.p[0] <= 25 for c in doors), [c.p for c in doors]
    # the same lanes with nobody sitting there: a loop of lanes, as a corridor's can be
    empty = _room_with_three_doors(seat=False)
    skel = skeleton_of(empty)
    assert triple_doors(skeleton_graph(skel, empty.res), skel, empty, max_width=1.5) == []


def _room_entered_by_two_lanes() -> Space:
    """A corridor lane (19.5 m) and, off it, a room walked in a grid of lanes (7.5 m × 4.5 m)
    entered by two lanes 0.45 m apart through one door: a loop of the lanes, no bridge."""
    free = np.zeros((50, 140), dtype=bool)
    free[5:7, 5:135] = True
    free[7:16, 66:68] = free[7:16, 71:73] = True
    for k in range(16, 46, 5):
        free[k:k + 2, 45:95] = True
    free[16:46, 45:47] = free[16:46, 93:95] = True
    return Space(free=free, res=0.15, dwell=free.astype(np.float64))


def test_a_room_entered_by_lanes_looping_through_its_door_is_cut_off_at_the_door() -> None:
    from treadmap.topology.movement import bridge_doors
    from treadmap.topology.pipeline import analyse

    space = _room_entered_by_two_lanes()
    skel = skeleton_of(space)
    assert bridge_doors(skeleton_graph(skel, space.res), skel, space, max_width=1.5) == []
    topo = analyse(space, mode="movement").topology
    assert len(topo.regions) == 2, [(r.id, r.area_m2) for r in topo.regions]
    assert len(topo.doorways) == 1
    # the door: on the entry lanes (x 9.9–11 m), between the corridor and the room
    x, y = topo.doorways[0].midpoint
    assert 9.8 < x < 11.1 and 1.0 < y < 2.4, topo.doorways[0].midpoint


def _office_lane(seat: bool) -> Space:
    """A corridor lane (16.5 m) and a lane 1.8 m long off it into an office; with *seat*,
    hours of sightings at its end, where someone sits at a desk."""
    free = np.zeros((30, 120), dtype=bool)
    free[5:7, 5:115] = True
    free[7:19, 60:62] = True
    dwell = free.astype(np.float64)
    if seat:
        dwell[17:19, 60:62] = 5000.0
    return Space(free=free, res=0.15, dwell=dwell)


def test_a_small_office_walked_only_to_its_seat_is_a_room_of_its_own() -> None:
    from treadmap.topology.pipeline import analyse

    # a lane this short spans no room (2 m): a stub of the corridor, unless someone sits there
    assert len(analyse(_office_lane(seat=False), mode="movement").topology.regions) == 1
    topo = analyse(_office_lane(seat=True), mode="movement").topology
    assert len(topo.regions) == 2, [(r.id, r.area_m2) for r in topo.regions]
    office = min(topo.regions, key=lambda r: r.area_m2)
    assert office.polygon.bounds[1] > 1.1  # beyond the corridor lane (y ≤ 1.05 m)
    assert len(topo.doorways) == 1 and office.id in topo.doorways[0].connects




def test_the_doorway_of_a_room_off_the_corridor_someone_sits_in_is_marked_seated() -> None:
    from treadmap.topology.movement import bridge_doors
    from treadmap.topology.pipeline import _kept_rooms
    from treadmap.topology.regions import Cut

    # three rooms off one corridor lane, each a grid of lanes; someone sits in the middle one
    space = _lanes_off_a_corridor()
    assert space.dwell is not None
    space.dwell[40:42, 88:90] = 5000.0
    skel = skeleton_of(space)
    g = skeleton_graph(skel, space.res)
    plain = bridge_doors(g, skel, space, max_width=1.5)
    marked = bridge_doors(g, skel, space, max_width=1.5, seat_marks=100.0)
    # the same three doorways, where they were: only the seated room's is marked
    assert [c.p for c in marked] == [c.p for c in plain] and len(plain) == 3
    assert [c.seated for c in plain] == [False, False, False]
    assert [c.seated for c in marked] == [False, True, False]
    # a seated doorway keeps its room however small (the region decisions' keep set)
    cut = Cut(point=marked[1], a=1, b=2, door=True)
    size = np.array([0, 500, 12])
    assert _kept_rooms([cut], np.arange(3), size, lambda q: float(size[q]), min_px=10) \
        == frozenset({2})
    cut.point = plain[1]
    assert _kept_rooms([cut], np.arange(3), size, lambda q: float(size[q]), min_px=10) \
        == frozenset()

def _draw_lane(free: np.ndarray, start: tuple[int, int], end: tuple[int, int], *,
               beside: int = -1, spur_at: int | None = None) -> None:
    """Draw a straight lane 2 px wide (the second pixel *beside* it in x) from *start* to
    *end* (``(j, i)`` pixels) into *free*; with *spur_at*, a short spur off it that many
    pixels down the lane: a person stepping aside, so the lane leaves its junction as a lane
    of its own (a bridge subtree), as on real sightings."""
    from skimage.draw import line

    rr, cc = line(*start, *end)
    free[rr, cc] = True
    free[rr, cc + beside] = True
    if spur_at is not None:
        free[rr[spur_at]:rr[spur_at] + 2, cc[spur_at] + 1:cc[spur_at] + 5] = True


def _desk_lanes_fanning_out() -> Space:
    """A corridor lane with one room off it: a lane through the door to a junction 1.7 m inside,
    from where three straight lanes (2 px at 0.15 m) fan out 4 m to three desks — how people
    walk into an office with three desks."""
    free = np.zeros((60, 160), dtype=bool)
    free[8:10, 10:150] = True  # the corridor lane
    free[9:21, 80:82] = True  # through the door to the junction
    for desk in ((46, 52), (50, 81), (46, 110)):
        _draw_lane(free, (20, 81), desk, spur_at=8)  # the person steps aside 1.2 m down
    return Space(free=free, res=0.15, dwell=free.astype(np.float64))


def _door_of_the_one_room(space: Space) -> tuple[float, float]:
    """Movement-mode topology of *space*: a corridor and one room off it, with one doorway,
    whose midpoint is returned."""
    from treadmap.topology.pipeline import analyse

    topo = analyse(space, mode="movement").topology
    assert len(topo.regions) == 2, [(r.id, r.area_m2) for r in topo.regions]
    assert len(topo.doorways) == 1
    return topo.doorways[0].midpoint


def test_lanes_fanning_out_to_desks_are_one_room() -> None:
    # the door is on the lane between the corridor and the junction (x 12.0–12.3 m)
    x, y = _door_of_the_one_room(_desk_lanes_fanning_out())
    assert 11.8 < x < 12.5 and 1.4 < y < 3.2, (x, y)


def _room_behind_a_dead_spot() -> Space:
    """A corridor lane with one room off it whose doorway lies in a dead spot: nobody is seen
    for 0.6 m of the lane through it (the links still cross), and beyond it three lanes fan
    out 3 m from a junction to three desks. The room is a piece of seen space of its own."""
    free = np.zeros((60, 160), dtype=bool)
    free[8:10, 10:150] = True  # the corridor lane
    free[9:21, 80:82] = True  # through the door to the junction
    for desk in ((40, 60), (44, 81), (40, 102)):
        _draw_lane(free, (20, 81), desk, spur_at=8)
    links = free.copy()
    free[11:15, 80:82] = False  # the dead spot in the doorway
    return Space(free=free, res=0.15, dwell=free.astype(np.float64), links=links)



def test_a_dead_spot_doorway_lies_in_the_middle_of_the_traffic_through_it() -> None:
    from treadmap.topology.movement import gap_doors

    # a corridor (label 1) and a room (2) with a dead spot 0.9 m deep in the door between them
    # (columns 50-56, 1.05 m): only links cross it. People pass all through the door, most
    # of them along its left jamb
    free = np.zeros((34, 110), dtype=bool)
    free[2:10, 10:100] = True
    free[16:30, 40:70] = True
    links = free.copy()
    links[10:16, 50:57] = True
    flow = np.where(links, 3.0, 0.0)
    flow[10:16, 50] = 5.0
    rooms = np.zeros(free.shape, dtype=np.int32)
    rooms[2:10, 10:100] = 1
    rooms[16:30, 40:70] = 2
    space = Space(free=free, res=0.15, links=links, flow=flow)
    (a, b, cp), = gap_doors(space, rooms)
    assert (a, b) == (1, 2) and cp.source == "gap"
    # the middle of the door, not its busiest jamb (column 50)
    assert 52 <= cp.p[1] <= 54 and 10 <= cp.p[0] < 16, cp.p

def test_a_room_behind_a_dead_spot_is_one_room() -> None:
    # inside its own piece the bridge tree is rooted in the room, so its desk lanes hung off
    # the root like rooms off a corridor: the room came out in two regions
    x, y = _door_of_the_one_room(_room_behind_a_dead_spot())
    assert 11.8 < x < 12.5 and 1.5 < y < 2.4, (x, y)  # the doorway is the dead spot


def _room_of_two_desk_groups() -> Space:
    """A corridor lane with one room off it: a lane through the door to a junction 1.7 m inside,
    from where two lanes run 3 m to a group of two desks each (a Y of desk lanes 3 m apart) —
    an office with its desks in two groups."""
    free = np.zeros((80, 300), dtype=bool)
    free[8:10, 10:290] = True  # the corridor lane, 42 m: more lanes than the room's
    free[9:21, 84:86] = True  # through the door to the junction
    for side in (-1, 1):
        group = (34, 85 + 16 * side)
        _draw_lane(free, (20, 85), group, spur_at=7)  # stepping aside a metre down the lane
        for desk in (-10, 10):
            _draw_lane(free, group, (56, group[1] + desk), spur_at=7)
    return Space(free=free, res=0.15, dwell=free.astype(np.float64))


def test_desk_groups_off_a_short_lobby_of_lanes_are_one_room() -> None:
    # each group's lanes span a room, but the lanes joining them to the door are 1.7 m long:
    # too short for a corridor with two doors along it, so the room's door is where they enter
    x, y = _door_of_the_one_room(_room_of_two_desk_groups())
    assert 12.4 < x < 12.9 and 1.4 < y < 3.2, (x, y)


def _lane_splitting_in_two(half_angle_deg: float) -> Space:
    """A corridor lane; a lane 4.5 m up from it to a junction; from there two lanes 4 m long,
    *half_angle_deg* either side of straight on, each ending across a desk row (a 3 m cross
    lane, so neither is a single lane)."""
    free = np.zeros((110, 300), dtype=bool)
    free[8:10, 10:290] = True  # the corridor lane, 42 m: the root of the bridge tree
    free[9:40, 150:152] = True  # 4.5 m up to the junction at row 39
    for side in (-1, 1):
        a = np.radians(half_angle_deg) * side
        j1, i1 = round(39 + 27 * np.cos(a)), round(151 + 27 * np.sin(a))
        _draw_lane(free, (39, 151), (j1, i1), beside=1)
        # the desk row, across the lane at its end
        _draw_lane(free, (j1 - round(10 * np.sin(a)), i1 + round(10 * np.cos(a))),
                   (j1 + round(10 * np.sin(a)), i1 - round(10 * np.cos(a))), beside=1)
    return Space(free=free, res=0.15, dwell=free.astype(np.float64))


def test_lanes_forking_ahead_are_one_room_and_lanes_branching_aside_are_not() -> None:
    from treadmap.topology.pipeline import analyse

    # a Y (each branch 30° off the way in): people parting for two desk rows in one room
    _door_of_the_one_room(_lane_splitting_in_two(30.0))
    # a T (90°): a way along two rooms, one off each side, stays three regions
    tee = analyse(_lane_splitting_in_two(90.0), mode="movement").topology
    assert len(tee.regions) == 3, [(r.id, r.area_m2) for r in tee.regions]
    assert len(tee.doorways) == 2


def test_only_obstacles_smaller_than_a_room_inside_free_space_are_objects() -> None:
    from treadmap.topology.walked import _objects

    free = np.zeros((60, 100), dtype=bool)
    free[5:55, 5:95] = True
    free[20:27, 20:34] = False  # a table 2.1 m × 1 m (0.15 m pixels)
    free[5:45, 60:62] = False  # a wall stub from the outer wall: not enclosed
    free[30:34, 70:90] = False  # an enclosed partition 3 m long: no object either (≥ 3 m)
    obj = _objects(free, 0.15, max_extent=3.0)
    assert obj[20:27, 20:34].all()
    assert not obj[5:45, 60:62].any()
    assert not obj[30:34, 70:90].any()
    assert not obj[0].any() and obj.sum() == 7 * 14



def test_a_sliver_between_a_wall_crossing_and_a_line_inside_the_room_joins_the_room() -> None:
    from treadmap.topology.critical import CriticalPoint
    from treadmap.topology.regions import Cut, decide

    # a corridor (1), a room (3), and between them a sliver 0.45 m deep (2): the lane crosses
    # the wall at column 40 (a walled line, 1.05 m) and narrows 0.45 m inside at column 44
    # (0.6 m)
    free = np.zeros((30, 80), dtype=bool)
    free[2:28, 2:40] = free[10:17, 40:44] = free[2:28, 44:78] = True
    labels = np.zeros(free.shape, dtype=np.int32)
    labels[2:28, 2:40], labels[10:17, 40:44], labels[2:28, 44:78] = 1, 2, 3
    space = Space(free=free, res=0.15)

    def cut(i: int, a: int, b: int, *, width: float, walled: bool) -> Cut:
        cp = CriticalPoint(p=(13, i), q1=(9, i), q2=(17, i), clearance=width / 2,
                           width=width, prominence=0.0, edge=(-1, -1, -1), walled=walled)
        return Cut(point=cp, a=a, b=b)

    part = decide(space, skeleton_of(space), labels,
                  [cut(40, 1, 2, width=1.05, walled=True), cut(44, 2, 3, width=0.6, walled=False)],
                  door_ratio=1e-9, min_room_area=1.0)
    # the wall's line is the doorway; the sliver is the room's, though its cut there is narrower
    assert [part.cuts[k].point.p for k in part.doors] == [(13, 40)]
    assert part.room_of[2] == part.room_of[3] != part.room_of[1]

def test_two_regions_reaching_one_opening_from_one_side_are_one_space() -> None:
    from treadmap.topology.critical import CriticalPoint
    from treadmap.topology.pipeline import _one_space_per_opening
    from treadmap.topology.regions import Cut, Partition

    # region 1 (a room) reached through one opening by two lanes seen apart: regions 2 and 3
    rooms = np.zeros((20, 30), dtype=np.int32)
    rooms[:, :10] = 1
    rooms[:10, 12:] = 2
    rooms[11:, 12:] = 3

    def door(j: int) -> Cut:
        cp = CriticalPoint(p=(j, 11), q1=(j - 3, 11), q2=(j + 3, 11), clearance=0.45,
                           width=0.9, prominence=0.0, edge=(-1, -1, -1))
        return Cut(point=cp, a=1, b=2 if j < 10 else 3, door=True)

    part = Partition(candidates=rooms, rooms=rooms.copy(), cuts=[door(9), door(11)],
                     doors=[0, 1], room_of=np.arange(4, dtype=np.int32))
    _one_space_per_opening(part, 0.15, {1: 3.0, 2: 3.0, 3: 3.0})  # 0.3 m apart: one opening
    assert sorted(np.unique(part.rooms).tolist()) == [0, 1, 2]
    # both doorways now join the same two regions (one of them is dropped later, by
    # _one_door_per_opening)
    assert {(int(part.room_of[c.a]), int(part.room_of[c.b])) for c in part.cuts} == {(1, 2)}
    apart = Partition(candidates=rooms, rooms=rooms.copy(), cuts=[door(2), door(17)],
                      doors=[0, 1], room_of=np.arange(4, dtype=np.int32))
    _one_space_per_opening(apart, 0.15, {1: 3.0, 2: 3.0, 3: 3.0})  # 2.25 m apart: two doors
    assert sorted(np.unique(apart.rooms).tolist()) == [0, 1, 2, 3]
    assert len(apart.doors) == 2


def test_mask_polygon_is_exact_and_one_polygon_per_piece() -> None:
    from scipy import ndimage as ndi

    from treadmap.topology.regions import mask_polygon
    from treadmap.topology.space import FOUR

    rng = np.random.default_rng(7)
    space = Space(free=np.ones((40, 50), dtype=bool), res=0.15, x0=-3.2, y0=1.7)
    for trial in range(30):
        # blobs of random shape: runs of adjacent rows meet in T-junctions everywhere
        mask = ndi.binary_opening(rng.random((40, 50)) < 0.55 + 0.01 * trial)
        geom = mask_polygon(mask, space)
        assert geom.is_valid, trial
        assert abs(geom.area - mask.sum() * 0.15 ** 2) < 1e-9, trial
        parts = len(getattr(geom, "geoms", [geom]))
        # pieces touching at a corner only are apart in 4-connectivity and in the polygon
        assert parts == ndi.label(mask, structure=FOUR)[1], trial


def test_closing_by_distance_transforms_is_the_disc_closing() -> None:
    # closed_over switches to two distance transforms for large discs: the same pixels as the
    # morphological closing by the disc, on masks of every density, at both sides of the switch
    from scipy import ndimage as ndi

    from treadmap.topology.space import EDT_CLOSING_RADIUS, closed_over

    rng = np.random.default_rng(11)
    for _ in range(60):
        shape = (int(rng.integers(5, 90)), int(rng.integers(5, 90)))
        r = int(rng.integers(EDT_CLOSING_RADIUS - 2, EDT_CLOSING_RADIUS + 6))
        mask = rng.random(shape) < rng.uniform(0.02, 0.5)
        yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
        disc = ndi.binary_closing(np.pad(mask, r + 1), structure=xx * xx + yy * yy <= r * r)
        expected = disc[r + 1:-r - 1, r + 1:-r - 1] | mask
        assert np.array_equal(closed_over(mask, r), expected), (shape, r)


def _corridor_band_with_short_visits() -> np.ndarray:
    """A corridor walked solid 1.5 m deep along 18 m and two lanes leaving it through its lower
    edge: 1.2 m in, then a patch 1 m across where the visitor stood (0.15 m px). Neither is a
    room by its own span (2 m), and nobody sat."""
    free = np.zeros((50, 130), dtype=bool)
    free[5:15, 5:125] = True
    for c in (40, 90):
        free[15:23, c:c + 2] = True
        free[23:30, c - 3:c + 4] = True
    return free


def _unrotate(p: tuple[int, int], shape: tuple[int, int], k: int) -> tuple[int, int]:
    """Pixel *p* of ``np.rot90(a, k)`` (of shape *shape*) as a pixel of ``a``."""
    j, i = p
    for _ in range(k):
        # rot90 maps a[j, i] to r[n - 1 - i, j] with n = a.shape[1]: undo one turn
        j, i = i, shape[0] - 1 - j
        shape = (shape[1], shape[0])
    return j, i


def test_lanes_leaving_a_corridor_band_through_its_edge_are_doorways() -> None:
    from treadmap.topology.pipeline import DOOR_CONFIDENCE, analyse
    from treadmap.topology.walked import wall_line_doors

    free = _corridor_band_with_short_visits()
    # every way the edge can face finds the same two doorways, across the lanes in the wall:
    # WALL_SETBACK_M (0.3 m, 2 px) past the band's edge (its last row is 14), where people
    # kept their half body's width off the wall's face
    for k in range(4):
        f = np.ascontiguousarray(np.rot90(free, k))
        doors = wall_line_doors(Space(free=f, res=0.15), [], max_width=1.5)
        back = sorted(_unrotate(c.p, f.shape, k) for c in doors)
        assert len(back) == 2, (k, back)
        for (j, i), col in zip(back, (40, 90), strict=True):
            assert j == 17 and col <= i <= col + 1, (k, back)
        assert all(abs(c.width - 0.45) < 1e-9 for c in doors), [c.width for c in doors]
    # the pipeline cuts the two visited offices off the corridor; without the wall line, the
    # short visits are spurs of it (one region)
    topo = analyse(Space(free=free, res=0.15, dwell=free.astype(np.float64)),
                   mode="movement").topology
    assert len(topo.regions) == 3 and len(topo.doorways) == 2, [
        (r.id, r.area_m2) for r in topo.regions]
    for d, x in zip(sorted(topo.doorways, key=lambda d: d.midpoint[0]), (6.15, 13.65),
                    strict=True):
        assert abs(d.midpoint[0] - x) < 0.2 and abs(d.midpoint[1] - 2.6) < 0.1, d.midpoint
        assert d.found_by == "wall", d.found_by
        assert d.confidence == DOOR_CONFIDENCE["wall"] == max(DOOR_CONFIDENCE.values())


def _office_walked_once(band: bool) -> np.ndarray:
    """A corridor 18 m long — walked solid 1.5 m deep, or a single lane — and an office off
    it walked once: a lane 1.2 m through the wall, then 2.4 m along the desks (0.15 m px).
    Beyond its doorway line the office holds under 1 m² of linked space, a room's least area."""
    free = np.zeros((40, 130), dtype=bool)
    free[5:15, 5:125] = True
    if not band:
        free[5:13, 5:125] = False
    free[15:23, 60:62] = True
    free[23:25, 53:69] = True
    return free


def test_a_doorway_a_wall_line_confirms_keeps_its_room_however_small() -> None:
    from treadmap.topology.graph import skeleton_graph
    from treadmap.topology.movement import bridge_doors
    from treadmap.topology.pipeline import analyse
    from treadmap.topology.skeleton import skeleton_of
    from treadmap.topology.walked import wall_confirmed, wall_crossings

    free = _office_walked_once(band=True)
    space = Space(free=free, res=0.15, dwell=free.astype(np.float64))
    # the lanes' bridge finds the doorway, and the lane crosses the band's edge beside it (the
    # crossing's line set back into the wall lies on the bridge doorway's row)
    skel = skeleton_of(space)
    doors = bridge_doors(skeleton_graph(skel, 0.15), skel, space, max_width=1.5)
    crossings = wall_crossings(space, max_width=1.5)
    assert [c.p for c in doors] == [(17, 60)] and [c.p for c in crossings] == [(17, 61)]
    assert [c.walled for c in wall_confirmed(doors, crossings, 0.15)] == [True]
    # so the office stays a room of its own, although smaller than a room's area
    topo = analyse(space, mode="movement").topology
    assert sorted(round(r.area_m2, 3) for r in topo.regions) == [0.945, 27.135], [
        (r.id, r.area_m2) for r in topo.regions]
    [door] = topo.doorways
    assert abs(door.midpoint[0] - 9.15) < 0.2 and abs(door.midpoint[1] - 2.6) < 0.2, door
    # off a single corridor lane no wall is seen: the small lane is a spur of the corridor
    free = _office_walked_once(band=False)
    topo = analyse(Space(free=free, res=0.15, dwell=free.astype(np.float64)),
                   mode="movement").topology
    assert len(topo.regions) == 1 and not topo.doorways, [(r.id, r.area_m2)
                                                           for r in topo.regions]


def test_a_room_found_only_at_a_wall_line_stays_however_small() -> None:
    """An office visited once, its lane leaving the corridor's band through the wall: too
    short for a bridge room (under 2 m), nobody sat, and under a room's 1 m² beyond the line.
    The crossing alone finds it, and the wall it passes keeps it a room of its own."""
    from treadmap.topology.pipeline import analyse
    from treadmap.topology.walked import wall_crossings

    free = np.zeros((40, 130), dtype=bool)
    free[5:15, 5:125] = True   # the corridor, walked solid 1.5 m deep
    free[15:23, 60:62] = True  # the lane through the wall, 1.2 m
    free[23:27, 58:64] = True  # where the visitor stood, 0.54 m²
    space = Space(free=free, res=0.15, dwell=free.astype(np.float64))
    assert all(c.walled for c in wall_crossings(space, max_width=1.5))
    topo = analyse(space, mode="movement").topology
    assert len(topo.regions) == 2 and len(topo.doorways) == 1, [
        (r.id, r.area_m2) for r in topo.regions]
    assert min(r.area_m2 for r in topo.regions) < 1.0
    [door] = topo.doorways
    assert abs(door.midpoint[0] - 9.15) < 0.2 and abs(door.midpoint[1] - 2.6) < 0.1, door


def _turned_band(deg: float, n: int = 170) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A corridor band 1.5 m deep and 18 m long along a wall at *deg* degrees, walked solid,
    and a lane 1-2 pixels wide leaving it through the wall for 1.5 m (0.15 m pixels about the
    centre): the raster and each pixel's position along and across the wall (pixels)."""
    jj, ii = np.mgrid[0:n, 0:n].astype(np.float64) - n // 2
    t = np.radians(deg)
    along = ii * np.cos(t) + jj * np.sin(t)
    across = jj * np.cos(t) - ii * np.sin(t)
    free = (np.abs(along) <= 60) & (across >= -10) & (across < 0)
    free |= (np.abs(along) < 1.0) & (across >= 0) & (across < 10)
    return free, along, across


@pytest.mark.parametrize("deg", [0.0, 7.0, 18.0, 36.0, 45.0, 54.0, 72.0, 99.0, 162.0, 243.0,
                                 315.0])
def test_a_wall_at_any_angle_is_crossed_once_just_past_the_band(deg: float) -> None:
    """Walls run at any angle (a pentagonal building, a diagonal wing): the lane leaving the
    band is found crossing it once, 0.15-0.6 m past the band's edge (the setback into the
    wall), across the lane (under 0.75 m: the lane and a pixel either side), whether the wall
    runs along the raster or between its axes (the turned views)."""
    from treadmap.topology.walked import wall_crossings

    free, along, across = _turned_band(deg)
    found = wall_crossings(Space(free=free, res=0.15), max_width=1.5)
    assert len(found) == 1, [(c.p, c.width) for c in found]
    [c] = found
    assert 1.0 <= across[c.p] <= 4.0 and abs(along[c.p]) <= 1.5, (across[c.p], along[c.p])
    assert c.walled and c.source == "wall" and c.width <= 0.75
    for q in (c.q1, c.q2):  # the line ends on the lane's sides, off the lanes
        assert not free[q] and np.hypot(q[0] - c.p[0], q[1] - c.p[1]) <= 3.0


def test_a_short_straight_edge_counts_at_the_angle_the_walls_mainly_run_at() -> None:
    """A lane leaves the 30° band 1.5 m before its end: its edge runs straight 1.5 m on that
    side, enough where the building's walls mainly run at 30° (the view that sees the most
    wall), not where that view is one of its few oblique ones — a longer band along the raster
    elsewhere makes 0° the main angle, and at 30° the edge must then run straight 2 m."""
    from treadmap.topology.walked import OBLIQUE_EDGE_M, wall_crossings

    free, along, across = _turned_band(30.0, n=200)
    free &= ~((np.abs(along) < 1.0) & (across >= 0))  # the lane moves towards the band's end
    free |= (np.abs(along - 49.0) < 1.0) & (across >= 0) & (across < 10)
    assert OBLIQUE_EDGE_M > (60 - 49 - 1) * 0.15 >= 1.0  # 1.5 m: straight for EDGE_M only
    [c] = wall_crossings(Space(free=free, res=0.15), max_width=1.5)
    assert abs(along[c.p] - 49.0) <= 1.5
    both = np.zeros((400, 200), dtype=bool)
    both[:200] = free
    both[300:310, 20:190] = True  # a band along the raster, 25.5 m, walked solid
    assert wall_crossings(Space(free=both, res=0.15), max_width=1.5) == []


def test_an_office_off_an_oblique_corridor_is_a_room_of_its_own() -> None:
    """The corridor and office of the test above, the wall at 36°: movement mode parts them
    at that wall, as it does where the wall runs along the raster."""
    from treadmap.topology.pipeline import analyse

    free, _along, across = _turned_band(36.0)
    topo = analyse(Space(free=free, res=0.15, dwell=free.astype(np.float64)),
                   mode="movement").topology
    assert len(topo.regions) == 2 and len(topo.doorways) == 1, [
        (r.id, r.area_m2) for r in topo.regions]
    assert topo.doorways[0].found_by == "wall"


def test_a_doorway_near_a_wall_crossing_moves_into_the_wall() -> None:
    """A doorway placed 0.75 m into the office (where another stage read the lanes) moves to
    the wall crossing's line 0.3 m past the band's edge; one farther than a metre, one whose
    crossing does not part the lanes (a second lane beside it) or carries less traffic keeps
    its line; of two doorways near one crossing only the nearer moves."""
    from treadmap.topology.critical import CriticalPoint
    from treadmap.topology.walked import wall_confirmed, wall_crossings

    def door(j: int) -> CriticalPoint:
        return CriticalPoint(p=(j, 60), q1=(j, 59), q2=(j, 62), clearance=0.22, width=0.45,
                             prominence=0.0, edge=(-1, -1, -1))

    free = np.zeros((40, 130), dtype=bool)
    free[5:15, 5:125] = True   # the corridor, walked solid 1.5 m deep (rows 5-14)
    free[15:32, 60:62] = True  # the lane through the wall into the office, 2.5 m
    free[32:34, 52:70] = True  # along the desks
    flow = free * 12.0  # everyone who went in passed the whole lane
    space = Space(free=free, res=0.15, flow=flow)
    crossings = wall_crossings(space, max_width=1.5)
    assert [c.p for c in crossings] == [(17, 61)]
    [moved] = wall_confirmed([door(22)], crossings, 0.15, space=space)
    assert (moved.p, moved.q1, moved.q2, moved.walled) == ((17, 61), (17, 59), (17, 62), True)
    [kept] = wall_confirmed([door(26)], crossings, 0.15, space=space)  # 1.35 m off
    assert (kept.p, kept.walled) == ((26, 60), False)
    near, far = wall_confirmed([door(19), door(22)], crossings, 0.15, space=space)
    assert (near.p, far.p) == ((17, 61), (22, 60)) and far.walled
    # without the lanes, or where a second lane from the corridor joins the first just past
    # the wall, the crossing's line does not part them: the doorway keeps its own line
    assert wall_confirmed([door(22)], crossings, 0.15)[0].p == (22, 60)
    beside = free.copy()
    beside[15:22, 64:66] = True
    beside[20:22, 60:66] = True
    [same] = wall_confirmed([door(22)], crossings, 0.15,
                            space=Space(free=beside, res=0.15, flow=beside * 12.0))
    assert (same.p, same.walled) == ((22, 60), True)
    # fewer are seen to cross the crossing's line than the doorway's: lanes still converging
    less = flow.copy()
    less[17, :] = 5.0
    [busier] = wall_confirmed([door(22)], crossings, 0.15,
                              space=Space(free=free, res=0.15, flow=less))
    assert (busier.p, busier.walled) == ((22, 60), True)


def test_no_wall_line_without_a_band_and_an_edge_on_both_sides() -> None:
    from treadmap.topology.walked import wall_line_doors

    # a lane leaving a single corridor lane: no band behind the line
    free = np.zeros((40, 130), dtype=bool)
    free[5:7, 5:125] = True
    free[7:25, 60:62] = True
    assert wall_line_doors(Space(free=free, res=0.15), [], max_width=1.5) == []
    # a lane leaving the band at its very end: no edge on one side of it
    free = _corridor_band_with_short_visits()
    free[15:30, 86:95] = False
    free[15:25, 6:8] = True
    doors = wall_line_doors(Space(free=free, res=0.15), [], max_width=1.5)
    assert [c.p[1] in (40, 41) for c in doors] == [True], [c.p for c in doors]
    # a passage wider than a door through the edge is no doorway
    free = _corridor_band_with_short_visits()
    free[15:30, 30:45] = True
    doors = wall_line_doors(Space(free=free, res=0.15), [], max_width=1.5)
    assert [c.p[1] in (90, 91) for c in doors] == [True], [c.p for c in doors]
    # a doorway already known within a metre is the same door
    space = Space(free=_corridor_band_with_short_visits(), res=0.15)
    known = wall_line_doors(space, [], max_width=1.5)
    assert len(known) == 2 and wall_line_doors(space, known, max_width=1.5) == []


def test_a_bridge_doorway_lies_where_the_walked_floor_narrows() -> None:
    from treadmap.topology.movement import bridge_doors

    # a corridor lane along its wall (row 14) and a lane 2.7 m long off it, through a door
    # (rows 14-16) into a room walked round its edge
    free = np.zeros((50, 260), dtype=bool)
    free[11:14, 5:255] = True
    free[14:32, 60:62] = True
    free[30:32, 40:82] = free[44:46, 40:82] = True
    free[32:46, 40:42] = free[32:46, 80:82] = True
    space = Space(free=free, res=0.15, dwell=free.astype(np.float64))
    skel = skeleton_of(space)
    g = skeleton_graph(skel, space.res)
    # the corridor lane runs by the wall, so a metre from it lies inside the room
    [deep] = bridge_doors(g, skel, space, max_width=1.5)
    assert deep.p == (19, 60)
    # the walked floor: the corridor's up to its wall, the door 0.6 m, the room's beyond
    walked = np.zeros_like(free)
    walked[5:14, 5:255] = True
    walked[14:17, 59:63] = True
    walked[17:46, 40:82] = True
    [door] = bridge_doors(g, skel, space, max_width=1.5,
                          floor_clearance=clearance_field(walked, space.res)[0])
    assert door.p == (16, 60) and door.width == deep.width
    # a floor as wide at the door as beyond it leaves the doorway where it was
    walked[14:17, 40:82] = True
    wide = clearance_field(walked, space.res)[0]
    assert [c.p for c in bridge_doors(g, skel, space, max_width=1.5,
                                      floor_clearance=wide)] == [(19, 60)]


def _forking_lane(fork: int, room: int) -> Space:
    """A corridor of two lanes with crossings (18 m, rows 1-8) and a room off it: its lane
    forks at row *fork*, to the side (3 m) and on into the room's lanes from row *room*."""
    free = np.zeros((room + 24, 130), dtype=bool)
    free[1:3, 5:125] = free[6:8, 5:125] = True
    for c in range(5, 125, 12):
        free[1:8, c:c + 2] = True
    free[8:room, 60:62] = True
    free[fork:fork + 2, 62:82] = True
    for k in range(room, room + 19, 6):
        free[k:k + 2, 44:80] = True
    for c in range(44, 80, 11):
        free[room:room + 19, c:c + 2] = True
    return Space(free=free, res=0.15, dwell=free.astype(np.float64))


def test_a_lane_forking_just_inside_a_door_gives_one_doorway() -> None:
    from treadmap.topology.movement import NESTED_DOOR_M, bridge_doors

    def doors(space: Space) -> list[tuple[int, int]]:
        skel = skeleton_of(space)
        return [c.p for c in bridge_doors(skeleton_graph(skel, space.res), skel, space,
                                          max_width=1.5)]

    # forking 0.9 m past the door, the way in and the way on both cut off a room: the door
    # is found twice, 1.05 m apart, and the outer line stays
    assert doors(_forking_lane(13, 22)) == [(11, 60)]
    # forking 1.8 m in, a room lies beyond a room
    outer, inner = doors(_forking_lane(20, 30))
    assert (inner[0] - outer[0]) * 0.15 > NESTED_DOOR_M


def _office_entered_seldom() -> LinkageDiagram:
    """A corridor 18 m × 1.8 m walked all day (0.3 m cells, every edge linked), and an office
    off it entered a few times a week: seen solidly for 1.2 m past its door (people slow
    there), then only on every other cell for 1.8 m and 4.8 m along its desks — at walking
    pace the sightings fall a cell apart. The links between them (3 votes) pass the diagram's
    threshold but are weak beside the corridor's 50."""
    seen: dict[tuple[int, int], int] = {}
    edges: dict[tuple[int, int, int], tuple[int, bool]] = {}
    for i in range(60):
        for j in range(6):
            seen[(i, j)] = 50
            if i + 1 < 60:
                edges[(i, j, 0)] = (50, True)
            if j + 1 < 6:
                edges[(i, j, 1)] = (50, True)
    for j in range(5, 15):  # the office lane, column 30, rows 6-15 (edge from row 5 up)
        edges[(30, j, 1)] = (3, True)
        if j + 1 <= 9 or (j + 1) % 2 == 1:
            seen[(30, j + 1)] = 3
    for i in range(22, 38):  # along the desks, row 15, columns 22-38
        edges[(i, 15, 0)] = (3, True)
        if i % 2 == 0:
            seen[(i, 15)] = 3
    ix, iy, d = (np.array([k[n] for k in edges]) for n in range(3))
    votes = np.array([v for v, _ in edges.values()], dtype=np.int64)
    cells = np.array(list(seen), dtype=np.int32)
    return LinkageDiagram(
        grid=Grid(0.3), ix=ix.astype(np.int32), iy=iy.astype(np.int32), dir=d.astype(np.uint8),
        votes=votes, persons=np.minimum(votes, 5), linked=np.array([k for _, k in edges.values()]),
        cell_ix=cells[:, 0], cell_iy=cells[:, 1],
        sightings=np.array(list(seen.values()), dtype=np.int64),
        z_mean=np.full(len(seen), 1.2))


def test_a_seldom_entered_office_seen_as_specks_is_a_room_of_its_own() -> None:
    from treadmap.topology import build_topology, free_space_estimate, movement_space

    ld = _office_entered_seldom()
    space = movement_space(ld)
    seen = free_space_estimate(ld, min_sightings=1, share=0.0)
    # the specks of the lane are rejoined across their one-cell gaps (the weak links there
    # are the strongest traffic within a metre); nothing else is added
    assert space.rejoined is not None and int(space.rejoined.sum()) > 0
    assert not (space.rejoined & seen.free).any()
    assert (space.free == (seen.free | space.rejoined)).all()
    x, y = space.to_xy(*np.nonzero(space.rejoined))
    assert float(y.min()) > 2.9 and float(y.max()) < 4.8, (x, y)  # past the solid 1.2 m
    # so the office is a region behind a doorway at the corridor's edge, not a spur of it
    topo = build_topology(ld)
    assert len(topo.regions) == 2, [(r.id, round(r.area_m2, 2)) for r in topo.regions]
    [door] = topo.doorways
    assert abs(door.midpoint[0] - 9.15) < 0.3 and 1.5 < door.midpoint[1] < 3.0, door.midpoint


def test_a_wall_line_across_one_of_two_lanes_side_by_side_is_spanned_over_both() -> None:
    from treadmap.topology.critical import CriticalPoint
    from treadmap.topology.regions import cut_regions
    from treadmap.topology.walked import across_openings

    # a corridor walked solid, a room beyond a wall, and two lanes through the door between
    # them in adjacent cells (one unlinked pixel apart)
    free = np.zeros((60, 80), dtype=bool)
    free[2:14, 2:78] = True
    free[24:56, 10:70] = True
    free[14:24, 34:36] = free[14:24, 37:39] = True
    space = Space(free=free, res=0.15, dwell=free.astype(np.float64), noise=0.05)
    # the crossing found on the left lane, along the wall's line (row 18)
    wall = CriticalPoint(p=(18, 35), q1=(18, 33), q2=(18, 36), clearance=0.2, width=0.45,
                         prominence=0.0, edge=(-1, -1, -1), walled=True, source="wall")
    labels, cuts = cut_regions(space, [wall])
    assert cuts == []  # the right lane joins the two sides round its end
    [wide] = across_openings(space, [wall], max_width=1.5)
    # across both lanes, its point on a lane in the opening's middle
    assert (wide.q1, wide.q2, wide.p, wide.walled) == ((18, 33), (18, 39), (18, 35), True)
    labels, cuts = cut_regions(space, [wide])
    assert len(cuts) == 1 and labels[5, 40] != labels[40, 40]
    # a line that parts the lanes, and a line no wall confirms, stay as they are
    assert across_openings(space, [wide], max_width=1.5) == [wide]
    plain = replace(wall, walled=False)
    assert across_openings(space, [plain], max_width=1.5) == [plain]
    # seen with more error than two lanes span, the seam is a lane's ragged edge: no door
    assert across_openings(replace(space, noise=0.3), [wall], max_width=1.5) == [wall]
