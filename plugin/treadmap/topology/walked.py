"""Doorways of walked space: the lanes closed into a map and segmented as one (movement mode).

The bridge and pair doorways of :mod:`treadmap.topology.movement` read how the lanes are
organised. A room whose lanes join the rest by more paths than its doors — parallel lanes
through one door, a loop through it, lanes along both sides of a desk block — hangs off the
rest by no bridge, and stays merged with its neighbour. Closed over the gaps between its lanes
(narrower than ``WALK_GAP_M``), the same room's walked floor narrows at its door as a room on
a map does; the map-mode segmentation (:func:`treadmap.topology.mapmode.map_partition`:
clearance minima of the skeleton with the bottleneck test, paper §5 Fig. 11, wall
continuations, corridor mouths) finds that door. Its doorways are added to the lane partition
where one splits a region into two parts that each span a room and no doorway is already near.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi

from treadmap.config import TopologySettings
from treadmap.errors import TopologyError
from treadmap.topology.critical import CriticalPoint, line_pixels
from treadmap.topology.regions import Cut, Partition, line_flow
from treadmap.topology.space import Space, closed_over

#: Gaps between lanes narrower than this are walked floor (a room's lanes lie closer; a wall
#: between two lanes is a whole cell of 0.3 m and kept apart only where nobody crosses it).
WALK_GAP_M = 0.9
#: A doorway of walked space nearer than this to a doorway already found is the same door.
SAME_DOOR_M = 1.0
_FOUR = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)


def walked_floor(space: Space) -> Space:
    """*space* with its free lanes closed over gaps narrower than ``WALK_GAP_M`` (same raster
    and movement layers)."""
    r = max(1, int(round(WALK_GAP_M / 2.0 / space.res)))
    return Space(free=closed_over(space.free, r), res=space.res, x0=space.x0, y0=space.y0,
                 flow=space.flow, dwell=space.dwell, z=space.z, observed=space.observed,
                 links=space.links)


def _extent(mask: npt.NDArray[np.bool_], res: float) -> float:
    js, is_ = np.nonzero(mask)
    return float(np.hypot(js.max() - js.min() + 1, is_.max() - is_.min() + 1) * res)


def split_at_walked_doors(space: Space, part: Partition, *, floor: Space, min_extent: float,
                          settings: TopologySettings | None = None) -> Partition:
    """*part* with its regions split at the doorways of walked space (module docstring).

    Parameters
    ----------
    space : Space
        Linked space (movement mode); *part* labels its free pixels.
    part : Partition
        The lane partition (bridge, pair and gap doorways).
    floor : Space, keyword-only
        The walked floor (:func:`walked_floor`) on the raster of *space*, made from all seen
        lanes: the specks too small to be space of their own are parts of the rooms' floor.
    min_extent : float, keyword-only
        Both parts of a split region must span this much (metres, bounding-box diagonal): a
        room, not a desk's corner.
    settings : TopologySettings or None, keyword-only
        Door width, smallest room and bottleneck ratio of the map-mode stages.

    Returns
    -------
    Partition
        *part* itself when nothing is split; otherwise a partition whose candidates are its
        regions, holding every doorway of *part* (sides re-read where a region was split) and
        the new ones (confidence 0.4, with their traffic).
    """
    # map mode builds on the pipeline module that calls this one: imported when used
    from treadmap.topology.mapmode import map_partition
    from treadmap.topology.mapmode_walls import region_sides

    try:
        _, mpart, *_ = map_partition(floor, settings=settings, what="walked space")
    except TopologyError:
        return part  # nothing a person fits through: no door to add
    rooms = part.rooms.copy()
    doors = [Cut(point=part.cuts[k].point, a=int(part.room_of[part.cuts[k].a]),
                 b=int(part.room_of[part.cuts[k].b]), door=True,
                 confidence=part.cuts[k].confidence, flow=part.cuts[k].flow)
             for k in part.doors]
    near = [d.point.p for d in doors]
    split: set[int] = set()
    nxt = int(rooms.max()) + 1
    limit = SAME_DOOR_M / space.res
    found = [mpart.cuts[k] for k in mpart.doors
             if mpart.room_of[mpart.cuts[k].a] != mpart.room_of[mpart.cuts[k].b]]
    for cut in sorted(found, key=lambda c: c.point.p):
        cp: CriticalPoint = cut.point
        if any(np.hypot(cp.p[0] - q[0], cp.p[1] - q[1]) < limit for q in near):
            continue
        rr, cc = line_pixels(cp, rooms.shape)
        on = rooms[rr, cc]
        on = on[on > 0]
        if on.size == 0:
            continue
        lb = int(np.bincount(on).argmax())
        region = rooms == lb
        region[rr, cc] = False
        lab, n = ndi.label(region, structure=_FOUR)
        if n < 2:
            continue  # the lanes pass around the line: it does not cut the region
        sizes = np.bincount(lab.ravel())
        sizes[0] = 0
        big, second = (int(v) for v in np.argsort(-sizes, kind="stable")[:2])
        if min(_extent(lab == big, space.res), _extent(lab == second, space.res)) < min_extent:
            continue
        rooms[lab == second] = nxt
        split |= {lb, nxt}
        doors.append(Cut(point=cp, a=lb, b=nxt, door=True, confidence=0.4,
                         flow=line_flow(space, rr, cc)))
        near.append(cp.p)
        nxt += 1
    if not split:
        return part
    cuts: list[Cut] = []
    for d in doors:
        if d.a in split or d.b in split:
            sides = region_sides(rooms, d.point)
            if sides is not None:
                d = Cut(point=d.point, a=sides[0], b=sides[1], door=True,
                        confidence=d.confidence, flow=d.flow)
        cuts.append(d)
    return Partition(candidates=rooms, rooms=rooms, cuts=cuts, doors=list(range(len(cuts))),
                     room_of=np.arange(int(rooms.max()) + 1, dtype=np.int32))
