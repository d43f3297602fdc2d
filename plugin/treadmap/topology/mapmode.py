"""Map mode: the topology stages on an occupancy-map image (robot or CAD map, issue 4 §8).

Results compare one-to-one with robotics room segmenters, and a plan can seed or check discovery.
The stages are those of :mod:`treadmap.topology.pipeline` (skeleton → graph → critical lines →
regions → doorway decision, paper §5), with map-specific steps around them:

* **passable space** (:func:`passable`): free space opened by a shoulder-wide disc, so cracks
  through scanned walls neither carry the skeleton nor hide the door beside them;
* critical points are also looked for on the skeleton graph **pruned once** (paper §5, Fig. 10):
  every jag of a scanned door jamb grows a spur that makes the door's skeleton pixel a junction,
  where a clearance minimum along one chain cannot be seen;
* **wall-continuation cuts** (:mod:`treadmap.topology.mapmode_walls`): gaps in walls wider than
  a door, alcove fronts — separations where the free space does not narrow;
* **corridor cross-sections merged** (:func:`merge_cross_sections`): a clearance minimum between
  door gaps of one corridor is no door;
* **corridor mouths** (:mod:`treadmap.topology.mapmode_mouths`): dead-end corridors split off
  the wide space they open into, and corridor pieces joined where an opening is no bottleneck
  of the corridor.
* **doorways centred** in their opening (:func:`centre_doorway`): a clearance minimum may lie at
  either face of a thick wall; the doorway is drawn mid-wall.
"""

from __future__ import annotations

from dataclasses import replace

import networkx as nx
import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi

from treadmap.config import TopologySettings
from treadmap.errors import TopologyError
from treadmap.floorplan import MIN_DOOR_WIDTH_M, FloorPlan
from treadmap.model import Topology
from treadmap.topology.critical import CriticalPoint, critical_points, dedupe, line_pixels
from treadmap.topology.graph import prune, refine, simplify, skeleton_graph
from treadmap.topology.mapmode_mouths import corridor_mouths, merge_corridor_runs
from treadmap.topology.mapmode_walls import WIDENING, chord, repartition, side_chords, wall_cuts
from treadmap.topology.objects import find_objects
from treadmap.topology.pipeline import (
    DEFAULT_DOOR_RATIO,
    TopologyResult,
    drop_specks,
    space_sub,
    to_topology,
)
from treadmap.topology.regions import Partition, cut_regions, decide
from treadmap.topology.skeleton import Skeleton, skeleton_of
from treadmap.topology.space import Space


def plan_space(plan: FloorPlan) -> Space:
    """The free pixels of *plan* as a :class:`Space` (rows flipped so row 0 is at the bottom)."""
    return Space(free=np.ascontiguousarray(plan.free[::-1]), res=float(plan.resolution))


def crop_to_free(space: Space, *, margin_m: float) -> Space:
    """*space* cut down to the bounding box of its free pixels plus *margin_m* (same frame)."""
    js, is_ = np.nonzero(space.free)
    m = int(np.ceil(margin_m / space.res))
    ny, nx_ = space.shape
    j0, j1 = max(int(js.min()) - m, 0), min(int(js.max()) + m + 1, ny)
    i0, i1 = max(int(is_.min()) - m, 0), min(int(is_.max()) + m + 1, nx_)
    sub = space_sub(space, (slice(j0, j1), slice(i0, i1)))
    return replace(sub, free=np.ascontiguousarray(sub.free))


def passable(free: npt.NDArray[np.bool_], res: float, *,
             min_width_m: float = MIN_DOOR_WIDTH_M) -> npt.NDArray[np.bool_]:
    """Free space a person fits through: the morphological opening of *free* by a disc of
    diameter *min_width_m* (shoulder width).

    Scanned maps have cracks through walls and slivers along them, one or two pixels wide; the
    skeleton runs through them, and their clearance minima hide the real door next to them.
    """
    r = 0.5 * min_width_m / res
    if r < 1.0:
        return free
    centres = ndi.distance_transform_edt(free) > r
    return np.asarray(ndi.distance_transform_edt(~centres) <= r, dtype=bool) & free


#: Map mode considers openings up to this many door widths as candidate separations: on a map
#: the bottleneck test (``door_ratio``) decides, and room-segmentation ground truths split rooms
#: at openings wider than a door (a hall opening onto a corridor, a wide passage).
WIDE_OPENING = 2.0
#: Obstacle kept around the free space's bounding box (metres): the walls' width and more.
CROP_MARGIN_M = 1.0
#: Thickest wall a door passes through (metres): how far a doorway is centred in its opening.
MAX_WALL_M = 1.0
#: A door's passage is no wider than this many times its narrowest width.
PASSAGE_SLACK = 1.25
#: Smallest object (m²) reported inside a region of a map: a pillar or a table leg block.
MIN_OBJECT_M2 = 0.1


def map_critical_points(space: Space, *, max_clearance: float) -> tuple[
        list[CriticalPoint], Skeleton, nx.MultiGraph, nx.MultiGraph]:
    """Critical points of *space* on the full skeleton graph and on the graph pruned once.

    Returns the points (deduplicated), the skeleton, the full graph and the backbone.
    """
    skel = skeleton_of(space)
    g = skeleton_graph(skel, space.res)
    backbone = simplify(g)
    pts = critical_points(g, skel, space.free, space.res, max_clearance=max_clearance)
    pruned = refine(prune(g))
    pts += critical_points(pruned, skel, space.free, space.res, max_clearance=max_clearance)
    return dedupe(pts, space.res), skel, g, backbone


def cross_section(free: npt.NDArray[np.bool_], c: CriticalPoint) -> bool:
    """Whether critical line *c* crosses a passage that is as wide beside it as at it.

    Between two door gaps a corridor's clearance dips a little — a clearance minimum, but
    the corridor beside the line is no wider than at it (:func:`side_chords`, median over
    offsets of ½ to 2 line lengths on each side): a cross-section of one corridor, not a door
    (the ground truths of room segmentation keep a corridor whole).
    """
    length = float(np.hypot(c.q1[0] - c.q2[0], c.q1[1] - c.q2[1]))
    if length < 2.0:
        return False
    sides = side_chords(free, c.q1, c.q2, [f * length for f in (0.5, 0.75, 1.0, 1.5, 2.0)])
    return all(float(np.median(side)) < WIDENING * length for side in sides)


def merge_cross_sections(free: npt.NDArray[np.bool_], part: Partition,
                         critical: list[CriticalPoint]) -> Partition:
    """Merge regions joined by a clearance-minimum doorway that only narrows a corridor.

    A corridor with door gaps on both sides bulges at each gap, so a jamb's slight narrowing
    between two gaps is a clearance minimum whose sides look wider than it.  With the gaps
    closed — every doorway that is not a clearance minimum (wall continuations, corridor
    mouths) drawn in as a wall — the corridor beside the line is as wide as at it
    (:func:`cross_section`): one corridor, merged back.
    """
    ids = {id(c) for c in critical}
    closed = free.copy()
    for k in part.doors:
        c = part.cuts[k].point
        if id(c) not in ids:
            rr, cc = line_pixels(c, free.shape)
            closed[rr, cc] = False
    rooms = part.rooms
    lut = np.arange(int(rooms.max()) + 1, dtype=np.int32)
    merged = False
    for k in part.doors:
        cut = part.cuts[k]
        if id(cut.point) in ids and cross_section(closed, cut.point):
            a, b = (int(lut[r]) for r in part.ends(cut))
            if a != b:
                lo, hi = min(a, b), max(a, b)
                lut[lut == hi] = lo
                merged = True
    if not merged:
        return part
    return repartition(part, lut[rooms], [])


def centre_doorway(free: npt.NDArray[np.bool_], c: CriticalPoint, res: float) -> CriticalPoint:
    """*c* moved, along its normal, to the middle of the opening it spans.

    A clearance minimum lies anywhere along a door's passage through a thick wall — at either
    end, where a jamb is rounded or a wall is jagged; the doorway is the middle of the passage
    (where a plan draws the door).  The passage runs on along the normal while the free chord
    parallel to the line stays within ``PASSAGE_SLACK`` of the line's width; one running on
    for more than ``MAX_WALL_M`` on either side is no passage through a wall (an alcove, a
    corridor) and the line stays where it is.
    """
    dj, di = float(c.q2[0] - c.q1[0]), float(c.q2[1] - c.q1[1])
    length = float(np.hypot(dj, di))
    if length < 2.0:
        return c
    dj, di = dj / length, di / length
    nj, ni = -di, dj
    ny, nx_ = free.shape
    limit = MAX_WALL_M / res
    ends = []
    for sgn in (1.0, -1.0):
        t = 0.0
        while t < limit:
            jj, ii = c.p[0] + sgn * (t + 1.0) * nj, c.p[1] + sgn * (t + 1.0) * ni
            j_, i_ = int(round(jj)), int(round(ii))
            if not (0 <= j_ < ny and 0 <= i_ < nx_) or not free[j_, i_]:
                break
            if chord(free, jj, ii, dj, di, 2.0 * length) > PASSAGE_SLACK * length + 2.0:
                break
            t += 1.0
        if t >= limit:
            return c  # runs on further than a wall is thick: an alcove or a corridor
        ends.append(sgn * t)
    shift = 0.5 * (ends[0] + ends[1])
    oj, oi = int(round(shift * nj)), int(round(shift * ni))
    if oj == 0 and oi == 0:
        return c
    p = (c.p[0] + oj, c.p[1] + oi)
    if not (0 <= p[0] < ny and 0 <= p[1] < nx_) or not free[p]:
        return c
    return CriticalPoint(p=p, q1=(c.q1[0] + oj, c.q1[1] + oi), q2=(c.q2[0] + oj, c.q2[1] + oi),
                         clearance=c.clearance, width=c.width, prominence=c.prominence,
                         edge=c.edge, source=c.source)


def map_partition(space: Space, *, settings: TopologySettings | None = None,
                  what: str = "the space") -> tuple[
        Space, Partition, list[CriticalPoint], Skeleton, nx.MultiGraph, nx.MultiGraph]:
    """The map-mode partition of the free space of *space* (no cropping, no objects).

    Passable space (:func:`passable`) → skeleton → clearance-minimum critical lines (paper §5,
    Fig. 11) on openings up to ``WIDE_OPENING`` door widths, on the full and the once-pruned
    skeleton graph → doorway decision (:func:`treadmap.topology.regions.decide`) →
    wall-continuation cuts (:mod:`treadmap.topology.mapmode_walls`) → corridor cross-sections
    merged (:func:`merge_cross_sections`) → corridor mouths split and corridor runs joined
    (:mod:`treadmap.topology.mapmode_mouths`) → doorways centred in their openings.

    Returns the passable space the stages ran on, the partition, the critical points, the
    skeleton, the full skeleton graph and the backbone. Raises
    :class:`~treadmap.errors.TopologyError` (naming *what*) when no free space is passable.
    """
    st = settings if settings is not None else TopologySettings()
    door_width = WIDE_OPENING * float(st.door_width)
    min_room_area = float(st.min_room_area)
    door_ratio = float(getattr(st, "door_ratio", DEFAULT_DOOR_RATIO))
    space = drop_specks(replace(space, free=passable(space.free, space.res)),
                        min_area_m2=min_room_area)
    if not space.free.any():
        raise TopologyError(f"{what} has no free space a person fits through (openings "
                            f"narrower than {MIN_DOOR_WIDTH_M} m)")
    pts, skel, g, backbone = map_critical_points(space, max_clearance=door_width / 2)
    labels, cuts = cut_regions(space, pts)
    part = decide(space, skel, labels, cuts, door_ratio=door_ratio, min_room_area=min_room_area)
    part = wall_cuts(space, part, min_room_area=min_room_area)
    part = merge_cross_sections(space.free, part, pts)
    part = corridor_mouths(skel.clearance, part, space.res, door_ratio=door_ratio,
                           min_room_area=min_room_area)
    part = merge_corridor_runs(skel.clearance, part, space.res, door_ratio=door_ratio)
    for k in part.doors:
        part.cuts[k].point = centre_doorway(space.free, part.cuts[k].point, space.res)
    return space, part, pts, skel, g, backbone


def analyse_plan(plan: FloorPlan, *, settings: TopologySettings | None = None) -> TopologyResult:
    """Every product of the topology stage for a floor plan (see :class:`TopologyResult`).

    The plan's free space, cropped to its bounding box, is partitioned by
    :func:`map_partition`; objects are found inside the regions.
    """
    if not plan.free.any():
        raise TopologyError(f"floor plan {plan.name or '?'} has no free pixel")
    base = crop_to_free(plan_space(plan), margin_m=CROP_MARGIN_M)
    space, part, pts, skel, g, backbone = map_partition(
        base, settings=settings, what=f"floor plan {plan.name or '?'}")
    objs = find_objects(space, part.rooms, min_area_m2=MIN_OBJECT_M2)
    res = TopologyResult(space=space, skeleton=skel, graph=g, backbone=backbone, critical=pts,
                         partition=part, objects=objs)
    res.topology = to_topology(res, mode="map")
    return res


def segment_plan(plan: FloorPlan, *, settings: TopologySettings | None = None) -> Topology:
    """Rooms, doorways, objects and backbone of an occupancy map (map mode)."""
    return analyse_plan(plan, settings=settings).topology
