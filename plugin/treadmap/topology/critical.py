"""Critical points and critical lines (paper §2 Fig. 3, §5 Fig. 11).

A critical point is a skeleton point whose clearance is a local minimum along the skeleton and at
most half a door width. Its critical line joins it to its two nearest obstacle points, one on each
side; cutting free space along those lines gives the candidate regions.
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np
from scipy.signal import find_peaks
from skimage.draw import line as draw_line

from treadmap.topology.skeleton import Skeleton
from treadmap.topology.space import BoolArray


@dataclass(slots=True)
class CriticalPoint:
    """A local clearance minimum on the skeleton with its critical line.

    ``p``, ``q1``, ``q2`` are pixels ``(j, i)``: the skeleton point and its two nearest obstacle
    points on opposite sides. ``clearance`` is in metres, ``width`` is ``|q1 q2|`` in metres
    (the opening the line spans), ``edge`` the skeleton-graph edge it lies on.
    """

    p: tuple[int, int]
    q1: tuple[int, int]
    q2: tuple[int, int]
    clearance: float
    width: float
    prominence: float
    edge: tuple[int, int, int]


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


def critical_points(
    g: nx.MultiGraph, skel: Skeleton, free: BoolArray, res: float, *, max_clearance: float,
    min_prominence: float | None = None,
) -> list[CriticalPoint]:
    """Local clearance minima along every skeleton edge, at most *max_clearance* (metres).

    A minimum must be lower than the skeleton on both sides by at least *min_prominence*
    (default: two pixels) before the skeleton drops lower again (the prominence of
    :func:`scipy.signal.find_peaks`), so flat corridors do not give a point per pixel. Minima at
    an edge's end pixels (junctions, end points) are not critical points.
    """
    prom = 2.0 * res if min_prominence is None else min_prominence
    ny, nx_ = free.shape
    clear = skel.clearance.ravel()
    out: list[CriticalPoint] = []
    for u, v, k, d in sorted(g.edges(keys=True, data=True), key=lambda e: (e[0], e[1], e[2])):
        pix = d["pixels"]
        if len(pix) < 3:
            continue
        c = clear[pix]
        # round to suppress float noise in plateaus so the plateau centre is found
        neg = -np.round(c / res, 6)
        peaks, props = find_peaks(neg, prominence=prom / res, plateau_size=1)
        for pk, pr in zip(peaks.tolist(), props["prominences"].tolist(), strict=True):
            cp = float(c[pk])
            if cp > max_clearance:
                continue
            j, i = divmod(int(pix[pk]), nx_)
            q1 = (int(skel.nearest[0, j, i]), int(skel.nearest[1, j, i]))
            radius = int(np.ceil(3.0 * np.hypot(q1[0] - j, q1[1] - i))) + 3
            q2 = _second_obstacle(free, (j, i), q1, radius)
            if q2 is None:
                continue
            width = float(np.hypot(q1[0] - q2[0], q1[1] - q2[1]) * res)
            out.append(CriticalPoint(p=(j, i), q1=q1, q2=q2, clearance=cp, width=width,
                                     prominence=float(pr) * res, edge=(u, v, k)))
    return out


def dedupe(points: list[CriticalPoint], res: float) -> list[CriticalPoint]:
    """Drop critical points lying within the opening of a narrower one (same bottleneck)."""
    order = sorted(range(len(points)), key=lambda k: (points[k].clearance, points[k].p))
    kept: list[CriticalPoint] = []
    for k in order:
        c = points[k]
        clash = False
        for o in kept:
            dist = np.hypot(c.p[0] - o.p[0], c.p[1] - o.p[1]) * res
            if dist < max(o.clearance, c.clearance) + 2 * res:
                clash = True
                break
        if not clash:
            kept.append(c)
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
