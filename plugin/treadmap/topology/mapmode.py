"""Map mode: the topology stages on an occupancy-map image (robot or CAD map, issue 4 §8).

Results compare one-to-one with robotics room segmenters, and a plan can seed or check discovery.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from treadmap.config import TopologySettings
from treadmap.errors import TopologyError
from treadmap.floorplan import FloorPlan
from treadmap.model import Topology
from treadmap.topology.mapmode_walls import wall_cuts
from treadmap.topology.objects import find_objects
from treadmap.topology.pipeline import TopologyResult, analyse, to_topology
from treadmap.topology.space import Space


def plan_space(plan: FloorPlan) -> Space:
    """The free pixels of *plan* as a :class:`Space` (rows flipped so row 0 is at the bottom)."""
    return Space(free=np.ascontiguousarray(plan.free[::-1]), res=float(plan.resolution))


#: Map mode considers openings up to this many door widths as candidate separations: on a map
#: the bottleneck test (``door_ratio``) decides, and room-segmentation ground truths split rooms
#: at openings wider than a door (a hall opening onto a corridor, a wide passage).
WIDE_OPENING = 2.0


def analyse_plan(plan: FloorPlan, *, settings: TopologySettings | None = None) -> TopologyResult:
    """Every product of the topology stage for a floor plan (see :class:`TopologyResult`).

    Clearance-minimum critical lines (paper §5, Fig. 11) on openings up to ``WIDE_OPENING``
    door widths, then wall-continuation cuts (:mod:`treadmap.topology.mapmode_walls`).
    """
    if not plan.free.any():
        raise TopologyError(f"floor plan {plan.name or '?'} has no free pixel")
    st = settings if settings is not None else TopologySettings()
    wide = replace(st, door_width=WIDE_OPENING * float(st.door_width))
    res = analyse(plan_space(plan), settings=wide, mode="map")
    min_room_area = float(st.min_room_area)
    part = wall_cuts(res.space, res.partition, min_room_area=min_room_area)
    if part is not res.partition:
        res.partition = part
        res.objects = find_objects(res.space, part.rooms, min_area_m2=0.1)
        res.topology = to_topology(res, mode="map")
    return res


def segment_plan(plan: FloorPlan, *, settings: TopologySettings | None = None) -> Topology:
    """Rooms, doorways, objects and backbone of an occupancy map (map mode)."""
    return analyse_plan(plan, settings=settings).topology
