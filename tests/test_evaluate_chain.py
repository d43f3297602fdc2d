"""``tools/evalchain.py`` (``make eval``): plan discovery, peer cells, caching, robustness."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

from conftest import ROOT, shared_path


def load_tool(name: str) -> ModuleType:
    """``tools/NAME.py`` as module *name* (registered, so that tools importing it find it)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def load_chain() -> ModuleType:
    return load_tool("evalchain")


DEV = ["Freiburg101_scan", "Freiburg52_scan", "lab_a_scan", "lab_b_scan", "lab_d_scan",
       "lab_intel", "lab_ipa", "office_a", "office_b", "office_c", "office_e", "office_f",
       "office_g", "office_i"]


def test_dev_plans_are_the_fourteen_furnished_gt_plans() -> None:
    shared_path("floorplans", "ipa")
    assert load_chain().dev_plans() == DEV


def test_peer_cells_scores_and_cache(tmp_path: Path) -> None:
    shared_path("floorplans", "peer-segmentations")
    ec = load_chain()
    cfg = ec.Config(cache=tmp_path, run_ours=False, run_map=False)
    stages: list[tuple[str, str]] = []
    res = ec.run_plan("lab_ipa", cfg, lambda p, s: stages.append((p, s)))
    assert set(res) == {"Voronoi", "DuDe", "MAORIS"}
    for cell in res.values():
        assert cell["error"] is None
        assert 0.8 < cell["metrics"]["recall"] <= 1.0
    assert any(s.startswith("scoring") for _, s in stages)
    # Second run: every score comes from the cache.
    stages.clear()
    again = ec.run_plan("lab_ipa", cfg, lambda p, s: stages.append((p, s)))
    assert again == res
    assert not any(s.startswith("scoring") for _, s in stages)


def test_failing_stage_goes_into_the_cell(tmp_path: Path) -> None:
    shared_path("floorplans", "ipa")
    ec = load_chain()
    ec.TREADMAP[:] = [str(tmp_path / "no-such-treadmap")]  # the map stage cannot start
    cfg = ec.Config(cache=tmp_path, run_ours=False, run_map=True)
    res = ec.run_plan("lab_ipa", cfg, lambda p, s: None)
    assert res["ours·map"]["error"]
    assert res["Voronoi"]["error"] is None  # the other methods still ran
    table, means, md = ec.render({"lab_ipa": res}, cfg)
    assert "ours·map" in md and "| lab_ipa | Voronoi |" in md
    summary = ec.summarise({"lab_ipa": res})
    assert summary["ours·map"]["plans"] == 0 and summary["Voronoi"]["plans"] == 1


def test_unknown_plan_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    shared_path("floorplans", "ipa")
    assert load_chain().main(["--plans", "nowhere", "--no-ours", "--no-map"]) == 2
    assert "unknown plan" in capsys.readouterr().out


def test_topoloop_attributes_the_iou_lost() -> None:
    # tools/topoloop.py: the GT itself loses nothing; one region over the whole plan loses each
    # room's IoU to merging, and every room split in two halves loses it to splitting; a
    # doorway far from every GT door between the two halves of one room cuts that room in
    # two, one as far off between two rooms does not
    from dataclasses import replace

    import numpy as np
    from shapely.geometry import LineString, Polygon, box

    from treadmap.evaluate import truth_as_topology
    from treadmap.export import prediction_from_geojson, to_geojson
    from treadmap.model import Doorway

    shared_path("floorplans", "ipa")
    load_chain()  # topoloop imports it by name
    loop = load_tool("topoloop")
    truth = loop.ec._truth("Freiburg52_scan", 0.05)
    graded = np.ones(len(truth.rooms) + 1, dtype=bool)
    graded[0] = False
    gt = truth_as_topology(truth)

    def lost(topo: object) -> dict[str, float]:
        pred = prediction_from_geojson(to_geojson(topo), source="test")  # type: ignore[arg-type]
        cont = loop.contingency(truth, pred)
        return loop.losses(loop.graded_room_rows(truth, cont, graded))  # type: ignore[no-any-return]

    none = lost(gt)
    assert none["split"] == none["merged"] == none["both"] == 0.0
    w, h = truth.plan.extent_m
    whole = truth_as_topology(truth)
    whole.regions = [whole.regions[0]]
    whole.regions[0].polygon = box(0, 0, w, h)
    merged = lost(whole)
    assert merged["n_merged"] == len(truth.rooms) and merged["split"] == 0.0
    halves = truth_as_topology(truth)
    regions = []
    for r in halves.regions:
        x0, y0, x1, y1 = r.polygon.bounds
        for k, (a, b) in enumerate(((x0, (x0 + x1) / 2), ((x0 + x1) / 2, x1))):
            part = r.polygon.intersection(box(a, y0, b, y1))
            if isinstance(part, Polygon) and part.area > 0:
                regions.append(replace(r, id=f"{r.id}-{k}", polygon=part))
    halves.regions = regions
    half = lost(halves)
    assert half["n_split"] >= 0.8 * len(truth.rooms) and half["merged"] == 0.0
    gt_doors = np.array([(d.x, d.y) for d in truth.doorways])
    far = {}
    for r in regions:
        x0, y0, x1, y1 = r.polygon.bounds
        c = ((x0 + x1) / 2, (y0 + y1) / 2)
        if np.hypot(*(gt_doors - c).T).min() > 2.0:
            far[r.id] = (r, c)
    halves_of = {rid[:-2] for rid in far if rid.endswith("-0") and rid[:-2] + "-1" in far}
    assert len(halves_of) >= 2, "two rooms whose halves lie far from every door"
    room, other = sorted(halves_of)[:2]
    (xa, ya), (xb, _) = far[room + "-0"][1], far[room + "-1"][1]
    xo, yo = far[other + "-0"][1]
    mids = [((xa + xb) / 2, ya), (xo, yo)]
    assert min(np.hypot(*(gt_doors - m).T).min() for m in mids) > 1.5
    halves.doorways = [
        Doorway(id="in", line=LineString([(mids[0][0], ya - 0.4), (mids[0][0], ya + 0.4)]),
                width_m=0.8, clearance_m=0.4, connects=(room + "-0", room + "-1")),
        Doorway(id="between", line=LineString([(xo - 0.4, yo), (xo + 0.4, yo)]), width_m=0.8,
                clearance_m=0.4, connects=(room + "-0", other + "-0"))]
    pred = prediction_from_geojson(to_geojson(halves), source="test")
    counted = loop.far_in_room(pred, pred.doorways, loop.contingency(truth, pred),
                               {"in": "bridge", "between": "gap"})
    assert counted == {"bridge": 1}


def test_coarsen_thins_each_person_and_adds_the_error_asked_for() -> None:
    # tools/coarsen.py: every k-th sighting of each person (in time order), and isotropic
    # Gaussian error whose 95 % radius is the one asked for; seeded, so the same bytes
    import numpy as np
    import pyarrow as pa
    import pyarrow.compute as pc

    load_chain()
    coarsen = load_tool("coarsen").coarsen
    n = 20000
    rng = np.random.default_rng(5)
    person = np.where(np.arange(n) % 3 == 0, "a", "b")  # interleaved, unsorted
    t = rng.permutation(n).astype(np.float64)
    table = pa.table({"person": person, "t": t, "x": np.zeros(n), "y": np.ones(n)})
    thin = coarsen(table, error_r95=0.0, keep_every=2, seed=1)
    for p in ("a", "b"):
        mine = np.sort(t[person == p])
        got = thin.filter(pc.equal(thin["person"], p))["t"].to_numpy()
        assert np.array_equal(got, mine[::2])
    noisy = coarsen(table, error_r95=0.3, keep_every=1, seed=1)
    r = np.hypot(noisy["x"].to_numpy(), noisy["y"].to_numpy() - 1.0)
    assert abs(float(np.quantile(r, 0.95)) - 0.3) < 0.01
    assert noisy.equals(coarsen(table, error_r95=0.3, keep_every=1, seed=1))
    assert not noisy.equals(coarsen(table, error_r95=0.3, keep_every=1, seed=2))


def test_routine_and_sensor_overrides_are_typed_checked_and_key_their_own_weeks(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # --routine / --sensor: fields converted to their defaults' types, unknown ones refused
    # by name; a week simulated with them is cached under its own key, while the default
    # weeks keep the key they had before the options existed (their cache stays valid)
    import json

    from treadmap.simulate import Routine, SensorModel

    shared_path("floorplans", "ipa")
    ec = load_chain()
    assert ec.parse_overrides("model=sfm, speed_max=1.6", Routine) == {"model": "sfm",
                                                                       "speed_max": 1.6}
    assert ec.parse_overrides("", SensorModel) == {}
    with pytest.raises(ValueError, match="rate: not a field of SensorModel"):
        ec.parse_overrides("rate=4", SensorModel)
    with pytest.raises(ValueError, match="rate_hz=fast: not a float"):
        ec.parse_overrides("rate_hz=fast", SensorModel)
    with pytest.raises(ValueError, match="rate_hz: expected key=value"):
        ec.parse_overrides("rate_hz", SensorModel)
    plain = ec.Config(cache=tmp_path)
    furn = ec.IPA / "lab_ipa_furnitures.png"
    gt = ec.IPA / "lab_ipa_gt_segmentation.png"
    key = ec._sha(ec._file_sha(furn), ec._file_sha(gt), ec.code_hash("simulate"),
                  json.dumps([1, 20, 8.0, 5, 0.05]))
    assert ec.sightings_path("lab_ipa", plain).name == f"lab_ipa-s1-{key[:16]}.parquet"
    sfm = ec.Config(cache=tmp_path, routine={"model": "sfm"})
    fast = ec.Config(cache=tmp_path, sensor={"rate_hz": 4.0})
    names = {ec.sightings_path("lab_ipa", c).name for c in (plain, sfm, fast)}
    assert len(names) == 3 and all(n.startswith("lab_ipa-s1-") for n in names)
    assert ec.main(["--plans", "lab_ipa", "--no-map", "--routine", "walk=fast"]) == 2
    assert "walk: not a field of Routine" in capsys.readouterr().out
