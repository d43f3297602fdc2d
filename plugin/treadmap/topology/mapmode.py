"""Map mode: the topology stages on an occupancy-map image (robot or CAD map, issue 4 §8).

Results compare one-to-one with robotics room segmenters, and a plan can seed or check discovery.
"""

from __future__ import annotations

import numpy as np

from treadmap.config import TopologySettings
from treadmap.errors import TopologyError
from treadmap.floorplan import FloorPlan
from treadmap.model import Topology
from treadmap.topology.pipeline import TopologyResult, analyse
from treadmap.topology.space import Space


def plan_space(plan: FloorPlan) -> Space:
    """The free pixels of *plan* as a :class:`Space` (rows flipped so row 0 is at the bottom)."""
    return Space(free=np.ascontiguousarray(plan.free[::-1]), res=float(plan.resolution))


def analyse_plan(plan: FloorPlan, *, settings: TopologySettings | None = None) -> TopologyResult:
    """Every product of the topology stage for a floor plan (see :class:`TopologyResult`)."""
    if not plan.free.any():
        raise TopologyError(f"floor plan {plan.name or '?'} has no free pixel")
    return analyse(plan_space(plan), settings=settings, mode="map")


def segment_plan(plan: FloorPlan, *, settings: TopologySettings | None = None) -> Topology:
    """Rooms, doorways, objects and backbone of an occupancy map (map mode)."""
    return analyse_plan(plan, settings=settings).topology
