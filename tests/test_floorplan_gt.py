"""Ground truth from IPA segmentation images: rooms, polygons, doorways, room graph."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from conftest import shared_path
from treadmap.errors import InputError
from treadmap.evaluate import rasterise_polygon
from treadmap.floorplan import (
    FloorPlan,
    derive_ground_truth,
    ground_truth_paths,
    load_ground_truth,
    mask_to_polygon,
)

RES = 0.05


def two_rooms() -> tuple[np.ndarray, np.ndarray]:
    """Two 3 m x 3 m rooms side by side, a 1 m door in the wall between them.

    Map 80 x 140 px: outer wall 10 px, room A cols 10..69, wall cols 70..79, room B cols
    80..139-10. The door spans rows 30..49 (20 px = 1 m) of the wall; the GT closes it with a
    2 px line at cols 74..75.
    """
    free = np.zeros((80, 150), dtype=bool)
    free[10:70, 10:70] = True  # room A: 60 x 60 px = 9 m²
    free[10:70, 80:140] = True  # room B
    free[30:50, 70:80] = True  # the door opening through the wall
    gt = free.copy()
    gt[30:50, 74:76] = False
    return free, gt


def test_two_rooms_rooms_doorway_graph() -> None:
    free, gt_free = two_rooms()
    gt = derive_ground_truth(free, gt_free, resolution=RES, name="two")
    assert [r.label for r in gt.rooms] == [1, 2]
    areas = sorted(r.area_m2 for r in gt.rooms)
    # room A + left half of the door (4 px x 20 rows) / room B + right half (4 px)
    assert areas == pytest.approx([60 * 60 * RES**2 + 4 * 20 * RES**2] * 2)
    assert len(gt.doorways) == 1
    d = gt.doorways[0]
    assert d.rooms == (1, 2)
    assert d.width_m == pytest.approx(1.0)
    # centre: cols 74..75 -> x = 75 px * 0.05; rows 30..49 -> y = (80 - 40) * 0.05
    assert d.x == pytest.approx(75 * RES)
    assert d.y == pytest.approx(40 * RES)
    assert d.line.length == pytest.approx(1.0)
    assert gt.graph.number_of_edges() == 1 and gt.graph.has_edge(1, 2)


def test_room_polygon_is_exact_in_metric_frame() -> None:
    free, gt_free = two_rooms()
    gt = derive_ground_truth(free, gt_free, resolution=RES)
    for room in gt.rooms:
        assert room.polygon.area == pytest.approx(room.area_m2)
        back = rasterise_polygon(room.polygon, shape=free.shape, resolution=RES)
        assert np.array_equal(back, gt.labels == room.label)
    # Frame: origin at the bottom-left; room A's bottom edge is row 69 -> y = (80 - 70) * 0.05
    a = gt.rooms[int(gt.labels[40, 40]) - 1]
    minx, miny, _, maxy = a.polygon.bounds
    assert (minx, miny, maxy) == pytest.approx((10 * RES, 10 * RES, 70 * RES))


def test_mask_to_polygon_with_hole_and_window() -> None:
    m = np.zeros((10, 12), dtype=bool)
    m[2:8, 3:10] = True
    m[4:6, 5:7] = False  # a hole
    poly = mask_to_polygon(m[1:9, 2:11], resolution=1.0, height=10, row0=1, col0=2)
    assert poly.area == pytest.approx(m.sum())
    assert len(poly.interiors) == 1
    assert np.array_equal(rasterise_polygon(poly, shape=m.shape, resolution=1.0), m)


def test_thickened_wall_is_not_a_doorway() -> None:
    free, gt_free = two_rooms()
    # The GT drawing thickens the top wall of room A and of the door opening by 3 px: it
    # touches room B only at its end, it closes no opening.
    gt_free[10:13, 10:80] = False
    gt = derive_ground_truth(free, gt_free, resolution=RES)
    assert len(gt.doorways) == 1
    assert gt.doorways[0].width_m == pytest.approx(1.0)


def test_specks_are_not_rooms_and_slits_not_doors() -> None:
    free, gt_free = two_rooms()
    free[72:76, 20:24] = True  # a 16 px speck (0.04 m²) in the bottom wall
    gt_free[72:76, 20:24] = True
    gt = derive_ground_truth(free, gt_free, resolution=RES)
    assert len(gt.rooms) == 2
    assert gt.labels[73, 21] == 0


def test_slit_beside_an_obstacle_is_not_a_doorway() -> None:
    free, gt_free = two_rooms()
    free[20:30, 70:80] = True  # widen the opening upwards to rows 20..49
    free[24:30, 70:80] = False  # ... with an obstacle leaving a 4 px (0.2 m) slit above it
    gt_free = free.copy()
    gt_free[20:50, 74:76] = False
    gt = derive_ground_truth(free, gt_free, resolution=RES)
    assert len(gt.rooms) == 2
    assert [round(d.width_m, 3) for d in gt.doorways] == [1.0]


def test_junction_of_lines_is_split_per_room_pair() -> None:
    # Room A on the left, a long corridor on the right split by a GT line in two; the line
    # between A and the corridor is met by the corridor's split line: a T junction.
    free = np.zeros((100, 100), dtype=bool)
    free[10:90, 10:40] = True  # room A
    free[10:90, 50:90] = True  # corridor
    free[30:70, 40:50] = True  # wide opening A <-> corridor (40 px = 2 m)
    gt = free.copy()
    gt[30:70, 44:46] = False  # line across the opening
    gt[49:51, 46:90] = False  # line splitting the corridor, meeting the first one
    g = derive_ground_truth(free, gt, resolution=RES)
    assert len(g.rooms) == 3
    pairs = sorted(d.rooms for d in g.doorways)
    a = int(g.labels[50, 20])
    top, bottom = int(g.labels[20, 70]), int(g.labels[80, 70])
    expect = sorted([tuple(sorted((a, top))), tuple(sorted((a, bottom))),
                     tuple(sorted((top, bottom)))])
    assert pairs == expect
    widths = {d.rooms: d.width_m for d in g.doorways}
    assert widths[tuple(sorted((a, top)))] == pytest.approx(1.0, abs=0.15)
    assert widths[tuple(sorted((top, bottom)))] == pytest.approx(2.2, abs=0.2)


def test_shape_mismatch_is_a_clear_error() -> None:
    free, gt = two_rooms()
    with pytest.raises(InputError, match="GT image"):
        derive_ground_truth(free, gt[:-1], resolution=RES)
    with pytest.raises(InputError, match="_gt_segmentation"):
        ground_truth_paths("lab_ipa.png")


def test_floorplan_frame_round_trip() -> None:
    plan = FloorPlan(free=np.zeros((80, 150), dtype=bool), resolution=RES)
    x, y = plan.to_metres([0, 79], [0, 149])
    assert x.tolist() == pytest.approx([0.025, 7.475])
    assert y.tolist() == pytest.approx([3.975, 0.025])
    r, c = plan.to_pixel(x, y)
    assert r.tolist() == [0, 79] and c.tolist() == [0, 149]


def test_lab_ipa_ground_truth() -> None:
    gt = load_ground_truth(shared_path("floorplans", "ipa", "lab_ipa_gt_segmentation.png"))
    assert gt.name == "lab_ipa"
    assert len(gt.rooms) == 10  # PROVENANCE.md: 10 GT regions >= 1 m²
    assert nx.is_connected(gt.graph)
    assert len(gt.doorways) == 12
    widths = np.array([d.width_m for d in gt.doorways])
    assert np.all((widths >= 0.3) & (widths <= 2.5))
    total = sum(r.area_m2 for r in gt.rooms)
    assert total == pytest.approx((gt.labels > 0).sum() * RES**2)


@pytest.mark.parametrize(
    ("name", "rooms"),
    [("Freiburg101_scan", 10), ("Freiburg52_scan", 10), ("lab_a_scan", 46), ("lab_b_scan", 24),
     ("lab_d_scan", 15), ("lab_intel", 26), ("office_a", 27), ("office_b", 30),
     ("office_c", 34), ("office_e", 32), ("office_f", 27), ("office_g", 36), ("office_i", 27)],
)
def test_dev_plans_match_provenance_counts(name: str, rooms: int) -> None:
    gt = load_ground_truth(shared_path("floorplans", "ipa", f"{name}_gt_segmentation.png"))
    assert len(gt.rooms) == rooms
    # every room of at least 4 m² but one (lab_intel's closed room) has a doorway
    isolated = [n for n in nx.isolates(gt.graph) if gt.graph.nodes[n]["area_m2"] >= 4]
    assert len(isolated) <= (1 if name == "lab_intel" else 0)
    assert all(0.3 <= d.width_m <= 4.0 for d in gt.doorways)
