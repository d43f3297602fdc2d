"""Objects inside regions: obstacles enclosed by free space, e.g. tables (paper §5, Figure 12).

An object is an obstacle component that free space surrounds completely (a hole in linked space,
not touching the building's outer boundary) and that lies within one region. Its footprint is
described by the minimum rotated rectangle: position, size, orientation. When the tag heights of
sightings around it are low — people seated (~0.85 m) rather than standing (~1.2 m) — it is
suggested to be a ``table``.

In linked space (movement mode) most holes are patches of floor nobody happened to cross: the
gaps between lanes, slivers between parallel lanes and triangles at corners. People keep about
half a body's width from a thing they walk around, so the hole round a real object is its
outline widened by that margin on every side: a compact, nearly rectangular hole at least a
metre across (``min_width_m``, ``min_fill``; see :func:`find_objects`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely
from scipy import ndimage as ndi
from shapely.geometry import MultiPoint, Polygon

from treadmap.topology.space import Space

#: Midway between a seated (~0.85 m) and a standing (~1.2 m) worn tag.
SEATED_BELOW_M = 1.02


@dataclass(slots=True)
class FoundObject:
    """An enclosed obstacle in metres (see :class:`treadmap.model.SpaceObject`)."""

    polygon: Polygon
    centre: tuple[float, float]
    size_m: tuple[float, float]
    orientation_deg: float
    area_m2: float
    room_label: int
    mean_height_m: float | None
    kind: str


def _rectangle(poly: Polygon) -> tuple[Polygon, tuple[float, float], float]:
    rect = shapely.minimum_rotated_rectangle(poly)
    if not isinstance(rect, Polygon):
        rect = poly.envelope if isinstance(poly.envelope, Polygon) else poly
    xs, ys = rect.exterior.coords.xy
    e1 = (xs[1] - xs[0], ys[1] - ys[0])
    e2 = (xs[2] - xs[1], ys[2] - ys[1])
    l1, l2 = float(np.hypot(*e1)), float(np.hypot(*e2))
    long_e = e1 if l1 >= l2 else e2
    angle = float(np.degrees(np.arctan2(long_e[1], long_e[0]))) % 180.0
    return rect, (max(l1, l2), min(l1, l2)), round(angle, 6) % 180.0


def find_objects(
    space: Space, rooms: npt.NDArray[np.int32], *, min_area_m2: float = 0.1,
    max_area_m2: float = 30.0, band_m: float = 0.9, min_width_m: float = 0.0,
    min_fill: float = 0.0,
) -> list[FoundObject]:
    """Obstacles enclosed by free space within one region (Figure 12).

    Parameters
    ----------
    space : Space
    rooms : int array
        Final region labels (0 = obstacle).
    min_area_m2, max_area_m2 : float, keyword-only
        Footprint limits: smaller holes are noise, larger ones are building structure.
    band_m : float, keyword-only
        Width of the band around the object in which sighting heights are averaged.
    min_width_m : float, keyword-only
        The footprint's minimum rotated rectangle is at least this wide (metres): a sliver of
        unvisited floor between two parallel lanes is no object.
    min_fill : float, keyword-only
        The obstacle covers at least this share of that rectangle: a thing's outline widened
        by a margin is nearly rectangular, a patch of floor bounded by lanes meeting at an
        angle is not (a triangle covers half its rectangle).

    Examples
    --------
    In a walked 6 m × 4 m room, an unvisited 1.6 m × 0.8 m rectangle is an object; a
    triangle of the same extent is no object when ``min_fill`` exceeds one half:

    >>> import numpy as np
    >>> from treadmap.topology.space import Space
    >>> free = np.ones((40, 60), dtype=bool)
    >>> free[10:18, 8:24] = False
    >>> jj, ii = np.mgrid[0:8, 0:16]
    >>> free[22:30, 36:52] &= ~(ii >= 2 * jj)
    >>> space = Space(free=free, res=0.1)
    >>> rooms = free.astype(np.int32)
    >>> [tuple(round(v, 2) for v in o.size_m)
    ...  for o in find_objects(space, rooms, min_area_m2=0.5, min_fill=0.6)]
    [(1.6, 0.8)]
    >>> len(find_objects(space, rooms, min_area_m2=0.5))
    2
    """
    obst = ~space.free
    lab, n = ndi.label(obst, structure=np.ones((3, 3), dtype=bool))
    if n == 0:
        return []
    border = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    px = space.res * space.res
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    slices = ndi.find_objects(lab)
    out: list[FoundObject] = []
    band = max(1, int(round(band_m / space.res)))
    for k in range(1, n + 1):
        if k in border or sizes[k] * px < min_area_m2 or sizes[k] * px > max_area_m2:
            continue
        sl = slices[k - 1]
        if sl is None:
            continue
        j0, j1 = max(sl[0].start - band - 1, 0), min(sl[0].stop + band + 1, obst.shape[0])
        i0, i1 = max(sl[1].start - band - 1, 0), min(sl[1].stop + band + 1, obst.shape[1])
        sub = lab[j0:j1, i0:i1] == k
        ring = ndi.binary_dilation(sub, structure=np.ones((3, 3), dtype=bool)) & ~sub
        ring_rooms = rooms[j0:j1, i0:i1][ring]
        if (ring_rooms == 0).any():
            continue  # touches other obstacles: part of the structure, not enclosed
        vals, counts = np.unique(ring_rooms, return_counts=True)
        room = int(vals[np.argmax(counts)])
        if counts.max() < 0.9 * counts.sum():
            continue  # straddles regions: a wall stub between them rather than an object
        jj, ii = np.nonzero(sub)
        x = space.x0 + (ii + i0) * space.res
        y = space.y0 + (jj + j0) * space.res
        r = space.res
        corners = np.concatenate([
            np.stack([x, y], 1), np.stack([x + r, y], 1),
            np.stack([x, y + r], 1), np.stack([x + r, y + r], 1)])
        hull = MultiPoint(corners).convex_hull
        if not isinstance(hull, Polygon):
            continue
        rect, size, angle = _rectangle(hull)
        if size[1] < min_width_m or sizes[k] * px < min_fill * rect.area:
            continue  # a sliver or a corner of floor between lanes, not a thing
        height: float | None = None
        if space.z is not None:
            near = ndi.binary_dilation(sub, iterations=band) & ~sub
            z = space.z[j0:j1, i0:i1][near]
            ok = np.isfinite(z)
            w = (space.dwell[j0:j1, i0:i1][near][ok] if space.dwell is not None
                 else np.ones(int(ok.sum())))
            if ok.any() and float(w.sum()) > 0:
                # every sighting counts once: people seated at a table for an hour outweigh
                # the passers-by on the lanes around it
                height = float(np.average(z[ok], weights=w))
        kind = "table" if height is not None and height < SEATED_BELOW_M else "obstacle"
        c = rect.centroid
        out.append(FoundObject(polygon=rect, centre=(float(c.x), float(c.y)), size_m=size,
                               orientation_deg=angle, area_m2=float(sizes[k] * px),
                               room_label=room, mean_height_m=height, kind=kind))
    out.sort(key=lambda o: (o.centre[1], o.centre[0]))
    return out
