"""Domain types shared by the stages: archive → votes → topology → graph.

These are plain data containers; the algorithms that fill them live in :mod:`treadmap.linkage`,
:mod:`treadmap.topology` and friends. Geometry is always in metres in the floor's metric frame
(x right, y up; raster inputs have their origin at the image's bottom-left corner, as ROS
map_server does).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from shapely.geometry import LineString, MultiPolygon, Polygon

#: Direction codes of a 4-neighbour cell edge: ``E`` joins (ix, iy)–(ix+1, iy), ``N`` joins
#: (ix, iy)–(ix, iy+1).
DIR_E: int = 0
DIR_N: int = 1
DIR_NAMES: tuple[str, str] = ("E", "N")

SpaceKind = Literal["room", "corridor", "unknown"]


@dataclass(frozen=True, slots=True)
class Grid:
    """The cell grid of the Linkage Diagram (paper §4).

    Cell ``(ix, iy)`` covers ``[ox + ix*cell, ox + (ix+1)*cell)`` ×
    ``[oy + iy*cell, oy + (iy+1)*cell)`` in the grid's frame: the positioning frame turned
    anticlockwise by ``angle_deg`` about ``(ox, oy)``, so that the cells can run along a
    building's main walls however it lies in the positioning frame (0: the frame itself).

    Examples
    --------
    >>> g = Grid(0.3, 0.0, 0.0, 90.0)
    >>> g.cell_of(-0.1, 0.4)       # 0.4 m along the grid's x axis, 0.1 m along its y axis
    (1, 0)
    >>> [round(v, 6) for v in g.centre(1, 0)]
    [-0.15, 0.45]
    """

    cell: float = 0.3
    ox: float = 0.0
    oy: float = 0.0
    angle_deg: float = 0.0

    def to_grid(self, x: Any, y: Any) -> tuple[Any, Any]:
        """Positioning-frame coordinates (scalars or arrays, metres) in the grid's frame."""
        if self.angle_deg == 0.0:
            return x, y
        t = np.radians(self.angle_deg)
        dx, dy = np.subtract(x, self.ox), np.subtract(y, self.oy)
        return (self.ox + np.cos(t) * dx + np.sin(t) * dy,
                self.oy - np.sin(t) * dx + np.cos(t) * dy)

    def to_world(self, u: Any, v: Any) -> tuple[Any, Any]:
        """Grid-frame coordinates (scalars or arrays, metres) in the positioning frame."""
        if self.angle_deg == 0.0:
            return u, v
        t = np.radians(self.angle_deg)
        du, dv = np.subtract(u, self.ox), np.subtract(v, self.oy)
        return (self.ox + np.cos(t) * du - np.sin(t) * dv,
                self.oy + np.sin(t) * du + np.cos(t) * dv)

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        """Return the cell holding point ``(x, y)`` (positioning frame)."""
        u, v = self.to_grid(x, y)
        return int(np.floor((u - self.ox) / self.cell)), int(np.floor((v - self.oy) / self.cell))

    def centre(self, ix: float, iy: float) -> tuple[float, float]:
        """Return the metric centre of cell ``(ix, iy)`` (positioning frame)."""
        x, y = self.to_world(self.ox + (ix + 0.5) * self.cell, self.oy + (iy + 0.5) * self.cell)
        return float(x), float(y)


@dataclass(slots=True)
class LinkageDiagram:
    """Votes per undirected 4-neighbour cell edge plus the per-cell occupancy (paper §4, Fig. 7–8).

    Attributes
    ----------
    grid : Grid
    ix, iy : int32 arrays
        The lower/left cell of each voted edge.
    dir : uint8 array
        :data:`DIR_E` or :data:`DIR_N`.
    votes : int64 array
        Number of links whose segment crosses the edge.
    persons : int64 array
        Number of distinct (pseudonymised) persons whose links cross the edge.
    linked : bool array
        The thresholded state (strongest fraction ``keep`` of voted edges).
    cell_ix, cell_iy, sightings : arrays
        Plain occupancy grid: sightings per cell (paper Fig. 4).
    z_mean : float64 array
        Mean tag height of the sightings in each occupancy cell (NaN where unknown); low values
        along a skeleton suggest seated people, hence a table (paper §5, Fig. 12).
    noise_m : float
        Standard deviation of the positioning error per axis (metres) estimated from the
        sightings (:func:`treadmap.linkage.day_noise`); NaN when unknown.
    """

    grid: Grid
    ix: npt.NDArray[np.int32]
    iy: npt.NDArray[np.int32]
    dir: npt.NDArray[np.uint8]
    votes: npt.NDArray[np.int64]
    persons: npt.NDArray[np.int64]
    linked: npt.NDArray[np.bool_]
    cell_ix: npt.NDArray[np.int32] = field(default_factory=lambda: np.zeros(0, np.int32))
    cell_iy: npt.NDArray[np.int32] = field(default_factory=lambda: np.zeros(0, np.int32))
    sightings: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    z_mean: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros(0, np.float64))
    noise_m: float = float("nan")


@dataclass(slots=True)
class Region:
    """A partition of linked space: a room or a corridor (paper §5, Fig. 11)."""

    id: str
    polygon: Polygon | MultiPolygon
    area_m2: float
    kind: SpaceKind = "unknown"
    label: str | None = None
    confidence: float = 1.0
    stats: dict[str, float] = field(default_factory=dict)


@dataclass(slots=True)
class Doorway:
    """A critical line accepted as a doorway between two regions (paper §5, Fig. 11)."""

    id: str
    line: LineString
    width_m: float
    clearance_m: float
    connects: tuple[str, str]
    confidence: float = 1.0
    flow: float = 0.0
    #: What proposed it (:data:`treadmap.topology.critical.SOURCES`; "" when not known).
    found_by: str = ""

    @property
    def midpoint(self) -> tuple[float, float]:
        """The centre of the doorway line."""
        p = self.line.interpolate(0.5, normalized=True)
        return float(p.x), float(p.y)


@dataclass(slots=True)
class SpaceObject:
    """A large static object found inside a region, e.g. a table (paper §5, Fig. 12)."""

    id: str
    polygon: Polygon
    kind: str
    size_m: tuple[float, float]
    orientation_deg: float
    region: str | None = None
    mean_height_m: float | None = None


@dataclass(slots=True)
class Waypoint:
    """A node of the pruned/refined backbone graph (paper §5, Fig. 10)."""

    id: str
    x: float
    y: float
    clearance_m: float
    region: str | None = None


@dataclass(slots=True)
class BackbonePath:
    """An edge of the backbone graph between two waypoints."""

    source: str
    target: str
    length_m: float
    min_clearance_m: float
    coords: list[tuple[float, float]] = field(default_factory=list)


@dataclass(slots=True)
class Topology:
    """The environment model produced by the topology stage for one epoch."""

    regions: list[Region] = field(default_factory=list)
    doorways: list[Doorway] = field(default_factory=list)
    objects: list[SpaceObject] = field(default_factory=list)
    waypoints: list[Waypoint] = field(default_factory=list)
    paths: list[BackbonePath] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
