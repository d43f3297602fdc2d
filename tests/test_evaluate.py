"""The scorer: self-score 1.0, hand-computed small cases, geodesic fill, peers' ranking."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from shapely.geometry import LineString, box
from typer.testing import CliRunner

from conftest import shared_path
from treadmap.cli import app
from treadmap.evaluate import (
    PredictedDoorway,
    Prediction,
    geodesic_fill,
    load_label_image,
    match_doorways,
    rasterise_polygon,
    score,
    truth_as_topology,
)
from treadmap.export import read_geojson, write_geojson
from treadmap.floorplan import GroundTruth, derive_ground_truth, load_ground_truth
from treadmap.model import Doorway, Region, Topology

RES = 0.05
H = 80


def three_rooms() -> GroundTruth:
    """Rooms A | B | C in a row (60 x 60 px each, 9 m²), 1 m doors A-B and B-C.

    Columns: A 10..69, wall 70..79, B 80..139, wall 140..149, C 150..209. Door rows 30..49.
    GT lines close the doors at cols 74..75 and 144..145.
    """
    free = np.zeros((H, 220), dtype=bool)
    for c0 in (10, 80, 150):
        free[10:70, c0 : c0 + 60] = True
    free[30:50, 70:80] = True
    free[30:50, 140:150] = True
    gt = free.copy()
    gt[30:50, 74:76] = False
    gt[30:50, 144:146] = False
    return derive_ground_truth(free, gt, resolution=RES, name="three")


def px_box(r0: int, r1: int, c0: int, c1: int):  # rows r0..r1-1, cols c0..c1-1
    return box(c0 * RES, (H - r1) * RES, c1 * RES, (H - r0) * RES)


def label_prediction(gt: GroundTruth) -> Prediction:
    return Prediction(labels=gt.labels.copy(), region_ids=[r.id for r in gt.rooms])


def metrics(s) -> dict:
    d = s.to_dict()
    return {k: d[k] for k in ("coverage", "precision", "recall", "precision_pooled",
                              "recall_pooled", "mean_iou")}


def assert_perfect(d: dict) -> None:
    for k in ("coverage", "precision", "recall", "precision_pooled", "recall_pooled", "mean_iou"):
        assert d[k] == 1.0, k
    for k in ("precision", "recall", "f1"):
        assert d["doorways"][k] == 1.0
        assert d["doorways_1m"][k] == 1.0
        assert d["adjacency"][k] == 1.0
    assert d["doorways"]["median_width_error_m"] == pytest.approx(0.0, abs=0.06)


def test_self_score_label_image_and_geojson(tmp_path: Path) -> None:
    gt = three_rooms()
    assert_perfect(score(gt, label_prediction(gt)).to_dict())
    path = write_geojson(truth_as_topology(gt), tmp_path / "gt.geojson")
    assert_perfect(score(gt, read_geojson(path)).to_dict())


def test_self_score_on_real_plan(tmp_path: Path) -> None:
    gt = load_ground_truth(shared_path("floorplans", "ipa", "lab_ipa_gt_segmentation.png"))
    assert_perfect(score(gt, label_prediction(gt)).to_dict())
    path = write_geojson(truth_as_topology(gt), tmp_path / "gt.geojson")
    d = score(gt, read_geojson(path)).to_dict()
    assert_perfect(d)
    assert d["doorways"]["median_width_error_m"] == 0.0
    # As a label image file with arbitrary colours and black walls.
    rng = np.random.default_rng(3)
    colours = rng.integers(1, 255, size=(len(gt.rooms) + 1, 3), dtype=np.uint8)
    colours[0] = 0
    img = tmp_path / "gt_colours.png"
    Image.fromarray(colours[gt.labels]).save(img)
    assert_perfect(score(gt, load_label_image(img, frame=gt.plan.free)).to_dict())


def test_two_rooms_merged_by_hand() -> None:
    gt = three_rooms()
    a, b, c = (int(gt.labels[40, x]) for x in (40, 110, 180))
    n_a, n_b, n_c = ((gt.labels == k).sum() for k in (a, b, c))
    # Prediction: A alone; B and C as one segment.
    lab = np.zeros_like(gt.labels)
    lab[gt.labels == a] = 1
    lab[(gt.labels == b) | (gt.labels == c)] = 2
    s = score(gt, Prediction(labels=lab, region_ids=["A", "BC"],
                             doorways=[PredictedDoorway(75 * RES, 40 * RES, 1.0, ("A", "BC"))]))
    d = s.to_dict()
    # recall: every GT room is wholly inside one segment
    assert d["recall"] == pytest.approx(1.0)
    # precision: segment A -> 1; segment BC -> max(n_b, n_c) / (n_b + n_c)
    p_bc = max(n_b, n_c) / (n_b + n_c)
    assert d["precision"] == pytest.approx((1.0 + p_bc) / 2)
    assert d["precision_pooled"] == pytest.approx((n_a + max(n_b, n_c)) / (n_a + n_b + n_c))
    # IoU: A 1; B n_b/(n_b+n_c); C n_c/(n_b+n_c)
    assert d["mean_iou"] == pytest.approx((1 + n_b / (n_b + n_c) + n_c / (n_b + n_c)) / 3)
    assert d["counts"] == {"gt_rooms": 3, "segments": 2, "gt_doorways": 2,
                           "predicted_doorways": 1}
    # doorways: the A-B one found, the B-C one missed
    assert (d["doorways"]["precision"], d["doorways"]["recall"]) == (1.0, 0.5)
    assert d["doorways"]["f1"] == pytest.approx(2 / 3)
    # adjacency: A-BC maps to A-B or A-C; BC's GT room of max overlap is B or C (equal areas:
    # the lower label), so the edge is A-B: precision 1, recall 1/2.
    assert d["adjacency"]["precision"] == 1.0
    assert d["adjacency"]["recall"] == 0.5


def test_one_region_for_everything_has_recall_one_but_low_precision() -> None:
    gt = three_rooms()
    lab = (gt.labels > 0).astype(np.int32)
    d = score(gt, Prediction(labels=lab, region_ids=["all"], doorways=[])).to_dict()
    assert d["recall"] == 1.0
    assert d["precision"] == pytest.approx(1 / 3, abs=0.01)
    assert d["doorways"]["f1"] == 0.0 and d["adjacency"]["f1"] == 0.0


def test_shifted_doorway_matches_within_tolerance(tmp_path: Path) -> None:
    gt = three_rooms()
    topo = truth_as_topology(gt)
    moved = []
    for door, shift in zip(topo.doorways, (0.3, 0.7), strict=True):
        (x0, y0), (x1, y1) = door.line.coords
        moved.append(Doorway(id=door.id, line=LineString([(x0 + shift, y0), (x1 + shift, y1)]),
                             width_m=door.width_m + 0.2, clearance_m=0.5,
                             connects=door.connects))
    topo.doorways = moved
    d = score(gt, read_geojson(write_geojson(topo, tmp_path / "p.geojson"))).to_dict()
    assert d["doorways"]["matched"] == 1 and d["doorways"]["f1"] == 0.5
    assert d["doorways_1m"]["matched"] == 2 and d["doorways_1m"]["f1"] == 1.0
    assert d["doorways"]["median_width_error_m"] == pytest.approx(0.2)
    assert d["adjacency"]["f1"] == 1.0  # doorway positions do not matter for adjacency


def test_missing_adjacency(tmp_path: Path) -> None:
    gt = three_rooms()
    topo = truth_as_topology(gt)
    topo.doorways = topo.doorways[:1]
    d = score(gt, read_geojson(write_geojson(topo, tmp_path / "p.geojson"))).to_dict()
    assert d["adjacency"] == {"precision": 1.0, "recall": 0.5, "f1": pytest.approx(2 / 3),
                              "n_truth": 2, "n_predicted": 1, "matched": 1}
    assert d["recall"] == 1.0 and d["precision"] == 1.0


def test_geodesic_fill_goes_around_walls() -> None:
    # A U-shaped corridor: the seed on the left arm reaches the right arm's far end only
    # through the bottom, the seed on the right arm is geodesically nearer there.
    passable = np.zeros((20, 20), dtype=bool)
    passable[0:20, 0:4] = True
    passable[16:20, 0:20] = True
    passable[0:20, 16:20] = True
    seeds = np.zeros((20, 20), dtype=np.int32)
    seeds[0, 0] = 1
    seeds[10, 17] = 2
    out = geodesic_fill(seeds, passable)
    assert out[0, 3] == 1 and out[0, 19] == 2
    assert out[19, 0] == 1 and out[19, 19] == 2
    assert (out[~passable] == 0).all() and (out[passable] > 0).all()
    # Deterministic, and a component without seeds stays unlabelled.
    passable[5, 8] = True
    out2 = geodesic_fill(seeds, passable)
    assert out2[5, 8] == 0 and np.array_equal(out2, geodesic_fill(seeds, passable))


def test_fill_grades_the_partition_not_the_coverage() -> None:
    gt = three_rooms()
    # Only a 1 m² blob in each room: coverage low, partition still perfect.
    lab = np.zeros_like(gt.labels)
    for k, c in enumerate((35, 105, 175), start=1):  # 10 x 10 px at each room's centre
        lab[35:45, c : c + 10] = k
    d = score(gt, Prediction(labels=lab, region_ids=["a", "b", "c"])).to_dict()
    assert d["coverage"] == pytest.approx(300 / (gt.labels > 0).sum(), abs=1e-6)
    assert d["recall"] == 1.0 and d["precision"] == 1.0 and d["mean_iou"] == 1.0
    # label images get their doorways from segment boundaries after the fill
    assert d["doorways"]["f1"] == 1.0 and d["adjacency"]["f1"] == 1.0


def test_sightings_variant_grades_entered_rooms_only(tmp_path: Path) -> None:
    gt = three_rooms()
    a, b = int(gt.labels[40, 40]), int(gt.labels[40, 110])
    # Prediction: A and B correct, C missing entirely (nobody went there).
    lab = np.where(np.isin(gt.labels, [a, b]), gt.labels, 0).astype(np.int32)
    topo = Topology(
        regions=[Region(id=f"r{k}", polygon=gt.rooms[k - 1].polygon, area_m2=1.0)
                 for k in (a, b)],
        doorways=[Doorway(id="d1", line=gt.doorways[0].line, width_m=1.0, clearance_m=0.5,
                          connects=("r" + str(a), "r" + str(b)))],
    )
    pred = read_geojson(write_geojson(topo, tmp_path / "p.geojson"))
    # 60 sightings in A, 60 in B, 10 in C (below 50: not entered)
    rng = np.random.default_rng(0)
    pts = []
    for (c0, n) in ((15, 60), (85, 60), (155, 10)):
        pts.append(np.column_stack([rng.uniform(c0, c0 + 50, n) * RES,
                                    rng.uniform(15, 65, n) * RES]))
    s = score(gt, pred, sightings=np.concatenate(pts))
    d = s.to_dict()
    e = d["entered"]
    assert e["counts"]["gt_rooms"] == 2 and e["sightings"] == 130
    assert e["recall"] == 1.0 and e["precision"] == 1.0 and e["mean_iou"] == 1.0
    assert e["doorways"]["f1"] == 1.0 and e["adjacency"]["f1"] == 1.0
    # all-rooms: C is filled by the flood from B (through the B-C door) -> B's segment
    # spills into C.
    assert d["recall"] == 1.0
    assert d["precision"] < 1.0 and d["doorways"]["recall"] == 0.5
    assert d["adjacency"]["recall"] == 0.5
    assert d["coverage"] == pytest.approx(2 / 3, abs=0.01)
    assert lab.sum() > 0


def test_match_doorways_is_one_to_one() -> None:
    # Greedy nearest matching would pair t0-p0 (0.45 m) and leave t1 alone; the optimal
    # assignment pairs t0-p1 (0.48 m) and t1-p0 (0.45 m).
    t = np.array([[0.0, 0.0], [0.9, 0.0]])
    p = np.array([[0.45, 0.0], [-0.48, 0.0], [5.0, 5.0]])
    s = match_doorways(t, np.array([1.0, 1.0]), p, np.array([1.1, 0.8, 1.0]), tolerance_m=0.5)
    assert s.matched == 2 and s.precision == pytest.approx(2 / 3) and s.recall == 1.0
    assert s.median_width_error_m == pytest.approx(0.15)
    empty = match_doorways(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0),
                           tolerance_m=0.5)
    assert empty.f1 == 1.0 and empty.median_width_error_m is None


def test_rasterise_polygon_pixel_centres() -> None:
    m = rasterise_polygon(px_box(2, 5, 3, 7), shape=(H, 20), resolution=RES)
    assert m.sum() == 12 and m[2:5, 3:7].all()
    # a polygon half outside the raster is clipped
    assert rasterise_polygon(box(-1, -1, 0.1, 0.1), shape=(H, 20), resolution=RES).sum() == 4


def test_label_image_crop_and_rescale_alignment(tmp_path: Path) -> None:
    gt = three_rooms()
    rgb = np.zeros((*gt.labels.shape, 3), dtype=np.uint8)
    for k in range(1, 4):
        rgb[gt.labels == k] = (40 * k, 200, 255 - 30 * k)
    # A crop (cols 76..219, without room A): placed back, only the window graded.
    crop = tmp_path / "crop.png"
    Image.fromarray(rgb[:, 76:]).save(crop)
    p = load_label_image(crop, frame=gt.plan.free)
    assert p.domain is not None and p.domain[:, 76:].all() and not p.domain[:, :76].any()
    assert "col 76" in p.notes[0]
    d = score(gt, p).to_dict()
    assert d["recall"] == pytest.approx(1.0) and d["counts"]["gt_rooms"] == 2
    # A 2x downscaled copy: rescaled back.
    small = tmp_path / "small.png"
    Image.fromarray(rgb).resize((110, 40), Image.Resampling.NEAREST).save(small)
    p2 = load_label_image(small, frame=gt.plan.free)
    assert p2.domain is None and "rescaled" in p2.notes[0]
    d2 = score(gt, p2).to_dict()
    assert d2["recall"] > 0.95 and d2["precision"] > 0.95


def test_cli_evaluate_writes_contract_json(tmp_path: Path) -> None:
    base = shared_path("floorplans", "ipa")
    peer = shared_path("floorplans", "peer-segmentations", "Voronoi", "lab_ipa.png")
    out = tmp_path / "s.json"
    sight = tmp_path / "s.csv"
    gt = load_ground_truth(base / "lab_ipa_gt_segmentation.png")
    rows = ["person,t,x,y"]
    for i, room in enumerate(gt.rooms[:3]):
        pt = room.polygon.representative_point()
        rows += [f"p{i},{1700000000 + j},{pt.x},{pt.y}" for j in range(60)]
    sight.write_text("\n".join(rows) + "\n")
    res = CliRunner().invoke(app, [
        "evaluate", "--truth", str(base / "lab_ipa_gt_segmentation.png"),
        "--map", str(base / "lab_ipa.png"), "--predicted", str(peer), "--json", str(out),
        "--sightings", str(sight),
    ])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    for key in ("coverage", "precision", "recall", "precision_pooled", "recall_pooled",
                "mean_iou"):
        assert isinstance(doc[key], float)
    assert set(doc["doorways"]) >= {"precision", "recall", "f1", "median_width_error_m"}
    assert set(doc["adjacency"]) >= {"precision", "recall", "f1"}
    assert doc["entered"]["counts"]["gt_rooms"] == 3
    assert "entered rooms" in res.output and "all rooms" in res.output


# Means quoted in issue 4 (recall, precision) for the peers on the dev plans; MAORIS's quote
# covers the 12 plans it was run on at full size.
PEERS = {
    "Voronoi": ("Voronoi/{}.png", 0.951, 0.969),
    "DuDe": ("DuDe_results-Incremental/{}.png", 0.961, 0.940),
    "MAORIS": ("maoris-t03m01R40D50/{}.png", 0.985, 0.965),
}
DEV12 = ["Freiburg101_scan", "Freiburg52_scan", "lab_a_scan", "lab_b_scan", "lab_d_scan",
         "lab_intel", "lab_ipa", "office_a", "office_b", "office_c", "office_e", "office_f"]


@pytest.mark.slow
def test_peers_reproduce_published_means_and_ranking() -> None:
    base = shared_path("floorplans", "ipa")
    peers = shared_path("floorplans", "peer-segmentations")
    means = {}
    truths = {plan: load_ground_truth(base / f"{plan}_gt_segmentation.png") for plan in DEV12}
    for name, (pattern, _, _) in PEERS.items():
        vals = []
        for plan in DEV12:
            gt = truths[plan]
            pred = load_label_image(peers / pattern.format(plan), frame=gt.plan.free)
            d = score(gt, pred).to_dict()
            vals.append((d["recall"], d["precision"], d["mean_iou"]))
        means[name] = np.mean(vals, axis=0)
    assert means["MAORIS"][0] >= means["Voronoi"][0] and means["MAORIS"][0] >= means["DuDe"][0]
    assert means["MAORIS"][2] >= means["Voronoi"][2] >= means["DuDe"][2]
    assert means["MAORIS"][:2] == pytest.approx([0.985, 0.965], abs=0.005)
    # Voronoi and DuDe quotes are over all 14 dev plans; the 12 here are within 0.01.
    assert means["Voronoi"][:2] == pytest.approx([0.951, 0.969], abs=0.01)
    assert means["DuDe"][:2] == pytest.approx([0.961, 0.940], abs=0.012)


def test_read_sightings_xy_formats_and_errors(tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from treadmap.errors import InputError
    from treadmap.evaluate import read_sightings_xy

    csv = tmp_path / "s.csv"
    csv.write_text("person,t,x,y\na,1,1.5,2.0\na,2,,3.0\nb,3,4.0,5.0\n")
    t = read_sightings_xy(csv)
    assert t.column("x").to_pylist() == [1.5, 4.0]  # the row without x is dropped
    pq.write_table(pa.table({"person": ["a"], "x": [1.0], "y": [2.0]}), tmp_path / "s.parquet")
    assert read_sightings_xy(tmp_path / "s.parquet").num_rows == 1
    (tmp_path / "s.jsonl").write_text('{"person": "a", "x": 1, "y": 2}\n')
    assert read_sightings_xy(tmp_path / "s.jsonl").column("y").to_pylist() == [2.0]
    (tmp_path / "bad.csv").write_text("person,t,x\na,1,1\n")
    with pytest.raises(InputError, match="bad.csv: sightings file lacks column"):
        read_sightings_xy(tmp_path / "bad.csv")
    with pytest.raises(InputError, match="no such sightings file"):
        read_sightings_xy(tmp_path / "none.csv")
