"""Topology stage: CLI segment-map, figures, skeleton determinism, map mode on a real plan."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image
from typer.testing import CliRunner

from treadmap.cli import app
from treadmap.floorplan import load_ground_truth, load_plan
from treadmap.topology import analyse_plan, segment_plan
from treadmap.topology.figures import FIGURES, render_topology
from treadmap.topology.skeleton import skeleton_of
from treadmap.topology.space import Space


def _write_two_rooms(path: Path) -> None:
    img = np.zeros((90, 175), dtype=np.uint8)
    img[5:85, 5:85] = 255
    img[5:85, 88:168] = 255
    img[36:54, 85:88] = 255
    Image.fromarray(img).save(path)


def test_segment_map_cli_writes_the_export(tmp_path: Path) -> None:
    png = tmp_path / "two.png"
    _write_two_rooms(png)
    out = tmp_path / "two.geojson"
    figs = tmp_path / "figs"
    res = CliRunner().invoke(app, ["segment-map", str(png), "--resolution", "0.05",
                                   "--out", str(out), "--figures", str(figs)])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    kinds = [f["properties"]["feature_type"] for f in doc["features"]]
    assert kinds.count("region") == 2 and kinds.count("doorway") == 1
    door = next(f for f in doc["features"] if f["properties"]["feature_type"] == "doorway")
    ids = {f["properties"]["id"] for f in doc["features"]
           if f["properties"]["feature_type"] == "region"}
    assert set(door["properties"]["connects"]) == ids
    for name in FIGURES:
        assert (figs / f"two_{name}").stat().st_size > 1000


def test_segment_map_cli_rejects_a_missing_file(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["segment-map", str(tmp_path / "nope.png"),
                                   "--out", str(tmp_path / "x.geojson")])
    assert res.exit_code != 0


def test_skeleton_is_deterministic() -> None:
    rng = np.random.default_rng(7)
    free = rng.random((120, 160)) > 0.08
    sp = Space(free=free, res=0.1)
    a, b = skeleton_of(sp), skeleton_of(sp)
    assert a.mask.tobytes() == b.mask.tobytes()
    assert a.clearance.tobytes() == b.clearance.tobytes()


def test_render_topology_writes_four_figures(tmp_path: Path) -> None:
    free = np.zeros((60, 120), dtype=bool)
    free[5:55, 5:55] = True
    free[5:55, 58:115] = True
    free[25:37, 55:58] = True
    from treadmap.floorplan import FloorPlan

    res = analyse_plan(FloorPlan(free=free, resolution=0.05, name="t"))
    paths = render_topology(res, tmp_path)
    assert [p.name for p in paths] == list(FIGURES)


def test_map_mode_on_a_real_plan_scores_well() -> None:
    from conftest import shared_path
    from treadmap.evaluate import score
    from treadmap.export import prediction_from_geojson, to_geojson

    base = shared_path("floorplans", "ipa")
    topo = segment_plan(load_plan(base / "office_f.png"))
    truth = load_ground_truth(base / "office_f_gt_segmentation.png",
                              map_path=base / "office_f.png")
    s = score(truth, prediction_from_geojson(to_geojson(topo))).all
    assert s.precision > 0.95 and s.recall > 0.95 and s.mean_iou > 0.9
