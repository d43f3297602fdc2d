"""Walkable geometry and room layout of a floor plan, for the pedestrian simulator.

Everything here is a pure function of rasters (``free[row, col]``, image orientation, row 0 at the
top) and returns metric objects in the project frame: metres, origin at the image's bottom-left
corner, x right, y up (see :mod:`treadmap.floorplan`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import shapely
from scipy import ndimage as ndi
from skimage.segmentation import expand_labels

from treadmap.errors import InputError

BoolMask = npt.NDArray[np.bool_]
_FOUR = ndi.generate_binary_structure(2, 1)
_EIGHT = ndi.generate_binary_structure(2, 2)


def disk(radius_px: int) -> BoolMask:
    """A digital disk structuring element of the given pixel radius."""
    r = max(int(radius_px), 0)
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    return np.asarray((xx * xx + yy * yy) <= r * r)


@dataclass(frozen=True, slots=True)
class Walkable:
    """The walkable area a simulated person's centre may occupy.

    Attributes
    ----------
    polygon : shapely.Polygon
        Valid polygon with holes, metres, project frame (what JuPedSim walks on).
    mask : ndarray of bool
        The raster the polygon was built from (image orientation).
    depth_m : ndarray of float32
        Distance in metres from each ``mask`` pixel to the nearest pixel outside it.
    resolution : float
        Metres per pixel.
    route : shapely.Polygon
        The polygon paths are planned in: ``polygon`` inset by ``route_inset_m`` and opened
        by ``route_open_m`` (its largest part); every place people go to lies inside it.
    """

    polygon: shapely.Polygon
    mask: BoolMask
    depth_m: npt.NDArray[np.float32]
    resolution: float
    route: shapely.Polygon

    def routable(self, rows: npt.NDArray[np.int64], cols: npt.NDArray[np.int64]) -> BoolMask:
        """True for pixels whose centre lies inside :attr:`route`."""
        h = self.mask.shape[0]
        x = (cols + 0.5) * self.resolution
        y = (h - rows - 0.5) * self.resolution
        return np.asarray(shapely.contains_xy(self.route, x, y))


def largest_component(mask: BoolMask) -> BoolMask:
    """The largest 4-connected component of ``mask`` (empty when ``mask`` is)."""
    lab, n = ndi.label(mask, structure=_FOUR)
    if n == 0:
        return np.zeros_like(mask, dtype=bool)
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    return np.asarray(lab == int(np.argmax(sizes)))


def mask_to_polygon(mask: BoolMask, resolution: float) -> shapely.Geometry:
    """Exact union of the pixel squares of ``mask`` in the metric frame (row runs, then union)."""
    rows = mask.shape[0]
    padded = np.zeros((rows, mask.shape[1] + 2), dtype=np.int8)
    padded[:, 1:-1] = mask
    d = np.diff(padded, axis=1)
    r_start, c_start = np.nonzero(d == 1)
    r_end, c_end = np.nonzero(d == -1)
    # np.nonzero is row-major, so starts and ends pair up run by run.
    # y of the top edge computed from its own integer so neighbouring rows share exact edges
    y0 = (rows - r_start - 1) * resolution
    y1 = (rows - r_start) * resolution
    boxes = shapely.box(c_start * resolution, y0, c_end * resolution, y1)
    return shapely.union_all(boxes)


def build_walkable(
    free: BoolMask,
    resolution: float,
    *,
    clearance_m: float = 0.1,
    passage_m: float = 0.35,
    simplify_px: float = 0.75,
    min_hole_m2: float = 0.0,
    route_inset_m: float = 0.08,
    route_open_m: float = 0.1,
) -> Walkable:
    """Walkable polygon of a floor plan for JuPedSim.

    The free mask is eroded by ``clearance_m`` (a margin between a body's centre line and walls,
    on top of the agent radius JuPedSim keeps itself), opened by a disk of diameter
    ``passage_m`` (slots a body cannot pass, e.g. between chairs, are closed: JuPedSim's router
    would otherwise send agents into them), the largest 4-connected component kept
    (a simulation needs one connected walkable area), polygonised exactly on pixel edges, and
    simplified by at most ``simplify_px`` pixels with topology preserved, so that an opening
    ``w`` wide stays at least ``w - 2·clearance_m - 2·simplify_px·resolution`` wide.

    Parameters
    ----------
    free : ndarray of bool
        ``free[row, col]``, True where people can stand (a furnished plan keeps furniture out).
    resolution : float
        Metres per pixel.
    clearance_m, passage_m, simplify_px, min_hole_m2 : float, keyword-only
        Erosion radius, narrowest passage kept (for the agents' bodies), simplification
        tolerance in pixels and the smallest obstacle hole kept.
    route_inset_m, route_open_m : float, keyword-only
        Inset and opening radius of the routing polygon (see :class:`Walkable`): path corners
        then stay clear of walls, and slivers between nearby obstacles, which derail the
        funnel algorithm, are closed.

    Raises
    ------
    InputError
        When nothing walkable remains.
    """
    r_px = int(round(clearance_m / resolution))
    eroded = ndi.binary_erosion(free, structure=disk(r_px)) if r_px > 0 else free.copy()
    o_px = int(round(passage_m / 2.0 / resolution))
    if o_px > 0:
        eroded = ndi.binary_opening(eroded, structure=disk(o_px))
    main = largest_component(eroded)
    if main.sum() < 100:
        raise InputError("floor plan: no walkable area left after eroding by the body clearance")
    raw = mask_to_polygon(main, resolution)
    geom = shapely.make_valid(raw.simplify(simplify_px * resolution, preserve_topology=True))
    poly = _largest_polygon(geom)
    if min_hole_m2 > 0:
        holes = [h for h in poly.interiors if shapely.Polygon(h).area >= min_hole_m2]
        poly = shapely.Polygon(poly.exterior, holes)
    poly = shapely.geometry.polygon.orient(poly)
    if not poly.is_valid or poly.is_empty:
        raise InputError("floor plan: could not build a valid walkable polygon")
    inset = (
        poly.buffer(-route_inset_m, quad_segs=2)
        .buffer(-route_open_m, quad_segs=2)
        .buffer(route_open_m, quad_segs=2)
        .simplify(0.01)
    )
    parts = [
        g for g in shapely.get_parts(inset) if isinstance(g, shapely.Polygon) and not g.is_empty
    ]
    if not parts:
        raise InputError("floor plan: walkable area too narrow for routing")
    route = max(parts, key=lambda g: g.area)
    shapely.prepare(route)
    depth = (ndi.distance_transform_edt(main) * resolution).astype(np.float32)
    return Walkable(polygon=poly, mask=main, depth_m=depth, resolution=resolution, route=route)


def _largest_polygon(geom: shapely.Geometry) -> shapely.Polygon:
    if isinstance(geom, shapely.Polygon):
        return geom
    polys = [g for g in shapely.get_parts(geom) if isinstance(g, shapely.Polygon)]
    multi = [
        p for g in shapely.get_parts(geom) if isinstance(g, shapely.MultiPolygon) for p in g.geoms
    ]
    polys += multi
    if not polys:
        raise InputError("floor plan: walkable area is not a polygon")
    return max(polys, key=lambda p: p.area)


@dataclass(slots=True)
class Rooms:
    """Room layout of a plan.

    Attributes
    ----------
    labels : ndarray of int32
        ``labels[row, col]``: 0 outside any room, else the room id 1..n.
    area_m2 : ndarray of float
        Area per label (index 0 unused).
    doors : list of (float, float, int, int)
        Doorway centres in metres and the two room ids they join.
    hub : int
        The corridor people pass through (0 if none): the room maximising
        ``doorways · sqrt(elongation)``, elongation = area / (2 · largest inner radius)².
    source : str
        ``"truth"`` (GT segmentation) or ``"free"`` (derived from the plan by erosion).
    """

    labels: npt.NDArray[np.int32]
    area_m2: npt.NDArray[np.float64]
    doors: list[tuple[float, float, int, int]] = field(default_factory=list)
    hub: int = 0
    source: str = "truth"

    def degree(self, room: int) -> int:
        """Number of doorways of ``room``."""
        return sum(1 for d in self.doors if room in (d[2], d[3]))


def rooms_from_truth(
    truth_free: BoolMask, plan_free: BoolMask, resolution: float, *, min_area_m2: float = 1.0
) -> Rooms:
    """Rooms of a GT segmentation (IPA style): each white 4-connected component is one room.

    Doorways are the separator lines: pixels free in the plan but not in the GT, grouped by
    8-connectivity; each joins the rooms found within two pixels of it.
    """
    if truth_free.shape != plan_free.shape:
        raise InputError(
            f"truth segmentation is {truth_free.shape[1]}x{truth_free.shape[0]} px but the plan is "
            f"{plan_free.shape[1]}x{plan_free.shape[0]} px"
        )
    labels, n = ndi.label(truth_free, structure=_FOUR)
    area = np.bincount(labels.ravel(), minlength=n + 1).astype(np.float64) * resolution**2
    small = area < min_area_m2
    small[0] = True
    labels = np.where(small[labels], 0, labels).astype(np.int32)
    sep = plan_free & ~truth_free
    return _finish(labels, area, sep, resolution, "truth")


def rooms_from_free(free: BoolMask, resolution: float, *, door_halfwidth_m: float = 0.5) -> Rooms:
    """Fallback room layout without ground truth: cut the plan at openings narrower than
    ``2·door_halfwidth_m`` (erode, label the cores, grow them back inside free space)."""
    r = int(round(door_halfwidth_m / resolution))
    core = ndi.binary_erosion(free, structure=disk(r))
    core_lab, n = ndi.label(core, structure=_FOUR)
    grown = expand_labels(core_lab, distance=r + 1)
    labels = np.where(free, grown, 0).astype(np.int32)
    area = np.bincount(labels.ravel(), minlength=n + 1).astype(np.float64) * resolution**2
    # Boundary pixels between two different labels play the role of the separator lines.
    right = (labels[:, :-1] != labels[:, 1:]) & (labels[:, :-1] > 0) & (labels[:, 1:] > 0)
    down = (labels[:-1, :] != labels[1:, :]) & (labels[:-1, :] > 0) & (labels[1:, :] > 0)
    sep = np.zeros_like(free)
    sep[:, :-1] |= right
    sep[:-1, :] |= down
    return _finish(labels, area, sep, resolution, "free")


def _elongation(
    labels: npt.NDArray[np.int32], area: npt.NDArray[np.float64], resolution: float
) -> dict[int, float]:
    """Area over the square of the widest inscribed disk's diameter, per room (corridors ≫ 1)."""
    out: dict[int, float] = {}
    for i, sl in enumerate(ndi.find_objects(labels), start=1):
        if sl is None or area[i] <= 0:
            continue
        sub = np.pad(labels[sl] == i, 1)
        r = float(ndi.distance_transform_edt(sub).max()) * resolution
        out[i] = float(area[i]) / max(2.0 * r, resolution) ** 2
    return out


def _finish(
    labels: npt.NDArray[np.int32],
    area: npt.NDArray[np.float64],
    sep: BoolMask,
    resolution: float,
    source: str,
) -> Rooms:
    sep_lab, nsep = ndi.label(sep, structure=_EIGHT)
    doors: list[tuple[float, float, int, int]] = []
    rows_total = labels.shape[0]
    for i, sl in enumerate(ndi.find_objects(sep_lab), start=1):
        if sl is None:
            continue
        r0, r1 = max(sl[0].start - 3, 0), sl[0].stop + 3
        c0, c1 = max(sl[1].start - 3, 0), sl[1].stop + 3
        comp = sep_lab[r0:r1, c0:c1] == i
        near = ndi.binary_dilation(comp, structure=_EIGHT, iterations=2)
        touched = np.unique(labels[r0:r1, c0:c1][near])
        touched = touched[touched > 0]
        if len(touched) < 2:
            continue
        # the two rooms sharing most of the line's neighbourhood
        counts = [(int(np.sum(labels[r0:r1, c0:c1][near] == t)), int(t)) for t in touched]
        counts.sort(reverse=True)
        a, b = sorted((counts[0][1], counts[1][1]))
        rr, cc = np.nonzero(comp)
        x = (float(cc.mean()) + c0 + 0.5) * resolution
        y = (rows_total - (float(rr.mean()) + r0) - 0.5) * resolution
        doors.append((x, y, a, b))
    rooms = Rooms(labels=labels, area_m2=area, doors=doors, source=source)
    ids = [int(i) for i in np.unique(labels) if i > 0]
    if ids:
        elong = _elongation(labels, area, resolution)
        rooms.hub = max(
            ids, key=lambda i: (rooms.degree(i) * math.sqrt(elong.get(i, 1.0)), area[i], -i)
        )
    return rooms
