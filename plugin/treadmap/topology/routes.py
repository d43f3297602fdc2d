"""Routes (paper §5): Dijkstra on the Linkage Diagram, and the backbone route on the skeleton.

* :func:`shortest_cell_route` — "given both start and end cells, a straightforward application of
  Dijkstra's algorithm will yield the shortest route" over linked edges.
* :func:`backbone_route` — "the shortest path from any point to the backbone, and then travel along
  the backbone to the destination": the route stays as far from obstacles as the skeleton does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from skimage.graph import MCP_Geometric

from treadmap.errors import TopologyError
from treadmap.model import DIR_E, LinkageDiagram
from treadmap.topology.pipeline import TopologyResult


@dataclass(slots=True)
class Route:
    """A route in metres: the polyline and its length."""

    coords: list[tuple[float, float]]
    length_m: float


def shortest_cell_route(
    ld: LinkageDiagram, start_xy: tuple[float, float], goal_xy: tuple[float, float]
) -> Route:
    """Shortest route between the cells of two points over linked edges (Dijkstra, §5).

    Raises :class:`~treadmap.errors.TopologyError` when a point's cell has no linked edge or the
    two cells are not connected.
    """
    sel = np.asarray(ld.linked, dtype=bool)
    ix = np.asarray(ld.ix, dtype=np.int64)[sel]
    iy = np.asarray(ld.iy, dtype=np.int64)[sel]
    d = np.asarray(ld.dir)[sel]
    jx = ix + (d == DIR_E)
    jy = iy + (d != DIR_E)
    a = np.stack([ix, iy], 1)
    b = np.stack([jx, jy], 1)
    cells, inv = np.unique(np.concatenate([a, b]), axis=0, return_inverse=True)
    inv = inv.ravel()
    n = len(cells)
    if n == 0:
        raise TopologyError("the Linkage Diagram has no linked edge: no route")
    u, v = inv[: len(a)], inv[len(a):]
    w = np.full(len(u), ld.grid.cell)
    graph = coo_matrix((np.concatenate([w, w]), (np.concatenate([u, v]), np.concatenate([v, u]))),
                       shape=(n, n)).tocsr()

    def index(xy: tuple[float, float]) -> int:
        c = ld.grid.cell_of(*xy)
        hit = np.flatnonzero((cells[:, 0] == c[0]) & (cells[:, 1] == c[1]))
        if len(hit) == 0:
            raise TopologyError(f"point {xy} lies in cell {c}, which has no linked edge")
        return int(hit[0])

    s, t = index(start_xy), index(goal_xy)
    dist, pred = dijkstra(graph, indices=s, return_predecessors=True)
    if not np.isfinite(dist[t]):
        raise TopologyError(f"no linked route from {start_xy} to {goal_xy}")
    path = [t]
    while path[-1] != s:
        path.append(int(pred[path[-1]]))
    path.reverse()
    coords = [ld.grid.centre(int(cells[k, 0]), int(cells[k, 1])) for k in path]
    return Route(coords=[(float(x), float(y)) for x, y in coords], length_m=float(dist[t]))


def _traceback(mcp: MCP_Geometric, end: tuple[int, int]) -> list[tuple[int, int]]:
    return [(int(a), int(b)) for a, b in mcp.traceback(end)]


def backbone_route(
    result: TopologyResult, start_xy: tuple[float, float], goal_xy: tuple[float, float]
) -> Route:
    """Point → nearest skeleton point → along the skeleton → destination (§5, Fig. 9).

    The legs to and from the skeleton are geodesic shortest paths through free space; the middle
    leg follows skeleton pixels, preferring high clearance (cost per step ``1 / clearance``), so
    the route keeps clear of obstacles. Raises :class:`~treadmap.errors.TopologyError` when a
    point is not in free space or no route exists.
    """
    space = result.space
    free = space.free
    skel = result.skeleton.mask
    grid = result.grid  # movement mode: the rasters lie in the grid's frame
    ends = []
    for xy in (start_xy, goal_xy):
        j, i = space.to_ji(*(xy if grid is None else map(float, grid.to_grid(*xy))))
        if not space.inside(j, i) or not free[j, i]:
            raise TopologyError(f"point {xy} is not in free (linked) space")
        ends.append((j, i))
    if not skel.any():
        raise TopologyError("empty skeleton: no backbone route")
    # legs: geodesic distance from each end through free space to the skeleton
    cost_free = np.where(free, 1.0, np.inf)
    legs = []
    for e, xy in zip(ends, (start_xy, goal_xy), strict=True):
        mcp = MCP_Geometric(cost_free, fully_connected=True)
        cum, _ = mcp.find_costs([e])
        cand = np.where(skel & np.isfinite(cum), cum, np.inf)
        k = int(np.argmin(cand))
        if not np.isfinite(cand.flat[k]):
            raise TopologyError(f"point {xy} cannot reach the backbone")
        hit = (k // free.shape[1], k % free.shape[1])
        legs.append(_traceback(mcp, hit))
    clear = result.skeleton.clearance
    cost_skel: npt.NDArray[np.float64] = np.where(
        skel, 1.0 / np.maximum(clear, space.res), np.inf)
    mcp = MCP_Geometric(cost_skel, fully_connected=True)
    a, b = legs[0][-1], legs[1][-1]
    cum, _ = mcp.find_costs([a], [b])
    if not np.isfinite(cum[b]):
        raise TopologyError(f"no backbone route from {start_xy} to {goal_xy}")
    middle = _traceback(mcp, b)
    pix = legs[0] + middle[1:] + legs[1][::-1][1:]
    js = np.array([p[0] for p in pix], dtype=np.float64)
    is_ = np.array([p[1] for p in pix], dtype=np.float64)
    xs, ys = space.to_xy(js, is_)
    if grid is not None:
        xs, ys = grid.to_world(xs, ys)
    coords = [(float(start_xy[0]), float(start_xy[1]))]
    coords += [(float(x), float(y)) for x, y in zip(xs, ys, strict=True)]
    coords.append((float(goal_xy[0]), float(goal_xy[1])))
    arr = np.asarray(coords)
    length = float(np.hypot(*np.diff(arr, axis=0).T).sum())
    return Route(coords=coords, length_m=length)
