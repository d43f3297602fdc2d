"""The raster every topology stage works on: free space plus optional movement layers.

Arrays are indexed ``[j, i]`` with ``i`` along x and ``j`` along y, **row 0 at the bottom**, so
pixel ``(j, i)`` has its centre at ``(x0 + (i + 0.5)·res, y0 + (j + 0.5)·res)`` in the floor's
metric frame (paper §5 works on the cell grid of the Linkage Diagram; map mode on an occupancy
image — both become a :class:`Space`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi

BoolArray = npt.NDArray[np.bool_]
FloatArray = npt.NDArray[np.float64]
#: 4-connectivity for :func:`scipy.ndimage.label`: regions touch along an edge, not a corner
#: (an 8-connected critical line blocks them).
FOUR = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)


@dataclass(slots=True)
class Space:
    """Free space on a metric raster, with what the movement tells about it.

    Attributes
    ----------
    free : bool array ``[ny, nx]``
        True where people can be (linked space, or free pixels of a map).
    res : float
        Metres per pixel.
    x0, y0 : float
        Metric position of the raster's lower-left corner.
    flow : float array or None
        Link votes crossing each pixel (movement mode): how much traffic passes there.
    dwell : float array or None
        Sightings per pixel (movement mode): where people stay.
    z : float array or None
        Mean tag height per pixel (NaN where unknown): low where people sit (Fig. 12).
    observed : bool array or None
        Pixels people were seen in or passed through (movement mode); None in map mode.
    links : bool array or None
        Pixels crossed by trusted links (movement mode): how people got between seen places,
        e.g. through a doorway in a dead spot.
    rejoined : bool array or None
        Pixels free only because trusted links rejoin a seldom-walked lane across its gaps
        (movement mode, :func:`treadmap.topology.linked.rejoined_lanes`): inferred floor, where
        no narrowing was seen.
    noise : float
        Standard deviation of the positioning error per axis (metres) the lanes were seen
        with (movement mode, :attr:`treadmap.model.LinkageDiagram.noise_m`); 0 when unknown.
    """

    free: BoolArray
    res: float
    x0: float = 0.0
    y0: float = 0.0
    flow: FloatArray | None = None
    dwell: FloatArray | None = None
    z: FloatArray | None = None
    observed: BoolArray | None = None
    links: BoolArray | None = None
    rejoined: BoolArray | None = None
    noise: float = 0.0

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)`` of the raster."""
        return (int(self.free.shape[0]), int(self.free.shape[1]))

    def to_xy(
        self, j: npt.ArrayLike, i: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """Metric centres of pixels ``(j, i)`` (fractional indices allowed)."""
        jj = np.asarray(j, dtype=np.float64)
        ii = np.asarray(i, dtype=np.float64)
        return self.x0 + (ii + 0.5) * self.res, self.y0 + (jj + 0.5) * self.res

    def to_ji(self, x: float, y: float) -> tuple[int, int]:
        """Pixel ``(j, i)`` holding the metric point ``(x, y)`` (may fall outside)."""
        return int(np.floor((y - self.y0) / self.res)), int(np.floor((x - self.x0) / self.res))

    def inside(self, j: int, i: int) -> bool:
        """Whether pixel ``(j, i)`` lies on the raster."""
        return 0 <= j < self.free.shape[0] and 0 <= i < self.free.shape[1]


#: From this disc radius (pixels) up, :func:`closed_over` uses distance transforms (same result).
EDT_CLOSING_RADIUS = 5


def closed_over(mask: BoolArray, radius: int) -> BoolArray:
    """*mask* with its gaps narrower than about ``2 * radius`` pixels filled: a morphological
    closing by a disc of *radius* pixels, computed on a padded copy so the raster's edge does
    not erode it (the result contains *mask*)."""
    r = int(radius)
    padded = np.pad(mask, r + 1)
    if r >= EDT_CLOSING_RADIUS:
        # the same closing from two distance transforms: dilation keeps what lies within r of
        # the mask, erosion what lies further than r from everything the dilation left out
        # (linear in the pixels, where the disc's cost grows with its area)
        near = ndi.distance_transform_edt(~padded) ** 2 <= r * r
        closed = ndi.distance_transform_edt(near) ** 2 > r * r
    else:
        yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
        closed = ndi.binary_closing(padded, structure=(xx * xx + yy * yy) <= r * r)
    return np.asarray(closed[r + 1:-r - 1, r + 1:-r - 1] | mask, dtype=bool)


def within(mask: BoolArray, radius: float) -> BoolArray:
    """Pixels within Euclidean distance *radius* of a pixel of *mask*: exactly
    ``distance_transform_edt(~mask) <= radius`` (the same float test of the same integer
    offsets) for a non-empty *mask*, and all False for an empty one.

    A union of row-shifted horizontal dilations — one per row offset of the disc, each a
    running maximum of the disc's half-width there — costs a few passes over the raster at
    the radii of rooms and corridors, where the distance transform costs several times more.

    Examples
    --------
    >>> m = np.zeros((7, 7), dtype=bool)
    >>> m[3, 3] = True
    >>> within(m, 2.0).astype(int)[1:6, 1:6]
    array([[0, 0, 1, 0, 0],
           [0, 1, 1, 1, 0],
           [1, 1, 1, 1, 1],
           [0, 1, 1, 1, 0],
           [0, 0, 1, 0, 0]])
    """
    ny, _ = mask.shape
    out = np.zeros(mask.shape, dtype=bool)
    if radius < 0:
        return out
    m8 = np.ascontiguousarray(mask).view(np.uint8)
    rows: dict[int, BoolArray] = {}
    reach = int(np.floor(radius))
    for dy in range(-reach, reach + 1):
        # the widest offset along the row with sqrt(dy² + dx²) <= radius, as the EDT tests it
        dx = int(np.floor(np.sqrt(max(radius * radius - dy * dy, 0.0))))
        while dx >= 0 and np.sqrt(np.float64(dy * dy + dx * dx)) > radius:
            dx -= 1
        while np.sqrt(np.float64(dy * dy + (dx + 1) ** 2)) <= radius:
            dx += 1
        if dx < 0:
            continue
        h = rows.get(dx)
        if h is None:
            h = ndi.maximum_filter1d(m8, size=2 * dx + 1, axis=1, mode="constant",
                                     cval=0).view(bool)
            rows[dx] = h
        # pixel (j, i) is reached from a mask pixel on row j + dy
        if dy >= 0:
            out[:ny - dy] |= h[dy:]
        else:
            out[-dy:] |= h[:ny + dy]
    return out


def box_extent(box: tuple[slice, ...] | None, res: float) -> float:
    """Bounding-box diagonal (metres) of a :func:`scipy.ndimage.find_objects` box (0 for
    None, a label with no pixel)."""
    if box is None:
        return 0.0
    return float(np.hypot(box[0].stop - box[0].start, box[1].stop - box[1].start) * res)
