"""Wall-continuation cuts for map mode (issue 4 §8).

Clearance minima (paper §5, Fig. 11) find doors: openings narrower than the spaces they join.
Architects — and the ground truths of room-segmentation benchmarks — also separate rooms along
lines where walls *would* continue: an opening wider than a door between two wall ends that are
collinear (a wall with a wide gap), or the open front of an alcove or cubicle whose two side walls
end at the same line.  A clearance-minimum method cannot see these, since the free space does not
narrow there.  This module adds them, in the spirit of the concave-vertex cuts of dual-space
decomposition (DuDe, Liu & Latecki) and the wall-end reasoning of MAORIS (Mielle et al. 2018):

1. **Wall ends.**  The end points of the obstacle skeleton (the medial axis of the walls, thinned
   within ``WALL_BAND_M`` of free space) whose branch runs straight for at least ``MIN_WALL_M``
   — the end of a wall, not a jag of a scanned wall or a room corner — and whose wall has free
   space on both faces (a wall keeps two spaces apart; the face of a solid block does not).
   The branch's principal axis gives the direction ``u`` from the end into the wall; the end's
   pixel is the wall's tip.  (Judging elongation from the obstacle pixels within a fixed radius
   of a convex corner was dropped: walls as thick as a third of that radius never passed.)
2. **Candidate cuts** continue each wall end's wall (along ``-u``) across the opening, in a
   straight free line, to the first obstacle within ``MAX_CUT_M``: a wide gap in a wall, or the
   open front of a cubicle whose front wall stops short of its neighbour's side wall.  A cut
   beside which the space is no wider than the cut on either side (``WIDENING``) is dropped: it
   crosses a corridor rather than closing a gap in a wall.
3. **Acceptance.**  All candidates are drawn at once; the pieces are merged back across every cut
   that does not separate two rooms — a piece smaller than a room (``min_room_area``) or a cut
   long relative to the smaller piece (``L² > SHORT_CUT · area``) — worst first.  A cut that
   does not disconnect anything (one side of a loop) changes nothing.

Requiring the continued wall to meet the far side at an obstacle corner (a jamb) was tried and
dropped: cubicle fronts end on the flank of the neighbouring divider, and raster corners are
jagged.  Pairing parallel wall ends (the open front of an alcove) was tried and dropped: door
jambs facing each other across a corridor look the same locally and chopped ring corridors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi
from skimage.draw import line as draw_line
from skimage.morphology import skeletonize

from treadmap.topology.critical import CriticalPoint
from treadmap.topology.pipeline import DEFAULT_DOOR_RATIO
from treadmap.topology.regions import Cut, Partition, UnionFind
from treadmap.topology.space import FOUR, Space

#: A wall end's skeleton branch runs at least this far (metres) from the end: shorter ones are
#: the jags of a scanned wall.  It also gives the wall end its direction.
WALL_RADIUS_M = 0.5
#: Walls up to twice this thick (metres) are thinned exactly.
WALL_BAND_M = 0.5
#: Shortest wall branch (metres): shorter skeleton spurs are jags of a scanned wall.
MIN_WALL_M = 0.3
#: A wall end's branch is straight: its points lie within this many pixels (std) of a line.
STRAIGHT_PX = 1.0
_OFFS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))
#: Longest wall-continuation cut considered (metres): an opening, not a hall.
MAX_CUT_M = 4.0
#: A cut of length L is short relative to a part of area A when L² <= SHORT_CUT * A.
SHORT_CUT = 2.0
#: Pixels at each end of a cut that may touch the wall (the corner of a thick wall end).
_END_SKIP = 3
#: Beside a wall-continuation cut, one side is this many times wider than the cut (the
#: bottleneck ratio of :data:`treadmap.topology.pipeline.DEFAULT_DOOR_RATIO`).
WIDENING = DEFAULT_DOOR_RATIO
#: Offsets (metres) from a cut at which the width beside it is measured.
SIDE_OFFSETS_M = (0.3, 0.6, 0.9)
#: Pixels sampled on each side of a cut to read the regions it separates.
SIDE_REACH_PX = 7
#: Shortest cut (metres): narrower gaps are cracks, not openings.
MIN_CUT_M = 0.5


_Pix = tuple[int, int]


@dataclass(slots=True, frozen=True)
class WallEnd:
    """A convex obstacle corner at the end of a wall: pixel ``(j, i)`` and unit direction ``u``
    (row, col) pointing from the end into the wall."""

    j: int
    i: int
    uj: float
    ui: float


def _two_sided(obst: npt.NDArray[np.bool_], end: _Pix, u: tuple[float, float], length: int, *,
               reach: float) -> bool:
    """Whether the wall running from *end* along *u* has free space on both faces.

    A wall separates two spaces; continuing it across an opening keeps them apart.  The face
    of a solid block (free space on one side only) separates nothing: its continuation would
    cut across whatever passes the block's corner.  Sampled across the wall at points along
    its first *length* pixels; free within *reach* pixels on each side at most of them.
    """
    ny, nx_ = obst.shape
    nj, ni = -u[1], u[0]
    hits = 0
    samples = range(max(1, length // 4), length + 1, max(1, length // 4))
    for t in samples:
        cj, ci = end[0] + t * u[0], end[1] + t * u[1]
        ok = True
        for sgn in (1.0, -1.0):
            found = False
            r = 0.5
            while r <= reach:
                jj, ii = int(round(cj + sgn * r * nj)), int(round(ci + sgn * r * ni))
                if not (0 <= jj < ny and 0 <= ii < nx_):
                    break
                if not obst[jj, ii]:
                    found = True
                    break
                r += 0.5
            ok &= found
        hits += ok
    return 2 * hits > len(samples)


def wall_ends(free: npt.NDArray[np.bool_], res: float) -> list[WallEnd]:
    """Wall ends of the obstacle raster (see module docstring, step 1).

    The end points of the obstacle skeleton (the medial axis of the walls) whose branch runs
    straight for at least ``WALL_RADIUS_M``; the end's pixel is the wall's tip, found by
    walking on from the skeleton end, out of the wall, along the branch direction.
    """
    obst = np.pad(~free, 1, constant_values=True)
    # thin only the walls: obstacle within WALL_BAND_M of free space (the outside of a building
    # is one huge obstacle whose thinning would take seconds and has no wall ends)
    band = obst & (ndi.distance_transform_edt(obst) <= WALL_BAND_M / res)
    sk = skeletonize(band)
    sk[0, :] = sk[-1, :] = False
    sk[:, 0] = sk[:, -1] = False
    nb = ndi.convolve(sk.astype(np.int16), np.ones((3, 3), np.int16), mode="constant",
                      cval=0) - sk
    steps = max(3, int(round(WALL_RADIUS_M / res)))
    ny, nx_ = obst.shape
    out: list[WallEnd] = []
    js, is_ = np.nonzero(sk & (nb == 1))
    for j0, i0 in zip(js.tolist(), is_.tolist(), strict=True):
        path = [(j0, i0)]
        prev: tuple[int, int] | None = None
        cur = (j0, i0)
        while len(path) <= steps:
            nxt = [(cur[0] + dj, cur[1] + di) for dj, di in _OFFS
                   if sk[cur[0] + dj, cur[1] + di] and (cur[0] + dj, cur[1] + di) != prev
                   and (cur[0] + dj, cur[1] + di) not in path]
            if len(nxt) != 1 or nb[nxt[0]] > 2:
                break
            prev, cur = cur, nxt[0]
            path.append(cur)
        if (len(path) - 1) * res < MIN_WALL_M:
            continue  # a spur of a jagged wall, not a wall
        # direction: principal axis of the branch, leaving out its end (a skeleton bends into
        # the corners of a square wall end); a branch bending into another wall is cut short
        skip = max(1, int(round(0.1 / res)))
        while True:
            pts = np.asarray(path[skip:], dtype=np.float64)
            cj, ci = pts.mean(axis=0)
            w, v = np.linalg.eigh(np.cov(pts.T))
            if w[0] <= STRAIGHT_PX * STRAIGHT_PX or (len(path) - 2) * res < MIN_WALL_M:
                break
            path = path[:-1]
        if w[0] > STRAIGHT_PX * STRAIGHT_PX:
            continue  # bent: a corner, not the end of a straight wall
        uj, ui = float(v[0, 1]), float(v[1, 1])
        if uj * (cj - j0) + ui * (ci - i0) < 0:
            uj, ui = -uj, -ui
        # the line through the branch, at the end
        s0 = uj * (j0 - cj) + ui * (i0 - ci)
        j0f, i0f = cj + s0 * uj, ci + s0 * ui
        j0, i0 = int(round(j0f)), int(round(i0f))
        if not (0 <= j0 < ny and 0 <= i0 < nx_) or not obst[j0, i0]:
            continue
        if not _two_sided(obst, (j0, i0), (uj, ui), steps, reach=2.0 * WALL_BAND_M / res):
            continue  # the face of a solid block: no spaces on both sides to keep apart
        t = 0.0
        tip = (j0, i0)
        while True:  # from the skeleton end out to the tip of the wall
            jj, ii = int(round(j0 - (t + 0.5) * uj)), int(round(i0 - (t + 0.5) * ui))
            if not (0 <= jj < ny and 0 <= ii < nx_) or not obst[jj, ii]:
                break
            tip = (jj, ii)
            t += 0.5
        tj, ti = tip[0] - 1, tip[1] - 1
        if 0 <= tj < free.shape[0] and 0 <= ti < free.shape[1]:
            out.append(WallEnd(j=tj, i=ti, uj=uj, ui=ui))
    return out


def _line_inner(a: _Pix, b: _Pix) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Pixels of the segment a–b without the ends' corner pixels (a thick wall end has two)."""
    rr, cc = draw_line(a[0], a[1], b[0], b[1])
    return rr[_END_SKIP:-_END_SKIP], cc[_END_SKIP:-_END_SKIP]


def _ray(free: npt.NDArray[np.bool_], e: WallEnd, max_px: float) -> _Pix | None:
    """First obstacle pixel on the continuation of the wall ending at *e* (within *max_px*)."""
    ny, nx_ = free.shape
    t = 1.0
    while t <= max_px:
        j = int(round(e.j - t * e.uj))
        i = int(round(e.i - t * e.ui))
        if not (0 <= j < ny and 0 <= i < nx_):
            return None
        if not free[j, i]:
            return (j, i) if t > 2.0 else None
        t += 0.5
    return None


def chord(free: npt.NDArray[np.bool_], j: float, i: float, dj: float, di: float,
           limit: float) -> float:
    """Free run (pixels) through ``(j, i)`` along ``±(dj, di)``, each way at most *limit*."""
    ny, nx_ = free.shape
    total = 0.0
    for sgn in (1.0, -1.0):
        t = 0.0
        while t < limit:
            jj, ii = int(round(j + sgn * (t + 0.5) * dj)), int(round(i + sgn * (t + 0.5) * di))
            if not (0 <= jj < ny and 0 <= ii < nx_) or not free[jj, ii]:
                break
            t += 0.5
        total += t
    return total


def side_chords(free: npt.NDArray[np.bool_], a: _Pix, b: _Pix,
                offsets_px: list[float]) -> tuple[list[float], list[float]]:
    """Chords of free space parallel to cut a–b, through points *offsets_px* off its middle on
    each side (pixels; each chord clipped at ``WIDENING`` times the cut's length each way)."""
    dj, di = float(b[0] - a[0]), float(b[1] - a[1])
    length = float(np.hypot(dj, di))
    if length == 0:
        return [], []
    dj, di = dj / length, di / length
    mj, mi = 0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])
    limit = WIDENING * length
    out: tuple[list[float], list[float]] = ([], [])
    for side, sgn in zip(out, (1.0, -1.0), strict=True):
        for off in offsets_px:
            side.append(chord(free, mj + sgn * di * off, mi - sgn * dj * off, dj, di, limit))
    return out


def _widens(free: npt.NDArray[np.bool_], a: _Pix, b: _Pix, res: float) -> bool:
    """Whether the space beside cut a–b is wider, along the cut, than the cut on either side.

    Beside a gap in a wall, or the open front of an alcove, the room runs on past the cut's
    ends; across a corridor, the corridor is as wide beside the cut as at it — the cut is a
    cross-section of one passage, not a boundary.  On each side the narrowest of the chords
    parallel to the cut (``SIDE_OFFSETS_M`` away) is compared with the cut; one side must be
    ``WIDENING`` times longer.
    """
    length = float(np.hypot(b[0] - a[0], b[1] - a[1]))
    if length == 0:
        return False
    sides = side_chords(free, a, b, [off / res for off in SIDE_OFFSETS_M])
    return any(min(side) >= WIDENING * length for side in sides)


def _candidates(free: npt.NDArray[np.bool_], ends: list[WallEnd],
                res: float) -> list[tuple[float, _Pix, _Pix]]:
    """Candidate cuts (length in pixels, end a, end b), shortest first (module docstring, 2)."""
    max_px = MAX_CUT_M / res
    out: set[tuple[float, _Pix, _Pix]] = set()

    def add(a: _Pix, b: _Pix) -> None:
        d = float(np.hypot(a[0] - b[0], a[1] - b[1]))
        if d * res < MIN_CUT_M or d > max_px:
            return
        rr, cc = _line_inner(a, b)
        if len(rr) == 0 or not free[rr, cc].all():
            return
        if not _widens(free, a, b, res):
            return
        lo, hi = min(a, b), max(a, b)
        out.add((d, lo, hi))

    for e in ends:  # each wall continues across the opening to the next obstacle
        h = _ray(free, e, max_px)
        if h is not None:
            add((e.j, e.i), h)
    return sorted(out)


def wall_cuts(space: Space, part: Partition, *, min_room_area: float) -> Partition:
    """Split regions of *part* along wall-continuation cuts (module docstring, steps 2–3).

    All candidate cuts are drawn at once; the pieces they make are then merged back across
    every cut that does not separate two rooms — the piece on one side smaller than a room, or
    the cut long relative to it — worst first, re-evaluated as pieces grow (as
    :func:`treadmap.topology.regions.decide` does for critical lines).  Returns a new
    :class:`Partition` whose candidates are its rooms; earlier doorways are kept (their sides
    re-read on the new labels) and every cut still separating two regions becomes a doorway.
    """
    free = space.free
    res = space.res
    rooms = part.rooms
    cands = _candidates(free, wall_ends(free, res), res)
    if not cands:
        return part
    lines = []
    cutmask = np.zeros(free.shape, dtype=bool)
    for d, a, b in cands:
        rr, cc = draw_line(a[0], a[1], b[0], b[1])
        keep = free[rr, cc]
        rr, cc = rr[keep], cc[keep]
        if (rooms[rr, cc] > 0).all():
            lines.append((d * res, a, b))
            cutmask[rr, cc] = True
    if not lines:
        return part
    # pieces: every old region cut by the lines, labelled on its own
    pieces = np.zeros(rooms.shape, dtype=np.int32)
    parent_room = [0]
    boxes = ndi.find_objects(rooms)
    for lb, box in enumerate(boxes, start=1):
        if box is None:
            continue
        m = (rooms[box] == lb) & ~cutmask[box]
        sub, n = ndi.label(m, structure=FOUR)
        if n == 0:
            continue
        base = len(parent_room) - 1
        view = pieces[box]
        view[sub > 0] = sub[sub > 0] + base
        parent_room.extend([lb] * n)
    hole = (rooms > 0) & (pieces == 0)
    if hole.any():
        _, idx = ndi.distance_transform_edt(pieces == 0, return_indices=True)
        pieces = np.where(hole, pieces[idx[0], idx[1]], pieces).astype(np.int32)
    npc = len(parent_room)
    area = np.bincount(pieces.ravel(), minlength=npc).astype(np.float64) * res * res
    links: list[tuple[float, int, int, _Pix, _Pix]] = []
    for length, a, b in lines:
        mid = ((a[0] + b[0]) // 2, (a[1] + b[1]) // 2)
        cp = CriticalPoint(p=mid, q1=a, q2=b, clearance=length / 2, width=length,
                           prominence=0.0, edge=(-1, -1, -1), source="wall")
        sides = region_sides(pieces, cp)
        if sides is None or parent_room[sides[0]] != parent_room[sides[1]]:
            continue
        links.append((length, sides[0], sides[1], a, b))
    uf = UnionFind(npc)
    r_area = area.copy()
    while True:
        worst: tuple[float, int, int] | None = None
        for length, pa, pb, _a, _b in links:
            ra, rb = uf.find(pa), uf.find(pb)
            if ra == rb:
                continue
            small = min(r_area[ra], r_area[rb])
            bad = np.inf if small < min_room_area else length * length / (SHORT_CUT * small)
            if bad > 1.0 and (worst is None or bad > worst[0]):
                worst = (bad, ra, rb)
        if worst is None:
            break
        _, ra, rb = worst
        tot = r_area[ra] + r_area[rb]
        r_area[uf.union(ra, rb)] = tot
    # pieces joined by no cut and smaller than a room (slivers between lines) join the
    # neighbouring piece of the same region
    roots = np.array([uf.find(k) for k in range(npc)], dtype=np.int32)
    merged = roots[pieces]
    for k in range(1, npc):
        if roots[k] == k and r_area[k] < min_room_area:
            merged[merged == k] = 0
    gone = (rooms > 0) & (merged == 0)
    if gone.any() and (merged > 0).any():
        _, idx = ndi.distance_transform_edt(merged == 0, return_indices=True)
        merged = np.where(gone, merged[idx[0], idx[1]], merged).astype(np.int32)
    # relabel 1..n in order of first appearance (deterministic)
    uniq = np.unique(merged[merged > 0])
    lut = np.zeros(int(merged.max()) + 1, dtype=np.int32)
    lut[uniq] = np.arange(1, len(uniq) + 1, dtype=np.int32)
    new = lut[merged]
    if len(uniq) == len(np.unique(rooms[rooms > 0])):
        return part
    kept: list[tuple[int, int]] = []
    extra: list[CriticalPoint] = []
    for length, _pa, _pb, a, b in sorted(links, key=lambda t: (t[0], t[3], t[4])):
        mid = ((a[0] + b[0]) // 2, (a[1] + b[1]) // 2)
        if any(np.hypot(mid[0] - m[0], mid[1] - m[1]) * res < 0.5 for m in kept):
            continue
        kept.append(mid)
        extra.append(CriticalPoint(p=mid, q1=a, q2=b, clearance=length / 2, width=length,
                                   prominence=0.0, edge=(-1, -1, -1), source="wall"))
    return repartition(part, new, extra)


def repartition(part: Partition, new: npt.NDArray[np.int32],
                extra: list[CriticalPoint]) -> Partition:
    """A :class:`Partition` whose regions (and candidates) are the labels *new*.

    The doorways of *part* are kept where they still separate two regions (their sides re-read
    on *new*); every line of *extra* separating two regions becomes a doorway too.
    """
    cuts: list[Cut] = []
    for k in part.doors:
        c = part.cuts[k]
        sides = region_sides(new, c.point)
        if sides is None:
            continue
        cuts.append(Cut(point=c.point, a=sides[0], b=sides[1], flow=c.flow, door=True,
                        confidence=c.confidence))
    for cp in extra:
        sides = region_sides(new, cp)
        if sides is None:
            continue
        cuts.append(Cut(point=cp, a=sides[0], b=sides[1], door=True, confidence=0.5))
    n_lab = int(new.max()) + 1
    return Partition(candidates=new, rooms=new, cuts=cuts, doors=list(range(len(cuts))),
                     room_of=np.arange(n_lab, dtype=np.int32))


def region_sides(rooms: npt.NDArray[np.int32], c: CriticalPoint) -> tuple[int, int] | None:
    """The two region labels on either side of critical line *c*, or None if it separates none.

    Sampled along the line's normal through its middle, out to ``SIDE_REACH_PX`` on each side:
    the labels met there, in order.  When regions are relabelled (pieces merged, slivers
    given to a neighbour), the boundary may have shifted a pixel or two off the line; the two
    regions it separates are then still the first and the last label met across it.
    """
    dj = c.q2[0] - c.q1[0]
    di = c.q2[1] - c.q1[1]
    n = float(np.hypot(dj, di))
    if n == 0:
        return None
    nj, ni = -di / n, dj / n
    shape = rooms.shape
    met: list[int] = []
    for step in range(-SIDE_REACH_PX, SIDE_REACH_PX + 1):
        jj = int(round(c.p[0] + nj * step))
        ii = int(round(c.p[1] + ni * step))
        if 0 <= jj < shape[0] and 0 <= ii < shape[1] and rooms[jj, ii] > 0:
            met.append(int(rooms[jj, ii]))
    if len(met) < 2 or met[0] == met[-1]:
        return None
    return min(met[0], met[-1]), max(met[0], met[-1])
