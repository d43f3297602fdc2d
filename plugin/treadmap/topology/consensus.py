"""Consensus of the topologies the same week gives at several cell phases.

Where the Linkage Diagram's cell boundaries fall (the grid's origin, a fraction of a cell)
moves single plans' rooms and doorways as much as any change of method does: a lane that
grazes a cell corner at one phase fills a whole cell at another, and a doorway that a
slightly wider or narrower lane suggests appears at one phase only. Cutting linked space
(paper §5, Fig. 11) is a hard decision at every critical point, so instead of trusting one
phase this module keeps what most phases agree on, as co-association (evidence accumulation)
clustering does for an ensemble of partitions (Fred & Jain, *Combining multiple clusterings
using evidence accumulation*, IEEE TPAMI 27(6), 2005):

1. every phase's regions are rasterised on one fine raster and each phase's labels spread to
   the pixels of the union it left unlabelled (nearest labelled pixel);
2. pixels with the same tuple of phase labels form an *atom*; atoms, largest first, join the
   cluster whose label tuple they share in more than half of the phases (half, when the base
   phase is among them), else start one;
3. clusters are split into their 4-connected pieces and pieces smaller than ``min_piece_m2``
   go to the nearest large one: the consensus regions;
4. a phase's doorway proposes a doorway between the consensus regions on its two sides;
   proposals of one pair within ``same_door_m`` are one opening, kept when two phases or more
   found it (else, so that no pair the phases connect falls apart, its best-supported one);
   the proposal nearest the opening's centre stands for it, its confidence scaled by the
   share of phases that found it.

Objects, waypoints and backbone paths are the base phase's, their regions looked up on the
consensus raster. The inputs must lie in one frame (the base phase's grid frame; see
:func:`treadmap.topology.build_consensus_topology`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi
from shapely.geometry import MultiPolygon, Polygon
from skimage.measure import label as label_pieces

from treadmap.errors import TopologyError
from treadmap.model import Doorway, Region, SpaceObject, Topology, Waypoint
from treadmap.topology.pipeline import _unique_id, doorway_crossings
from treadmap.topology.regions import mask_polygon
from treadmap.topology.space import Space

#: Consensus pieces smaller than this (m²) join the nearest larger one: slivers where the
#: phases' boundaries disagree by a pixel or two.
MIN_PIECE_M2 = 0.3
#: A doorway's sides are read this far (metres) from its midpoint along the line's normal;
#: where that lies off linked space, the nearer and farther offsets are tried.
SIDE_M = (0.4, 0.25, 0.6)
#: Proposals of one pair of regions this close (metres, midpoint to midpoint) are one opening.
SAME_DOOR_M = 0.75


@dataclass(frozen=True, slots=True)
class _Frame:
    """The consensus raster: pixel ``(j, i)`` has its centre at ``(x0 + (i+½)·res, y0 +
    (j+½)·res)``."""

    x0: float
    y0: float
    res: float
    shape: tuple[int, int]

    def pixel(self, x: float, y: float) -> tuple[int, int] | None:
        i = int(np.floor((x - self.x0) / self.res))
        j = int(np.floor((y - self.y0) / self.res))
        if 0 <= j < self.shape[0] and 0 <= i < self.shape[1]:
            return j, i
        return None


def _frame(phases: Sequence[Topology], res: float) -> _Frame:
    bounds = np.array([r.polygon.bounds for t in phases for r in t.regions])
    # a quarter pixel off the round metres: the phases' pixel edges (multiples of their own
    # raster, shifted by a fraction of a cell) then never pass through a pixel centre
    x0 = np.floor(bounds[:, 0].min() / res) * res - res + res / 4
    y0 = np.floor(bounds[:, 1].min() / res) * res - res + res / 4
    nx = int(np.ceil((bounds[:, 2].max() - x0) / res)) + 2
    ny = int(np.ceil((bounds[:, 3].max() - y0) / res)) + 2
    return _Frame(float(x0), float(y0), res, (ny, nx))


def _fill(out: npt.NDArray[np.int32], geom: Polygon | MultiPolygon, value: int,
          frame: _Frame) -> None:
    """Set the pixels of *out* whose centre lies in *geom* to *value* (holes excluded).

    A scanline fill by the even-odd rule: every pixel row's centre line crosses the rings'
    edges at points that, sorted, pair into the runs inside the polygon (a hole's edges end
    and restart a run), so each part costs one vectorised pass over rows × edges.
    """
    parts = geom.geoms if isinstance(geom, MultiPolygon) else [geom]
    res = frame.res
    for part in parts:
        if part.is_empty:
            continue
        rings = [np.asarray(r.coords) for r in (part.exterior, *part.interiors)]
        a = np.concatenate([r[:-1] for r in rings])
        b = np.concatenate([r[1:] for r in rings])
        minx, miny, maxx, maxy = part.bounds
        j0 = max(0, int(np.ceil((miny - frame.y0) / res - 0.5)))
        j1 = min(frame.shape[0] - 1, int(np.floor((maxy - frame.y0) / res - 0.5)))
        i0 = max(0, int(np.ceil((minx - frame.x0) / res - 0.5)))
        i1 = min(frame.shape[1], int(np.floor((maxx - frame.x0) / res - 0.5)) + 1)
        if j1 < j0 or i1 <= i0:
            continue
        yc = frame.y0 + (np.arange(j0, j1 + 1) + 0.5) * res
        lo, hi = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
        row, edge = np.nonzero((lo[None, :] <= yc[:, None]) & (yc[:, None] < hi[None, :]))
        t = (yc[row] - a[edge, 1]) / (b[edge, 1] - a[edge, 1])
        xc = a[edge, 0] + t * (b[edge, 0] - a[edge, 0])
        order = np.lexsort((xc, row))
        row, xc = row[order], xc[order]
        # pixel columns whose centre lies in [start, end) of each run
        first = np.clip(np.ceil((xc[0::2] - frame.x0) / res - 0.5).astype(np.int64), i0, i1)
        last = np.clip(np.ceil((xc[1::2] - frame.x0) / res - 0.5).astype(np.int64), i0, i1)
        delta = np.zeros((j1 - j0 + 1, i1 - i0 + 1), dtype=np.int32)
        np.add.at(delta, (row[0::2], first - i0), 1)
        np.add.at(delta, (row[0::2], last - i0), -1)
        inside = np.cumsum(delta, axis=1)[:, :-1] > 0
        out[j0:j1 + 1, i0:i1][inside] = value


def phase_labels(phases: Sequence[Topology], frame: _Frame) -> npt.NDArray[np.int32]:
    """``[phase, j, i]`` labels: region *k* of a phase is ``k + 1``; over the union of all
    phases' regions every pixel carries each phase's label (its nearest where it had none),
    0 elsewhere."""
    labels = np.zeros((len(phases), *frame.shape), dtype=np.int32)
    for p, topo in enumerate(phases):
        for k, region in enumerate(topo.regions, start=1):
            _fill(labels[p], region.polygon, k, frame)
    support = (labels > 0).any(axis=0)
    for p in range(len(phases)):
        empty = labels[p] == 0
        if (empty & support).any():
            j, i = ndi.distance_transform_edt(empty, return_distances=False,
                                              return_indices=True)
            labels[p] = labels[p][j, i]
    labels[:, ~support] = 0
    return labels


def consensus_labels(labels: npt.NDArray[np.int32]) -> npt.NDArray[np.int32]:
    """Co-association clusters of pixels (1, 2, … ; 0 off the support), as atoms of equal
    label tuples joined largest first (module docstring, step 2).

    Examples
    --------
    Three phases agree on a left and a right room except one phase's boundary, one pixel off:

    >>> a = np.array([[1, 1, 2, 2]] * 2)
    >>> b = np.array([[1, 1, 1, 2]] * 2)
    >>> consensus_labels(np.stack([a, a, b]))[0].tolist()
    [1, 1, 2, 2]
    """
    n = labels.shape[0]
    support = (labels > 0).all(axis=0)
    tuples = labels[:, support].T
    # one integer per label tuple (mixed radix) sorts far faster than rows of a 2-D array
    radix = tuples.max(axis=0).astype(np.int64) + 1 if len(tuples) else np.ones(n, np.int64)
    if float(np.prod(radix.astype(np.float64))) < 2.0 ** 62:
        weights = np.concatenate([[1], np.cumprod(radix[::-1])[:-1]])[::-1]
        keys_1d = tuples.astype(np.int64) @ weights
        _, first, inverse, counts = np.unique(keys_1d, return_index=True, return_inverse=True,
                                              return_counts=True)
        atoms = tuples[first]
    else:
        atoms, inverse, counts = np.unique(tuples, axis=0, return_inverse=True,
                                           return_counts=True)
    order = np.argsort(-counts, kind="stable")  # largest first, ties by label tuple
    keys = np.zeros((0, n), dtype=np.int32)
    cluster_of = np.zeros(len(atoms), dtype=np.int32)
    for a in order:
        atom = atoms[a]
        if len(keys):
            agree = (keys == atom).sum(axis=1)
            base = keys[:, 0] == atom[0]
            ok = (2 * agree > n) | ((2 * agree == n) & base)
            if ok.any():
                cand = np.flatnonzero(ok)
                # most phases agreeing, then the base phase agreeing, then the oldest cluster
                best = cand[np.lexsort((cand, ~base[cand], -agree[cand]))[0]]
                cluster_of[a] = best
                continue
        cluster_of[a] = len(keys)
        keys = np.vstack([keys, atom[None, :]])
    out = np.zeros(labels.shape[1:], dtype=np.int32)
    out[support] = cluster_of[np.ravel(inverse)] + 1
    return out


def consensus_pieces(clusters: npt.NDArray[np.int32], *, min_pixels: int) -> npt.NDArray[np.int32]:
    """The 4-connected pieces of each cluster (1, 2, … in raster order), pieces of fewer than
    *min_pixels* given to the nearest larger piece (module docstring, step 3)."""
    pieces = label_pieces(clusters, background=0, connectivity=1).astype(np.int32)
    sizes = np.bincount(pieces.ravel())
    small = sizes < min_pixels
    small[0] = False
    if small[1:].any() and not small[1:].all():
        drop = small[pieces]
        j, i = ndi.distance_transform_edt(drop | (pieces == 0), return_distances=False,
                                          return_indices=True)
        pieces[drop] = pieces[j, i][drop]
    _, relabel = np.unique(pieces, return_inverse=True)
    out = relabel.reshape(pieces.shape).astype(np.int32)
    return out if pieces.min() == 0 else out + 1


def _regions(phases: Sequence[Topology], labels: npt.NDArray[np.int32],
             pieces: npt.NDArray[np.int32],
             frame: _Frame) -> tuple[list[Region], npt.NDArray[np.int64]]:
    """Consensus regions: piece *k* becomes ``regions[k - 1]``; kind, label and stats from the
    base phase's region it overlaps most (its id too, for the largest such piece), its
    ``phase_agreement`` the mean over phases of the best IoU with one of their regions. Also
    the pixels of each piece (row) in each base region (column; 0: none)."""
    base = phases[0]
    n_pieces = int(pieces.max())
    size = np.bincount(pieces.ravel(), minlength=n_pieces + 1).astype(np.float64)
    flat = pieces.ravel()
    inside = flat > 0
    best_iou = np.zeros((len(phases), n_pieces + 1))
    source = np.zeros(n_pieces + 1, dtype=np.int64)
    base_inter = np.zeros((n_pieces + 1, len(base.regions) + 1), dtype=np.int64)
    for p, topo in enumerate(phases):
        lab = labels[p].ravel()
        m = len(topo.regions) + 1
        inter = np.bincount(flat[inside] * m + lab[inside],
                            minlength=(n_pieces + 1) * m).reshape(n_pieces + 1, m)
        area = np.bincount(lab[inside], minlength=m).astype(np.float64)
        iou = inter / np.maximum(size[:, None] + area[None, :] - inter, 1.0)
        best_iou[p] = iou.max(axis=1)
        if p == 0:
            base_inter = inter
            source = np.argmax(inter[:, 1:], axis=1) + 1  # base region label per piece
    boxes = ndi.find_objects(pieces)
    order = sorted(range(1, n_pieces + 1), key=lambda k: (-size[k], k))
    used: set[str] = set()
    ids: dict[int, str] = {}
    for k in order:
        src = base.regions[int(source[k]) - 1]
        if src.id not in used:
            ids[k] = src.id
            used.add(src.id)
        else:
            box = boxes[k - 1]
            assert box is not None
            depth = ndi.distance_transform_edt(np.pad(pieces[box] == k, 1))[1:-1, 1:-1]
            j, i = np.unravel_index(int(np.argmax(depth)), depth.shape)
            x = frame.x0 + (box[1].start + i + 0.5) * frame.res
            y = frame.y0 + (box[0].start + j + 0.5) * frame.res
            ids[k] = _unique_id("R", x, y, used)
    regions: list[Region] = []
    for k in range(1, n_pieces + 1):
        box = boxes[k - 1]
        assert box is not None
        mask = pieces[box] == k
        sub = Space(free=mask, res=frame.res,
                    x0=frame.x0 + box[1].start * frame.res,
                    y0=frame.y0 + box[0].start * frame.res)
        src = base.regions[int(source[k]) - 1]
        stats = {**src.stats, "phase_agreement": round(float(best_iou[:, k].mean()), 4)}
        regions.append(replace(src, id=ids[k], polygon=mask_polygon(mask, sub),
                               area_m2=float(size[k] * frame.res ** 2), stats=stats))
    return regions, base_inter


def _sides(door: Doorway, pieces: npt.NDArray[np.int32],
           frame: _Frame) -> tuple[int, int] | None:
    """The consensus pieces on the two sides of *door* (across its line), or None."""
    xy = np.asarray(door.line.coords)
    d = xy[-1] - xy[0]
    length = float(np.hypot(*d))
    if length == 0.0:
        return None
    normal = np.array([-d[1], d[0]]) / length
    mx, my = door.midpoint
    for off in SIDE_M:
        ends = []
        for sign in (1.0, -1.0):
            px = frame.pixel(mx + sign * off * normal[0], my + sign * off * normal[1])
            ends.append(int(pieces[px]) if px is not None else 0)
        if ends[0] > 0 and ends[1] > 0:
            return (ends[0], ends[1]) if ends[0] != ends[1] else None
    return None


def _doorways(phases: Sequence[Topology], pieces: npt.NDArray[np.int32], frame: _Frame,
              ids: list[str], *, same_door_m: float) -> list[Doorway]:
    """Consensus doorways (module docstring, step 4)."""
    n = len(phases)
    by_pair: dict[tuple[int, int], list[tuple[int, Doorway]]] = {}
    for p, topo in enumerate(phases):
        for door in sorted(topo.doorways, key=lambda d: d.id):
            sides = _sides(door, pieces, frame)
            if sides is not None:
                by_pair.setdefault((min(sides), max(sides)), []).append((p, door))
    out: list[Doorway] = []
    used: set[str] = set()
    for (a, b), props in sorted(by_pair.items()):
        groups: list[list[tuple[int, Doorway]]] = []
        for prop in props:  # single linkage on the midpoints, in phase then id order
            mx, my = prop[1].midpoint
            near = [g for g in groups if any(np.hypot(mx - q.midpoint[0], my - q.midpoint[1])
                                             <= same_door_m for _, q in g)]
            if not near:
                groups.append([prop])
                continue
            keep = near[0]
            keep.append(prop)
            for g in near[1:]:
                keep.extend(g)
                groups.remove(g)
        support = [len({p for p, _ in g}) for g in groups]
        kept = [g for g, s in zip(groups, support, strict=True) if s >= 2]
        if not kept:  # the pair stays joined: its best-supported proposal
            kept = [groups[int(np.argmax([len(g) for g in groups]))]]
        for g in kept:
            cx = float(np.mean([d.midpoint[0] for _, d in g]))
            cy = float(np.mean([d.midpoint[1] for _, d in g]))
            # the proposal nearest the opening's centre, of any phase: the phases place one
            # door a cell apart (the base's own was 0.01 F1 worse on the dev weeks)
            rep = min((d for _, d in g),
                      key=lambda d: (np.hypot(d.midpoint[0] - cx, d.midpoint[1] - cy), d.id))
            share = sum(max(d.confidence for q, d in g if q == p)
                        for p in {p for p, _ in g}) / n
            did = rep.id if rep.id not in used else _unique_id("D", *rep.midpoint, used)
            used.add(did)
            ra, rb = ids[a - 1], ids[b - 1]
            out.append(replace(rep, id=did, connects=(min(ra, rb), max(ra, rb)),
                               confidence=round(float(share), 4)))
    return sorted(out, key=lambda d: d.id)


def consensus_topology(phases: Sequence[Topology], *, resolution: float = 0.05,
                       min_piece_m2: float = MIN_PIECE_M2,
                       same_door_m: float = SAME_DOOR_M) -> Topology:
    """The topology most of *phases* agree on (module docstring); ``phases[0]`` is the base.

    Parameters
    ----------
    phases : sequence of Topology
        One week's topologies at several cell phases, in one frame.
    resolution : float
        Pixel size (metres) of the consensus raster.
    min_piece_m2 : float
        Smaller consensus pieces join the nearest larger one.
    same_door_m : float
        Doorway proposals of one pair of regions this close are one opening.

    Returns
    -------
    Topology
        ``meta`` is the base phase's plus ``phases`` (how many were combined).

    Examples
    --------
    Two rooms side by side with a doorway; the second phase puts the wall 0.1 m further
    right and misses the doorway, the third adds a stray cut through the left room:

    >>> from shapely.geometry import LineString, box
    >>> def topo(wall, doors, cut=None):
    ...     rooms = [box(0, 0, wall, 4), box(wall, 0, 8, 4)]
    ...     if cut:
    ...         rooms = [box(0, 0, wall, cut), box(0, cut, wall, 4), rooms[1]]
    ...     regions = [Region(id=f"R{k}", polygon=g, area_m2=g.area)
    ...                for k, g in enumerate(rooms)]
    ...     dw = [Doorway(id="D1", line=LineString([(wall, 1.5), (wall, 2.5)]), width_m=1.0,
    ...                   clearance_m=0.5, connects=("R0", "R1"), confidence=0.8)][:doors]
    ...     return Topology(regions=regions, doorways=dw)
    >>> t = consensus_topology([topo(4.0, 1), topo(4.1, 0), topo(4.0, 1, cut=2.0)])
    >>> [(r.id, round(r.area_m2)) for r in t.regions]
    [('R0', 16), ('R1', 16)]
    >>> [(d.id, d.connects, d.confidence) for d in t.doorways]
    [('D1', ('R0', 'R1'), 0.5333)]
    """
    if not phases:
        raise TopologyError("consensus of cell phases: no phase given")
    if not any(t.regions for t in phases):
        return phases[0]  # nothing linked enough at any phase: the base's empty topology
    phases = [t for t in phases if t.regions]
    if len(phases) == 1:
        return phases[0]
    frame = _frame(phases, resolution)
    labels = phase_labels(phases, frame)
    clusters = consensus_labels(labels)
    pieces = consensus_pieces(clusters,
                              min_pixels=max(1, int(round(min_piece_m2 / resolution ** 2))))
    regions, base_inter = _regions(phases, labels, pieces, frame)
    ids = [r.id for r in regions]
    doorways = _doorways(phases, pieces, frame, ids, same_door_m=same_door_m)
    base = phases[0]

    def region_at(x: float, y: float) -> str | None:
        px = frame.pixel(x, y)
        k = int(pieces[px]) if px is not None else 0
        return ids[k - 1] if k > 0 else None

    # an object lies in a hole of linked space: its region is the consensus region that most
    # of the base phase's region holding it became
    became = {r.id: ids[int(np.argmax(base_inter[1:, k]))]
              for k, r in enumerate(base.regions, start=1) if base_inter[1:, k].any()}
    objects: list[SpaceObject] = []
    for o in base.objects:
        c = o.polygon.representative_point()
        region = became.get(o.region) if o.region is not None else None
        objects.append(replace(o, region=region or region_at(c.x, c.y)))
    waypoints: list[Waypoint] = [replace(w, region=region_at(w.x, w.y)) for w in base.waypoints]
    # the skeleton's paths; the base's crossings through its own doorways are made anew
    paths = list(base.paths[: int(base.meta.get("backbone_edges", len(base.paths)))])
    paths += doorway_crossings(waypoints, paths, doorways)
    meta = {**base.meta, "phases": len(phases)}
    return Topology(regions=regions, doorways=doorways, objects=objects, waypoints=waypoints,
                    paths=paths, meta=meta)
