"""Floor-plan rasters (IPA room-segmentation benchmark style) and their metric frame.

Frame used everywhere in treadmap for raster inputs: metres, origin at the image's bottom-left
corner, x to the right, y up (the ROS map_server convention). Arrays stay in image orientation
(row 0 is the top row); :meth:`FloorPlan.to_metres` and :meth:`FloorPlan.to_pixel` convert.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
from PIL import Image, UnidentifiedImageError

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
        with Image.open(p) as im:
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
