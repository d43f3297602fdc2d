"""The GeoJSON export contract: schema, determinism, round trip into the scorer, CLI."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import jsonschema
import pytest
from shapely.geometry import LineString, MultiPolygon, Polygon, box
from typer.testing import CliRunner

from treadmap.cli import app
from treadmap.errors import InputError
from treadmap.export import (
    dumps,
    prediction_from_geojson,
    read_geojson,
    to_geojson,
    validate_geojson,
    write_geojson,
)
from treadmap.model import Doorway, Region, SpaceObject, Topology
from treadmap.resources import schema


def sample_topology() -> Topology:
    # Deliberately unsorted, clockwise exterior, float noise.
    cw = Polygon([(0, 0), (0, 3.00000001), (3, 3), (3, 0)])
    holed = Polygon([(4, 0), (8, 0), (8, 3), (4, 3)], holes=[[(5, 1), (6, 1), (6, 2), (5, 2)]])
    return Topology(
        regions=[
            Region(id="r2", polygon=holed, area_m2=11.0, kind="corridor", label="hall"),
            Region(id="r1", polygon=cw, area_m2=9.0000001, kind="room"),
            Region(id="r3", polygon=MultiPolygon([box(10, 0, 11, 1), box(9, 2, 10, 3)]),
                   area_m2=2.0),
        ],
        doorways=[
            Doorway(id="d1", line=LineString([(3.0, 1.0), (3.0, 2.0)]), width_m=1.0,
                    clearance_m=0.5, connects=("r1", "r2"), confidence=0.9, flow=12.0,
                    found_by="bridge"),
        ],
        objects=[
            SpaceObject(id="o1", polygon=box(5, 1, 6, 2), kind="table", size_m=(1.0, 1.0),
                        orientation_deg=0.0, region="r2", mean_height_m=0.85),
        ],
        meta={"epoch": "2026-01-05_2026-01-31", "cell": 0.3, "bad": float("nan")},
    )


def test_schema_is_valid_draft_2020_12() -> None:
    sch = json.loads(schema("export", ".schema.json"))
    assert sch["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(sch)


def test_export_validates_and_is_well_formed() -> None:
    doc = to_geojson(sample_topology(), crs_note="test frame")
    jsonschema.Draft202012Validator(json.loads(schema("export", ".schema.json"))).validate(doc)
    assert doc["type"] == "FeatureCollection"
    assert doc["metadata"]["crs_note"] == "test frame"
    assert doc["metadata"]["epoch"] == "2026-01-05_2026-01-31"
    assert "bad" not in doc["metadata"]  # NaN meta is dropped, never written
    types = [(f["properties"]["feature_type"], f["id"]) for f in doc["features"]]
    assert types == [("region", "r1"), ("region", "r2"), ("region", "r3"),
                     ("doorway", "d1"), ("object", "o1")]
    r1 = doc["features"][0]
    ring = r1["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1]
    assert Polygon(ring).exterior.is_ccw  # RFC 7946: exterior counter-clockwise
    assert [3.0, 3.0] in ring  # 3.00000001 rounded
    assert r1["properties"]["area_m2"] == 9.0
    assert r1["properties"]["label"] is None and r1["properties"]["kind"] == "room"
    hall = doc["features"][1]
    assert len(hall["geometry"]["coordinates"]) == 2
    assert not Polygon(hall["geometry"]["coordinates"][1]).exterior.is_ccw  # hole clockwise
    assert doc["features"][2]["geometry"]["type"] == "MultiPolygon"
    door = doc["features"][3]
    assert door["geometry"]["type"] == "LineString"
    assert door["properties"]["connects"] == ["r1", "r2"]
    assert door["properties"]["width_m"] == 1.0 and door["properties"]["confidence"] == 0.9
    obj = doc["features"][4]
    assert obj["properties"]["size_m"] == [1.0, 1.0] and obj["properties"]["kind"] == "table"


def test_export_is_byte_identical(tmp_path: Path) -> None:
    a = write_geojson(sample_topology(), tmp_path / "a.geojson")
    topo = sample_topology()
    topo.regions.reverse()
    b = write_geojson(topo, tmp_path / "b.geojson")
    assert a.read_bytes() == b.read_bytes()
    assert a.read_text().endswith("\n")
    assert dumps(to_geojson(sample_topology())) == a.read_text()


@pytest.mark.parametrize(
    ("mutate", "where"),
    [
        (lambda d: d["features"][3]["properties"].pop("width_m"), "features/3"),
        (lambda d: d["features"][0]["properties"].update(kind="hall"), "features/0"),
        (lambda d: d["features"][3]["properties"].update(connects=["r1"]), "features/3"),
        (lambda d: d["features"][0]["geometry"].update(type="LineString"), "features/0"),
        (lambda d: d.update(type="Feature"), "type"),
        (lambda d: d["features"][3]["properties"].update(found_by="guess"), "features/3"),
    ],
)
def test_invalid_documents_are_rejected_with_their_path(mutate, where: str) -> None:
    doc = copy.deepcopy(to_geojson(sample_topology()))
    mutate(doc)
    with pytest.raises(InputError, match=where):
        validate_geojson(doc, source="x.geojson")


def test_duplicate_ids_are_rejected() -> None:
    doc = to_geojson(sample_topology())
    doc["features"][1]["properties"]["id"] = "r1"
    with pytest.raises(InputError, match="duplicate id 'r1'"):
        validate_geojson(doc)


def test_read_geojson_round_trip(tmp_path: Path) -> None:
    path = write_geojson(sample_topology(), tmp_path / "t.geojson")
    pred = read_geojson(path)
    assert [rid for rid, _ in pred.regions] == ["r1", "r2", "r3"]
    assert pred.regions[1][1].area == pytest.approx(11.0)
    assert pred.doorways is not None and len(pred.doorways) == 1
    d = pred.doorways[0]
    assert (d.x, d.y, d.width_m, d.connects) == (3.0, 1.5, 1.0, ("r1", "r2"))
    assert prediction_from_geojson(json.loads(path.read_text())).regions[0][0] == "r1"


def test_read_geojson_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such GeoJSON"):
        read_geojson(tmp_path / "missing.geojson")
    bad = tmp_path / "bad.geojson"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="bad.geojson"):
        read_geojson(bad)


def test_cli_export_without_epoch_is_a_clear_error(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["--state", str(tmp_path / "state"), "export",
                                   "--out", str(tmp_path / "x.geojson")])
    assert res.exit_code != 0
    assert not (tmp_path / "x.geojson").exists()
    res = CliRunner().invoke(app, ["--state", str(tmp_path / "state"), "export", "--format",
                                   "shp", "--out", str(tmp_path / "x.shp")])
    assert res.exit_code != 0


def test_a_doorway_says_what_found_it_and_keeps_it_through_the_state() -> None:
    # found_by names the evidence that proposed the doorway (treadmap.topology.critical.SOURCES):
    # exported when known, omitted when not (older topologies), kept by the epoch state
    from dataclasses import replace

    from treadmap.state import topology_from_dict, topology_to_dict
    from treadmap.topology.critical import SOURCES

    topo = sample_topology()
    props = to_geojson(topo)["features"][3]["properties"]
    assert props["found_by"] == "bridge" and "bridge" in SOURCES
    # the schema's list is the package's
    sch = json.loads(schema("export", ".schema.json"))
    assert tuple(sch["$defs"]["doorway"]["properties"]["properties"]["properties"]["found_by"]
                 ["enum"]) == SOURCES
    assert topology_from_dict(topology_to_dict(topo)).doorways[0].found_by == "bridge"
    topo.doorways[0] = replace(topo.doorways[0], found_by="")
    assert "found_by" not in to_geojson(topo)["features"][3]["properties"]
    stored = topology_to_dict(topo)
    assert "found_by" not in stored["doorways"][0]
    assert topology_from_dict(stored).doorways[0].found_by == ""
