"""Map mode (issue 4 §8): wall-continuation cuts, corridor mouths, passable space, real plans."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from conftest import shared_path
from treadmap.evaluate import load_prediction, score
from treadmap.export import dumps, to_geojson, write_geojson
from treadmap.floorplan import FloorPlan, load_ground_truth, load_plan
from treadmap.topology import segment_plan
from treadmap.topology.critical import CriticalPoint
from treadmap.topology.mapmode_mouths import corridor_mouths, merge_corridor_runs
from treadmap.topology.mapmode_walls import _two_sided, _widens, wall_ends
from treadmap.topology.regions import Cut, Partition
from treadmap.topology.skeleton import clearance_field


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


# ---------------------------------------------------------------------------------------------
# Corridor mouths, passable space, wall-continuation filtering, determinism, real plans


def _hall_with_dead_end(corridor_w_px: int = 24) -> FloorPlan:
    """An 8 m × 6 m hall with a dead-end corridor (5 m long) leaving its top wall (0.05 m px).

    The corridor's walls continue the hall's walls nowhere and the free space does not narrow
    at the mouth: clearance only grows from the corridor's end into the hall.
    """
    free = np.zeros((240, 180), dtype=bool)
    free[10:130, 10:170] = True  # hall, rows 10..129 (6 m), cols 10..169 (8 m)
    free[130:230, 60:60 + corridor_w_px] = True  # corridor up from the hall's top wall
    return FloorPlan(free=free, resolution=0.05, name="hall_dead_end")


def test_a_dead_end_corridor_is_split_off_the_hall_it_opens_into() -> None:
    topo = segment_plan(_hall_with_dead_end())
    areas = sorted(round(r.area_m2, 1) for r in topo.regions)
    assert len(areas) == 2, areas
    assert 5.0 <= areas[0] <= 7.0  # the corridor, 1.2 m × 5 m
    assert len(topo.doorways) == 1
    d = topo.doorways[0]
    assert 0.9 <= d.width_m <= 2.0
    # the doorway lies at the mouth (the hall's top wall, y = 6.5 m counted from the bottom)
    x, y = d.line.interpolate(0.5, normalized=True).coords[0]
    assert 2.9 <= x <= 4.3
    free_rows = _hall_with_dead_end().free.shape[0]
    mouth_y = (free_rows - 130) * 0.05
    assert abs(y - mouth_y) < 0.6


def test_a_wide_alcove_is_not_a_corridor() -> None:
    # as wide as it is deep (3 m × 2 m): a bay of the hall, not a corridor off it
    free = np.zeros((200, 180), dtype=bool)
    free[10:130, 10:170] = True
    free[130:170, 60:120] = True
    topo = segment_plan(FloorPlan(free=free, resolution=0.05, name="bay"))
    assert len(topo.regions) == 1


def test_a_passage_joining_the_body_twice_is_not_a_dead_end() -> None:
    # a hall with a 1.2 m passage looping round a block above it: one region
    free = np.zeros((260, 220), dtype=bool)
    free[10:130, 10:210] = True
    free[130:250, 30:190] = True
    free[130:226, 54:166] = False  # the block: the passage is 24 px (1.2 m) wide
    rooms = free.astype(np.int32)
    part = Partition(candidates=rooms, rooms=rooms, cuts=[], doors=[],
                     room_of=np.arange(2, dtype=np.int32))
    clear, _ = clearance_field(free, 0.05)
    out = corridor_mouths(clear, part, 0.05, door_ratio=1.5, min_room_area=1.0)
    assert out is part


def test_cracks_through_a_wall_do_not_hide_its_door() -> None:
    # two rooms; the 0.15 m wall between them has a 0.9 m door and, beside it, a one-pixel
    # crack (a scan artefact) that people cannot pass
    free = np.zeros((90, 175), dtype=bool)
    free[5:85, 5:85] = True
    free[5:85, 88:168] = True
    free[36:54, 85:88] = True  # door
    free[60, 85:88] = True  # crack
    free[20, 85:88] = True  # another crack
    topo = segment_plan(FloorPlan(free=free, resolution=0.05, name="cracked"))
    rooms = [r for r in topo.regions if r.area_m2 >= 4.0]
    assert len(rooms) == 2
    assert len(topo.doorways) == 1
    assert 0.6 <= topo.doorways[0].width_m <= 1.2


def test_a_cut_across_a_corridor_is_no_wall_continuation() -> None:
    free = np.zeros((100, 300), dtype=bool)
    free[40:70, 5:295] = True  # a 1.5 m corridor along columns
    # across the corridor (rows 39 → 70 at column 150): the corridor is as wide beside it
    assert not _widens(free, (39, 150), (70, 150), 0.05)
    # a gap in a wall between two rooms: beside it, the rooms run on along the wall
    rooms = np.zeros((200, 120), dtype=bool)
    rooms[5:95, 5:115] = True
    rooms[100:195, 5:115] = True
    rooms[95:100, 40:70] = True  # 1.5 m gap in the wall (rows 95..99)
    assert _widens(rooms, (97, 39), (97, 70), 0.05)


def test_segment_map_is_deterministic_on_a_scanned_plan() -> None:
    plan = load_plan(shared_path("floorplans", "ipa", "Freiburg52_scan.png"), resolution=0.05)
    a = dumps(to_geojson(segment_plan(plan)))
    b = dumps(to_geojson(segment_plan(plan)))
    assert a == b


def test_freiburg101_dead_end_corridors_and_doors_are_found(tmp_path: Path) -> None:
    """Regression on a real scanned plan: two dead-end corridors, doors beside wall cracks."""
    base = shared_path("floorplans", "ipa")
    plan = load_plan(base / "Freiburg101_scan.png", resolution=0.05)
    truth = load_ground_truth(base / "Freiburg101_scan_gt_segmentation.png",
                              map_path=base / "Freiburg101_scan.png", resolution=0.05)
    out = tmp_path / "f101.geojson"
    write_geojson(segment_plan(plan), out)
    s = score(truth, load_prediction(out, truth=truth)).all
    assert s.n_segments == s.n_gt_rooms == 10
    assert s.mean_iou >= 0.95 and s.precision >= 0.98 and s.recall >= 0.98


def _lab_corridor() -> FloorPlan:
    """A 1.2 m corridor with four rooms above and four below, each entered through a 1.5 m gap
    in the corridor wall — wider than the corridor, so the corridor bulges at every gap."""
    free = np.zeros((260, 500), dtype=bool)
    free[110:134, 10:490] = True  # corridor, rows 110..133
    for k in range(4):
        c0 = 10 + k * 120
        free[10:105, c0:c0 + 115] = True  # room above (wall rows 105..109)
        free[139:250, c0:c0 + 115] = True  # room below (wall rows 134..138)
        free[105:110, c0 + 20:c0 + 50] = True  # door gap above
        free[134:139, c0 + 60:c0 + 90] = True  # door gap below
    return FloorPlan(free=free, resolution=0.05, name="lab_corridor")


def test_a_corridor_with_wide_door_gaps_stays_one_region() -> None:
    topo = segment_plan(_lab_corridor())
    areas = sorted(r.area_m2 for r in topo.regions)
    assert len(areas) == 9, areas  # eight rooms and one corridor
    corridor = [a for a in areas if 28.0 < a < 31.0]
    assert len(corridor) == 1  # 24 m × 1.2 m plus the door gaps
    assert len(topo.doorways) == 8


def test_only_a_wall_with_space_on_both_faces_is_continued() -> None:
    obst = np.zeros((60, 60), dtype=bool)
    obst[28:33, 10:40] = True  # a 0.25 m wall along columns, its end at column 10
    assert _two_sided(obst, (30, 12), (0.0, 1.0), 10, reach=20.0)
    block = obst.copy()
    block[33:60, 10:40] = True  # solid below the wall: the wall is a block's face
    assert not _two_sided(block, (30, 12), (0.0, 1.0), 10, reach=20.0)


def test_corridor_pieces_join_unless_the_opening_is_a_bottleneck() -> None:
    # a 1.2 m × 20 m corridor cut in two halves at column 200
    free = np.zeros((34, 410), dtype=bool)
    free[5:29, 5:405] = True
    rooms = np.where(free, 1, 0).astype(np.int32)
    rooms[:, 200:][free[:, 200:]] = 2
    clear, _ = clearance_field(free, 0.05)

    def split_at(width_m: float) -> Partition:
        cp = CriticalPoint(p=(17, 200), q1=(4, 200), q2=(29, 200), clearance=width_m / 2,
                           width=width_m, prominence=0.1, edge=(-1, -1, -1))
        return Partition(candidates=rooms, rooms=rooms, cuts=[Cut(point=cp, a=1, b=2, door=True)],
                         doors=[0], room_of=np.arange(3, dtype=np.int32))

    whole = merge_corridor_runs(clear, split_at(1.2), 0.05, door_ratio=1.5)
    assert len(np.unique(whole.rooms[whole.rooms > 0])) == 1
    assert whole.doors == []
    door = split_at(0.6)  # half the corridor's width: a door in the corridor
    assert merge_corridor_runs(clear, door, 0.05, door_ratio=1.5) is door


def test_corridor_runs_read_a_cut_by_the_regions_its_candidates_belong_to() -> None:
    # the corridor of the test above, in three candidate pieces of which the first two are
    # already one region: the cut names candidates 2 and 3, the regions are 1 and 2 (this
    # crashed with an IndexError before: candidate 3 was looked up as a region)
    free = np.zeros((34, 410), dtype=bool)
    free[5:29, 5:405] = True
    cand = np.where(free, 1, 0).astype(np.int32)
    cand[:, 100:][free[:, 100:]] = 2
    cand[:, 200:][free[:, 200:]] = 3
    room_of = np.array([0, 1, 1, 2], dtype=np.int32)
    clear, _ = clearance_field(free, 0.05)
    cp = CriticalPoint(p=(17, 200), q1=(4, 200), q2=(29, 200), clearance=0.6, width=1.2,
                       prominence=0.1, edge=(-1, -1, -1))
    part = Partition(candidates=cand, rooms=room_of[cand],
                     cuts=[Cut(point=cp, a=2, b=3, door=True)], doors=[0], room_of=room_of)
    whole = merge_corridor_runs(clear, part, 0.05, door_ratio=1.5)
    assert len(np.unique(whole.rooms[whole.rooms > 0])) == 1
    assert whole.doors == []


def test_a_doorway_through_a_thick_wall_sits_in_the_middle_of_the_wall() -> None:
    free = np.zeros((100, 200), dtype=bool)
    free[5:95, 5:90] = True
    free[5:95, 102:195] = True  # wall columns 90..101: 0.6 m thick, centre x = 4.8 m
    free[40:58, 90:102] = True  # a 0.9 m door through it
    free[40:42, 98:102] = False  # the jambs stick out a little at the wall's right-hand face:
    free[56:58, 98:102] = False  # the clearance minimum lies there, not mid-wall
    topo = segment_plan(FloorPlan(free=free, resolution=0.05, name="thick_wall"))
    assert len(topo.doorways) == 1
    x, _ = topo.doorways[0].line.interpolate(0.5, normalized=True).coords[0]
    assert abs(x - 4.8) <= 0.06
