"""Doorways of walked space: the lanes closed into a map and segmented as one (movement mode).

The bridge and triple doorways of :mod:`treadmap.topology.movement` read how the lanes are
organised. A room whose lanes join the rest by more paths than its doors — parallel lanes
through one door, a loop through it, lanes along both sides of a desk block — hangs off the
rest by no bridge, and stays merged with its neighbour. Closed over the gaps between its lanes
(narrower than ``WALK_GAP_M``), the same room's walked floor narrows at its door as a room on
a map does; the map-mode segmentation (:func:`treadmap.topology.mapmode.map_partition`:
clearance minima of the skeleton with the bottleneck test, paper §5 Fig. 11, wall
continuations, corridor mouths) finds that door. Its doorways no wider than a door are cut into
the lane partition; a region falling into parts that each span a room is split at them.

The same closing turns the lanes through one door — parallel, or looping through it — into one
passage, so a room entered by several lanes hangs off the walked floor by a bridge of its
skeleton graph (:func:`walked_doors`): the bridge test of
:func:`treadmap.topology.movement.bridge_doors`, asked only for rooms with none further in, and
with the seat test for small offices walked in a single short lane.

A room visited briefly along one lane, with nobody seated, passes none of these tests: the lane
into it is a spur of the corridor like any lane to a place where people stand. But people
walking along a corridor cover its floor up to its walls, so the corridor's walked floor is a
band with straight edges, and a lane leaving the band through its edge passes a wall there — a
door (:func:`wall_line_doors`, the movement-mode counterpart of map mode's wall continuations,
:mod:`treadmap.topology.mapmode_walls`), whatever the angle of the wall. On the 14 dev plans it
adds +0.006 / +0.007 mean best IoU and +0.006 / +0.009 doorway F1 (seeds 1 / 2). The room it
leads into stays however small its lanes are, as a seated room does (also where another stage
found the doorway there already and the crossing confirms it, :func:`wall_confirmed`), and is
not merged with the region across for touching it along a wide contact elsewhere
(:func:`~treadmap.topology.movement.merge_wide_openings`): +0.010 / +0.004 mean best IoU and
+0.009 / +0.003 adjacency F1 together.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi
from scipy.spatial import cKDTree

from treadmap.config import TopologySettings
from treadmap.errors import TopologyError
from treadmap.topology.critical import CriticalPoint, line_pixels
from treadmap.topology.graph import skeleton_graph
from treadmap.topology.movement import (
    SEAT_RATIO,
    bridge_doors,
    near_rejoined,
    pieces_round_line,
    touches_rejoined,
)
from treadmap.topology.regions import Cut, Partition, line_flow
from treadmap.topology.skeleton import skeleton_of
from treadmap.topology.space import FOUR, Space, box_extent, closed_over

#: Gaps between lanes narrower than this are walked floor: a room's lanes lie closer. A thin
#: wall with lanes along both faces closes over too — the walked floor only adds doorways to
#: the lane partition, which keeps that wall.
WALK_GAP_M = 0.9
#: A doorway of walked space nearer than this to a doorway already found is the same door.
SAME_DOOR_M = 1.0
#: Sighted with error σ per axis, a lane's walked floor spreads about ±2σ round where people
#: walked, so it is at least this many σ wide: a narrowing of walked floor that is narrower is
#: the ragged edge of the error, not the jambs of a door (:func:`split_at_walked_doors`); so
#: are narrower lanes of linked space without a wall seen beside them
#: (:func:`treadmap.topology.pipeline.analyse`); see :func:`narrowest_lane`.
NOISE_SPREAD_SIGMAS = 4.0


def narrowest_lane(space: Space) -> float:
    """The narrowest a lane of *space* seen with its positioning noise can be (metres):
    ``NOISE_SPREAD_SIGMAS`` times ``space.noise``; 0 when the noise is unknown.

    >>> narrowest_lane(Space(free=np.zeros((1, 1), dtype=bool), res=0.15, noise=0.12))
    0.48
    """
    return NOISE_SPREAD_SIGMAS * space.noise


def walked_floor(space: Space) -> Space:
    """*space* with its free lanes closed over gaps narrower than ``WALK_GAP_M`` (same raster
    and movement layers), less the spread positioning noise adds.

    Sighted with error of standard deviation ``space.noise`` per axis, each lane's links reach
    about that much further to either side, so the gaps between lanes — across a thin wall
    too — are twice that narrower, and the closing's radius is that much smaller. (On the 14
    dev plans' week with 0.3 m r95 error, σ ≈ 0.12 m, the radius 0.3 m instead of 0.45 m
    raised mean best IoU from 0.602 to 0.631, doorway F1 from 0.362 to 0.420 and adjacency
    F1 from 0.765 to 0.854; at Bat accuracy, σ ≈ 0.01 m, it stays 0.45 m, where the smaller
    radius lost on one seed of two.)

    >>> import numpy as np
    >>> free = np.zeros((12, 14), dtype=bool)
    >>> free[:, 3] = free[:, 9] = True          # two lanes 0.9 m apart (0.15 m pixels)
    >>> int(walked_floor(Space(free=free, res=0.15)).free[6].sum())  # one floor across
    7
    >>> int(walked_floor(Space(free=free, res=0.15, noise=0.12)).free[6].sum())  # two lanes
    2
    """
    r = max(1, int(round((WALK_GAP_M / 2.0 - space.noise) / space.res)))
    return replace(space, free=closed_over(space.free, r))


@dataclass(slots=True)
class WalkedFloor:
    """The map-mode segmentation of walked floor (:func:`segment_walked_floor`).

    Attributes
    ----------
    passable : Space
        The walked floor a person fits through, as the map-mode stages ran on it.
    partition : Partition
        Its map-mode partition (doorways: clearance minima passing the bottleneck test, wall
        continuations, corridor mouths).
    """

    passable: Space
    partition: Partition


def segment_walked_floor(floor: Space, *,
                         settings: TopologySettings | None = None) -> WalkedFloor | None:
    """Segment *floor* (:func:`walked_floor`) with the map-mode stages; None when no free
    space of it is passable (nothing a person fits through)."""
    # map mode builds on the pipeline module that calls this one: imported when used
    from treadmap.topology.mapmode import map_partition

    try:
        passable, part, *_ = map_partition(floor, settings=settings, what="walked space")
    except TopologyError:
        return None
    return WalkedFloor(passable=passable, partition=part)


def walked_doors(space: Space, known: list[CriticalPoint], *, max_width: float,
                 min_area_m2: float, rooms_at: Sequence[tuple[int, int]] = (),
                 floor: Space | None = None) -> list[CriticalPoint]:
    """Doorways of rooms hanging off the walked floor by one passage (module docstring).

    The walked floor of *space* (:func:`walked_floor`: of the lanes the regions are found on,
    every lane kept, however narrow — a small office is often walked in one) without its
    pieces smaller than *min_area_m2*; the bridge doorways of its skeleton graph
    (:func:`~treadmap.topology.movement.bridge_doors`: rooms with no room further in, with the
    seat test) that do not cross a corridor — a passage as wide beside the line as at it
    (:func:`~treadmap.topology.mapmode.cross_section`; a seated room's single lane is, and is
    kept) — and lie farther than ``SAME_DOOR_M`` from every doorway in *known*.

    *rooms_at* are pixels of doorways the lanes cut off rooms by (bridges): a part of the walked
    floor holding one is no leaf — a dead-end corridor closes into one lane with the room at
    its end. The walked floor lies on the raster of *space*, so the lines cut its lanes as
    they are. *floor* is ``walked_floor(space)`` where the caller has it already.

    Examples
    --------
    Two lanes 0.45 m apart through one doorway into a room off a corridor lane: no bridge of
    the lanes (they form a loop), but one of the walked floor, where they close into one
    passage.

    >>> import numpy as np
    >>> from treadmap.topology.space import Space
    >>> free = np.zeros((50, 140), dtype=bool)
    >>> free[5:7, 5:135] = True                 # the corridor lane, 19.5 m
    >>> free[7:16, 66:68] = free[7:16, 71:73] = True
    >>> for k in range(16, 46, 5):              # the room's lanes, 7.5 m × 4.5 m
    ...     free[k:k + 2, 45:95] = True
    >>> free[16:46, 45:47] = free[16:46, 93:95] = True
    >>> space = Space(free=free, res=0.15, dwell=free.astype(float))
    >>> [(c.p, c.width) for c in walked_doors(space, [], max_width=1.5, min_area_m2=1.0)]
    [((15, 69), 1.2)]
    """
    # both build on the pipeline module that calls this one: imported when used
    from treadmap.topology.mapmode import cross_section
    from treadmap.topology.pipeline import drop_specks

    floor = drop_specks(walked_floor(space) if floor is None else floor,
                        min_area_m2=min_area_m2)
    skel = skeleton_of(floor)
    # a room off the corridor someone sits in is kept however small, as on the lanes
    doors = bridge_doors(skeleton_graph(skel, floor.res), skel, floor, max_width=max_width,
                         leaves_only=True, rooms_at=rooms_at, seat_ratio=SEAT_RATIO,
                         seat_marks=SEAT_RATIO,
                         floor_clearance=skel.clearance)
    return apart_from([c for c in doors if c.seated or not cross_section(floor.free, c)],
                       known, SAME_DOOR_M / floor.res)


def _near(found: Sequence[CriticalPoint], known: Sequence[CriticalPoint],
          limit: float) -> list[bool]:
    """For each doorway of *found*, whether one of *known* lies within *limit* pixels of it
    (the same door found again)."""
    if not known or not found:
        return [False] * len(found)
    dist = cKDTree(np.asarray([c.p for c in known], dtype=np.float64)).query(
        np.asarray([c.p for c in found], dtype=np.float64), distance_upper_bound=limit)[0]
    return [bool(d <= limit) for d in dist]


def apart_from(found: list[CriticalPoint], known: Sequence[CriticalPoint],
               limit: float) -> list[CriticalPoint]:
    """The doorways of *found* farther than *limit* pixels from every one in *known* (nearer,
    they are the same door found again), in their order.

    Examples
    --------
    >>> from treadmap.topology.critical import CriticalPoint
    >>> def line(j, i):
    ...     return CriticalPoint(p=(j, i), q1=(j, i - 3), q2=(j, i + 3), clearance=0.45,
    ...                          width=0.9, prominence=0.0, edge=(-1, -1, -1))
    >>> [c.p for c in apart_from([line(10, 17), line(10, 30)], [line(10, 10)], 8.0)]
    [(10, 30)]
    """
    return [c for c, n in zip(found, _near(found, known, limit), strict=True) if not n]


#: Walked floor at least this deep behind a wall line: a band of lanes closed into floor (a
#: corridor walked along), deeper than the one lane a line along its edge would be.
BAND_M = 0.75
#: The band's edge runs straight for at least this far on both sides of a lane crossing it...
EDGE_M = 1.0
#: ... along at least this share of that length (the edge of walked floor is jagged by a pixel
#: or two where people walked less near the wall; within ``EDGE_JAG_PX`` rows of the line).
EDGE_SHARE = 0.8
EDGE_JAG_PX = 3
#: The lane crossing the line reaches at least this far beyond it: into a room, not a dent.
BEYOND_M = 1.0
#: People keep their half body's width (about 0.25 m) off a wall's face, so the walked floor
#: of a corridor ends that far in front of the wall; the door is in the wall, beyond the
#: band's edge. The doorway line of a crossing is set back this far past the edge (metres).
#: On the 14 dev plans the real doors lay a median 0.38 m past the edge along the lane
#: (seed 1, 52 crossings within 1.5 m of one). Seeds 1 / 2, against the line at the edge:
#: 0.15 m: doorway F1 +0.003 / -0.003; 0.3 m: +0.007 / +0.005 (mean IoU +0.001 / +0.004,
#: adjacency F1 -0.002 / +0.005); 0.45 m: +0.009 / 0.000 (mean IoU 0.000 / +0.002).
WALL_SETBACK_M = 0.3
#: Walls at other angles are looked for in views of the raster turned by multiples of this
#: (degrees): a wall within half a step of a view's rows or columns drifts by at most
#: ``OBLIQUE_EDGE_M`` · tan 7.5° ≈ 0.26 m along its edge, within ``EDGE_JAG_PX`` pixels at
#: the 0.15 m raster.
OBLIQUE_STEP_DEG = 15.0
#: In a view at an angle the building's walls do not mainly run at, the band's edge must run
#: straight this far on both sides of the lane (metres, twice ``EDGE_M``): turning by nearest
#: pixel jags every edge, and five more views give the edge of walked floor more chances to
#: look straight by accident — an open hall walked along its diagonals (Freiburg 101). On the
#: 14 dev plans (seed 1) 1.0 m in every turned view gave mean best IoU +0.012 but doorway F1
#: -0.018, recall -0.010; 2.0 m adds only the walls of the pentagonal office_e and one of
#: lab_d.
OBLIQUE_EDGE_M = 2.0
#: An edge of walked floor straight for this far (metres) is a wall: a corridor's side, not the
#: rim of a lane's blob. A view's walls are the total length of such edges along its rows and
#: columns (:func:`_straight_edges_m`).
WALL_RUN_M = 3.0
#: Views whose walls add up to at least this share of the most in any view are the angles the
#: building's walls mainly run at (two for a pentagon, one for most buildings, whose walls are
#: square to each other): there the band's edge need run straight only ``EDGE_M``. Seed 1
#: with the building turned by 0° / 30° / 45° (``tools/topoloop.py --turn``), against
#: ``EDGE_M`` for the raster's own rows and columns only: mean best IoU +0.002 / +0.010 /
#: +0.001, doorway F1 +0.003 / +0.030 / +0.003; seed 2 +0.003 / +0.002.
MAIN_WALLS_SHARE = 0.75


def _run_up(w: npt.NDArray[np.bool_], n: int) -> npt.NDArray[np.bool_]:
    """Free pixels of *w* from which a straight run of *n* free pixels (itself included) goes
    towards row 0."""
    out = w.copy()
    for k in range(1, n):
        out[k:] &= w[:-k]
        out[:k] = False
    return out


def _reach_down(w: npt.NDArray[np.bool_], n: int) -> npt.NDArray[np.bool_]:
    """Free pixels of *w* from which an 8-connected path of free pixels runs on for *n* rows
    (itself included) away from row 0: a lane, straight or slanting, goes on from there.

    >>> w = np.zeros((6, 5), dtype=bool)
    >>> w[1, 2] = w[2, 1] = w[3, 2] = w[4, 3] = True       # a slanting lane, 4 rows
    >>> np.argwhere(_reach_down(w, 4)).tolist(), np.argwhere(_reach_down(w, 5)).tolist()
    ([[1, 2]], [])
    """
    out = w.copy()
    for _ in range(1, n):
        below = np.zeros_like(out)
        below[:-1] = out[1:]
        near = below.copy()
        near[:, 1:] |= below[:, :-1]
        near[:, :-1] |= below[:, 1:]
        out = w & near
    return out


def _crossings(w: npt.NDArray[np.bool_], res: float, max_px: int,
               edge_m: float = EDGE_M) -> list[tuple[int, int, int]]:
    """``(j, a, b)``: lanes crossing, between columns ``a`` and ``b``, a straight edge of a
    band of walked floor *w* at row ``j``, the band on the side of row 0, the edge straight
    for *edge_m* on both sides (:func:`wall_line_doors`)."""
    ny, nx_ = w.shape
    band, side = int(round(BAND_M / res)), int(round(edge_m / res))
    beyond = int(round(BEYOND_M / res))
    if ny < 2 * EDGE_JAG_PX + 1 or nx_ < 2 * side + 1:
        return []
    deep = _run_up(w, band)
    onward = _reach_down(w, beyond)
    jag = EDGE_JAG_PX
    js = np.arange(jag, ny - jag)
    near = np.zeros((len(js), nx_), bool)
    for k in range(1, jag + 1):
        near |= deep[js - k]
    # an edge: the band just before the line, nothing walked just after it
    edge = near & ~w[js + 1] & ~w[js + 2]
    # a crossing: walked floor through the line that runs on beyond it
    cross = w[js] & w[js + 1] & w[js + 2] & onward[js + 1]
    pad = np.zeros((len(js), 1), bool)
    step = np.diff(np.hstack([pad, cross, pad]).astype(np.int8), axis=1)
    rows_a, a = np.nonzero(step == 1)
    rows_b, b = np.nonzero(step == -1)  # same order: runs alternate start, end in each row
    ok = ((b - a) <= max_px) & (a >= side) & (b + side <= nx_)
    cs = np.hstack([np.zeros((len(js), 1), np.int32), np.cumsum(edge, axis=1, dtype=np.int32)])
    r, a, b = rows_a[ok], a[ok], b[ok]
    left = cs[r, a] - cs[r, a - side]
    right = cs[r, b + side] - cs[r, b]
    good = (left >= EDGE_SHARE * side) & (right >= EDGE_SHARE * side)
    # a lane crosses the jagged edge on a few rows in turn: the first (nearest the band) counts
    out: list[tuple[int, int, int]] = []
    first = 0  # crossings are in row order: those before *first* lie too many rows back
    for q, x, y in zip(r[good].tolist(), a[good].tolist(), b[good].tolist(), strict=True):
        j = int(js[q])
        while first < len(out) and out[first][0] < j - 2 * jag:
            first += 1
        if not any(x < pb and pa < y for _, pa, pb in out[first:]):
            out.append((j, x, y))
    return out


def wall_line_doors(space: Space, known: Sequence[CriticalPoint], *, max_width: float,
                    floor: Space | None = None,
                    crossings: Sequence[CriticalPoint] | None = None) -> list[CriticalPoint]:
    """Doorways where a lane crosses the straight edge of a band of walked floor.

    People walking along a corridor cover its floor up to its walls, so the walked floor
    (:func:`walked_floor`) of a corridor is a band with straight edges; a lane leaving it
    through an edge passes a wall, hence a door. The room behind it may be walked by that one
    lane and show no bottleneck, no bridge of its own size and no seat (a short visit) — it is
    found here, as map mode continues a wall across an opening
    (:mod:`treadmap.topology.mapmode_walls`). A crossing counts where the band is at least
    ``BAND_M`` deep, its edge straight (within ``EDGE_JAG_PX`` pixels) for ``EDGE_M`` on both
    sides of the lane along ``EDGE_SHARE`` of that, the lane no wider than *max_width* at the
    line and reaching ``BEYOND_M`` past it. Edges are looked for along the raster's rows and
    columns, facing all four ways (walls of most buildings run so), then at other angles in
    turned views (:func:`wall_crossings`). The doorway line runs
    along the edge, set back ``WALL_SETBACK_M`` past it into the wall, across the lane of
    *space* there; doorways within ``SAME_DOOR_M`` of one in
    *known* or of one found before (in pixel order) are the same door. *floor* is
    ``walked_floor(space)`` and *crossings* ``wall_crossings(space, ...)`` where the caller
    has them already.

    Examples
    --------
    A corridor walked 1.5 m deep along its 18 m (rows 5-14), and one lane leaving it through
    its edge for 1.5 m (no room by its own size, nobody sat): the doorway lies across the lane
    0.3 m past the edge, in the wall.

    >>> import numpy as np
    >>> from treadmap.topology.space import Space
    >>> free = np.zeros((40, 130), dtype=bool)
    >>> free[5:15, 5:125] = True                # the corridor, walked solid
    >>> free[15:25, 60:62] = True               # a lane 1.5 m into a room
    >>> space = Space(free=free, res=0.15, dwell=free.astype(float))
    >>> [(c.p, c.q1, c.q2, round(c.width, 2)) for c in wall_line_doors(space, [], max_width=1.5)]
    [((17, 61), (17, 59), (17, 62), 0.45)]

    A lane leaving a single lane (no band) or the end of the corridor (no edge beside it) is
    no doorway:

    >>> free = np.zeros((40, 130), dtype=bool)
    >>> free[5:7, 5:125] = True
    >>> free[7:25, 60:62] = True
    >>> wall_line_doors(Space(free=free, res=0.15), [], max_width=1.5)
    []
    """
    limit = SAME_DOOR_M / space.res
    if crossings is None:
        crossings = wall_crossings(space, max_width=max_width, floor=floor)
    found = apart_from(list(crossings), known, limit)
    out: list[CriticalPoint] = []
    for c in found:
        if all(np.hypot(c.p[0] - o.p[0], c.p[1] - o.p[1]) > limit for o in out):
            out.append(c)
    return out


def wall_crossings(space: Space, *, max_width: float,
                   floor: Space | None = None) -> list[CriticalPoint]:
    """Every line where a lane crosses the straight edge of a band of walked floor, sorted by
    pixel — one per crossing, the same opening possibly several times (the tests and the line
    of :func:`wall_line_doors`, which keeps one per door). Each is ``walled``: the region its
    lane enters stays however small, as where a crossing confirms another stage's doorway
    (:func:`wall_confirmed`). Seeds 1 / 2 against unwalled new doorways: mean IoU +0.003 /
    +0.003, adjacency F1 +0.005 / +0.001, doorway F1 +0.001 / +0.001, recall -0.003 /
    -0.002 (a crossing inside a room walked solid near its door keeps a sliver).

    Edges are looked for along the rows and columns of the raster, then of views of it turned
    by ``OBLIQUE_STEP_DEG`` at a time (:func:`_turned_view`): walls at any angle — a
    pentagonal building, a diagonal wing, a building lying askew in the positioning frame. In
    the views that see the most wall (``MAIN_WALLS_SHARE``, :func:`_straight_edges_m`: the
    angles the building's walls mainly run at) the band's edge must run straight for
    ``EDGE_M``, elsewhere for ``OBLIQUE_EDGE_M``; a crossing found again in a later view
    within ``SAME_DOOR_M`` of one found before is that one again. On the 14 dev plans (seeds
    1 / 2), against the raster's own rows and columns alone: mean best IoU +0.012 / +0.009,
    adjacency F1 +0.016 / +0.010, doorway F1 +0.005 / +0.012 (office_e, walled at five
    angles: +0.109 / +0.121 mean IoU), precision 0.000 / 0.000, recall -0.001 / -0.002.

    Examples
    --------
    A corridor band 1.5 m deep along a wall at 36° and a lane 0.3 m wide leaving it across
    that wall for 1.5 m: one crossing, 0.3 m past the band's edge, across the lane.

    >>> import numpy as np
    >>> from treadmap.topology.space import Space
    >>> jj, ii = np.mgrid[0:160, 0:160].astype(float)
    >>> t = np.radians(36.0)
    >>> along = (ii - 80) * np.cos(t) + (jj - 80) * np.sin(t)
    >>> across = (jj - 80) * np.cos(t) - (ii - 80) * np.sin(t)
    >>> free = (np.abs(along) <= 60) & (across >= -10) & (across < 0)   # the band, 18 m
    >>> free |= (np.abs(along) < 1.0) & (across >= 0) & (across < 10)   # the lane
    >>> [c] = wall_crossings(Space(free=free, res=0.15), max_width=1.5)
    >>> q = np.subtract(c.p, (80, 80))
    >>> past = float(q[0] * np.cos(t) - q[1] * np.sin(t)) * 0.15   # metres past the edge
    >>> bool(0.15 <= past <= 0.6), bool(c.width <= 0.6)
    (True, True)
    """
    res = space.res
    w0 = (walked_floor(space) if floor is None else floor).free
    max_px = int(np.floor(max_width / res))
    views = [_View(w0, space.free)] + [
        _turned_view(w0, space.free, float(deg), res)
        for deg in np.arange(OBLIQUE_STEP_DEG, 90.0 - 1e-9, OBLIQUE_STEP_DEG)]
    walls = [_straight_edges_m(v.walked, res) for v in views]
    found: list[CriticalPoint] = []
    for view, wall_m in zip(views, walls, strict=True):
        main = wall_m >= MAIN_WALLS_SHARE * max(walls)
        lines = view.back(_crossing_lines(view.walked, view.free, res, max_px,
                                          EDGE_M if main else OBLIQUE_EDGE_M))
        # a crossing seen again in a later view, within SAME_DOOR_M of one found, is that one
        found += apart_from(lines, found, SAME_DOOR_M / res)
    found.sort(key=lambda c: (c.p, c.q1, c.q2))
    return found


def _crossing_lines(w0: npt.NDArray[np.bool_], free: npt.NDArray[np.bool_], res: float,
                    max_px: int, edge_m: float) -> list[CriticalPoint]:
    """The lines of :func:`wall_crossings` for edges along the rows and columns of walked
    floor *w0*, across the lanes of *free* (same raster)."""
    setback = int(round(WALL_SETBACK_M / res))
    found: list[CriticalPoint] = []
    # the four ways an edge can face: rows or columns, the band before or after the line
    for transpose in (False, True):
        for flip in (False, True):
            w = w0.T if transpose else w0
            f = free.T if transpose else free
            if flip:
                w, f = w[::-1], f[::-1]
            for j0, a, b in _crossings(np.ascontiguousarray(w), res, max_px, edge_m):
                # the lane of *space* in the wall: the first row from the band's edge set back
                # by WALL_SETBACK_M outwards where the lanes through the crossing are no wider
                # than a door (the walked floor's edge is jagged: failing that, the first one
                # inwards)
                back = j0 + setback
                rows = [*range(back, min(back + EDGE_JAG_PX + 1, f.shape[0])),
                        *range(back - 1, max(j0 - EDGE_JAG_PX, 0) - 1, -1)]
                for j in rows:
                    cols = np.flatnonzero(f[j, a:b]) + a
                    if len(cols) == 0:
                        continue
                    mid = int(cols[len(cols) // 2])
                    lo = mid
                    while lo > 0 and f[j, lo - 1]:
                        lo -= 1
                    hi = mid
                    while hi < f.shape[1] - 1 and f[j, hi + 1]:
                        hi += 1
                    if hi - lo + 1 <= max_px:
                        break
                else:
                    continue
                if lo == 0 or hi == f.shape[1] - 1:
                    continue
                jj = f.shape[0] - 1 - j if flip else j
                pts = [(jj, mid), (jj, lo - 1), (jj, hi + 1)]
                if transpose:
                    pts = [(q[1], q[0]) for q in pts]
                width = float(hi - lo + 2) * res
                found.append(CriticalPoint(p=pts[0], q1=pts[1], q2=pts[2], clearance=width / 2,
                                           width=width, prominence=0.0, edge=(-1, -1, -1),
                                           walled=True, source="wall"))
    return found


def _straight_edges_m(w: npt.NDArray[np.bool_], res: float) -> float:
    """Total length (metres) of the edges of walked floor *w* along its rows and columns,
    facing all four ways, that run straight (within ``EDGE_JAG_PX`` pixels) for at least
    ``WALL_RUN_M``, the band at least ``BAND_M`` deep before them: how much wall a view
    sees."""
    band, run = int(round(BAND_M / res)), WALL_RUN_M / res
    total = 0
    for transpose in (False, True):
        for flip in (False, True):
            v = w.T if transpose else w
            v = np.ascontiguousarray(v[::-1] if flip else v)
            edge = np.zeros_like(v)
            edge[:-2] = _run_up(v, band)[:-2] & ~v[1:-1] & ~v[2:]
            jagged = edge.copy()
            for k in range(1, EDGE_JAG_PX + 1):
                jagged[k:] |= edge[:-k]
            # runs along the rows: a column of False between rows keeps them apart
            flat = np.pad(jagged, ((0, 0), (1, 1))).ravel().astype(np.int8)
            step = np.diff(flat)
            lengths = np.flatnonzero(step == -1) - np.flatnonzero(step == 1)
            total += int(lengths[lengths >= run].sum())
    return float(total) * res


@dataclass
class _View:
    """Walked floor and lanes on a raster, turned or not (:func:`_turned_view`); *back* puts
    lines found in the view on the raster it was turned from."""

    walked: npt.NDArray[np.bool_]
    free: npt.NDArray[np.bool_]
    back: Callable[[list[CriticalPoint]], list[CriticalPoint]] = lambda lines: lines


def _turned_view(w0: npt.NDArray[np.bool_], free: npt.NDArray[np.bool_], deg: float,
                 res: float) -> _View:
    """The view of *w0* and *free* (*res* m/px) turned by *deg* degrees, cut to the floor's
    box.

    The view is resampled by nearest pixel (:func:`scipy.ndimage.affine_transform`). Back on
    the raster, a line's centre must fall on a lane of *free*; each end moves outwards along
    the line to the first pixel off the lanes (within ``EDGE_JAG_PX`` + 2 pixels; else no
    line)."""
    t = np.radians(deg)
    rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    ny, nx_ = free.shape
    shape = (int(np.ceil(abs(ny * rot[0, 0]) + abs(nx_ * rot[1, 0]))) + 2,
             int(np.ceil(abs(ny * rot[1, 0]) + abs(nx_ * rot[0, 0]))) + 2)
    # view pixel o shows raster pixel rot @ o + offset (both turned about their centres)
    offset = np.array([(ny - 1) / 2.0, (nx_ - 1) / 2.0]) - rot @ np.array(
        [(shape[0] - 1) / 2.0, (shape[1] - 1) / 2.0])
    # both masks turned at once, as the two bits of one raster
    both = ndi.affine_transform(w0.astype(np.uint8) | (free.astype(np.uint8) << 1), rot,
                                offset=offset, output_shape=shape, order=0)
    vw, vf = (both & 1) > 0, (both & 2) > 0
    # most of a turned view is the canvas round the floor: only the floor's box is searched
    rows, cols = np.flatnonzero((vw | vf).any(axis=1)), np.flatnonzero((vw | vf).any(axis=0))
    if len(rows) == 0:
        return _View(vw[:0, :0], vf[:0, :0])
    r0, c0 = max(int(rows[0]) - 2, 0), max(int(cols[0]) - 2, 0)
    box = np.s_[r0:int(rows[-1]) + 3, c0:int(cols[-1]) + 3]

    def at(q: tuple[int, int]) -> npt.NDArray[np.float64]:
        # where view pixel *q* (of the box) lies on the raster
        return np.asarray(rot @ (np.asarray(q, dtype=np.float64) + (r0, c0)) + offset)

    def off_lanes(e: npt.NDArray[np.float64], p: npt.NDArray[np.int64]) -> tuple[int, int] | None:
        # from *e* outwards (away from *p*), the first pixel off the lanes of *free*
        d = e - p
        n = float(np.hypot(d[0], d[1]))
        if n == 0.0:
            return None
        for k in range(EDGE_JAG_PX + 3):
            q = np.round(e + k * d / n).astype(np.int64)
            if not (0 <= q[0] < ny and 0 <= q[1] < nx_):
                return None
            if not free[q[0], q[1]]:
                return int(q[0]), int(q[1])
        return None

    def back(lines: list[CriticalPoint]) -> list[CriticalPoint]:
        out: list[CriticalPoint] = []
        for cp in lines:
            p = np.round(at(cp.p)).astype(np.int64)
            if not (0 <= p[0] < ny and 0 <= p[1] < nx_) or not free[p[0], p[1]]:
                continue
            e1, e2 = off_lanes(at(cp.q1), p), off_lanes(at(cp.q2), p)
            if e1 is None or e2 is None:
                continue
            width = float(np.hypot(e1[0] - e2[0], e1[1] - e2[1])) * res
            out.append(CriticalPoint(p=(int(p[0]), int(p[1])), q1=e1, q2=e2,
                                     clearance=width / 2, width=width, prominence=0.0,
                                     edge=(-1, -1, -1), walled=True, source="wall"))
        return out

    return _View(vw[box], vf[box], back)


#: Turns whose views see at least this share of the most wall are on the plateau round the
#: walls' angle (:func:`wall_angle`).
WALL_ANGLE_FLAT = 0.9


def wall_angle(space: Space, *, floor: Space | None = None) -> tuple[float, float, float]:
    """The angle (degrees, in [-45°, 45°)) of the building's main walls to the raster's axes,
    and the walls seen there and along the axes (metres, :func:`_straight_edges_m`).

    The view that sees the most wall, of views turned by ``OBLIQUE_STEP_DEG``; then, of views a
    degree apart within a step of it, the middle of those seeing at least ``WALL_ANGLE_FLAT``
    of the most. An edge counts as straight within ``EDGE_JAG_PX`` pixels over ``WALL_RUN_M``,
    so the angle is good to a few degrees (1-2° on the dev plans turned by 30°, 5° off on
    Freiburg 101): it tells which way the walls run, the walking heading
    (:func:`treadmap.linkage.walking_angle`) refines it where corridors carry the walking.
    ``treadmap tune`` reports both, for ``linkage.angle_deg``.

    Examples
    --------
    A corridor band 1.5 m deep and 18 m long along a wall at 36°:

    >>> jj, ii = np.mgrid[0:160, 0:160].astype(float) - 80
    >>> t = np.radians(36.0)
    >>> along, across = ii * np.cos(t) + jj * np.sin(t), jj * np.cos(t) - ii * np.sin(t)
    >>> free = (np.abs(along) <= 60) & (np.abs(across) < 5)
    >>> angle, there, axes = wall_angle(Space(free=free, res=0.15))
    >>> abs(angle - 36.0) <= 2.0, there > 2 * 15.0 > axes
    (True, True)
    """
    walked = walked_floor(space) if floor is None else floor

    def walls(deg: int) -> float:
        # the view turned by deg, which shows the walls at -deg along its axes
        return walls_along(space, float(-deg), floor=walked)

    step = int(OBLIQUE_STEP_DEG)
    seen = {d: walls(d) for d in range(0, 90, step)}
    best = max(sorted(seen), key=seen.__getitem__)
    near = list(range(best - step, best + step + 1))
    for d in near:
        if d % 90 not in seen:
            seen[d % 90] = walls(d)
    # an edge stays straight within the jag tolerance over a few degrees of turn: the middle
    # of the turns that see nearly the most wall
    top = max(seen[d % 90] for d in near)
    flat = [d for d in near if seen[d % 90] >= WALL_ANGLE_FLAT * top]
    mid = round(float(np.mean(flat)))
    # a view turned by +d (raster rows are y, columns x) shows walls at -d along its axes
    angle = float((45 - mid) % 90 - 45)
    return angle, seen[mid % 90], seen[0]


def walls_along(space: Space, angle_deg: float, *, floor: Space | None = None) -> float:
    """Metres of straight wall (:func:`_straight_edges_m`) the walked floor of *space* shows
    running at *angle_deg* (degrees, anticlockwise) to the raster's axes, or along them.

    Where people walk mostly at one heading, this tells whether walls run that way: along a
    corridor they do, on a diagonal path across a hall they do not
    (:func:`treadmap.alignment.choose_angle`).

    Examples
    --------
    The 36° band of :func:`wall_angle`: its two long edges, seen at 36° and not along the
    axes.

    >>> jj, ii = np.mgrid[0:160, 0:160].astype(float) - 80
    >>> t = np.radians(36.0)
    >>> along, across = ii * np.cos(t) + jj * np.sin(t), jj * np.cos(t) - ii * np.sin(t)
    >>> space = Space(free=(np.abs(along) <= 60) & (np.abs(across) < 5), res=0.15)
    >>> walls_along(space, 36.0) > 2 * 15.0 > walls_along(space, 0.0)
    True
    """
    w0 = (walked_floor(space) if floor is None else floor).free
    # a view turned by +d shows walls at -d along its axes (wall_angle)
    d = float((-angle_deg) % 90.0)
    view = w0 if d == 0.0 else _turned_view(w0, space.free, d, space.res).walked
    return _straight_edges_m(view, space.res)


def wall_confirmed(doors: Sequence[CriticalPoint], crossings: Sequence[CriticalPoint],
                   res: float, *, space: Space | None = None) -> list[CriticalPoint]:
    """*doors* with ``walled`` set on those within ``SAME_DOOR_M`` of a wall crossing
    (:func:`wall_crossings`; *res* is their raster's, m/px), the others as they are.

    A lane leaving a corridor's walked band through its straight edge passes a wall, so the
    lane beyond is a room's however little of it people walked: the region behind such a
    doorway stays, as a seated room's does, when it is smaller than a room's area (a single
    lane 3 m into an office covers under 1 m² of linked space).

    With *space* (the lanes the doorways cut, with their traffic), a doorway also moves to
    the line of its nearest crossing: the door is in the wall (``WALL_SETBACK_M``), where
    another stage, reading where the lanes narrow or branch, often places it up to a metre
    into the room. A crossing moves only the doorway nearest to it (two doors of neighbouring
    rooms can share one), only where its line parts the lanes there (:func:`_parts_lanes`),
    and only where at least as much traffic crosses it
    (:func:`~treadmap.topology.regions.line_flow`: everyone passes through a door, so a line
    fewer are seen to cross — lanes still converging on it — is not the door); else the
    doorway keeps its own line.

    Seeds 1 / 2 against keeping every line: doorway F1 0.537 -> 0.541 / 0.520 -> 0.533, mean
    IoU 0.725 / 0.716 -> 0.717, adjacency F1 0.840 / 0.815 -> 0.816. Without the traffic test
    F1 rose to 0.540 / 0.547, but in the Wuppertal bottleneck (real tracks) the doorway moved
    to the gap's mouth, where 51 of the 75 people were seen to cross; moving every doorway
    within reach lost mean IoU (-0.007 / -0.004).

    Examples
    --------
    >>> from treadmap.topology.critical import CriticalPoint
    >>> def door(j, i):
    ...     return CriticalPoint(p=(j, i), q1=(j, i - 2), q2=(j, i + 2), clearance=0.3,
    ...                          width=0.6, prominence=0.0, edge=(-1, -1, -1))
    >>> [c.walled for c in wall_confirmed([door(15, 60), door(15, 90)], [door(16, 61)], 0.15)]
    [True, False]
    """
    if not crossings or not doors:
        return list(doors)
    limit = SAME_DOOR_M / res
    # one query serves both: the crossings within reach of each doorway, and its nearest one
    tree = cKDTree(np.asarray([c.p for c in crossings], dtype=np.float64))
    dist, idx = tree.query(np.asarray([c.p for c in doors], dtype=np.float64))
    out = [replace(c, walled=True) if d <= limit else c
           for c, d in zip(doors, dist.tolist(), strict=True)]
    if space is None:
        return out
    nearest: dict[int, int] = {}  # crossing -> the doorway nearest to it (ties: the first)
    for q, (d, k) in enumerate(zip(dist.tolist(), idx.tolist(), strict=True)):
        if d <= limit and (k not in nearest or d < dist[nearest[k]]):
            nearest[k] = q
    for k, q in sorted(nearest.items()):
        x = crossings[k]
        if _parts_lanes(space.free, x) and line_flow(space, *line_pixels(x, space.shape)) >= \
                line_flow(space, *line_pixels(doors[q], space.shape)):
            out[q] = replace(out[q], p=x.p, q1=x.q1, q2=x.q2, width=x.width,
                             clearance=x.clearance, walled=True)
    return out


def _parts_lanes(free: npt.NDArray[np.bool_], cp: CriticalPoint) -> bool:
    """Whether the line of *cp* parts the lanes of *free* round it: cut out of a window a few
    pixels larger than the line, the first free pixels 2-4 px off its middle on either side
    (across the line) fall in different 4-connected pieces."""
    u = np.array([cp.q2[0] - cp.q1[0], cp.q2[1] - cp.q1[1]], dtype=np.float64)
    u /= max(float(np.hypot(*u)), 1e-9)
    across = np.array([-u[1], u[0]])
    h = max(abs(cp.q1[0] - cp.q2[0]), abs(cp.q1[1] - cp.q2[1])) + 6
    lab, (j0, i0) = pieces_round_line(free, cp, h)
    pieces = []
    for sign in (1.0, -1.0):
        for t in (2, 3, 4):
            j = int(round(cp.p[0] + sign * t * across[0])) - j0
            i = int(round(cp.p[1] + sign * t * across[1])) - i0
            if 0 <= j < lab.shape[0] and 0 <= i < lab.shape[1] and lab[j, i] > 0:
                pieces.append(int(lab[j, i]))
                break
        else:
            return False
    return pieces[0] != pieces[1]


#: Lanes through one opening lie side by side; the raster between two of them in adjacent
#: cells is their unlinked edge, this many pixels (:func:`across_openings`).
LANE_SEAM_PX = 1


def across_openings(space: Space, doors: Sequence[CriticalPoint], *,
                    max_width: float) -> list[CriticalPoint]:
    """*doors* with each walled line that does not part the lanes extended along itself over
    the lanes beside it that pass the same opening, in their order.

    A wall crossing's line (:func:`wall_crossings`, :func:`wall_confirmed`) spans the lane
    it was found on, between its first pixels off the lanes. People pass a door side by side,
    so several lanes can cross the wall line through one opening, in adjacent cells whose
    edge was never linked: one pixel of unlinked edge (``LANE_SEAM_PX``) between them. The
    lane beside then joins the two sides round the line's end and the line cuts nothing
    (:func:`~treadmap.topology.regions.cut_regions` drops it: the room goes into the
    corridor). Where a walled line does not part the lanes (:func:`_parts_lanes`), it is
    extended at both ends over every further lane that follows such a seam, and the extended
    line, no wider than *max_width* (a door), replaces it when it does part them; other
    lines stay as they are. Lanes side by side span at least one lane seen with the
    positioning error (:func:`narrowest_lane`): narrower, a seam is the error's ragged edge
    of one lane, and the line stays. The extended line's point is the lane pixel on it
    nearest the opening's middle. (Seeds 1 / 2 of the 14 dev plans, four cell phases each:
    mean best IoU +0.004 / 0.000, doorway F1 +0.007 / +0.004, adjacency F1 +0.012 / -0.001,
    precision +0.001 / +0.001, recall 0 / 0; seed 1 under the social force model, and at 2
    Hz with 0.15 m r95 error, within 0.002 on every figure; extending every line, not only
    walled ones: doorway F1 -0.007 on seed 2; over gaps of any width within the walked floor,
    lines ran along open floor across a room's lanes: adjacency F1 -0.045 on lab_ipa, seed 2.)

    Examples
    --------
    Two lanes 0.3 m wide cross a wall line side by side, one unlinked pixel apart, from a
    corridor (rows 0-9) into a room (rows 14-29). The crossing found on the left one cuts
    nothing; extended over the right one, it parts the room from the corridor:

    >>> import numpy as np
    >>> free = np.zeros((30, 60), dtype=bool)
    >>> free[0:10, 0:60] = True                 # the corridor
    >>> free[10:14, 28:30] = free[10:14, 31:33] = True
    >>> free[14:30, 20:40] = True               # the room
    >>> line = CriticalPoint(p=(12, 28), q1=(12, 27), q2=(12, 30), clearance=0.15,
    ...                      width=0.45, prominence=0.0, edge=(-1, -1, -1), walled=True)
    >>> [(c.q1, c.q2, round(c.width, 2)) for c in across_openings(
    ...     Space(free=free, res=0.15), [line], max_width=1.5)]
    [((12, 27), (12, 33), 0.9)]

    Two unlinked pixels between the lanes (cells apart, not side by side): two openings.

    >>> free[10:14, 31:33] = False
    >>> free[10:14, 32:34] = True
    >>> across_openings(Space(free=free, res=0.15), [line], max_width=1.5)[0].q2
    (12, 30)
    """
    min_width = narrowest_lane(space)
    return [_across_opening(space.free, c, space.res, min_width, max_width) if c.walled else c
            for c in doors]


def _across_opening(free: npt.NDArray[np.bool_], cp: CriticalPoint, res: float,
                    min_width: float, max_width: float) -> CriticalPoint:
    """The walled line *cp* extended over the lanes beside it (:func:`across_openings`)."""
    if _parts_lanes(free, cp):
        return cp
    u = np.array([cp.q2[0] - cp.q1[0], cp.q2[1] - cp.q1[1]], dtype=np.float64)
    norm = float(np.hypot(u[0], u[1]))
    if norm == 0.0:
        return cp
    u /= norm
    ny, nx_ = free.shape
    max_px = max_width / res
    ends: list[tuple[int, int]] = []
    for sign in (-1.0, 1.0):
        end: tuple[int, int] | None = None  # the first pixel off the last lane met
        on_lane, seam, t = True, 0, 0.0
        while t <= max_px:
            t += 1.0
            j = int(round(cp.p[0] + sign * t * u[0]))
            i = int(round(cp.p[1] + sign * t * u[1]))
            if not (0 <= j < ny and 0 <= i < nx_):
                break
            if free[j, i]:
                on_lane, seam = True, 0
                continue
            if on_lane:
                end = (j, i)
            on_lane, seam = False, seam + 1
            if seam > LANE_SEAM_PX:
                break
        else:
            return cp  # a lane runs on along the wall line further than a door is wide
        if end is None:
            return cp
        ends.append(end)
    q1, q2 = ends
    if {q1, q2} == {cp.q1, cp.q2}:
        return cp
    width = float(np.hypot(q1[0] - q2[0], q1[1] - q2[1])) * res
    if not min_width <= width <= max_width:
        return cp
    # its point: the lane pixel on the line nearest the opening's middle
    n = max(1, int(round(float(np.hypot(q2[0] - q1[0], q2[1] - q1[1])))))
    on = [(j, i) for j, i in ((int(round(q1[0] + (q2[0] - q1[0]) * k / n)),
                               int(round(q1[1] + (q2[1] - q1[1]) * k / n))) for k in range(n + 1))
          if free[j, i]]
    mid = ((q1[0] + q2[0]) / 2.0, (q1[1] + q2[1]) / 2.0)
    p = min(on, key=lambda q: (np.hypot(q[0] - mid[0], q[1] - mid[1]), q)) if on else cp.p
    wide = replace(cp, p=p, q1=q1, q2=q2, width=width, clearance=width / 2.0)
    return wide if _parts_lanes(free, wide) else cp


def _objects(free: npt.NDArray[np.bool_], res: float, *,
             max_extent: float) -> npt.NDArray[np.bool_]:
    """Obstacles enclosed by free space and spanning less than *max_extent* metres: things
    people walk around (a table, a pillar, an unwalked patch), not walls."""
    lab, n = ndi.label(np.pad(~free, 1, constant_values=True), structure=np.ones((3, 3), bool))
    lab = lab[1:-1, 1:-1]  # the padding joins every obstacle touching the edge into one
    keep = np.zeros(n + 1, dtype=bool)
    outer = set(np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]])).tolist())
    for k, box in enumerate(ndi.find_objects(lab), start=1):
        if box is None or k in outer:
            continue
        keep[k] = box_extent(box, res) < max_extent
    return keep[lab]


def split_at_walked_doors(space: Space, part: Partition, walked: WalkedFloor, *,
                          min_extent: float, max_width: float) -> Partition:
    """*part* with its regions split at the doorways of walked floor (module docstring).

    Every doorway of the walked floor's map-mode partition no wider than a door and no
    narrower than a lane seen with the positioning noise (:func:`narrowest_lane`), not ending
    on an object (an enclosed obstacle spanning less than 1.5 × *min_extent*: the passages
    on either side of a table are no doors) and not within ``SAME_DOOR_M`` of a doorway of
    *part* is cut into the lane raster at once; a region falling into two or more pieces
    that each span *min_extent* is split into them (smaller pieces join the nearest of them),
    and the walked doorways between the pieces become doorways.

    Parameters
    ----------
    space : Space
        Linked space (movement mode); *part* labels its free pixels.
    part : Partition
        The lane partition (bridge, pair and gap doorways).
    walked : WalkedFloor
        The segmented walked floor (:func:`segment_walked_floor`) on the raster of *space*.
    min_extent : float, keyword-only
        Each part of a split region spans this much (metres, bounding-box diagonal): a room,
        not a desk's corner.
    max_width : float, keyword-only
        A door's width: wider walked doorways are not used.

    Returns
    -------
    Partition
        *part* itself when nothing is split; otherwise a partition whose candidates are its
        regions, holding every doorway of *part* (sides re-read where a region was split) and
        the new ones (confidence 0.4, with their traffic).
    """
    from treadmap.topology.mapmode_walls import region_sides

    mpart = walked.partition
    known = [part.cuts[k].point.p for k in part.doors]
    limit = SAME_DOOR_M / space.res
    beside = _objects(walked.passable.free, space.res, max_extent=1.5 * min_extent)
    inferred = near_rejoined(space)
    # (the 0.3 m r95 week of the 14 dev plans, σ ≈ 0.12 m: 142 walked doorways split regions,
    # 85 of them over 1.5 m from a real door, most 0.3-0.67 m wide; with this bound mean best
    # IoU 0.644 -> 0.651, doorway F1 0.427 -> 0.433, recall +0.008, precision -0.002; at Bat
    # accuracy and at 0.15 m r95 (σ ≈ 0.06 m: 0.25 m, under the narrowest line, 2 px) nothing
    # changes)
    min_width = narrowest_lane(space)
    lines = np.zeros(space.shape, dtype=bool)
    found: list[CriticalPoint] = []
    for k in sorted(mpart.doors, key=lambda k: mpart.cuts[k].point.p):
        cp = mpart.cuts[k].point
        if mpart.closed(mpart.cuts[k]):
            continue  # its two sides were merged later: no longer a doorway
        if cp.width > max_width or beside[cp.q1] or beside[cp.q2]:
            continue  # wider than a door, or a passage beside a table
        if cp.width < min_width:
            continue  # narrower than the positioning error spreads a lane
        if any(np.hypot(cp.p[0] - q[0], cp.p[1] - q[1]) < limit for q in known):
            continue
        if touches_rejoined(inferred, cp):
            continue  # on floor rejoined from links, where no narrowing was seen
        rr, cc = line_pixels(cp, space.shape)
        lines[rr, cc] = True
        found.append(replace(cp, source="split"))
    if not found:
        return part
    rooms = part.rooms.copy()
    nxt = int(rooms.max()) + 1
    split: set[int] = set()
    boxes = ndi.find_objects(part.rooms)
    for lb in sorted(int(v) for v in np.unique(part.rooms[lines]) if v > 0):
        box = boxes[lb - 1]
        assert box is not None
        mask = part.rooms[box] == lb
        lab, n = ndi.label(mask & ~lines[box], structure=FOUR)
        if n < 2:
            continue  # the lanes pass around the lines: they do not cut the region
        sizes = np.bincount(lab.ravel(), minlength=n + 1)
        spans = [box_extent(b, space.res) for b in ndi.find_objects(lab)]
        big = [k for k in range(1, n + 1) if spans[k - 1] >= min_extent]
        if len(big) < 2:
            continue
        big.sort(key=lambda k: (-int(sizes[k]), k))
        seeds = np.zeros(mask.shape, dtype=np.int32)
        for rank, k in enumerate(big):
            seeds[lab == k] = lb if rank == 0 else nxt + rank - 1
        nxt += len(big) - 1
        # small pieces and the line pixels go to the nearest room-sized piece
        _, idx = ndi.distance_transform_edt(seeds == 0, return_indices=True)
        view = rooms[box]
        view[mask] = seeds[idx[0], idx[1]][mask]
        split |= {int(v) for v in np.unique(seeds) if v > 0}
    if not split:
        return part
    cuts: list[Cut] = []
    for k in part.doors:
        c = part.cuts[k]
        a, b = part.ends(c)
        if a in split or b in split:
            sides = region_sides(rooms, c.point)
            if sides is not None:
                a, b = sides
        cuts.append(Cut(point=c.point, a=a, b=b, door=True, confidence=c.confidence,
                        flow=c.flow))
    joined = {(min(c.a, c.b), max(c.a, c.b)) for c in cuts}
    for cp in sorted(found, key=lambda c: c.p):
        sides = region_sides(rooms, cp)
        if sides is None or sides[0] == sides[1] or not set(sides) & split:
            continue
        pair = (min(sides), max(sides))
        if pair in joined:
            continue
        joined.add(pair)
        cuts.append(Cut(point=cp, a=sides[0], b=sides[1], door=True, confidence=0.4,
                        flow=line_flow(space, *line_pixels(cp, space.shape))))
    return Partition(candidates=rooms, rooms=rooms, cuts=cuts, doors=list(range(len(cuts))),
                     room_of=np.arange(int(rooms.max()) + 1, dtype=np.int32))
