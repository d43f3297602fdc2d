"""The scorer: grade any room segmentation — ours or a peer's — against IPA ground truth.

Metrics (issue 3), computed by :func:`score`:

- **coverage**: share of GT room pixels inside a predicted region (before filling);
- then every GT free pixel takes the label of the predicted region reached first by a geodesic
  4-connected flood through the map's free space (:func:`geodesic_fill`) — sightings never cover
  every corner, and this grades the partition rather than the coverage;
- **Bormann et al. (ICRA 2016)** per-segment *recall* (mean over GT rooms ≥ 1 m² of the largest
  share of the room covered by one segment) and *precision* (mean over segments of the largest
  share of the segment inside one GT room), their pixel-pooled versions, and the **mean best
  IoU** over GT rooms; counts of GT rooms and segments;
- **doorways**: predicted doorway midpoints matched one-to-one to GT doorway centres (Hungarian
  assignment, :func:`scipy.optimize.linear_sum_assignment`) within 0.5 m and 1 m: precision,
  recall, F1 and the median width error of the matches;
- **adjacency**: every predicted region is mapped to the GT room it overlaps most; predicted
  doorway edges between regions become edges between GT rooms (self-edges dropped) and are
  compared with the GT room graph: edge precision, recall, F1.

With sightings, a second variant grades only the GT rooms holding at least 50 sightings (and
the doorways between two such rooms): movement cannot reveal a room nobody entered.

Predictions are either our GeoJSON export (:func:`treadmap.export.read_geojson`) or a label
image (each colour one segment, black = background), as the peer outputs of the MAORIS
benchmark material are. Label images carry no doorways: the boundaries between two segments
through free space (after filling) serve as their doorways and adjacency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
import numpy as np
import numpy.typing as npt
import pyarrow as pa
from PIL import Image, UnidentifiedImageError
from scipy import ndimage as ndi
from scipy.optimize import linear_sum_assignment
from scipy.signal import fftconvolve
from shapely.geometry import MultiPolygon, Polygon

from treadmap.errors import InputError
from treadmap.floorplan import MIN_DOOR_WIDTH_M, GroundTruth
from treadmap.model import Doorway, Region, Topology

#: Rooms holding fewer sightings than this are not graded in the "entered" variant.
MIN_SIGHTINGS = 50
#: Doorway match tolerances (metres).
DOOR_TOLERANCES = (0.5, 1.0)
#: A predicted doorway belongs to the GT rooms within this radius of its midpoint (metres).
DOOR_ROOM_RADIUS_M = 0.5
_EIGHT = np.ones((3, 3), dtype=bool)


# --------------------------------------------------------------------------------------------
# Prediction containers


@dataclass(slots=True)
class PredictedDoorway:
    """A predicted doorway: its midpoint, width and (optionally) the regions it joins."""

    x: float
    y: float
    width_m: float
    connects: tuple[str, str] | None = None
    id: str = ""


@dataclass(slots=True)
class Prediction:
    """A segmentation to grade.

    Attributes
    ----------
    labels : int32 array or None
        Segment label per pixel in the GT raster frame (0 = none); ``None`` for a vector
        prediction, rasterised by :func:`score` at the GT's resolution and height.
    region_ids : list of str
        Id of label ``k`` is ``region_ids[k - 1]``.
    regions : list of (id, polygon)
        Vector regions in metres (GeoJSON predictions).
    doorways : list of PredictedDoorway or None
        ``None`` (label images): derived from the segment boundaries after filling.
    domain : bool array or None
        Pixels the prediction covers (a cropped peer output); ``None`` means the whole plan.
    source : str
    notes : list of str
        How the prediction was read (alignment offsets and the like).
    """

    labels: npt.NDArray[np.int32] | None = None
    region_ids: list[str] = field(default_factory=list)
    regions: list[tuple[str, Polygon | MultiPolygon]] = field(default_factory=list)
    doorways: list[PredictedDoorway] | None = None
    domain: npt.NDArray[np.bool_] | None = None
    source: str = ""
    notes: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# Rasterisation of vector regions (pixel centres, even-odd rule)


def _ring_edges(geom: Polygon | MultiPolygon) -> npt.NDArray[np.float64]:
    parts = geom.geoms if isinstance(geom, MultiPolygon) else [geom]
    edges = []
    for p in parts:
        if p.is_empty:
            continue
        for ring in [p.exterior, *p.interiors]:
            c = np.asarray(ring.coords, dtype=np.float64)[:, :2]
            if len(c) >= 2:
                edges.append(np.column_stack([c[:-1], c[1:]]))
    if not edges:
        return np.zeros((0, 4))
    return np.concatenate(edges)


def _scanline_window(
    geom: Polygon | MultiPolygon, *, shape: tuple[int, int], resolution: float
) -> tuple[int, int, npt.NDArray[np.bool_]] | None:
    """Scanline fill of *geom* inside its bounding box: ``(row0, col0, window)`` or None."""
    h, w = shape
    e = _ring_edges(geom)
    if e.size == 0:
        return None
    x0, y0, x1, y1 = e.T
    keep = y0 != y1
    x0, y0, x1, y1 = x0[keep], y0[keep], x1[keep], y1[keep]
    ymin, ymax = np.minimum(y0, y1), np.maximum(y0, y1)
    # Row r has centre y = (h - r - 0.5) * res; an edge crosses it when ymin <= y < ymax.
    r_first = np.maximum(np.floor(h - 0.5 - ymax / resolution).astype(np.int64) + 1, 0)
    r_last = np.minimum(np.floor(h - 0.5 - ymin / resolution).astype(np.int64), h - 1)
    n = np.maximum(r_last - r_first + 1, 0)
    if n.sum() == 0:
        return None
    idx = np.repeat(np.arange(len(n)), n)
    rows = r_first[idx] + (np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n))
    yc = (h - rows - 0.5) * resolution
    xs = x0[idx] + (yc - y0[idx]) * (x1[idx] - x0[idx]) / (y1[idx] - y0[idx])
    order = np.lexsort((xs, rows))
    rows, xs = rows[order], xs[order]
    if rows.size % 2 or np.any(rows[0::2] != rows[1::2]):
        raise InputError("polygon is not closed: a scanline crosses it an odd number of times")
    left_r = rows[0::2]
    c0 = np.clip(np.ceil(xs[0::2] / resolution - 0.5).astype(np.int64), 0, w)
    c1 = np.clip(np.ceil(xs[1::2] / resolution - 0.5).astype(np.int64), 0, w)
    ok = c1 > c0
    if not ok.any():
        return None
    left_r, c0, c1 = left_r[ok], c0[ok], c1[ok]
    r0, r1 = int(left_r.min()), int(left_r.max()) + 1
    k0, k1 = int(c0.min()), int(c1.max())
    ww = k1 - k0 + 1
    size = (r1 - r0) * ww
    diff = np.bincount((left_r - r0) * ww + (c0 - k0), minlength=size) - np.bincount(
        (left_r - r0) * ww + (c1 - k0), minlength=size
    )
    window = np.cumsum(diff.reshape(r1 - r0, ww)[:, : ww - 1], axis=1) > 0
    return r0, k0, window


def rasterise_polygon(
    geom: Polygon | MultiPolygon, *, shape: tuple[int, int], resolution: float
) -> npt.NDArray[np.bool_]:
    """Pixels whose centre lies inside *geom* (metric frame: origin bottom-left, y up).

    A scanline fill at pixel centres with the even-odd rule (holes are respected); edges are
    half-open in y so a vertex on a scanline is counted once. An exact pixel outline (see
    :func:`treadmap.floorplan.mask_to_polygon`) rasterises back to its pixels exactly.
    """
    out = np.zeros(shape, dtype=bool)
    win = _scanline_window(geom, shape=shape, resolution=resolution)
    if win is not None:
        r0, c0, m = win
        out[r0 : r0 + m.shape[0], c0 : c0 + m.shape[1]] = m
    return out


def rasterise_regions(
    regions: list[tuple[str, Polygon | MultiPolygon]],
    *,
    shape: tuple[int, int],
    resolution: float,
) -> npt.NDArray[np.int32]:
    """Label raster of *regions*: label ``k`` is ``regions[k - 1]``; the first one wins overlaps."""
    labels = np.zeros(shape, dtype=np.int32)
    for k, (_, geom) in enumerate(regions, start=1):
        win = _scanline_window(geom, shape=shape, resolution=resolution)
        if win is None:
            continue
        r0, c0, m = win
        sub = labels[r0 : r0 + m.shape[0], c0 : c0 + m.shape[1]]
        sub[m & (sub == 0)] = k
    return labels


# --------------------------------------------------------------------------------------------
# Label images


def _colour_codes(path: Path) -> npt.NDArray[np.int64]:
    try:
        with Image.open(path) as im:
            has_alpha = im.mode in ("RGBA", "LA", "PA") or "transparency" in im.info
            rgba = np.asarray(im.convert("RGBA"), dtype=np.int64)
    except FileNotFoundError:
        raise InputError(f"{path}: no such label image") from None
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"{path}: cannot read label image: {exc}") from None
    code = (rgba[..., 0] << 16) | (rgba[..., 1] << 8) | rgba[..., 2]
    if has_alpha:
        code = np.where(rgba[..., 3] == 0, 0, code)
    return code


def align_window(
    small: npt.NDArray[np.bool_], big: npt.NDArray[np.bool_]
) -> tuple[int, int, float]:
    """Offset ``(row, col)`` of *small* inside *big* maximising free/occupied agreement.

    Uses the cross-correlation of the ±1-encoded masks (FFT). Returns the offset and the share
    of *small*'s pixels that agree with *big* there.
    """
    if small.shape[0] > big.shape[0] or small.shape[1] > big.shape[1]:
        raise InputError(
            f"prediction is {small.shape[1]}x{small.shape[0]} px, larger than the map "
            f"({big.shape[1]}x{big.shape[0]} px)"
        )
    a = np.where(small, 1.0, -1.0).astype(np.float32)
    b = np.where(big, 1.0, -1.0).astype(np.float32)
    corr = fftconvolve(b, a[::-1, ::-1], mode="valid")
    r, c = np.unravel_index(int(np.argmax(corr)), corr.shape)
    agree = (float(corr[r, c]) / a.size + 1.0) / 2.0
    return int(r), int(c), agree


def _bbox(mask: npt.NDArray[np.bool_]) -> tuple[int, int, int, int]:
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        raise InputError("empty mask")
    return int(rows[0]), int(rows[-1]), int(cols[0]), int(cols[-1])


def _fit_to_frame(
    labels: npt.NDArray[np.int32], frame: npt.NDArray[np.bool_], *, source: Path
) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.bool_] | None, str]:
    """Bring a label image of another size into the map frame.

    First as a crop (:func:`align_window`, ≥ 90 % agreement; only the window is graded), else
    as a uniformly rescaled copy of the whole plan (MAORIS' ``office_g_small`` and
    ``office_i_small`` are the plans downscaled by 2.3 and 2.1): the scale and offset map the
    bounding box of the segments onto that of the free space, labels are resampled by nearest
    neighbour, and the result must agree with the free space on ≥ 90 % of the box.
    """
    h, w = labels.shape
    seg = labels > 0
    if not seg.any():
        raise InputError(f"{source}: label image holds no segment")
    if h <= frame.shape[0] and w <= frame.shape[1]:
        r, c, agree = align_window(seg, frame)
        if agree >= 0.9:
            full = np.zeros(frame.shape, dtype=np.int32)
            full[r : r + h, c : c + w] = labels
            domain = np.zeros(frame.shape, dtype=bool)
            domain[r : r + h, c : c + w] = True
            return full, domain, (
                f"cropped {w}x{h} px prediction placed at row {r}, col {c} ({agree:.1%} "
                "agreement); only that window is graded"
            )
    br0, br1, bc0, bc1 = _bbox(frame)
    sr0, sr1, sc0, sc1 = _bbox(seg)
    sy = (br1 - br0 + 1) / (sr1 - sr0 + 1)
    sx = (bc1 - bc0 + 1) / (sc1 - sc0 + 1)
    if abs(sy - sx) > 0.03 * max(sx, sy):
        raise InputError(
            f"{source}: {w}x{h} px image does not fit the {frame.shape[1]}x{frame.shape[0]} px "
            f"map (neither a crop nor a uniform rescale: x scale {sx:.3f}, y scale {sy:.3f})"
        )
    scale = (sx + sy) / 2
    rows = np.arange(frame.shape[0])
    cols = np.arange(frame.shape[1])
    src_r = np.floor(sr0 + (rows - br0 + 0.5) / scale).astype(np.int64)
    src_c = np.floor(sc0 + (cols - bc0 + 0.5) / scale).astype(np.int64)
    ok_r = (src_r >= 0) & (src_r < h)
    ok_c = (src_c >= 0) & (src_c < w)
    full = np.zeros(frame.shape, dtype=np.int32)
    full[np.ix_(ok_r, ok_c)] = labels[np.ix_(src_r[ok_r], src_c[ok_c])]
    box = (slice(br0, br1 + 1), slice(bc0, bc1 + 1))
    agree = float(((full[box] > 0) == frame[box]).mean())
    if agree < 0.9:
        raise InputError(
            f"{source}: {w}x{h} px image does not fit the {frame.shape[1]}x{frame.shape[0]} px "
            f"map (best agreement {agree:.1%} as a crop or a {scale:.3f}x rescale)"
        )
    return full, None, (
        f"rescaled {w}x{h} px prediction by {scale:.3f} onto the map ({agree:.1%} agreement "
        "with free space)"
    )


def load_label_image(
    path: Path | str, *, frame: npt.NDArray[np.bool_] | None = None
) -> Prediction:
    """Read a label image: each distinct colour is one segment, black (and transparent) none.

    Parameters
    ----------
    path : path
    frame : bool array, keyword-only, optional
        Free space of the map the GT is drawn on. An image of another size is brought into
        this frame by :func:`_fit_to_frame` (a crop is placed where it fits and only its window
        is graded via ``Prediction.domain``; a rescaled copy of the plan is resampled), and
        ``Prediction.notes`` says what was done.

    Raises
    ------
    InputError
        Unreadable image, or one that fits the frame neither as a crop nor as a rescale.
    """
    p = Path(path)
    code = _colour_codes(p)
    # 24-bit colour codes: a histogram and a lookup table beat sorting 4 M pixels.
    present = np.bincount(code.ravel(), minlength=1 << 24)
    colours = np.flatnonzero(present)
    lut = np.zeros(1 << 24, dtype=np.int32)
    lut[colours] = np.arange(colours.size, dtype=np.int32)
    inv: npt.NDArray[np.int32] = lut[code]
    del lut, present
    labels: npt.NDArray[np.int32]
    if colours.size and colours[0] == 0:
        labels = inv  # black is label 0
        seg_colours = colours[1:]
    else:
        labels = inv + 1
        seg_colours = colours
    ids = [f"#{int(c):06x}" for c in seg_colours]
    notes: list[str] = []
    domain = None
    if frame is not None and labels.shape != frame.shape:
        labels, domain, note = _fit_to_frame(labels, frame, source=p)
        notes.append(note)
    return Prediction(labels=labels, region_ids=ids, domain=domain, source=str(p), notes=notes)


def load_prediction(path: Path | str, *, truth: GroundTruth) -> Prediction:
    """Load *path* as a GeoJSON export (``.geojson``/``.json``) or a label image."""
    p = Path(path)
    if p.suffix.lower() in (".geojson", ".json"):
        from treadmap.export import read_geojson

        return read_geojson(p)
    return load_label_image(p, frame=truth.plan.free)


# --------------------------------------------------------------------------------------------
# Geodesic fill


@numba.njit(cache=True)
def _bfs_fill(
    seeds: npt.NDArray[np.int32], passable: npt.NDArray[np.bool_]
) -> npt.NDArray[np.int32]:
    h, w = seeds.shape
    out = np.zeros((h, w), dtype=np.int32)
    queue = np.empty(h * w, dtype=np.int64)
    head = 0
    tail = 0
    for r in range(h):
        for c in range(w):
            if seeds[r, c] > 0 and passable[r, c]:
                out[r, c] = seeds[r, c]
                queue[tail] = r * w + c
                tail += 1
    while head < tail:
        i = queue[head]
        head += 1
        r = i // w
        c = i - r * w
        lab = out[r, c]
        if r > 0 and out[r - 1, c] == 0 and passable[r - 1, c]:
            out[r - 1, c] = lab
            queue[tail] = i - w
            tail += 1
        if r < h - 1 and out[r + 1, c] == 0 and passable[r + 1, c]:
            out[r + 1, c] = lab
            queue[tail] = i + w
            tail += 1
        if c > 0 and out[r, c - 1] == 0 and passable[r, c - 1]:
            out[r, c - 1] = lab
            queue[tail] = i - 1
            tail += 1
        if c < w - 1 and out[r, c + 1] == 0 and passable[r, c + 1]:
            out[r, c + 1] = lab
            queue[tail] = i + 1
            tail += 1
    return out


def geodesic_fill(
    seeds: npt.NDArray[np.int32], passable: npt.NDArray[np.bool_]
) -> npt.NDArray[np.int32]:
    """Give every passable pixel the label of the seed region its 4-connected flood reaches first.

    A multi-source breadth-first search (O(pixels)); ties go to the seed met first in row-major
    order, so the result is deterministic. Pixels that no seed reaches stay 0; seeds outside
    *passable* are ignored.
    """
    if seeds.shape != passable.shape:
        raise InputError(f"seed raster {seeds.shape} and free space {passable.shape} differ")
    return _bfs_fill(np.ascontiguousarray(seeds, dtype=np.int32), np.ascontiguousarray(passable))


# --------------------------------------------------------------------------------------------
# Doorways of a label raster


def _pixel_line(
    rows: npt.NDArray[np.int64], cols: npt.NDArray[np.int64], *, resolution: float, height: int
) -> tuple[float, float, float]:
    """Metric centre and length (principal-axis extent + 1 px) of a pixel set."""
    pts = np.column_stack([rows, cols]).astype(np.float64)
    c = pts.mean(axis=0)
    if len(pts) > 1:
        w, v = np.linalg.eigh(np.cov((pts - c).T))
        proj = (pts - c) @ v[:, int(np.argmax(w))]
        length = float(proj.max() - proj.min() + 1.0)
    else:
        length = 1.0
    return (c[1] + 0.5) * resolution, (height - c[0] - 0.5) * resolution, length * resolution


def boundary_doorways(
    labels: npt.NDArray[np.int32],
    passable: npt.NDArray[np.bool_],
    *,
    resolution: float,
    region_ids: list[str],
    min_width_m: float = MIN_DOOR_WIDTH_M,
) -> list[PredictedDoorway]:
    """Doorways of a label raster: each connected boundary between two segments through free space.

    The pixels on both sides of 4-neighbour label changes (both passable, both labelled) are
    grouped per pair of labels into 8-connected pieces; a piece's centre is the doorway
    midpoint and its extent along its principal axis the width. Pieces narrower than
    *min_width_m* are dropped, as in the GT (:func:`treadmap.floorplan.derive_ground_truth`).
    """
    h = labels.shape[0]
    rows_l, cols_l, keys_l = [], [], []
    s = int(labels.max()) + 1
    for axis in (0, 1):
        if axis == 0:
            a, b = labels[:-1, :], labels[1:, :]
            pa_, pb_ = passable[:-1, :], passable[1:, :]
        else:
            a, b = labels[:, :-1], labels[:, 1:]
            pa_, pb_ = passable[:, :-1], passable[:, 1:]
        m = (a > 0) & (b > 0) & (a != b) & pa_ & pb_
        r, c = np.nonzero(m)
        la, lb = a[r, c].astype(np.int64), b[r, c].astype(np.int64)
        key = np.minimum(la, lb) * s + np.maximum(la, lb)
        rows_l += [r, r + (1 if axis == 0 else 0)]
        cols_l += [c, c + (1 if axis == 1 else 0)]
        keys_l += [key, key]
    if not rows_l:
        return []
    rows = np.concatenate(rows_l).astype(np.int64)
    cols = np.concatenate(cols_l).astype(np.int64)
    keys = np.concatenate(keys_l)
    if rows.size == 0:
        return []
    order = np.lexsort((cols, rows, keys))
    rows, cols, keys = rows[order], cols[order], keys[order]
    out: list[PredictedDoorway] = []
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    ends = np.r_[starts[1:], keys.size]
    for st, en in zip(starts.tolist(), ends.tolist(), strict=True):
        key_st = int(keys[st])
        seg_a, seg_b = divmod(key_st, s)
        rr, cc = rows[st:en], cols[st:en]
        r0, c0 = int(rr.min()), int(cc.min())
        win = np.zeros((int(rr.max()) - r0 + 1, int(cc.max()) - c0 + 1), dtype=bool)
        win[rr - r0, cc - c0] = True
        comp, n = ndi.label(win, structure=_EIGHT)
        for j in range(1, n + 1):
            jr, jc = np.nonzero(comp == j)
            x, y, width = _pixel_line(jr + r0, jc + c0, resolution=resolution, height=h)
            if width < min_width_m:
                continue
            out.append(
                PredictedDoorway(
                    x=x, y=y, width_m=width,
                    connects=(region_ids[seg_a - 1], region_ids[seg_b - 1]),
                    id=f"b{len(out) + 1}",
                )
            )
    return out


# --------------------------------------------------------------------------------------------
# Scores


@dataclass(slots=True)
class DoorwayScores:
    """Doorway detection at one match tolerance."""

    tolerance_m: float
    precision: float
    recall: float
    f1: float
    median_width_error_m: float | None
    n_truth: int
    n_predicted: int
    matched: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping."""
        return {
            "precision": _js(self.precision), "recall": _js(self.recall), "f1": _js(self.f1),
            "median_width_error_m": _js(self.median_width_error_m),
            "tolerance_m": self.tolerance_m, "n_truth": self.n_truth,
            "n_predicted": self.n_predicted, "matched": self.matched,
        }


@dataclass(slots=True)
class AdjacencyScores:
    """Room-graph edges of the prediction mapped onto GT rooms vs the GT room graph."""

    precision: float
    recall: float
    f1: float
    n_truth: int
    n_predicted: int
    matched: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping."""
        return {
            "precision": _js(self.precision), "recall": _js(self.recall), "f1": _js(self.f1),
            "n_truth": self.n_truth, "n_predicted": self.n_predicted, "matched": self.matched,
        }


@dataclass(slots=True)
class VariantScores:
    """All metrics for one set of graded rooms."""

    coverage: float
    precision: float
    recall: float
    precision_pooled: float
    recall_pooled: float
    mean_iou: float
    n_gt_rooms: int
    n_segments: int
    doorways: DoorwayScores
    doorways_1m: DoorwayScores
    adjacency: AdjacencyScores

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping with the contract keys of ``treadmap evaluate --json``."""
        return {
            "coverage": _js(self.coverage),
            "precision": _js(self.precision),
            "recall": _js(self.recall),
            "precision_pooled": _js(self.precision_pooled),
            "recall_pooled": _js(self.recall_pooled),
            "mean_iou": _js(self.mean_iou),
            "doorways": self.doorways.to_dict(),
            "doorways_1m": self.doorways_1m.to_dict(),
            "adjacency": self.adjacency.to_dict(),
            "counts": {
                "gt_rooms": self.n_gt_rooms, "segments": self.n_segments,
                "gt_doorways": self.doorways.n_truth,
                "predicted_doorways": self.doorways.n_predicted,
            },
        }


@dataclass(slots=True)
class Scores:
    """Result of :func:`score`: all GT rooms, and (with sightings) the entered rooms."""

    all: VariantScores
    entered: VariantScores | None = None
    min_sightings: int = MIN_SIGHTINGS
    n_sightings: int | None = None
    plan: str = ""
    source: str = ""
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` document: the all-rooms metrics at top level, ``entered`` nested."""
        d = self.all.to_dict()
        d["entered"] = None if self.entered is None else {
            **self.entered.to_dict(), "min_sightings": self.min_sightings,
            "sightings": self.n_sightings,
        }
        d["plan"] = self.plan
        d["predicted"] = self.source
        d["notes"] = list(self.notes)
        return d


def _js(v: float | None) -> float | None:
    if v is None or not math.isfinite(v):
        return None
    return round(float(v), 6)


def _prf(matched: int, n_pred: int, n_truth: int) -> tuple[float, float, float]:
    """Precision, recall, F1; an empty side counts as perfect only when both are empty."""
    p = matched / n_pred if n_pred else (1.0 if n_truth == 0 else 0.0)
    r = matched / n_truth if n_truth else (1.0 if n_pred == 0 else 0.0)
    f = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return p, r, f


def match_doorways(
    truth_xy: npt.NDArray[np.float64],
    truth_w: npt.NDArray[np.float64],
    pred_xy: npt.NDArray[np.float64],
    pred_w: npt.NDArray[np.float64],
    *,
    tolerance_m: float,
) -> DoorwayScores:
    """One-to-one matching of predicted doorway midpoints to GT doorway centres.

    Hungarian assignment minimising total distance, pairs farther than *tolerance_m* being
    forbidden; a match counts when its distance is within the tolerance.
    """
    nt, npred = len(truth_xy), len(pred_xy)
    matched = 0
    errors: list[float] = []
    if nt and npred:
        d = np.hypot(truth_xy[:, None, 0] - pred_xy[None, :, 0],
                     truth_xy[:, None, 1] - pred_xy[None, :, 1])
        big = 1e6
        cost = np.where(d <= tolerance_m, d, big)
        ri, ci = linear_sum_assignment(cost)
        ok = cost[ri, ci] < big
        matched = int(ok.sum())
        errors = np.abs(truth_w[ri[ok]] - pred_w[ci[ok]]).tolist()
    p, r, f = _prf(matched, npred, nt)
    med = float(np.median(errors)) if errors else None
    return DoorwayScores(tolerance_m, p, r, f, med, nt, npred, matched)


def sightings_per_room(
    truth: GroundTruth, x: npt.ArrayLike, y: npt.ArrayLike
) -> npt.NDArray[np.int64]:
    """Number of sightings falling in each GT room (index = room label; index 0 = none)."""
    rows, cols = truth.plan.to_pixel(x, y)
    h, w = truth.shape
    ok = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    lab = truth.labels[rows[ok], cols[ok]]
    return np.bincount(lab, minlength=len(truth.rooms) + 1).astype(np.int64)


def _sightings_xy(sightings: Any) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    if isinstance(sightings, pa.Table):
        return (np.asarray(sightings.column("x").to_numpy(zero_copy_only=False), dtype=np.float64),
                np.asarray(sightings.column("y").to_numpy(zero_copy_only=False), dtype=np.float64))
    arr = np.asarray(sightings, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise InputError("sightings must be a table with x, y columns or an (N, 2) array")
    return arr[:, 0], arr[:, 1]


def _rooms_near(truth: GroundTruth, x: float, y: float, radius_px: int) -> set[int]:
    rows, cols = truth.plan.to_pixel(x, y)
    r, c = int(rows), int(cols)
    h, w = truth.shape
    win = truth.labels[max(r - radius_px, 0) : max(min(r + radius_px + 1, h), 0),
                       max(c - radius_px, 0) : max(min(c + radius_px + 1, w), 0)]
    return {int(v) for v in np.unique(win) if v > 0}


def _grade(
    truth: GroundTruth,
    raw: npt.NDArray[np.int32],
    filled: npt.NDArray[np.int32],
    n_seg: int,
    graded: npt.NDArray[np.bool_],
    domain: npt.NDArray[np.bool_] | None,
    pred_doors: list[PredictedDoorway],
    seg_room: npt.NDArray[np.int64],
    label_of: dict[str, int],
) -> VariantScores:
    """Metrics over the GT rooms flagged in *graded* (index = room label)."""
    res = truth.resolution
    gl = truth.labels
    sel = graded[gl]
    if domain is not None:
        sel &= domain
    g = gl[sel].astype(np.int64)
    s_f = filled[sel].astype(np.int64)
    s_raw = raw[sel]
    n_rooms = len(truth.rooms)
    cont = np.bincount(g * (n_seg + 1) + s_f, minlength=(n_rooms + 1) * (n_seg + 1))
    cont = cont.reshape(n_rooms + 1, n_seg + 1)
    room_px = cont.sum(axis=1)
    seg_px = cont[:, 1:].sum(axis=0)
    min_px = 1.0 / (res * res)
    rooms = np.flatnonzero(room_px >= min_px)
    rooms = rooms[rooms > 0]
    segs = np.flatnonzero(seg_px > 0)
    coverage = float((s_raw > 0).mean()) if s_raw.size else float("nan")
    if rooms.size:
        best = cont[rooms, 1:].max(axis=1) if n_seg else np.zeros(rooms.size)
        recall = float(np.mean(best / room_px[rooms]))
        recall_pooled = float(best.sum() / room_px[rooms].sum())
        if n_seg:
            inter = cont[rooms, 1:].astype(np.float64)
            union = room_px[rooms, None] + seg_px[None, :] - inter
            iou = np.where(union > 0, inter / np.maximum(union, 1), 0.0)
            mean_iou = float(iou.max(axis=1).mean())
        else:
            mean_iou = 0.0
    else:
        recall = recall_pooled = mean_iou = float("nan")
    if segs.size:
        sc = cont[1:, 1:][:, segs]
        sbest = sc.max(axis=0)
        precision = float(np.mean(sbest / seg_px[segs]))
        precision_pooled = float(sbest.sum() / seg_px[segs].sum())
    else:
        precision = precision_pooled = float("nan") if not rooms.size else 0.0

    # Doorways: GT doorways between two graded rooms (centre inside the domain).
    rad = int(math.ceil(DOOR_ROOM_RADIUS_M / res))
    h, w = truth.shape
    t_xy, t_w = [], []
    for d in truth.doorways:
        if not (graded[d.rooms[0]] and graded[d.rooms[1]]):
            continue
        if domain is not None:
            r, c = truth.plan.to_pixel(d.x, d.y)
            if not (0 <= int(r) < h and 0 <= int(c) < w and domain[int(r), int(c)]):
                continue
        t_xy.append((d.x, d.y))
        t_w.append(d.width_m)
    p_xy, p_w = [], []
    for pd in pred_doors:
        r, c = truth.plan.to_pixel(pd.x, pd.y)
        inside = 0 <= int(r) < h and 0 <= int(c) < w
        if domain is not None and not (inside and domain[int(r), int(c)]):
            continue
        near = _rooms_near(truth, pd.x, pd.y, rad) if inside else set()
        if near and not all(graded[k] for k in near):
            continue
        p_xy.append((pd.x, pd.y))
        p_w.append(pd.width_m)
    txy = np.asarray(t_xy, dtype=np.float64).reshape(-1, 2)
    pxy = np.asarray(p_xy, dtype=np.float64).reshape(-1, 2)
    tw, pw = np.asarray(t_w, dtype=np.float64), np.asarray(p_w, dtype=np.float64)
    doors = match_doorways(txy, tw, pxy, pw, tolerance_m=DOOR_TOLERANCES[0])
    doors1 = match_doorways(txy, tw, pxy, pw, tolerance_m=DOOR_TOLERANCES[1])

    # Adjacency.
    truth_edges = {(min(a, b), max(a, b)) for a, b in truth.graph.edges()
                   if graded[a] and graded[b]}
    pred_edges: set[tuple[int, int]] = set()
    for pd in pred_doors:
        if pd.connects is None:
            continue
        la, lb = label_of.get(pd.connects[0], 0), label_of.get(pd.connects[1], 0)
        if la <= 0 or lb <= 0:
            continue
        ga, gb = int(seg_room[la]), int(seg_room[lb])
        if ga <= 0 or gb <= 0 or ga == gb or not (graded[ga] and graded[gb]):
            continue
        pred_edges.add((min(ga, gb), max(ga, gb)))
    hit = len(pred_edges & truth_edges)
    ap, ar, af = _prf(hit, len(pred_edges), len(truth_edges))
    adjacency = AdjacencyScores(ap, ar, af, len(truth_edges), len(pred_edges), hit)
    return VariantScores(
        coverage=coverage, precision=precision, recall=recall,
        precision_pooled=precision_pooled, recall_pooled=recall_pooled, mean_iou=mean_iou,
        n_gt_rooms=int(rooms.size), n_segments=int(segs.size),
        doorways=doors, doorways_1m=doors1, adjacency=adjacency,
    )


def score(
    truth: GroundTruth,
    predicted: Prediction,
    *,
    sightings: Any = None,
    min_sightings: int = MIN_SIGHTINGS,
) -> Scores:
    """Grade *predicted* against *truth* (all metrics of issue 3; see the module docstring).

    Parameters
    ----------
    truth : GroundTruth
        From :func:`treadmap.floorplan.load_ground_truth`.
    predicted : Prediction
        From :func:`load_prediction`, :func:`treadmap.export.read_geojson` or
        :func:`load_label_image`.
    sightings : pyarrow.Table or (N, 2) array, keyword-only, optional
        Sightings (columns ``x``, ``y`` in metres); adds the ``entered`` variant grading only
        GT rooms holding at least *min_sightings* of them.
    min_sightings : int, keyword-only

    Returns
    -------
    Scores
    """
    shape, res = truth.shape, truth.resolution
    notes = list(predicted.notes)
    if predicted.labels is None:
        raw = rasterise_regions(predicted.regions, shape=shape, resolution=res)
        ids = [rid for rid, _ in predicted.regions]
    else:
        if predicted.labels.shape != shape:
            raise InputError(
                f"{predicted.source}: prediction is {predicted.labels.shape[1]}x"
                f"{predicted.labels.shape[0]} px, ground truth {shape[1]}x{shape[0]} px"
            )
        raw = predicted.labels.astype(np.int32)
        ids = list(predicted.region_ids)
    n_seg = len(ids)
    if raw.size and int(raw.max()) > n_seg:
        raise InputError(f"{predicted.source}: label {int(raw.max())} has no region id")
    passable = truth.plan.free | (truth.labels > 0)
    if predicted.domain is not None:
        passable = passable & predicted.domain
    filled = geodesic_fill(raw, passable)
    label_of = {rid: k for k, rid in enumerate(ids, start=1)}
    if predicted.doorways is None:
        pred_doors = boundary_doorways(filled, passable, resolution=res, region_ids=ids)
    else:
        pred_doors = list(predicted.doorways)
    # Each segment's GT room of maximum overlap (over all GT room pixels in the domain).
    in_dom = truth.labels > 0
    if predicted.domain is not None:
        in_dom &= predicted.domain
    n_rooms = len(truth.rooms)
    cont = np.bincount(
        truth.labels[in_dom].astype(np.int64) * (n_seg + 1) + filled[in_dom],
        minlength=(n_rooms + 1) * (n_seg + 1),
    ).reshape(n_rooms + 1, n_seg + 1)
    seg_room = np.where(cont[1:, :].max(axis=0) > 0, cont[1:, :].argmax(axis=0) + 1, 0)
    seg_room[0] = 0

    everything = np.ones(n_rooms + 1, dtype=bool)
    everything[0] = False
    all_scores = _grade(truth, raw, filled, n_seg, everything, predicted.domain, pred_doors,
                        seg_room, label_of)
    entered = None
    n_sight = None
    if sightings is not None:
        x, y = _sightings_xy(sightings)
        n_sight = int(x.size)
        counts = sightings_per_room(truth, x, y)
        graded = counts >= min_sightings
        graded[0] = False
        entered = _grade(truth, raw, filled, n_seg, graded, predicted.domain, pred_doors,
                         seg_room, label_of)
    return Scores(all=all_scores, entered=entered, min_sightings=min_sightings,
                  n_sightings=n_sight, plan=truth.name, source=predicted.source, notes=notes)


# --------------------------------------------------------------------------------------------
# The ground truth as a topology (self-check, demos)


def truth_as_topology(truth: GroundTruth) -> Topology:
    """The GT rooms and doorways as a :class:`Topology` (exports to GeoJSON; scores 1.0)."""
    regions = [Region(id=r.id, polygon=r.polygon, area_m2=r.area_m2, kind="unknown", label=r.id)
               for r in truth.rooms]
    doorways = [
        Doorway(id=d.id, line=d.line, width_m=d.width_m, clearance_m=d.width_m / 2,
                connects=(f"gt-{d.rooms[0]}", f"gt-{d.rooms[1]}"))
        for d in truth.doorways
    ]
    return Topology(regions=regions, doorways=doorways,
                    meta={"source": f"ground truth {truth.name}"})


def read_sightings_xy(path: Path | str) -> pa.Table:
    """Read the ``x``, ``y`` columns of a sightings file (CSV, Parquet or JSON Lines).

    Only positions matter for counting sightings per GT room, so this skips the full contract
    validation of :func:`treadmap.ingest.read_sightings` (seconds per million rows); rows with
    a missing or non-finite position are dropped.

    Raises
    ------
    InputError
        The file is missing, unreadable, or has no ``x``/``y`` column.
    """
    import pyarrow.compute as pc

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such sightings file")
    suffix = p.suffix.lower()
    try:
        if suffix in (".parquet", ".pq"):
            import pyarrow.parquet as pq

            names = pq.read_schema(p).names
            missing = [c for c in ("x", "y") if c not in names]
            if missing:
                raise InputError(f"{p}: sightings file lacks column(s) {', '.join(missing)}")
            table = pq.read_table(p, columns=["x", "y"])
        elif suffix in (".jsonl", ".ndjson", ".json"):
            import pyarrow.json as pajson

            table = pajson.read_json(p)
        else:
            import pyarrow.csv as pacsv

            table = pacsv.read_csv(p)
    except (OSError, pa.ArrowInvalid) as exc:
        raise InputError(f"{p}: cannot read sightings: {exc}") from None
    missing = [c for c in ("x", "y") if c not in table.column_names]
    if missing:
        raise InputError(f"{p}: sightings file lacks column(s) {', '.join(missing)}")
    try:
        xy = pa.table({c: pc.cast(table.column(c), pa.float64()) for c in ("x", "y")})
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as exc:
        raise InputError(f"{p}: columns x, y must be numbers (metres): {exc}") from None
    ok = pc.and_(pc.is_finite(xy.column("x")), pc.is_finite(xy.column("y")))
    return xy.filter(pc.fill_null(ok, False))


__all__ = [
    "AdjacencyScores", "DoorwayScores", "PredictedDoorway", "Prediction", "Scores",
    "VariantScores", "boundary_doorways", "geodesic_fill", "load_label_image", "load_prediction",
    "match_doorways", "rasterise_polygon", "rasterise_regions", "score", "sightings_per_room",
    "truth_as_topology",
]
