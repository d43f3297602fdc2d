"""Skeleton graph, prune and refine (paper §5, Figures 9–10).

Nodes are skeleton junctions (≥ 3 skeleton neighbours, adjacent junction pixels merged) and end
points; edges are the pixel paths between them, with their length and minimum clearance in metres.
Parallel edges are kept (:class:`networkx.MultiGraph`): a loop around a table has two sides.

*Prune* removes every vertex connected to only one other (end points, spurs); *refine* replaces
every vertex with exactly two connections (a conduit vertex) by a single edge. The paper found
refine → prune → refine best (:func:`simplify`).
"""

from __future__ import annotations

import networkx as nx
import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi

from treadmap.topology.skeleton import Skeleton

_OFFS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))
_SQRT2 = float(np.sqrt(2.0))


def _neighbour_count(mask: npt.NDArray[np.bool_]) -> npt.NDArray[np.int64]:
    k = np.ones((3, 3), dtype=np.int64)
    k[1, 1] = 0
    return ndi.convolve(mask.astype(np.int64), k, mode="constant", cval=0) * mask


def _path_length(js: npt.NDArray[np.int64], is_: npt.NDArray[np.int64], res: float) -> float:
    if len(js) < 2:
        return 0.0
    d = np.hypot(np.diff(js), np.diff(is_))
    return float(d.sum() * res)


def skeleton_graph(skel: Skeleton, res: float) -> nx.MultiGraph:
    """Turn a skeleton raster into a graph (Figure 9).

    Node attributes: ``j``, ``i`` (pixel), ``clearance`` (m), ``kind`` (``junction`` | ``end`` |
    ``loop``). Edge attributes: ``length`` (m), ``min_clearance`` (m), ``pixels`` (flat pixel
    indices from one end to the other, both end pixels included). Node ids are the flat index of a
    representative pixel, so the graph is deterministic.
    """
    mask = skel.mask
    ny, nx_ = mask.shape
    count = _neighbour_count(mask)
    nodepix = mask & (count != 2)
    lab, nlab = ndi.label(nodepix, structure=np.ones((3, 3), dtype=bool))
    g = nx.MultiGraph()
    flat_lab = lab.ravel()
    # representative pixel of each node cluster: the one with largest clearance, then lowest index
    node_of_label = np.zeros(nlab + 1, dtype=np.int64)
    if nlab:
        idx = np.flatnonzero(flat_lab)
        labs = flat_lab[idx]
        cl = skel.clearance.ravel()[idx]
        order = np.lexsort((idx, -cl, labs))
        first = np.ones(len(order), dtype=bool)
        first[1:] = labs[order][1:] != labs[order][:-1]
        reps = idx[order][first]
        node_of_label[labs[order][first]] = reps
        sizes = np.bincount(labs, minlength=nlab + 1)
        for lb, rep in zip(labs[order][first], reps, strict=True):
            j, i = divmod(int(rep), nx_)
            kind = "end" if sizes[lb] == 1 and count[j, i] <= 1 else "junction"
            g.add_node(int(rep), j=j, i=i, clearance=float(skel.clearance[j, i]), kind=kind)
    flat_mask = mask.ravel()
    clear_flat = skel.clearance.ravel()
    pix = np.flatnonzero(flat_mask)
    pj, pi = np.divmod(pix, nx_)
    # each skeleton pixel's skeleton neighbours (flat indices, -1 for none), in _OFFS order
    nb = np.full((len(pix), len(_OFFS)), -1, dtype=np.int64)
    for k, (dj, di) in enumerate(_OFFS):
        jj, ii = pj + dj, pi + di
        ok = (jj >= 0) & (jj < ny) & (ii >= 0) & (ii < nx_)
        q = np.where(ok, jj * nx_ + ii, 0)
        ok &= flat_mask[q]
        nb[ok, k] = q[ok]
    is_node = nodepix.ravel()[pix]
    # a chain pixel has exactly two neighbours: the walk leaves it by the one it did not come
    # from, so two lookups replace a scan of eight offsets per pixel (the walk is the cost)
    chain = ~is_node
    first_two = np.argsort(nb[chain] < 0, axis=1, kind="stable")[:, :2]
    ends = np.take_along_axis(nb[chain], first_two, axis=1)
    cpix = pix[chain].tolist()
    nb0 = dict(zip(cpix, ends[:, 0].tolist(), strict=True))
    nb1 = dict(zip(cpix, ends[:, 1].tolist(), strict=True))
    node_pixels = pix[is_node].tolist()
    lab_of = dict(zip(node_pixels, flat_lab[pix[is_node]].tolist(), strict=True))
    node_of = {p: int(node_of_label[lb]) for p, lb in lab_of.items()}
    visited: set[int] = set()

    def add_edge(u: int, v: int, path: list[int]) -> None:
        arr = np.asarray(path, dtype=np.int64)
        js, is_ = np.divmod(arr, nx_)
        g.add_edge(u, v, length=_path_length(js, is_, 1.0) * res,
                   min_clearance=float(clear_flat[arr].min()), pixels=arr)

    for p, row in zip(node_pixels, nb[is_node].tolist(), strict=True):
        u = node_of[p]
        lp = lab_of[p]
        for q in row:
            if q < 0 or q in lab_of:  # a node pixel: the same 8-connected cluster, same node
                continue
            if q in visited:
                continue
            path = [u] if u != p else []
            path += [p, q]
            visited.add(q)
            prev, cur = p, q
            while True:
                a = nb0[cur]
                r = nb1[cur] if a == prev else a
                if r in lab_of:
                    if cur == q and lab_of[r] == lp:
                        r = -1  # the chain returns to the cluster it left: a dead end
                    else:
                        path.append(r)
                        v = node_of[r]
                        if v != r:
                            path.append(v)
                        add_edge(u, v, path)
                        break
                elif r in visited:
                    r = -1
                if r < 0:  # dead end inside a chain (should not happen): close as an end node
                    g.add_node(cur, j=cur // nx_, i=cur % nx_, clearance=float(clear_flat[cur]),
                               kind="end")
                    add_edge(u, cur, path)
                    break
                visited.add(r)
                path.append(r)
                prev, cur = cur, r
    # isolated cycles (no junction, no end): one node per cycle, a self-loop
    for p in cpix:
        if p in visited:
            continue
        visited.add(p)
        g.add_node(p, j=p // nx_, i=p % nx_, clearance=float(clear_flat[p]), kind="loop")
        path = [p]
        prev, cur = -1, p
        while True:
            a = nb0[cur]
            r = nb1[cur] if a == prev else a
            if r in visited:
                break
            visited.add(r)
            path.append(r)
            prev, cur = cur, r
        path.append(p)
        add_edge(p, p, path)
    return g


def _merge_pixels(a: npt.NDArray[np.int64], a_from_u: bool, b: npt.NDArray[np.int64],
                  b_from_v: bool) -> npt.NDArray[np.int64]:
    """Join two pixel paths that meet at a shared vertex."""
    pa = a if a_from_u else a[::-1]
    pb = b if b_from_v else b[::-1]
    return np.concatenate([pa, pb[1:]])


def prune(g: nx.MultiGraph) -> nx.MultiGraph:
    """Remove every vertex connected to only one other: end points and spurs (paper §5)."""
    h = g.copy()
    _prune(h)
    return h


def _prune(h: nx.MultiGraph) -> None:
    h.remove_nodes_from([n for n in h.nodes if h.degree(n) == 1])


def refine(g: nx.MultiGraph, *, res: float | None = None) -> nx.MultiGraph:
    """Replace every conduit vertex (exactly two connections) by one edge (paper §5)."""
    h = g.copy()
    _refine(h)
    return h


def _refine(h: nx.MultiGraph) -> None:
    for n in sorted(h.nodes):
        if n not in h or h.degree(n) != 2 or h.number_of_edges(n, n) > 0:
            continue
        (a, _, ka, da), (b, _, kb, db) = sorted(
            ((nb, n, k, d) for _, nb, k, d in h.edges(n, keys=True, data=True)),
            key=lambda t: (t[0], t[2]),
        )
        attrs = {
            "length": da["length"] + db["length"],
            "min_clearance": min(da["min_clearance"], db["min_clearance"]),
        }
        if "pixels" in da and "pixels" in db:
            pa, pb = da["pixels"], db["pixels"]
            # orient pa to run a -> n and pb to run n -> b
            a_ends_at_n = _ends_at(pa, n)
            b_starts_at_n = _starts_at(pb, n)
            attrs["pixels"] = _merge_pixels(pa, a_ends_at_n, pb, b_starts_at_n)
        h.remove_edge(a, n, ka)
        h.remove_edge(n, b, kb)
        h.remove_node(n)
        h.add_edge(a, b, **attrs)


def _ends_at(p: npt.NDArray[np.int64], n: int) -> bool:
    return bool(p[-1] == n) or not bool(p[0] == n)


def _starts_at(p: npt.NDArray[np.int64], n: int) -> bool:
    return bool(p[0] == n) or not bool(p[-1] == n)


def simplify(g: nx.MultiGraph) -> nx.MultiGraph:
    """Refine, prune, refine — the order the paper found best (Figure 10)."""
    # one copy, edited in place: the same graph as the three copies of the composition
    h = g.copy()
    _refine(h)
    _prune(h)
    _refine(h)
    return h
