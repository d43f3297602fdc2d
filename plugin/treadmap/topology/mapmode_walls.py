"""Wall-continuation cuts for map mode (issue 4 §8).

Clearance minima (paper §5, Fig. 11) find doors: openings narrower than the spaces they join.
Architects — and the ground truths of room-segmentation benchmarks — also separate rooms along
lines where walls *would* continue: an opening wider than a door between two wall ends that are
collinear (a wall with a wide gap), or the open front of an alcove or cubicle whose two side walls
end at the same line.  A clearance-minimum method cannot see these, since the free space does not
narrow there.  This module adds them, in the spirit of the concave-vertex cuts of dual-space
decomposition (DuDe, Liu & Latecki) and the wall-end reasoning of MAORIS (Mielle et al. 2018):

1. **Wall ends.**  An obstacle pixel with at least five free 8-neighbours is a convex obstacle
   corner (a reflex vertex of free space).  It is a *wall end* when the obstacle within a small
   radius is elongated (principal-axis ratio) — the end of a wall, not a bump or a room corner;
   its direction ``u`` points from the end into the wall.
2. **Candidate cuts** continue each wall end's wall (along ``-u``) across the opening, in a
   straight free line, to the first obstacle within ``MAX_CUT_M``: a wide gap in a wall, or the
   open front of a cubicle whose front wall stops short of its neighbour's side wall.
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

from treadmap.topology.critical import CriticalPoint
from treadmap.topology.regions import Cut, Partition
from treadmap.topology.space import Space

_FOUR = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)
#: Radius (metres) of the neighbourhood that gives a wall end its direction.
WALL_RADIUS_M = 0.5
#: A wall end's obstacle neighbourhood is at least this elongated (eigenvalue ratio).
WALL_ELONGATION = 3.0
#: Longest wall-continuation cut considered (metres): an opening, not a hall.
MAX_CUT_M = 4.0
#: A cut of length L is short relative to a part of area A when L² <= SHORT_CUT * A.
SHORT_CUT = 2.0
#: Pixels at each end of a cut that may touch the wall (the corner of a thick wall end).
_END_SKIP = 3
#: Shortest cut (metres): narrower gaps are cracks, not openings.
MIN_CUT_M = 0.5


@dataclass(slots=True, frozen=True)
class WallEnd:
    """A convex obstacle corner at the end of a wall: pixel ``(j, i)`` and unit direction ``u``
    (row, col) pointing from the end into the wall."""

    j: int
    i: int
    uj: float
    ui: float


def obstacle_corners(free: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    """Convex obstacle corners: obstacle pixels with at least five free 8-neighbours."""
    nfree = ndi.convolve(free.astype(np.int16), np.ones((3, 3), np.int16), mode="constant",
                         cval=0)
    return ~free & (nfree >= 5)


def wall_ends(free: npt.NDArray[np.bool_], res: float) -> list[WallEnd]:
    """Wall ends of the obstacle raster (see module docstring, step 1)."""
    obst = ~free
    cand = obstacle_corners(free)
    js, is_ = np.nonzero(cand)
    r = max(2, int(round(WALL_RADIUS_M / res)))
    oj, oi = np.mgrid[-r:r + 1, -r:r + 1]
    disc = (oj * oj + oi * oi) <= r * r
    padded = np.pad(obst, r, constant_values=False)
    out: list[WallEnd] = []
    for j, i in zip(js.tolist(), is_.tolist(), strict=True):
        win = padded[j:j + 2 * r + 1, i:i + 2 * r + 1] & disc
        vj = oj[win].astype(np.float64)
        vi = oi[win].astype(np.float64)
        if len(vj) < r:
            continue
        mj, mi = vj.mean(), vi.mean()
        cov = np.cov(np.vstack([vj, vi]))
        w, v = np.linalg.eigh(cov)
        if w[1] < WALL_ELONGATION * max(w[0], 0.0):
            continue
        aj, ai = float(v[0, 1]), float(v[1, 1])
        if aj * mj + ai * mi < 0:
            aj, ai = -aj, -ai
        # the end of the wall: the obstacle lies on one side along the axis
        if aj * mj + ai * mi < 0.25 * r:
            continue
        out.append(WallEnd(j=j, i=i, uj=aj, ui=ai))
    return out


_Pix = tuple[int, int]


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
        lo, hi = min(a, b), max(a, b)
        out.add((d, lo, hi))

    for e in ends:  # each wall continues across the opening to the next obstacle
        h = _ray(free, e, max_px)
        if h is not None:
            add((e.j, e.i), h)
    return sorted(out)


class _Union:
    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, a: int) -> int:
        while self.parent[a] != a:
            self.parent[a] = self.parent[self.parent[a]]
            a = self.parent[a]
        return a

    def union(self, a: int, b: int) -> int:
        ra, rb = self.find(a), self.find(b)
        lo, hi = min(ra, rb), max(ra, rb)
        self.parent[hi] = lo
        return lo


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
        sub, n = ndi.label(m, structure=_FOUR)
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
                           prominence=0.0, edge=(-1, -1, -1))
        sides = _sides(pieces, cp)
        if sides is None or parent_room[sides[0]] != parent_room[sides[1]]:
            continue
        links.append((length, sides[0], sides[1], a, b))
    uf = _Union(npc)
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
    cuts: list[Cut] = []
    for k in part.doors:
        c = part.cuts[k]
        sides = _sides(new, c.point)
        if sides is None:
            continue
        cuts.append(Cut(point=c.point, a=sides[0], b=sides[1], flow=c.flow, door=True,
                        confidence=c.confidence))
    kept: list[tuple[int, int]] = []
    for length, _pa, _pb, a, b in sorted(links, key=lambda t: (t[0], t[3], t[4])):
        mid = ((a[0] + b[0]) // 2, (a[1] + b[1]) // 2)
        if any(np.hypot(mid[0] - m[0], mid[1] - m[1]) * res < 0.5 for m in kept):
            continue
        cp = CriticalPoint(p=mid, q1=a, q2=b, clearance=length / 2, width=length,
                           prominence=0.0, edge=(-1, -1, -1))
        sides = _sides(new, cp)
        if sides is None:
            continue
        kept.append(mid)
        cuts.append(Cut(point=cp, a=sides[0], b=sides[1], door=True, confidence=0.5))
    n_lab = int(new.max()) + 1
    return Partition(candidates=new, rooms=new, cuts=cuts, doors=list(range(len(cuts))),
                     room_of=np.arange(n_lab, dtype=np.int32))


def _sides(rooms: npt.NDArray[np.int32], c: CriticalPoint) -> tuple[int, int] | None:
    """The two region labels on either side of critical line *c* (sampled along its normal)."""
    dj = c.q2[0] - c.q1[0]
    di = c.q2[1] - c.q1[1]
    n = float(np.hypot(dj, di))
    if n == 0:
        return None
    nj, ni = -di / n, dj / n
    shape = rooms.shape
    sides = []
    for sgn in (1.0, -1.0):
        found = 0
        for step in range(1, 8):
            jj = int(round(c.p[0] + sgn * nj * step))
            ii = int(round(c.p[1] + sgn * ni * step))
            if 0 <= jj < shape[0] and 0 <= ii < shape[1] and rooms[jj, ii] > 0:
                found = int(rooms[jj, ii])
                break
        sides.append(found)
    if sides[0] and sides[1] and sides[0] != sides[1]:
        return min(sides), max(sides)
    return None
