"""Critical points and critical lines (paper §2 Fig. 3, §5 Fig. 11).

A critical point is a skeleton point whose clearance is a local minimum along the skeleton and at
most half a door width. Its critical line joins it to its two nearest obstacle points, one on each
side; cutting free space along those lines gives the candidate regions.
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi
from scipy.spatial import cKDTree
from skimage.draw import line as draw_line

from treadmap.topology.skeleton import Skeleton
from treadmap.topology.space import BoolArray

#: What proposed a critical line (``CriticalPoint.source``, a doorway's ``found_by``):
#: ``clearance`` a clearance minimum of the skeleton (the paper's critical point, §5); map mode
#: ``wall`` a line joining two wall ends and ``mouth`` the mouth of a side space; movement mode
#: ``bridge`` a lane whose removal cuts off a room, ``triple`` one of three lanes that cut off
#: a room someone sits in (a 3-edge cut), ``pair`` one of two lanes that do (a 2-edge cut; no
#: longer proposed, kept for exports written before), ``walked`` a passage of walked floor
#: that does, ``wall`` a lane leaving a corridor through the straight edge of its walked
#: floor, ``gap`` trusted links across a dead spot between two pieces of seen space, ``split``
#: a doorway of the walked floor's map-mode segmentation; ``operator`` a doorway an
#: operator's split decision drew.
SOURCES = ("clearance", "wall", "mouth", "bridge", "pair", "walked", "gap", "split", "operator",
           "triple")


@dataclass(slots=True)
class CriticalPoint:
    """A local clearance minimum on the skeleton with its critical line.

    ``p``, ``q1``, ``q2`` are pixels ``(j, i)``: the skeleton point and its two nearest obstacle
    points on opposite sides. ``clearance`` is in metres, ``width`` is ``|q1 q2|`` in metres
    (the opening the line spans), ``edge`` the skeleton-graph edge it lies on. ``seated``
    marks the doorway of a room found by the seat in it (movement mode,
    :func:`treadmap.topology.movement.bridge_doors`): its region stays however small.
    ``walled`` marks one where a lane leaves a corridor through a wall
    (:func:`treadmap.topology.walked.wall_crossings`,
    :func:`~treadmap.topology.walked.wall_confirmed`): its region stays however small too.
    ``source`` names the evidence that proposed the line (:data:`SOURCES`); it becomes the
    doorway's ``found_by``.
    """

    p: tuple[int, int]
    q1: tuple[int, int]
    q2: tuple[int, int]
    clearance: float
    width: float
    prominence: float
    edge: tuple[int, int, int]
    seated: bool = False
    walled: bool = False
    source: str = "clearance"


def _second_obstacle(free: BoolArray, p: tuple[int, int], q1: tuple[int, int],
                     radius: int) -> tuple[int, int] | None:
    """Nearest obstacle pixel to *p* on the side opposite to *q1* (angle > 90° from p→q1)."""
    ny, nx_ = free.shape
    j0, i0 = p
    ja, jb = max(j0 - radius, 0), min(j0 + radius + 1, ny)
    ia, ib = max(i0 - radius, 0), min(i0 + radius + 1, nx_)
    win = ~free[ja:jb, ia:ib]
    js, is_ = np.nonzero(win)
    js = js + ja
    is_ = is_ + ia
    # the raster border is an obstacle too
    border_j: list[int] = []
    border_i: list[int] = []
    if ja == 0:
        border_j += [-1] * (ib - ia)
        border_i += list(range(ia, ib))
    if jb == ny:
        border_j += [ny] * (ib - ia)
        border_i += list(range(ia, ib))
    if ia == 0:
        border_j += list(range(ja, jb))
        border_i += [-1] * (jb - ja)
    if ib == nx_:
        border_j += list(range(ja, jb))
        border_i += [nx_] * (jb - ja)
    if border_j:
        js = np.concatenate([js, np.asarray(border_j)])
        is_ = np.concatenate([is_, np.asarray(border_i)])
    if len(js) == 0:
        return None
    vj, vi = js - j0, is_ - i0
    uj, ui = q1[0] - j0, q1[1] - i0
    opposite = vj * uj + vi * ui < 0
    if not opposite.any():
        return None
    d2 = (vj * vj + vi * vi).astype(np.float64)
    d2[~opposite] = np.inf
    k = int(np.lexsort((is_, js, d2))[0])
    return int(js[k]), int(is_[k])


def _pixel_graph(pixels: npt.NDArray[np.int64], nx_: int) -> tuple[npt.NDArray[np.int64],
                                                                     npt.NDArray[np.int64]]:
    """8-neighbour adjacency (both directions) among *pixels* (sorted flat indices)."""
    pj, pi = np.divmod(pixels, nx_)
    src: list[npt.NDArray[np.int64]] = []
    dst: list[npt.NDArray[np.int64]] = []
    for dj, di in ((0, 1), (1, -1), (1, 0), (1, 1)):
        q = (pj + dj) * nx_ + (pi + di)
        ok = (pi + di >= 0) & (pi + di < nx_)
        pos = np.searchsorted(pixels, q)
        pos = np.minimum(pos, len(pixels) - 1)
        hit = ok & (pixels[pos] == q)
        a = np.flatnonzero(hit)
        b = pos[hit]
        src += [a, b]
        dst += [b, a]
    return np.concatenate(src), np.concatenate(dst)


def _side_maxima(start: int, nbrs: list[list[int]], c: list[float], steps: int) -> list[float]:
    """Largest clearance reachable from *start* within *steps* along each skeleton branch."""
    out = []
    for first in nbrs[start]:
        seen = {start, first}
        frontier = [first]
        best = c[first]
        for _ in range(steps):
            nxt = []
            for a in frontier:
                for b in nbrs[a]:
                    if b not in seen:
                        seen.add(b)
                        nxt.append(b)
                        if c[b] > best:
                            best = c[b]
            frontier = nxt
            if not frontier:
                break
        out.append(best)
    return out


def _suppress(cand: npt.NDArray[np.int64], pixels: npt.NDArray[np.int64],
              c: npt.NDArray[np.float64], nx_: int, res: float) -> npt.NDArray[np.int64]:
    """Non-minimum suppression: keep a candidate only if no lower (or equal, earlier) candidate
    lies within its own clearance plus two pixels — one point per bottleneck."""
    if len(cand) == 0:
        return cand
    js, is_ = np.divmod(pixels[cand], nx_)
    pts = np.stack([js, is_], 1).astype(np.float64)
    tree = cKDTree(pts)
    order = np.lexsort((pixels[cand], c[cand]))
    alive = np.ones(len(cand), dtype=bool)
    kept = np.zeros(len(cand), dtype=bool)
    for k in order.tolist():
        if not alive[k]:
            continue
        kept[k] = True
        r = c[cand[k]] / res + 2.0
        for m in tree.query_ball_point(pts[k], r):
            if m != k:
                alive[m] = False
    return cand[kept]


def critical_points(
    g: nx.MultiGraph, skel: Skeleton, free: BoolArray, res: float, *, max_clearance: float,
    window: float | None = None, reach: float | None = None, min_rise: float | None = None,
) -> list[CriticalPoint]:
    """Local clearance minima along the skeleton, at most *max_clearance* metres (Fig. 3, 11).

    The skeleton used is the graph after one prune, so spurs running into corners (whose clearance
    falls to zero) do not mask the bottleneck they branch from. A skeleton pixel is a critical
    point when no skeleton pixel within *window* metres along the skeleton (default: the largest
    clearance of interest, ``max_clearance``) is lower, and when on both sides the skeleton rises
    by at least *min_rise* (default two pixels) within *reach* metres (default ``4 ·
    max_clearance``) — so a flat corridor does not give a point per pixel.
    """
    win = max_clearance if window is None else window
    far = 4.0 * max_clearance if reach is None else reach
    rise = 2.0 * res if min_rise is None else min_rise
    ny, nx_ = free.shape
    parts = [d["pixels"] for _, _, d in g.edges(data=True)]
    if not parts:
        return []
    pixels = np.unique(np.concatenate(parts))
    c = skel.clearance.ravel()[pixels]
    src, dst = _pixel_graph(pixels, nx_)
    # local minima along each skeleton chain (window clipped at the chain's ends)
    w = max(1, int(np.ceil(win / res)))
    cand_pix: list[int] = []
    clear_flat = skel.clearance.ravel()
    for _, _, d in sorted(g.edges(data=True), key=lambda e: (int(e[2]["pixels"][0]),
                                                          int(e[2]["pixels"][-1]))):
        chain = d["pixels"]
        if len(chain) < 3:
            continue
        cc = clear_flat[chain]
        mn = ndi.minimum_filter1d(cc, size=2 * w + 1, mode="nearest")
        hit = np.flatnonzero((cc <= mn + 1e-9) & (cc <= max_clearance))
        hit = hit[(hit > 0) & (hit < len(chain) - 1)]
        cand_pix += chain[hit].tolist()
    if not cand_pix:
        return []
    cand = np.unique(np.searchsorted(pixels, np.asarray(cand_pix, dtype=np.int64)))
    cand = _suppress(cand, pixels, c, nx_, res)
    nbrs: list[list[int]] = [[] for _ in range(len(pixels))]
    for a, b in zip(src.tolist(), dst.tolist(), strict=True):
        nbrs[a].append(b)
    steps = int(np.ceil(far / res))
    out: list[CriticalPoint] = []
    c_list = c.tolist()  # Python floats: the branch walks read one per pixel
    for k in cand.tolist():
        if len(nbrs[k]) != 2:  # a junction or an end: not a point on one passage
            continue
        sides = _side_maxima(k, nbrs, c_list, steps)
        prom = min(sides) - float(c[k])
        if prom < rise:
            continue
        j, i = divmod(int(pixels[k]), nx_)
        q1 = (int(skel.nearest[0, j, i]), int(skel.nearest[1, j, i]))
        radius = int(np.ceil(3.0 * np.hypot(q1[0] - j, q1[1] - i))) + 3
        q2 = _second_obstacle(free, (j, i), q1, radius)
        if q2 is None:
            continue
        width = float(np.hypot(q1[0] - q2[0], q1[1] - q2[1]) * res)
        out.append(CriticalPoint(p=(j, i), q1=q1, q2=q2, clearance=float(c[k]), width=width,
                                 prominence=prom, edge=(-1, -1, -1)))
    return out


def dedupe(points: list[CriticalPoint], res: float) -> list[CriticalPoint]:
    """Drop critical points lying within the opening of a narrower one (same bottleneck)."""
    if not points:
        return []
    order = sorted(range(len(points)), key=lambda k: (points[k].clearance, points[k].p))
    pts = np.array([points[k].p for k in range(len(points))], dtype=np.float64)
    tree = cKDTree(pts)
    gone = np.zeros(len(points), dtype=bool)
    kept: list[CriticalPoint] = []
    cmax = max(c.clearance for c in points)
    for k in order:
        if gone[k]:
            continue
        c = points[k]
        kept.append(c)
        for m in tree.query_ball_point(pts[k], (max(c.clearance, cmax) + 2 * res) / res):
            if m != k and not gone[m]:
                o = points[m]
                dist = np.hypot(c.p[0] - o.p[0], c.p[1] - o.p[1]) * res
                if dist < max(o.clearance, c.clearance) + 2 * res:
                    gone[m] = True
    kept.sort(key=lambda c: c.p)
    return kept


def line_pixels(c: CriticalPoint, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of the critical line q1 → p → q2 (8-connected: it blocks 4-connected regions)."""
    r1, c1 = draw_line(c.q1[0], c.q1[1], c.p[0], c.p[1])
    r2, c2 = draw_line(c.p[0], c.p[1], c.q2[0], c.q2[1])
    rr = np.concatenate([r1, r2])
    cc = np.concatenate([c1, c2])
    ok = (rr >= 0) & (rr < shape[0]) & (cc >= 0) & (cc < shape[1])
    return rr[ok], cc[ok]
