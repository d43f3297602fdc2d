"""Floor-plan rasters (IPA room-segmentation benchmark style) and their metric frame.

Frame used everywhere in treadmap for raster inputs: metres, origin at the image's bottom-left
corner, x to the right, y up (the ROS map_server convention). Arrays stay in image orientation
(row 0 is the top row); :meth:`FloorPlan.to_metres` and :meth:`FloorPlan.to_pixel` convert.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import numpy as np
import numpy.typing as npt
import shapely
from PIL import Image, UnidentifiedImageError
from scipy import ndimage as ndi
from shapely.geometry import LineString, MultiPolygon, Polygon

from treadmap.errors import InputError

#: IPA convention: grey value >= 250 is free space, anything darker is wall or obstacle.
FREE_THRESHOLD = 250
#: IPA benchmark maps are 0.05 m per pixel.
IPA_RESOLUTION = 0.05


@dataclass(slots=True)
class FloorPlan:
    """A binary floor plan: ``free[row, col]`` is True where people can stand."""

    free: npt.NDArray[np.bool_]
    resolution: float = IPA_RESOLUTION
    name: str = ""

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the raster."""
        return (int(self.free.shape[0]), int(self.free.shape[1]))

    @property
    def extent_m(self) -> tuple[float, float]:
        """Width and height of the plan in metres."""
        return self.shape[1] * self.resolution, self.shape[0] * self.resolution

    def to_metres(
        self, rows: npt.ArrayLike, cols: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Metric coordinates of pixel centres ``(rows, cols)``."""
        r = np.asarray(rows, dtype=np.float64)
        c = np.asarray(cols, dtype=np.float64)
        return (c + 0.5) * self.resolution, (self.shape[0] - r - 0.5) * self.resolution

    def to_pixel(
        self, x: npt.ArrayLike, y: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """Pixel ``(rows, cols)`` holding metric points ``(x, y)`` (may fall outside the image)."""
        xa = np.asarray(x, dtype=np.float64)
        ya = np.asarray(y, dtype=np.float64)
        cols = np.floor(xa / self.resolution).astype(np.int64)
        rows = (self.shape[0] - 1 - np.floor(ya / self.resolution)).astype(np.int64)
        return rows, cols


def read_grey(path: Path | str) -> npt.NDArray[np.uint8]:
    """Read an image as 8-bit grey, with a clear error naming the file."""
    p = Path(path)
    try:
        with Image.open(p) as opened:
            im: Image.Image = opened
            if im.mode in ("RGBA", "LA", "P"):
                im = im.convert("RGBA")
                bg = Image.new("RGBA", im.size, (255, 255, 255, 255))
                im = Image.alpha_composite(bg, im)
            return np.asarray(im.convert("L"), dtype=np.uint8)
    except FileNotFoundError:
        raise InputError(f"{p}: no such floor-plan file") from None
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"{p}: cannot read image: {exc}") from None


def load_plan(path: Path | str, *, resolution: float = IPA_RESOLUTION) -> FloorPlan:
    """Load a floor-plan PNG: grey >= 250 is free, else wall/obstacle.

    Parameters
    ----------
    path : path
        ``NAME.png`` or ``NAME_furnitures.png`` (furniture drawn in as obstacles).
    resolution : float, keyword-only
        Metres per pixel (0.05 for the IPA maps).
    """
    grey = read_grey(path)
    return FloorPlan(free=grey >= FREE_THRESHOLD, resolution=resolution, name=Path(path).stem)


# --------------------------------------------------------------------------------------------
# Ground truth from an IPA ``NAME_gt_segmentation.png`` (Bormann et al., ICRA 2016)
# --------------------------------------------------------------------------------------------

#: GT rooms smaller than this are specks of anti-aliasing, not rooms (Bormann et al. grade
#: rooms of at least 1 m²).
MIN_ROOM_AREA_M2 = 1.0
#: Suffix of the IPA ground-truth segmentation image.
GT_SUFFIX = "_gt_segmentation"
#: Separator pieces shorter than this are crossings of lines or slits between obstacles,
#: not openings a person passes through (shoulder width ~0.3 m).
MIN_DOOR_WIDTH_M = 0.3
_FOUR = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)
_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(slots=True)
class GTRoom:
    """One ground-truth room: a white 4-connected component of the GT image.

    Attributes
    ----------
    label : int
        Its value in :attr:`GroundTruth.labels` (1-based).
    id : str
        ``"gt-<label>"``.
    area_m2 : float
    polygon : shapely Polygon or MultiPolygon
        Exact union of its pixels in the metric frame (origin bottom-left, y up).
    """

    label: int
    id: str
    area_m2: float
    polygon: Polygon | MultiPolygon


@dataclass(slots=True)
class GTDoorway:
    """A separator line of the GT image: a doorway between two GT rooms.

    Attributes
    ----------
    id : str
    x, y : float
        Centre of the separator pixels (metres).
    width_m : float
        Length of the opening: extent of the line along its principal axis, plus one pixel.
    rooms : tuple of int
        The two GT room labels it joins (sorted).
    line : shapely LineString
        The opening, from one end of the separator line to the other through its centre.
    n_pixels : int
    """

    id: str
    x: float
    y: float
    width_m: float
    rooms: tuple[int, int]
    line: LineString
    n_pixels: int


@dataclass(slots=True)
class GroundTruth:
    """Ground truth of one plan: room raster, room polygons, doorways and the room graph.

    Attributes
    ----------
    plan : FloorPlan
        The plain map ``NAME.png`` (its ``free`` is the walkable space the scorer floods).
    labels : int32 array
        GT room label per pixel; 0 where there is no room (walls, separator lines, specks of
        less than :data:`MIN_ROOM_AREA_M2`).
    rooms : list of GTRoom
        Sorted by label; ``rooms[k - 1].label == k``.
    doorways : list of GTDoorway
    graph : networkx.Graph
        Nodes are room labels (attribute ``area_m2``), edges join rooms sharing a doorway
        (attribute ``doorways``: list of doorway ids).
    """

    plan: FloorPlan
    labels: npt.NDArray[np.int32]
    rooms: list[GTRoom]
    doorways: list[GTDoorway]
    graph: nx.Graph
    name: str = ""

    @property
    def resolution(self) -> float:
        """Metres per pixel."""
        return self.plan.resolution

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the raster."""
        return self.plan.shape


def mask_to_polygon(
    mask: npt.NDArray[np.bool_],
    *,
    resolution: float,
    height: int,
    row0: int = 0,
    col0: int = 0,
) -> Polygon | MultiPolygon:
    """Exact metric outline of the pixels of *mask* (a union of pixel squares).

    Parameters
    ----------
    mask : bool array
        A window of a raster whose full height is *height* rows; the window's top-left pixel
        is ``(row0, col0)`` of the full raster.
    resolution : float, keyword-only
        Metres per pixel.
    height : int, keyword-only
        Rows of the full raster (the frame's origin is its bottom-left corner).

    Returns
    -------
    Polygon or MultiPolygon
        Pixel centres of *mask* lie strictly inside, all others strictly outside, so
        rasterising it at pixel centres gives *mask* back exactly.
    """
    m = np.pad(mask.astype(np.int8), ((0, 0), (1, 1)))
    d = np.diff(m, axis=1)
    rs, cs = np.nonzero(d == 1)
    _, ce = np.nonzero(d == -1)
    if rs.size == 0:
        return Polygon()
    rows = rs + row0
    boxes = shapely.box(
        (cs + col0) * resolution,
        (height - rows - 1) * resolution,
        (ce + col0) * resolution,
        (height - rows) * resolution,
    )
    merged = shapely.simplify(shapely.union_all(boxes), 0.0)
    if isinstance(merged, Polygon | MultiPolygon):
        return merged
    polys = [g for g in getattr(merged, "geoms", []) if isinstance(g, Polygon)]
    return MultiPolygon(polys)


def _line_extent(
    rows: npt.NDArray[np.int64], cols: npt.NDArray[np.int64]
) -> tuple[float, float, float, npt.NDArray[np.float64]]:
    """Centre and extent (in pixels) of a pixel set along its principal axis.

    Returns ``(centre_row, centre_col, length_px, axis)`` where *length_px* counts pixels
    (max − min of the projections, plus one) and *axis* is the unit ``(drow, dcol)``.
    """
    pts = np.column_stack([rows, cols]).astype(np.float64)
    c = pts.mean(axis=0)
    if len(pts) < 2:
        return float(c[0]), float(c[1]), 1.0, np.array([0.0, 1.0])
    cov = np.cov((pts - c).T)
    w, v = np.linalg.eigh(cov)
    axis = v[:, int(np.argmax(w))]
    # Fix the sign so the axis is deterministic.
    if axis[1] < -1e-12 or (abs(axis[1]) <= 1e-12 and axis[0] < 0):
        axis = -axis
    proj = (pts - c) @ axis
    return float(c[0]), float(c[1]), float(proj.max() - proj.min() + 1.0), axis


def derive_ground_truth(
    map_free: npt.NDArray[np.bool_],
    gt_free: npt.NDArray[np.bool_],
    *,
    resolution: float = IPA_RESOLUTION,
    name: str = "",
    min_room_area_m2: float = MIN_ROOM_AREA_M2,
    min_door_width_m: float = MIN_DOOR_WIDTH_M,
) -> GroundTruth:
    """Rooms, doorways and the room graph of an IPA ground-truth segmentation.

    Each white 4-connected component of the GT image of at least *min_room_area_m2* is one
    room (as in Bormann et al., ICRA 2016, and the IPA ``computePrecisionRecall``). The
    separator lines are the pixels free in the plain map but not in the GT image; each
    8-connected component is split into the openings it closes (:func:`_split_separator`:
    every pixel goes to the pair of rooms nearest to it and counts only when it lies across
    them, so walls the GT drawing merely thickened are not doorways). Pieces shorter than
    *min_door_width_m* are dropped (crossings of lines, slits between obstacles).

    Parameters
    ----------
    map_free : bool array
        Free space of ``NAME.png``.
    gt_free : bool array
        Free space of ``NAME_gt_segmentation.png`` (same shape).
    resolution : float, keyword-only
    name : str, keyword-only
    min_room_area_m2 : float, keyword-only
    min_door_width_m : float, keyword-only

    Returns
    -------
    GroundTruth
    """
    if map_free.shape != gt_free.shape:
        raise InputError(
            f"{name or 'ground truth'}: GT image is {gt_free.shape[1]}x{gt_free.shape[0]} px "
            f"but the map is {map_free.shape[1]}x{map_free.shape[0]} px"
        )
    height = int(map_free.shape[0])
    raw, n_raw = ndi.label(gt_free, structure=_FOUR)
    min_px = min_room_area_m2 / (resolution * resolution)
    sizes = np.bincount(raw.ravel(), minlength=n_raw + 1)
    keep = np.flatnonzero(sizes >= min_px)
    keep = keep[keep > 0]
    remap = np.zeros(n_raw + 1, dtype=np.int32)
    remap[keep] = np.arange(1, keep.size + 1, dtype=np.int32)
    labels = remap[raw]
    rooms: list[GTRoom] = []
    for k, sl in enumerate(ndi.find_objects(labels), start=1):
        if sl is None:  # pragma: no cover - remap is dense
            continue
        sub = labels[sl] == k
        poly = mask_to_polygon(
            sub, resolution=resolution, height=height, row0=sl[0].start, col0=sl[1].start
        )
        rooms.append(GTRoom(k, f"gt-{k}", float(sub.sum()) * resolution**2, poly))

    # Doorways: separator pixels (free in the map, not in the GT image).
    sep = map_free & ~gt_free
    # Separator components and which rooms each touches.
    comp, n_comp = ndi.label(sep, structure=_EIGHT)
    doorways: list[GTDoorway] = []
    graph = nx.Graph()
    for room in rooms:
        graph.add_node(room.label, area_m2=room.area_m2, id=room.id)
    if n_comp:
        pieces: list[tuple[tuple[int, int], npt.NDArray[np.int64], npt.NDArray[np.int64]]] = []
        for k, sl in enumerate(ndi.find_objects(comp), start=1):
            if sl is None:  # pragma: no cover
                continue
            r0, c0 = max(sl[0].start - 1, 0), max(sl[1].start - 1, 0)
            r1, c1 = min(sl[0].stop + 1, height), min(sl[1].stop + 1, map_free.shape[1])
            win = comp[r0:r1, c0:c1] == k
            ring = ndi.binary_dilation(win, structure=_EIGHT) & ~win
            touching = np.unique(labels[r0:r1, c0:c1][ring])
            touching = touching[touching > 0]
            rr, cc = np.nonzero(win)
            rr = rr + r0
            cc = cc + c0
            if touching.size < 2:
                continue  # a retouched wall or a speck, not an opening between two rooms
            pieces.extend(_split_separator(rr, cc, labels, touching))
        pieces.sort(key=lambda p: (p[0], int(p[1].min()), int(p[2].min())))
        i = 0
        for (a, b), rr, cc in pieces:
            cr, cc_, length, axis = _line_extent(rr, cc)
            if length * resolution < min_door_width_m:
                continue
            i += 1
            x, y = (cc_ + 0.5) * resolution, (height - cr - 0.5) * resolution
            half = 0.5 * length * resolution
            dx, dy = float(axis[1]) * half, -float(axis[0]) * half
            did = f"gtd-{i}"
            doorways.append(
                GTDoorway(
                    id=did,
                    x=float(x),
                    y=float(y),
                    width_m=float(length * resolution),
                    rooms=(a, b),
                    line=LineString([(x - dx, y - dy), (x + dx, y + dy)]),
                    n_pixels=int(rr.size),
                )
            )
            if graph.has_edge(a, b):
                graph.edges[a, b]["doorways"].append(did)
            else:
                graph.add_edge(a, b, doorways=[did])
    plan = FloorPlan(free=map_free, resolution=resolution, name=name)
    return GroundTruth(
        plan=plan, labels=labels, rooms=rooms, doorways=doorways, graph=graph, name=name
    )


#: A separator pixel lies across an opening between rooms a and b when its distances to both
#: rooms sum to at most the line's thickness plus two pixels (at least this many pixels); wall
#: retouches running along a wall are farther from the room on the wall's other side.
_ACROSS_PX = 6.0


def _split_separator(
    rr: npt.NDArray[np.int64],
    cc: npt.NDArray[np.int64],
    labels: npt.NDArray[np.int32],
    touching: npt.NDArray[np.int32],
) -> list[tuple[tuple[int, int], npt.NDArray[np.int64], npt.NDArray[np.int64]]]:
    """Split a separator component into the openings it closes, one per pair of rooms.

    Each separator pixel belongs to the pair of its two nearest rooms (Euclidean distance,
    ties broken by the lower label) and counts only when it lies *across* them (distance sum
    at most the line thickness + 2 px, at least :data:`_ACROSS_PX`): this keeps the line drawn
    across a doorway and drops walls the GT drawing thickened along a room. The pixels of one
    pair form one piece per group of pixels closer than 3 px to each other (the crossing of two
    lines leaves no fragments).
    """
    h, w = labels.shape
    pad = 12
    r0, c0 = max(int(rr.min()) - pad, 0), max(int(cc.min()) - pad, 0)
    r1, c1 = min(int(rr.max()) + pad + 1, h), min(int(cc.max()) + pad + 1, w)
    win = labels[r0:r1, c0:c1]
    lr, lc = rr - r0, cc - c0
    dist = np.stack(
        [ndi.distance_transform_edt(win != lab)[lr, lc] for lab in touching.tolist()], axis=1
    )
    order = np.argsort(dist, axis=1, kind="stable")[:, :2]
    near = np.take_along_axis(dist, order, axis=1).sum(axis=1)
    line = np.zeros(win.shape, dtype=bool)
    line[lr, lc] = True
    thickness = 2.0 * float(ndi.distance_transform_edt(line).max())
    across = near <= max(_ACROSS_PX, thickness + 2.0)
    pair_a = touching[np.minimum(order[:, 0], order[:, 1])]
    pair_b = touching[np.maximum(order[:, 0], order[:, 1])]
    out = []
    pairs = {(int(x), int(y)) for x, y in zip(pair_a[across], pair_b[across], strict=True)}
    for a, b in sorted(pairs):
        sel = across & (pair_a == a) & (pair_b == b)
        mask = np.zeros(win.shape, dtype=bool)
        mask[lr[sel], lc[sel]] = True
        grown, n = ndi.label(ndi.binary_dilation(mask, structure=_EIGHT), structure=_EIGHT)
        for j in range(1, n + 1):
            jr, jc = np.nonzero(mask & (grown == j))
            if jr.size:
                out.append(((a, b), jr + r0, jc + c0))
    return out


def ground_truth_paths(gt_path: Path | str) -> tuple[Path, Path]:
    """Return ``(map_path, gt_path)`` for ``NAME_gt_segmentation.png`` (map ``NAME.png``)."""
    p = Path(gt_path)
    stem = p.stem
    if not stem.endswith(GT_SUFFIX):
        raise InputError(f"{p}: a ground-truth image is named NAME{GT_SUFFIX}.png")
    return p.with_name(stem[: -len(GT_SUFFIX)] + p.suffix), p


def load_ground_truth(
    gt_path: Path | str,
    *,
    map_path: Path | str | None = None,
    resolution: float = IPA_RESOLUTION,
    min_room_area_m2: float = MIN_ROOM_AREA_M2,
) -> GroundTruth:
    """Load an IPA ground-truth segmentation and derive rooms, doorways and the room graph.

    Parameters
    ----------
    gt_path : path
        ``NAME_gt_segmentation.png``.
    map_path : path, keyword-only, optional
        The plain map; default ``NAME.png`` next to *gt_path*.
    resolution : float, keyword-only
    min_room_area_m2 : float, keyword-only
    """
    gt_p = Path(gt_path)
    if map_path is None:
        map_p, _ = ground_truth_paths(gt_p)
    else:
        map_p = Path(map_path)
    plan = load_plan(map_p, resolution=resolution)
    gt_free = read_grey(gt_p) >= FREE_THRESHOLD
    if gt_free.shape != plan.free.shape:
        raise InputError(
            f"{gt_p}: GT image is {gt_free.shape[1]}x{gt_free.shape[0]} px but map {map_p} is "
            f"{plan.free.shape[1]}x{plan.free.shape[0]} px"
        )
    name = gt_p.stem[: -len(GT_SUFFIX)] if gt_p.stem.endswith(GT_SUFFIX) else gt_p.stem
    return derive_ground_truth(
        plan.free, gt_free, resolution=resolution, name=name, min_room_area_m2=min_room_area_m2
    )
