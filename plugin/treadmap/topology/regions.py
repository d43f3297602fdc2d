"""Regions from critical lines, and the decision which lines are doorways (paper §5, Fig. 11).

Cutting free space along every critical line gives the paper's candidate partitions. The paper
stops there; we go on and decide which cuts are doorways, merging the regions joined by the others:

* **Bottleneck.** A doorway is an opening clearly narrower than the spaces on both sides: its
  clearance is at most ``1/door_ratio`` of the largest clearance of each region it joins (a room
  or corridor is wider than its doors; a gentle narrowing of a corridor or a gap between
  furniture is not a door).
* **Movement** (when present) is not used by this decision: on linked space the candidates
  themselves come from the movement (:mod:`treadmap.topology.movement`). Every cut records the
  traffic through it (``flow``: the busiest lane across the line), which the doorway carries on
  into the state, the export and the graph.
* **Size.** Regions smaller than ``min_room_area`` are not rooms: they join the neighbour they share
  the widest cut with, of the cuts not ``walled`` if there are any (movement mode: a walled line
  is where a lane crosses a wall, the door; a line a metre inside, where the lanes narrow or
  branch in the room, leaves a sliver between the two).

Every region gets a polygon in metres, area, kind (room | corridor) and a stable id derived from
its most interior point.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import shapely
from scipy import ndimage as ndi
from shapely.geometry import MultiPolygon, Polygon

from treadmap.topology.critical import CriticalPoint, line_pixels
from treadmap.topology.skeleton import Skeleton
from treadmap.topology.space import FOUR, Space


@dataclass(slots=True)
class Cut:
    """A critical line after labelling: the two candidate regions it separates."""

    point: CriticalPoint
    a: int
    b: int
    flow: float = 0.0
    door: bool = False
    confidence: float = 0.0


@dataclass(slots=True)
class Partition:
    """Candidate regions (Fig. 11) and the merged rooms.

    ``candidates`` labels the cut raster (0 = obstacle); ``rooms`` labels the final regions;
    ``cuts`` are all critical lines that separate two candidates; ``doors`` the accepted ones
    (indices into ``cuts``).
    """

    candidates: npt.NDArray[np.int32]
    rooms: npt.NDArray[np.int32]
    cuts: list[Cut]
    doors: list[int] = field(default_factory=list)
    room_of: npt.NDArray[np.int32] = field(default_factory=lambda: np.zeros(1, np.int32))

    def ends(self, cut: Cut) -> tuple[int, int]:
        """The regions (labels of ``rooms``) on the two sides of *cut*, whose ``a`` and ``b``
        name candidate regions (mapped through ``room_of``)."""
        return int(self.room_of[cut.a]), int(self.room_of[cut.b])

    def pair(self, cut: Cut) -> tuple[int, int]:
        """:meth:`ends` of *cut*, the lower label first: the key of the two regions it joins.

        Examples
        --------
        >>> from treadmap.topology.critical import CriticalPoint
        >>> cp = CriticalPoint(p=(0, 0), q1=(0, 0), q2=(0, 1), clearance=0.5, width=1.0,
        ...                    prominence=0.0, edge=(-1, -1, -1))
        >>> part = Partition(candidates=np.zeros((1, 1), np.int32),
        ...                  rooms=np.zeros((1, 1), np.int32), cuts=[Cut(cp, a=1, b=2)],
        ...                  doors=[0], room_of=np.array([0, 5, 3], np.int32))
        >>> part.ends(part.cuts[0]), part.pair(part.cuts[0])
        ((5, 3), (3, 5))
        >>> part.room_of[1] = 3                  # region 5 merged into region 3
        >>> part.drop_closed_doors()
        >>> part.doors
        []
        """
        a, b = self.ends(cut)
        return (a, b) if a <= b else (b, a)

    def closed(self, cut: Cut) -> bool:
        """Whether the two sides of *cut* now lie in one region (merged since it was cut)."""
        a, b = self.ends(cut)
        return a == b

    def drop_closed_doors(self) -> None:
        """Drop from ``doors`` the doorways that are :meth:`closed` (after regions were
        merged)."""
        self.doors = [k for k in self.doors if not self.closed(self.cuts[k])]


def cut_regions(space: Space,
                points: list[CriticalPoint]) -> tuple[npt.NDArray[np.int32], list[Cut]]:
    """Cut free space along the critical lines and label the pieces (4-connected, Fig. 11).

    Line pixels are then given to the adjacent piece holding their nearest free pixel. Returns the
    labels and, for every line that separates two different pieces, a :class:`Cut` whose
    ``flow`` is the traffic through it (:func:`line_flow`).
    """
    free = space.free
    shape = free.shape
    cut = free.copy()
    lines = []
    for c in points:
        rr, cc = line_pixels(c, shape)
        lines.append((rr, cc))
        cut[rr, cc] = False
    lab, _ = ndi.label(cut, structure=FOUR)
    cuts: list[Cut] = []
    for c, (rr, cc) in zip(points, lines, strict=True):
        # labels on the two sides of the line, sampled along its normal through p
        dj = c.q2[0] - c.q1[0]
        di = c.q2[1] - c.q1[1]
        n = np.hypot(dj, di)
        if n == 0:
            continue
        nj, ni = -di / n, dj / n  # normal to the line
        sides = []
        for sgn in (1.0, -1.0):
            found = 0
            for step in range(1, 6):
                jj = int(round(c.p[0] + sgn * nj * step))
                ii = int(round(c.p[1] + sgn * ni * step))
                if 0 <= jj < shape[0] and 0 <= ii < shape[1] and lab[jj, ii] > 0:
                    found = int(lab[jj, ii])
                    break
            sides.append(found)
        if not (sides[0] and sides[1] and sides[0] != sides[1]):
            # a short bent line (q1, p, q2 not in a row) may have no piece along its normal
            # within reach: then the pieces it touches, when they are just two
            touching = _touching(lab, rr, cc)
            if len(touching) == 2:
                sides = touching
        if sides[0] and sides[1] and sides[0] != sides[1]:
            # every pass through the opening crosses the line: the busiest lane across it
            # (Linkage Diagram votes) is the traffic the doorway carries at least
            cuts.append(Cut(point=c, a=min(sides), b=max(sides), flow=line_flow(space, rr, cc)))
    # hand line pixels (free but unlabelled) to the nearest labelled pixel
    hole = free & (lab == 0)
    if hole.any() and (lab > 0).any():
        _, idx = ndi.distance_transform_edt(lab == 0, return_indices=True)
        lab = np.where(hole, lab[idx[0], idx[1]], lab)
    return lab.astype(np.int32), cuts


def _touching(lab: npt.NDArray[np.int32], rr: npt.NDArray[np.intp],
              cc: npt.NDArray[np.intp]) -> list[int]:
    """The labelled pieces 4-adjacent to the line pixels ``(rr, cc)``, in label order."""
    ny, nx_ = lab.shape
    found: set[int] = set()
    for dj, di in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        j, i = rr + dj, cc + di
        ok = (j >= 0) & (j < ny) & (i >= 0) & (i < nx_)
        found.update(int(v) for v in np.unique(lab[j[ok], i[ok]]) if v > 0)
    return sorted(found)


def line_flow(space: Space, rr: npt.NDArray[np.intp], cc: npt.NDArray[np.intp]) -> float:
    """Traffic through an opening whose line covers pixels ``(rr, cc)``: the largest movement
    flow on it (every pass crosses the line, so the busiest lane across it is what the opening
    carries at least); 0 without movement data."""
    if space.flow is None or len(rr) == 0:
        return 0.0
    return float(space.flow[rr, cc].max())


class UnionFind:
    """Disjoint sets over ``0 .. n-1`` (path halving); the root of a union is its smaller
    label, so merges are deterministic."""

    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, a: int) -> int:
        while self.parent[a] != a:
            self.parent[a] = self.parent[self.parent[a]]
            a = self.parent[a]
        return a

    def union(self, a: int, b: int) -> int:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return ra
        lo, hi = min(ra, rb), max(ra, rb)
        self.parent[hi] = lo
        return lo


def decide(
    space: Space, skel: Skeleton, labels: npt.NDArray[np.int32], cuts: list[Cut], *,
    door_ratio: float, min_room_area: float, keep: frozenset[int] = frozenset(),
) -> Partition:
    """Decide which cuts are doorways and merge the regions the others join.

    Pure: works on region statistics only (area, largest clearance) and cut clearance and
    width. See the module docstring for the rules. Candidate regions in *keep* do not join a
    neighbour for being smaller than *min_room_area* (a room found by its seat, movement mode).
    """
    n = int(labels.max()) + 1
    px_area = space.res * space.res
    area = np.bincount(labels.ravel(), minlength=n).astype(np.float64) * px_area
    maxc = np.zeros(n)
    np.maximum.at(maxc, labels.ravel(), skel.clearance.ravel())
    uf = UnionFind(n)
    r_area = area.copy()
    r_maxc = maxc.copy()

    def merge(a: int, b: int) -> None:
        ra, rb = uf.find(a), uf.find(b)
        if ra == rb:
            return
        r = uf.union(ra, rb)
        r_area[r] = area_sum = r_area[ra] + r_area[rb]
        r_maxc[r] = max(r_maxc[ra], r_maxc[rb])
        del area_sum

    def doorness(c: Cut) -> float:
        """> 1 when the opening is narrower than both sides by more than door_ratio."""
        ra, rb = uf.find(c.a), uf.find(c.b)
        side = min(r_maxc[ra], r_maxc[rb])
        return float(side / (door_ratio * max(c.point.clearance, space.res)))

    # 1) merge across cuts that are no bottleneck, least door-like first, re-evaluating as merged
    #    regions grow (a merged region's largest clearance only grows)
    changed = True
    while changed:
        changed = False
        live = [c for c in cuts if uf.find(c.a) != uf.find(c.b)]
        live.sort(key=lambda c: (doorness(c), c.point.p))
        for c in live:
            if uf.find(c.a) == uf.find(c.b):
                continue
            if doorness(c) < 1.0:
                merge(c.a, c.b)
                changed = True
                break
    # 2) regions too small to be rooms join the neighbour across their widest cut
    changed = True
    while changed:
        changed = False
        roots = sorted({uf.find(k) for k in range(1, n)}, key=lambda r: (r_area[r], r))
        for r in roots:
            if r_area[r] >= min_room_area or r in keep:
                continue
            best: Cut | None = None
            for c in cuts:
                ra, rb = uf.find(c.a), uf.find(c.b)
                if ra == rb or r not in (ra, rb):
                    continue
                # seeds 1 / 2, four cell phases each, against the widest cut of all: doorway
                # F1 +0.003 / +0.004, the rest within 0.001
                if best is None or _join_rank(c) > _join_rank(best):
                    best = c
            if best is not None:
                merge(best.a, best.b)
                changed = True
                break
    roots_of = np.array([uf.find(k) for k in range(n)], dtype=np.int32)
    rooms = roots_of[labels]
    rooms[labels == 0] = 0
    doors: list[int] = []
    for k, c in enumerate(cuts):
        if uf.find(c.a) != uf.find(c.b):
            c.door = True
            c.confidence = float(min(1.0, max(0.0, doorness(c) - 0.5)))
            doors.append(k)
    roots_of[0] = 0
    return Partition(candidates=labels, rooms=rooms.astype(np.int32), cuts=cuts, doors=doors,
                     room_of=roots_of)


def _join_rank(c: Cut) -> tuple[bool, float, int]:
    """The order in which a region too small for a room joins a neighbour across its cuts
    (highest first): not walled, widest, then the lowest row."""
    return (not c.point.walled, c.point.width, -c.point.p[0])


def mask_polygon(mask: npt.NDArray[np.bool_], space: Space) -> Polygon | MultiPolygon:
    """Polygon (metres) of a pixel mask: the union of its row runs, exact on pixel edges."""
    m = np.pad(mask, ((0, 0), (1, 1)), constant_values=False).astype(np.int8)
    d = np.diff(m, axis=1)
    sj, si = np.nonzero(d == 1)
    _, ei = np.nonzero(d == -1)
    # nonzero lists row by row, left to right: the k-th start and k-th end are one run
    # runs repeated in the rows below (lanes, walls) become one tall box: far fewer boxes
    order = np.lexsort((sj, ei, si))
    sj, si, ei = sj[order], si[order], ei[order]
    new = np.ones(len(sj), dtype=bool)
    new[1:] = (si[1:] != si[:-1]) | (ei[1:] != ei[:-1]) | (sj[1:] != sj[:-1] + 1)
    first = np.flatnonzero(new)
    last = np.r_[first[1:], len(sj)] - 1
    x0 = space.x0 + si[first] * space.res
    x1 = space.x0 + ei[first] * space.res
    # both edges from row indices: boxes of adjacent rows share an edge exactly (y0 + res
    # differs from the next row's y0 in the last bit, and the union then leaves slivers)
    y0 = space.y0 + sj[first] * space.res
    y1 = space.y0 + (sj[last] + 1) * space.res
    boxes = shapely.box(x0, y0, x1, y1)
    # not a coverage union: boxes meet in T-junctions (no shared vertex), which a coverage
    # union leaves apart — a room came out as slivers of a MultiPolygon
    geom = shapely.union_all(boxes)
    geom = shapely.simplify(geom, 0.0)
    if isinstance(geom, Polygon | MultiPolygon):
        return geom
    polys = [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon)]
    return MultiPolygon(polys)


def stable_id(prefix: str, x: float, y: float) -> str:
    """A deterministic id from a metric position rounded to half a metre."""
    return f"{prefix}{int(round(x * 2)):+05d}{int(round(y * 2)):+05d}"
