"""Map mode: wall-continuation cuts (issue 4 §8)."""

from __future__ import annotations

import numpy as np

from treadmap.floorplan import FloorPlan
from treadmap.topology import segment_plan
from treadmap.topology.mapmode_walls import wall_ends


def _wide_gap_plan() -> FloorPlan:
    """Two 5 m × 5 m rooms side by side; the wall between them has a 2.5 m gap (0.05 m px)."""
    free = np.zeros((120, 220), dtype=bool)
    free[10:110, 10:210] = True
    free[10:110, 108:112] = False  # dividing wall, 0.2 m thick
    free[35:85, 108:112] = True  # 2.5 m gap: wider than a door, no clearance minimum
    return FloorPlan(free=free, resolution=0.05, name="wide_gap")


def test_wall_ends_point_into_their_wall() -> None:
    plan = _wide_gap_plan()
    ends = wall_ends(plan.free[::-1].copy(), 0.05)
    assert ends
    for e in ends:
        assert 108 <= e.i <= 111
        assert abs(e.uj) > 0.9  # the dividing wall is vertical (rows)


def test_a_wide_gap_in_a_wall_separates_two_rooms() -> None:
    topo = segment_plan(_wide_gap_plan())
    assert len(topo.regions) == 2
    areas = sorted(r.area_m2 for r in topo.regions)
    assert areas[0] > 20.0 and areas[1] < 27.0
    assert len(topo.doorways) >= 1
    assert all(1.5 < d.width_m < 3.0 for d in topo.doorways)


def test_a_wall_stub_in_a_corridor_loop_does_not_split() -> None:
    # a ring corridor around a block: a wall end on one side does not disconnect anything
    free = np.zeros((160, 160), dtype=bool)
    free[10:150, 10:150] = True
    free[40:120, 40:120] = False
    free[10:25, 80:82] = False  # a stub from the outer wall into the corridor
    topo = segment_plan(FloorPlan(free=free, resolution=0.05, name="ring"))
    assert len(topo.regions) == 1
