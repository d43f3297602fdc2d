"""Voronoi skeleton of free space with clearance in metres (paper §5, Figure 9).

The skeleton is the medial axis of free space: the locus of points with two or more equidistant
obstacles (the Voronoi diagram of the obstacle boundary, paper §2 and Fig. 3). We compute it with
the thinning of :func:`skimage.morphology.skeletonize`, which — unlike ``medial_axis`` — has no
random tie-breaking, so identical input gives identical skeletons. Clearance is the Euclidean
distance from a pixel centre to the nearest obstacle boundary, in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi
from skimage.morphology import skeletonize

from treadmap.topology.space import BoolArray, FloatArray, Space


@dataclass(slots=True)
class Skeleton:
    """The skeleton raster with its clearance field.

    Attributes
    ----------
    mask : bool array
        Skeleton pixels.
    clearance : float array
        Distance to the nearest obstacle in metres for every pixel (0 on obstacles).
    nearest : int array ``[2, ny, nx]``
        ``(j, i)`` of the nearest obstacle pixel for every pixel (scipy EDT indices).
    """

    mask: BoolArray
    clearance: FloatArray
    nearest: npt.NDArray[np.int64]


def clearance_field(free: BoolArray, res: float) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """Clearance (metres) and nearest-obstacle indices of every pixel.

    The raster border counts as an obstacle. Clearance is measured to the obstacle boundary, i.e.
    half a pixel less than the centre-to-centre distance.
    """
    padded = np.pad(free, 1, constant_values=False)
    edt, idx = ndi.distance_transform_edt(padded, return_indices=True)
    edt = edt[1:-1, 1:-1]
    nearest = idx[:, 1:-1, 1:-1].astype(np.int64) - 1
    clear = np.where(free, np.maximum(edt - 0.5, 0.0) * res, 0.0)
    return clear.astype(np.float64), nearest


def skeleton_of(space: Space) -> Skeleton:
    """Skeleton (Voronoi diagram) of the free space of *space* with clearance (Figure 9).

    Deterministic: thinning has no random tie-breaking.
    """
    clear, nearest = clearance_field(space.free, space.res)
    mask = skeletonize(space.free) if space.free.any() else np.zeros_like(space.free)
    return Skeleton(mask=np.asarray(mask, dtype=bool), clearance=clear, nearest=nearest)
