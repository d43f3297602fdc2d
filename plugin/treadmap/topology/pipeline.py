"""The topology stage on a :class:`~treadmap.topology.space.Space` (paper §5).

skeleton with clearance (Fig. 9) → skeleton graph → refine/prune/refine (Fig. 10) → critical
points and lines → candidate regions (Fig. 11) → doorway decision and rooms → objects (Fig. 12).
:func:`analyse` returns a :class:`TopologyResult` holding every intermediate product (for the
figures and for routes); :func:`to_topology` turns it into the shared
:class:`treadmap.model.Topology`.

Movement mode differs in one stage: on linked space the doorway candidates are the bridges of
the skeleton graph that cut off room-like parts, and the 3-edge cuts that cut off rooms people
sit in (:mod:`treadmap.topology.movement`), not the clearance minima, which on a net of
walking lanes mark lanes rather than doors. The lanes closed into walked floor
(:mod:`treadmap.topology.walked`) add the bridges their lanes hide (several lanes through one
door) and small offices found by the seat in them; regions are then split at the doorways of
the walked floor's own map-mode segmentation.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any

import networkx as nx
import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi
from scipy.spatial import cKDTree
from shapely.affinity import rotate
from shapely.geometry import LineString

from treadmap.config import TopologySettings
from treadmap.model import (
    BackbonePath,
    Doorway,
    Grid,
    Region,
    SpaceKind,
    SpaceObject,
    Topology,
    Waypoint,
)
from treadmap.topology.critical import CriticalPoint, critical_points, dedupe, line_pixels
from treadmap.topology.graph import simplify, skeleton_graph
from treadmap.topology.movement import (
    NESTED_DOOR_M,
    SEAT_RATIO,
    SEAT_ROOM_M2,
    bridge_doors,
    gap_doors,
    merge_overlapping_rooms,
    merge_wide_openings,
    outside_room_pieces,
    seen_narrowings,
    sitting_places,
    triple_doors,
)
from treadmap.topology.objects import FoundObject, find_objects
from treadmap.topology.regions import (
    Cut,
    Partition,
    cut_regions,
    decide,
    line_flow,
    mask_polygon,
    stable_id,
)
from treadmap.topology.skeleton import Skeleton, clearance_field, skeleton_of
from treadmap.topology.space import FOUR, Space, box_extent, closed_over
from treadmap.topology.walked import (
    across_openings,
    apart_from,
    narrowest_lane,
    segment_walked_floor,
    split_at_walked_doors,
    walked_doors,
    walked_floor,
    wall_confirmed,
    wall_crossings,
    wall_line_doors,
)

#: A doorway's clearance is at most this fraction of the largest clearance of each side.
DEFAULT_DOOR_RATIO = 1.5
#: Movement mode: a region spanning less than this is a fragment of a room, not a room.
MIN_ROOM_EXTENT_M = 2.0
#: Movement mode: the hole in linked space round the smallest thing people walk around (a
#: 0.5 m² table, Fig. 12) widened by the half body's width (0.25 m) they keep from it on every
#: side, (0.7 + 0.5)² ≈ 1.5 m²; smaller holes are gaps between lanes.
MIN_OBJECT_AREA_M2 = 1.5
#: Movement mode: that hole is at least this wide (a table 0.5 m across plus the margins) ...
MIN_OBJECT_WIDTH_M = 1.0
#: ... and covers at least this share of its minimum rotated rectangle (a thing's widened
#: outline is nearly rectangular; a corner of floor between lanes, a triangle, covers half).
MIN_OBJECT_FILL = 0.6
#: Movement mode: doorways closer than this are one opening (found once per lane through it).
SAME_OPENING_M = 0.5
#: Regions longer than this many widths (area / width²) are corridors.
CORRIDOR_ELONGATION = 4.0
#: Movement mode: a doorway's confidence by what found it (``found_by``): the share of the
#: doorways of that kind lying within 0.5 m of a real door, pooled over three simulated weeks
#: of the 14 dev plans (seeds 1 and 2, and seed 1 under the social force model; 1,499
#: doorways, on 6096d05). In each week a lane through a wall line is surest (0.65-0.87) and a
#: walked floor's split among the least sure (0.17-0.37). A 3-edge cut (``triple``, added
#: later): 48 of 197 (seeds 1 and 2 at four cell phases each).
DOOR_CONFIDENCE = {"wall": 0.77, "gap": 0.6, "bridge": 0.56, "walked": 0.34, "split": 0.25,
                   "triple": 0.24}


@dataclass(slots=True)
class TopologyResult:
    """Everything the topology stage computed for one space (documented contract for figures).

    Attributes
    ----------
    space : Space
        The free-space raster the stages ran on (linked space in movement mode).
    skeleton : Skeleton
        Skeleton pixels and clearance (Fig. 9).
    graph : networkx.MultiGraph
        The full skeleton graph (Fig. 9).
    backbone : networkx.MultiGraph
        After refine → prune → refine (Fig. 10).
    critical : list of CriticalPoint
        All critical points with their lines (Fig. 11 candidates).
    partition : Partition
        Candidate regions, accepted doorways and the room labels.
    objects : list of FoundObject
    topology : treadmap.model.Topology
        In the positioning frame.
    grid : treadmap.model.Grid or None
        Movement mode: the Linkage Diagram's grid. The rasters above lie in its frame, turned
        by ``grid.angle_deg`` from the positioning frame (:func:`in_positioning_frame`).
    """

    space: Space
    skeleton: Skeleton
    graph: nx.MultiGraph
    backbone: nx.MultiGraph
    critical: list[CriticalPoint]
    partition: Partition
    objects: list[FoundObject]
    topology: Topology = field(default_factory=Topology)
    grid: Grid | None = None


def drop_specks(space: Space, *, min_area_m2: float) -> Space:
    """Remove free components smaller than *min_area_m2*: noise, not space anyone can use."""
    lab, n = ndi.label(space.free, structure=FOUR)
    if n == 0:
        return space
    sizes = np.bincount(lab.ravel(), minlength=n + 1) * space.res * space.res
    keep = sizes >= min_area_m2
    keep[0] = False
    free = keep[lab]
    if bool((free == space.free).all()):
        return space
    return replace(space, free=free)


def _setting(settings: TopologySettings | None, name: str, default: Any) -> Any:
    return getattr(settings, name, default) if settings is not None else default


def analyse(space: Space, *, settings: TopologySettings | None = None,
            mode: str = "map") -> TopologyResult:
    """Run every stage on *space* and return all products (see :class:`TopologyResult`)."""
    door_width = float(_setting(settings, "door_width", 1.5))
    min_room_area = float(_setting(settings, "min_room_area", 1.0))
    door_ratio = float(_setting(settings, "door_ratio", DEFAULT_DOOR_RATIO))
    # one worker for the walked floor (movement mode); idle and threadless in map mode
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="treadmap-walked") as pool:
        if mode == "movement":
            # the lanes through a door are as wide as the door plus the spread of the positioning
            # error on both sides (0.3 m r95 week of the 14 dev plans: mean best IoU +0.012,
            # adjacency F1 +0.037)
            door_width += 2.0 * space.noise
            floor = walked_floor(space)  # before the specks go: they are floor of the rooms too
            # its map-mode segmentation needs nothing the lanes' stages find: it runs beside them
            # (a third of the stage's time, much of it in code that releases the GIL)
            walked_future = pool.submit(segment_walked_floor, floor, settings=settings)
        seen = space
        space = drop_specks(space, min_area_m2=min_room_area)
        skel = skeleton_of(space)
        g = skeleton_graph(skel, space.res)
        backbone = simplify(g)
        if mode == "movement":
            # the lanes closed into walked floor: it narrows at a door, where the door is placed
            lanes_floor = walked_floor(space)
            # a room off a corridor whose lanes hold a seat is kept however small (seeds 1 / 2,
            # four cell phases each: mean best IoU +0.003 / +0.001, adjacency F1 +0.006 /
            # +0.002, doorway F1 +0.002 / +0.001, recall -0.003 / 0, precision +0.001 / 0)
            pts = _found_by(bridge_doors(
                g, skel, space, max_width=door_width, seat_marks=SEAT_RATIO,
                floor_clearance=clearance_field(lanes_floor.free, space.res)[0]), "bridge")
            bridged = [c.p for c in pts]
            # a room with three doors that someone sits in: a 3-edge cut; one of its doorways this
            # near a bridge's is that door again. Two lanes (a 2-edge cut) made doorways too, 47
            # of 62 inside one GT room; in their place (seeds 1 / 2, four cell phases each):
            # recall +0.007 / +0.012, mean best IoU +0.009 / +0.005, doorway F1 +0.010 / +0.011,
            # adjacency F1 -0.004 / +0.002, precision -0.003 / -0.001
            pts += apart_from(_found_by(triple_doors(g, skel, space, max_width=door_width),
                                        "triple"), pts, NESTED_DOOR_M / space.res)
            # rooms entered by several lanes through one door: one passage of walked floor
            pts += _found_by(walked_doors(space, pts, max_width=door_width,
                                          min_area_m2=min_room_area, rooms_at=bridged,
                                          floor=lanes_floor), "walked")
            # a lane leaving a corridor through the straight edge of its walked floor passes a wall:
            # a doorway found there already moves into the wall and keeps its room however small,
            # others are new doorways
            crossings = wall_crossings(space, max_width=door_width, floor=lanes_floor)
            pts = wall_confirmed(pts, crossings, space.res, space=space)
            pts += wall_line_doors(space, pts, max_width=door_width, crossings=crossings)
            # people squeeze through a door: the lanes across it are no wider than the door. Seen
            # with error σ they spread about ±2σ, so narrower lanes are no door's, unless a wall is
            # seen beside them (0.3 m r95 week, σ ≈ 0.12 m: mean best IoU +0.005, doorway F1 +0.011,
            # recall +0.012, precision and adjacency F1 -0.002; walled ones too: adjacency -0.011)
            min_width = narrowest_lane(space)
            pts = [c for c in pts if c.width <= door_width and (c.walled or c.width >= min_width)]
            # floor rejoined from links is inferred, not seen: no narrowing on it makes a door
            pts = seen_narrowings(space, pts)
            # a line across one of the lanes that pass a door side by side cuts nothing: it
            # spans them all
            pts = across_openings(space, pts, max_width=door_width)
            # a room behind a doorway in a dead spot is a piece of its own: no doorways inside it
            pts = outside_room_pieces(space, pts)
            labels, cuts = cut_regions(space, pts)
            # a room found by its seat, or behind a wall, is small: the lanes beyond its doorway
            # are all it shows
            seat_px = SEAT_ROOM_M2 / space.res ** 2
            area = np.bincount(labels.ravel())
            part = decide(space, skel, labels, cuts, door_ratio=1e-9, min_room_area=min_room_area,
                          keep=_kept_rooms(cuts, np.arange(len(area)), area,
                                           lambda q: float(area[q]), min_px=seat_px))
            known = {part.pair(c) for c in part.cuts}
            extent = _extents(part.rooms, space.res)
            for a, b, cp in gap_doors(space, part.rooms, known=known):
                small = [r for r in (a, b) if extent.get(r, 0.0) < MIN_ROOM_EXTENT_M]
                if small:
                    # a fragment of a room cut off by a dead spot, not a room behind a door
                    keep, drop = (b, a) if a in small else (a, b)
                    _merge_region(part, keep, drop, extent)
                    continue
                part.cuts.append(Cut(point=cp, a=a, b=b, door=True, confidence=0.5,
                                     flow=line_flow(space, *line_pixels(cp, space.shape))))
                part.doors.append(len(part.cuts) - 1)
            _one_space_per_opening(part, space.res, extent)
            # regions touching along well over a door's width are one room split at a lane branch,
            # unless a wall is known between them
            walled = {part.pair(part.cuts[k]) for k in part.doors if part.cuts[k].point.walled}
            wide = merge_wide_openings(part.rooms, space.res, max_door_m=2.0 * door_width,
                                       apart=walled)
            for keep, drop in wide:
                _merge_region(part, keep, drop, extent)
            _absorb_fragments(part, space.res, extent, keep=_kept_rooms(
                (part.cuts[k] for k in part.doors), part.room_of, np.bincount(part.rooms.ravel()),
                lambda q: extent.get(q, 0.0), min_px=seat_px))
            _one_door_per_opening(part, space, door_width=door_width)
            walked = walked_future.result()
            if walked is not None:
                part = split_at_walked_doors(space, part, walked, min_extent=MIN_ROOM_EXTENT_M,
                                             max_width=door_width)
            # rooms do not overlap: regions whose lanes' boxes do are one room's lanes, cut apart
            # where they fork for different desks (seeds 1 / 2, four cell phases each: mean best
            # IoU +0.008 / +0.007, recall +0.009 / +0.009, doorway F1 +0.006 / +0.005, precision
            # -0.001 / -0.001, adjacency F1 0 / -0.001)
            joined = [part.ends(part.cuts[k]) for k in part.doors]
            for keep, drop in merge_overlapping_rooms(part.rooms, joined, space.res):
                _merge_region(part, keep, drop)
            part.rooms = sitting_places(seen, space, part.rooms)
        else:
            pts = dedupe(critical_points(g, skel, space.free, space.res,
                                         max_clearance=door_width / 2), space.res)
            labels, cuts = cut_regions(space, pts)
            part = decide(space, skel, labels, cuts, door_ratio=door_ratio,
                          min_room_area=min_room_area)
        if mode == "movement":
            objs = find_objects(space, part.rooms, min_area_m2=MIN_OBJECT_AREA_M2,
                                min_width_m=MIN_OBJECT_WIDTH_M, min_fill=MIN_OBJECT_FILL)
        else:
            objs = find_objects(space, part.rooms, min_area_m2=0.1)
    res = TopologyResult(space=space, skeleton=skel, graph=g, backbone=backbone, critical=pts,
                         partition=part, objects=objs)
    res.topology = to_topology(res, mode=mode)
    return res


def _found_by(points: Iterable[CriticalPoint], source: str) -> list[CriticalPoint]:
    """*points* marked as proposed by *source* (:data:`~treadmap.topology.critical.SOURCES`)."""
    return [replace(c, source=source) for c in points]


def _extents(rooms: npt.NDArray[np.int32], res: float) -> dict[int, float]:
    """Bounding-box diagonal (metres) of every region label."""
    return {k: box_extent(box, res)
            for k, box in enumerate(ndi.find_objects(rooms), start=1) if box is not None}


def _merge_region(part: Partition, keep: int, drop: int,
                  extent: dict[int, float] | None = None) -> None:
    """Relabel region *drop* as *keep* (pixels and candidate map); in *extent*, where the
    extents are still wanted, *keep* spans the larger of the two."""
    part.rooms[part.rooms == drop] = keep
    part.room_of[part.room_of == drop] = keep
    if extent is not None:
        extent[keep] = max(extent.get(keep, 0.0), extent.pop(drop, 0.0))


def _unique_id(prefix: str, x: float, y: float, used: set[str]) -> str:
    """:func:`stable_id` of *x*, *y*, suffixed ``.2``, ``.3`` … while taken in *used*
    (two features within half a metre); the id returned is added to *used*."""
    base = stable_id(prefix, x, y)
    uid, n = base, 1
    while uid in used:
        n += 1
        uid = f"{base}.{n}"
    used.add(uid)
    return uid


def _kept_rooms(cuts: Iterable[Cut], room_of: npt.NDArray[np.integer[Any]],
                size: npt.NDArray[np.integer[Any]], rank: Callable[[int], float], *,
                min_px: float) -> frozenset[int]:
    """The regions behind the ``seated`` or ``walled`` doorways among *cuts* (rooms however
    small, :class:`~treadmap.topology.critical.CriticalPoint`), when they hold at least
    *min_px* pixels (*size*, by label). Of the two regions a seated doorway joins (candidate
    labels mapped through *room_of*), that is the one ranked first by *rank* (the smaller);
    of those a walled one joins, the one ranked first of those with no other neighbour — the
    room its lane enters, not a stretch of lane between two doorways."""
    cuts = list(cuts)
    ends = [(int(room_of[c.a]), int(room_of[c.b])) for c in cuts]
    neighbours: dict[int, set[int]] = {}
    for a, b in ends:
        if a != b:
            neighbours.setdefault(a, set()).add(b)
            neighbours.setdefault(b, set()).add(a)
    out: set[int] = set()
    for c, (a, b) in zip(cuts, ends, strict=True):
        if c.point.seated:
            pool = [a, b]
        elif c.point.walled:
            pool = [q for q in (a, b) if len(neighbours.get(q, ())) == 1]
        else:
            continue
        if pool:
            r = min(pool, key=lambda q: (rank(q), q))
            if r < len(size) and size[r] >= min_px:
                out.add(r)
    return frozenset(out)


def _absorb_fragments(part: Partition, res: float, extent: dict[int, float], *,
                      keep: frozenset[int] = frozenset()) -> None:
    """Give regions spanning less than a room to the nearest region (within a room's span).

    Dead spots and seldom-used corners leave islands of seen space; they are parts of the room
    around them, not rooms (movement mode). Regions in *keep* (rooms found by their seat)
    stay."""
    rooms = part.rooms
    ny, nx_ = rooms.shape
    # a region nearer than a room's span lies within that many pixels of the fragment's box:
    # the distance transform need not cover the whole floor
    reach = int(np.ceil(MIN_ROOM_EXTENT_M / res)) + 1
    for lb in sorted(extent, key=lambda k: (extent[k], k)):
        if lb in keep or extent.get(lb, 0.0) >= MIN_ROOM_EXTENT_M:
            continue
        js, is_ = np.nonzero(rooms == lb)
        if len(js) == 0:
            continue
        j0, j1 = max(int(js.min()) - reach, 0), min(int(js.max()) + reach + 1, ny)
        i0, i1 = max(int(is_.min()) - reach, 0), min(int(is_.max()) + reach + 1, nx_)
        win = rooms[j0:j1, i0:i1]
        others = (win > 0) & (win != lb)
        if not others.any():
            continue
        dist, idx = ndi.distance_transform_edt(~others, return_indices=True)
        k = int(np.argmin(np.where(win == lb, dist, np.inf)))
        if dist.flat[k] * res > MIN_ROOM_EXTENT_M:
            continue
        j, i = divmod(k, win.shape[1])
        _merge_region(part, int(win[idx[0, j, i], idx[1, j, i]]), lb, extent)
    part.drop_closed_doors()


def _one_space_per_opening(part: Partition, res: float, extent: dict[int, float]) -> None:
    """Merge regions reaching one opening from the same side (movement mode).

    Two doorways within ``SAME_OPENING_M`` of each other that share a region are one opening:
    the lanes beyond it were seen as separate pieces (a dead spot in the doorway, joined
    across it one by one, :func:`~treadmap.topology.movement.gap_doors`), and the two regions
    they lead to are one space."""
    limit = SAME_OPENING_M / res
    merged = True
    while merged:
        merged = False
        doors = sorted(part.doors, key=lambda k: part.cuts[k].point.p)
        if len(doors) < 2:
            break
        pts = np.asarray([part.cuts[k].point.p for k in doors], dtype=np.float64)
        # only doorways near each other can be one opening: test those pairs, in the order
        # the doorways sort (the first qualifying pair merges, then the search starts again)
        near = sorted(cKDTree(pts).query_pairs(limit + 1.0))
        for n1, n2 in near:
            c1, c2 = part.cuts[doors[n1]], part.cuts[doors[n2]]
            s1, s2 = set(part.ends(c1)), set(part.ends(c2))
            if len(s1) != 2 or len(s2) != 2 or len(s1 & s2) != 1:
                continue
            if np.hypot(c1.point.p[0] - c2.point.p[0],
                        c1.point.p[1] - c2.point.p[1]) > limit:
                continue
            (x,), (y,) = s1 - s2, s2 - s1
            _merge_region(part, min(x, y), max(x, y), extent)
            merged = True
            break
    part.drop_closed_doors()


def _one_door_per_opening(part: Partition, space: Space, *, door_width: float) -> None:
    """Keep one doorway per opening: doorways joining the same two regions closer than a door
    width are one door found twice (a bridge and a dead-spot gap, or two parallel lanes through
    it); the one carrying most traffic stays."""
    flow = space.flow if space.flow is not None else np.zeros(space.shape)
    by_pair: dict[tuple[int, int], list[int]] = {}
    for k in part.doors:
        by_pair.setdefault(part.pair(part.cuts[k]), []).append(k)
    keep: list[int] = []
    for pair in sorted(by_pair):
        ks = sorted(by_pair[pair], key=lambda k: (-float(flow[part.cuts[k].point.p]),
                                                  part.cuts[k].point.p))
        chosen: list[int] = []
        for k in ks:
            p = part.cuts[k].point.p
            if all(np.hypot(p[0] - part.cuts[o].point.p[0], p[1] - part.cuts[o].point.p[1])
                   * space.res >= door_width for o in chosen):
                chosen.append(k)
        keep += chosen
    part.doors = sorted(keep)


def space_sub(space: Space, box: tuple[slice, slice]) -> Space:
    """The geometry of a sub-window of *space* (free mask only)."""
    return Space(free=space.free[box], res=space.res,
                 x0=space.x0 + box[1].start * space.res, y0=space.y0 + box[0].start * space.res)


def _span(mask: npt.NDArray[np.bool_], res: float) -> tuple[float, float]:
    """Area and width (m², m) of the space a region's lanes span: the region closed over gaps
    between lanes up to ``MIN_ROOM_EXTENT_M`` (a room's lanes fill it with loops about that
    size; a corridor's lanes run along it), width twice its largest clearance."""
    closed = closed_over(mask, max(1, int(round(MIN_ROOM_EXTENT_M / 2.0 / res))))
    # the region's box is tight: pad it so its edge counts as the obstacle it is
    clear = ndi.distance_transform_edt(np.pad(closed, 1))
    return float(closed.sum() * res * res), 2.0 * float(clear.max()) * res


def _xy(space: Space, pix: tuple[int, int] | tuple[float, float]) -> tuple[float, float]:
    x, y = space.to_xy(pix[0], pix[1])
    return float(x), float(y)


def doorway_crossings(waypoints: list[Waypoint], paths: list[BackbonePath],
                      doorways: list[Doorway]) -> list[BackbonePath]:
    """Backbone edges through the doorways the skeleton does not cross (paper §5).

    A doorway in a positioning dead spot joins two regions across floor nobody was seen on, so
    the skeleton of linked space — and the backbone pruned from it — stops short of it on both
    sides, and no route would pass a door people use every day. For each such doorway (in id
    order) whose two regions' waypoints lie in different parts of the backbone, the waypoints
    of each region nearest the doorway's midpoint are joined through it: a path of two straight
    legs, its clearance the doorway's.

    Examples
    --------
    >>> from shapely.geometry import LineString
    >>> from treadmap.model import BackbonePath, Doorway, Waypoint
    >>> wps = [Waypoint("W1", 0.0, 0.0, 0.5, "A"), Waypoint("W2", 3.0, 0.0, 0.5, "A"),
    ...        Waypoint("W3", 7.0, 0.0, 0.5, "B")]
    >>> paths = [BackbonePath("W1", "W2", 3.0, 0.5)]
    >>> door = Doorway("D1", LineString([(5, -0.5), (5, 0.5)]), 1.0, 0.5, ("A", "B"))
    >>> [(p.source, p.target, p.length_m) for p in doorway_crossings(wps, paths, [door])]
    [('W2', 'W3', 4.0)]
    >>> doorway_crossings(wps, paths + [BackbonePath("W2", "W3", 4.0, 0.3)], [door])
    []
    """
    parts = nx.utils.UnionFind(w.id for w in waypoints)
    for path in paths:
        parts.union(path.source, path.target)
    by_region: dict[str, list[Waypoint]] = {}
    for w in waypoints:
        if w.region is not None:
            by_region.setdefault(w.region, []).append(w)
    out: list[BackbonePath] = []
    for d in sorted(doorways, key=lambda d: d.id):
        mx, my = d.midpoint
        ends = []
        for region in d.connects:
            near = by_region.get(region)
            if not near:
                break
            ends.append(min(near, key=lambda w: (np.hypot(w.x - mx, w.y - my), w.id)))
        if len(ends) != 2 or parts[ends[0].id] == parts[ends[1].id]:
            continue
        a, b = ends
        out.append(BackbonePath(
            source=a.id, target=b.id,
            length_m=float(np.hypot(a.x - mx, a.y - my) + np.hypot(b.x - mx, b.y - my)),
            min_clearance_m=float(d.clearance_m),
            coords=[(a.x, a.y), (mx, my), (b.x, b.y)]))
        parts.union(a.id, b.id)
    return out


def to_topology(res: TopologyResult, *, mode: str = "map") -> Topology:
    """Assemble the shared :class:`~treadmap.model.Topology` (regions, doorways, objects, paths)."""
    space = res.space
    rooms = res.partition.rooms
    clear = res.skeleton.clearance
    labels = [int(v) for v in np.unique(rooms) if v > 0]
    regions: list[Region] = []
    id_of: dict[int, str] = {}
    used: set[str] = set()
    nxp = rooms.shape[1]
    boxes = ndi.find_objects(rooms)
    for lb in labels:
        box = boxes[lb - 1]
        assert box is not None
        sub = space_sub(space, box)
        mask = rooms[box] == lb
        flat = np.flatnonzero(mask.ravel())
        c = clear[box].ravel()[flat]
        rep = int(flat[np.lexsort((flat, -c))[0]])
        rj, ri = divmod(rep, mask.shape[1])
        x, y = _xy(space, (rj + box[0].start, ri + box[1].start))
        rid = _unique_id("R", x, y, used)
        id_of[lb] = rid
        poly = mask_polygon(mask, sub)
        area = float(mask.sum() * space.res * space.res)
        if mode == "movement":
            # linked space is a net of lanes: a room's shape is the space its lanes span
            span_area, width = _span(mask, space.res)
        else:
            span_area, width = area, 2.0 * float(c.max())
        elong = span_area / max(width * width, 1e-9)
        stats = {"max_clearance_m": float(c.max()), "elongation": float(elong)}
        if space.dwell is not None:
            stats["dwell"] = float(space.dwell[box][mask].sum())
        if space.flow is not None:
            stats["flow"] = float(space.flow[box][mask].sum())
        if mode == "movement":
            # 0 for a room seen only where people sit (no lane, so no doorway is known)
            stats["walked_share"] = float(space.free[box][mask].mean())
        kind: SpaceKind = "corridor" if elong >= CORRIDOR_ELONGATION else "room"
        regions.append(Region(id=rid, polygon=poly, area_m2=area, kind=kind, stats=stats))
    doorways: list[Doorway] = []
    seen: set[str] = set()
    for k in res.partition.doors:
        cut = res.partition.cuts[k]
        p = cut.point
        a, b = (id_of.get(r) for r in res.partition.ends(cut))
        if a is None or b is None or a == b:
            continue
        q1, q2 = _xy(space, p.q1), _xy(space, p.q2)
        mid = _xy(space, p.p)
        did = _unique_id("D", *mid, seen)
        confidence = DOOR_CONFIDENCE.get(p.source, cut.confidence) if mode == "movement" \
            else cut.confidence
        doorways.append(Doorway(id=did, line=LineString([q1, mid, q2]), width_m=p.width,
                                clearance_m=p.clearance, connects=(min(a, b), max(a, b)),
                                confidence=confidence, flow=cut.flow, found_by=p.source))
    objects: list[SpaceObject] = []
    for o in res.objects:
        oid = _unique_id("O", *o.centre, seen)
        objects.append(SpaceObject(id=oid, polygon=o.polygon, kind=o.kind, size_m=o.size_m,
                                   orientation_deg=o.orientation_deg,
                                   region=id_of.get(o.room_label), mean_height_m=o.mean_height_m))
    waypoints: list[Waypoint] = []
    paths: list[BackbonePath] = []
    wid: dict[int, str] = {}
    for n_ in sorted(res.backbone.nodes):
        d = res.backbone.nodes[n_]
        x, y = _xy(space, (d["j"], d["i"]))
        w = f"W{n_}"
        wid[n_] = w
        lb = int(rooms[d["j"], d["i"]])
        waypoints.append(Waypoint(id=w, x=x, y=y, clearance_m=float(d["clearance"]),
                                  region=id_of.get(lb)))
    for u, v, _k, d in sorted(res.backbone.edges(keys=True, data=True),
                              key=lambda e: (e[0], e[1], e[2])):
        js, is_ = np.divmod(np.asarray(d["pixels"]), nxp)
        xs, ys = space.to_xy(js, is_)
        coords = [(float(a), float(b)) for a, b in zip(xs, ys, strict=True)]
        paths.append(BackbonePath(source=wid[u], target=wid[v], length_m=float(d["length"]),
                                  min_clearance_m=float(d["min_clearance"]), coords=coords))
    # rooms joined across a dead spot have no skeleton between them: route through the door
    paths += doorway_crossings(waypoints, paths, doorways)
    meta: dict[str, Any] = {
        "mode": mode,
        "resolution_m": space.res,
        "origin": [space.x0, space.y0],
        "shape": list(space.shape),
        "critical_points": len(res.critical),
        "candidate_regions": int(res.partition.candidates.max()),
        "skeleton_nodes": res.graph.number_of_nodes(),
        "skeleton_edges": res.graph.number_of_edges(),
        "backbone_nodes": res.backbone.number_of_nodes(),
        "backbone_edges": res.backbone.number_of_edges(),
    }
    return Topology(regions=regions, doorways=doorways, objects=objects, waypoints=waypoints,
                    paths=paths, meta=meta)


def in_positioning_frame(topo: Topology, grid: Grid) -> Topology:
    """*topo*, computed in the frame of *grid* (its cells along the axes), turned back into
    the positioning frame: every geometry turned by ``grid.angle_deg`` about the grid's
    origin, objects' orientations with it. Ids stay as made in the grid's frame (stable while
    the grid is). With an angle of 0, *topo* itself.

    Examples
    --------
    >>> from shapely.geometry import box
    >>> from treadmap.model import Region
    >>> t = Topology(regions=[Region(id="R", polygon=box(1, 0, 2, 1), area_m2=1.0)],
    ...              waypoints=[Waypoint(id="W", x=1.0, y=0.0, clearance_m=0.5)])
    >>> t = in_positioning_frame(t, Grid(0.3, 0.0, 0.0, 90.0))
    >>> [round(v, 6) for v in t.regions[0].polygon.bounds], round(t.waypoints[0].y, 6)
    ([-1.0, 1.0, 0.0, 2.0], 1.0)
    """
    if grid.angle_deg == 0.0:
        return topo
    angle, origin = grid.angle_deg, (grid.ox, grid.oy)

    def point(x: float, y: float) -> tuple[float, float]:
        u, v = grid.to_world(x, y)
        return float(u), float(v)

    out = moved(topo, lambda g: rotate(g, angle, origin=origin), point, turn_deg=angle)
    out.meta["grid_angle_deg"] = angle
    return out


def moved(topo: Topology, geom: Callable[[Any], Any],
          point: Callable[[float, float], tuple[float, float]], *,
          turn_deg: float = 0.0) -> Topology:
    """*topo* with every geometry mapped by *geom* (shapely geometries) and *point* (waypoints,
    path vertices), objects' orientations turned by *turn_deg*; ``meta`` copied."""
    waypoints = [replace(w, x=x, y=y)
                 for w, (x, y) in ((w, point(w.x, w.y)) for w in topo.waypoints)]
    return Topology(
        regions=[replace(r, polygon=geom(r.polygon)) for r in topo.regions],
        doorways=[replace(d, line=geom(d.line)) for d in topo.doorways],
        objects=[replace(o, polygon=geom(o.polygon),
                         orientation_deg=float((o.orientation_deg + turn_deg) % 180.0)
                         if turn_deg else o.orientation_deg)
                 for o in topo.objects],
        waypoints=waypoints,
        paths=[replace(p, coords=[point(x, y) for x, y in p.coords]) for p in topo.paths],
        meta=dict(topo.meta))
