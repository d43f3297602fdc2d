"""Movement mode on real pedestrian tracks with exactly known walls (../shared/data/trajectories).

The Wuppertal 2018 bottleneck experiment (PedPy demo data, MIT; Adrian et al., J. R. Soc.
Interface 2020): 75 people leave a 5.6 m waiting area through a 0.5 m gap between two barriers,
``x`` in [-0.25, 0.25], ``y`` in [-1.1, 0] (the gap's jambs are chamfered above ``y = -0.15``),
filmed at 25 fps. The archive → votes → topology chain, run by the CLI as on any site, must find
that gap as the doorway between the waiting area and the space beyond, however few metres of the
far side the cameras saw.
"""

from __future__ import annotations

import json
from pathlib import Path

from shapely.geometry import shape
from typer.testing import CliRunner

from conftest import shared_path
from treadmap.cli import app

PEOPLE = 75
GAP_X = (-0.25, 0.25)
GAP_Y = (-1.1, 0.0)
GAP_WIDTH_M = 0.5
CELL_M = 0.3


def test_juelich_bottleneck_is_one_doorway_in_the_gap(tmp_path: Path) -> None:
    src = shared_path("trajectories", "juelich", "bottleneck", "040_c_56_h-.txt")
    state = str(tmp_path / "state")
    out = tmp_path / "topology.geojson"
    runner = CliRunner()
    for args in (["ingest", "--format", "juelich", str(src)], ["refresh", "--no-publish"],
                 ["export", "--out", str(out)]):
        res = runner.invoke(app, ["--state", state, *args])
        assert res.exit_code == 0, (args, res.output)
    doc = json.loads(out.read_text())
    doors = [f for f in doc["features"] if f["properties"].get("feature_type") == "doorway"]
    assert len(doors) == 1, [d["properties"] for d in doors]
    door = shape(doors[0]["geometry"])
    mid = door.interpolate(0.5, normalized=True)
    assert GAP_X[0] <= mid.x <= GAP_X[1] and GAP_Y[0] <= mid.y <= GAP_Y[1], mid.wkt
    props = doors[0]["properties"]
    # the raster is the cell grid at half a cell: the width is exact to a cell
    assert abs(props["width_m"] - GAP_WIDTH_M) <= CELL_M, props
    # nearly everybody walked through it
    assert props["flow"] >= 0.8 * PEOPLE, props
    # it joins the waiting area (above the barriers) to the far side (below the gap)
    regions = {f["properties"]["id"]: shape(f["geometry"]) for f in doc["features"]
               if f["properties"].get("feature_type") == "region"}
    sides = sorted(regions[r].centroid.y for r in props["connects"])
    assert sides[0] < GAP_Y[0] + 0.5 and sides[1] > GAP_Y[1] + 1.0, sides
