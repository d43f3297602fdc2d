"""Tests of the real-data loaders (datasets.load) on the data sets in ../shared/data."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from conftest import shared_path
from treadmap.cli import app
from treadmap.datasets import SCHEMA, edinburgh_epoch, load
from treadmap.errors import InputError


def _speeds(table: pa.Table, *, max_dt: float = 2.0) -> np.ndarray:
    """Speeds between consecutive sightings of the same track (m/s)."""
    p = np.asarray(table.column("person").to_pylist(), dtype=object)
    t = table.column("t").cast(pa.int64()).to_numpy() / 1e6
    x = table.column("x").to_numpy()
    y = table.column("y").to_numpy()
    same = p[1:] == p[:-1]
    d = np.diff(t)
    ok = same & (d > 0) & (d <= max_dt)
    return np.hypot(np.diff(x), np.diff(y))[ok] / d[ok]


def _check_contract(table: pa.Table) -> None:
    assert table.schema.equals(SCHEMA)
    persons = np.asarray(table.column("person").to_pylist(), dtype=object)
    t = table.column("t").cast(pa.int64()).to_numpy()
    key_sorted = (persons[1:] > persons[:-1]) | ((persons[1:] == persons[:-1]) & (t[1:] >= t[:-1]))
    assert key_sorted.all()


def _track_speed(table: pa.Table, *, max_dt: float) -> np.ndarray:
    """Median speed per track (robust to frame jitter and to people queueing)."""
    df = table.to_pandas()
    df["tt"] = df.t.astype("int64") / 1e6
    out = []
    for _, g in df.groupby("person"):
        if len(g) < 3:
            continue
        d = np.diff(g.tt.to_numpy())
        s = np.hypot(np.diff(g.x.to_numpy()), np.diff(g.y.to_numpy()))
        ok = (d > 0) & (d <= max_dt)
        if ok.sum() >= 2:
            out.append(np.median(s[ok] / d[ok]))
    return np.asarray(out)


def test_juelich_metres_and_centimetres() -> None:
    root = shared_path("trajectories", "juelich")
    table = load("juelich", root)
    _check_contract(table)
    names = set(table.column("person").to_pylist())
    assert "juelich:040_c_56_h-:1" in names and "juelich:uo-100-180-180:1" in names
    x = table.column("x").to_numpy()
    y = table.column("y").to_numpy()
    z = table.column("z").to_numpy()
    # experiments fit in halls ~ 10 m across; heads 1.4-2.0 m (cm files converted too)
    assert np.abs(x).max() < 10 and np.abs(y).max() < 10
    assert np.nanmin(z) > 1.3 and np.nanmax(z) < 2.1
    # the HERMES file (cm, 16 fps, no header): 1262 frames ≈ 79 s
    uo = load("juelich", root / "uni-directional" / "uo-180-180-180.txt")
    secs = (
        uo.column("t").cast(pa.int64()).to_numpy()
        - uo.column("t").cast(pa.int64()).to_numpy().min()
    ) / 1e6
    assert 80 < secs.max() < 100  # PROVENANCE: 90 s
    uni = load("juelich", root / "uni-directional" / "traj_UNI_CORR_500_01.txt")
    assert 4.0 < np.ptp(uni.column("y").to_numpy()) < 5.5  # 5 m wide corridor
    v = _track_speed(uni, max_dt=0.5)
    assert 0.5 < np.median(v) < 2.0
    v = _track_speed(uo, max_dt=0.5)
    assert 0.5 < np.median(v) < 2.0


def test_edinburgh_pixels_to_metres() -> None:
    path = shared_path("trajectories", "edinburgh", "annotations", "tracks.01Jul.txt")
    table = load("edinburgh", path)
    _check_contract(table)
    assert table.num_rows == 111_230
    assert len(set(table.column("person").to_pylist())) == 1262
    x, y = table.column("x").to_numpy(), table.column("y").to_numpy()
    assert x.min() >= 0 and x.max() <= 640 * 0.0247 and y.min() >= 0 and y.max() <= 480 * 0.0247
    t = table.column("t").to_pylist()
    assert min(t).date() == dt.date(2010, 7, 1)
    hours = (max(t) - min(t)).total_seconds() / 3600
    assert 9 < hours < 11  # PROVENANCE: ≈ 10 h at 9 fps
    v = _speeds(table, max_dt=0.5)
    share = ((v > 0.3) & (v < 2.0)).mean()
    assert share > 0.6
    assert 0.8 < np.median(v) < 1.6
    assert table.column("z").null_count == table.num_rows


def test_edinburgh_epoch_from_file_name(tmp_path: Path) -> None:
    assert edinburgh_epoch(Path("tracks.24Aug.txt")) == dt.datetime(2009, 8, 24, tzinfo=dt.UTC)
    assert edinburgh_epoch(Path("tracks.01Aug.txt")) == dt.datetime(2010, 8, 1, tzinfo=dt.UTC)
    with pytest.raises(InputError, match="file name"):
        edinburgh_epoch(Path("forum.txt"))


def test_thor_metres() -> None:
    table = load("thor", shared_path("trajectories", "thor"))
    _check_contract(table)
    assert table.num_rows == 2180 + 2721
    assert (
        len(set(table.column("person").to_pylist())) == 87 + 126
    )  # (PROVENANCE: ids 32001-32129, with gaps)
    x, y = table.column("x").to_numpy(), table.column("y").to_numpy()
    assert x.min() > -6 and x.max() < 7 and y.min() > -7 and y.max() < 9  # the lab room
    v = _speeds(table, max_dt=0.5)
    assert 0.7 < np.median(v) < 1.5


def test_ms_indoor_malls() -> None:
    root = shared_path("malls")
    table = load("ms-indoor", root)
    _check_contract(table)
    floors = set(table.column("floor").to_pylist())
    assert "site1/F1" in floors and None not in floors
    f1 = load("ms-indoor", root / "site1" / "F1")
    assert f1.num_rows == 742 and len(set(f1.column("person").to_pylist())) == 106
    import json

    info = json.loads((root / "site1" / "F1" / "floor_info.json").read_text())["map_info"]
    x, y = f1.column("x").to_numpy(), f1.column("y").to_numpy()
    assert x.min() >= 0 and x.max() <= info["width"] and y.min() >= 0 and y.max() <= info["height"]
    t = f1.column("t").to_pylist()
    assert dt.datetime(2019, 11, 19, tzinfo=dt.UTC) <= min(t) and max(t) <= dt.datetime(
        2019, 12, 7, tzinfo=dt.UTC
    )
    v = _speeds(f1, max_dt=15.0)
    assert ((v > 0.3) & (v < 2.0)).mean() > 0.9


def test_errors_name_file_and_line(tmp_path: Path) -> None:
    bad = tmp_path / "run.txt"
    bad.write_text("# framerate: 25\n# id frame x/m y/m z/m\n1 0 0.1 0.2 1.7\n1 1 0.1 oops 1.7\n")
    with pytest.raises(InputError, match=r"run\.txt:4"):
        load("juelich", bad)
    nofps = tmp_path / "nofps.txt"
    nofps.write_text("# id frame x y\n1 0 0.1 0.2\n")
    with pytest.raises(InputError, match="framerate"):
        load("juelich", nofps)
    thor = tmp_path / "exp.csv"
    thor.write_text("0.1,1,0.5,0.5,0,0\n0.5,1,0.6\n")
    with pytest.raises(InputError, match=r"exp\.csv:2"):
        load("thor", thor)
    ms = tmp_path / "trace.txt"
    ms.write_text("#\tSiteID:s\tFloorName:F1\n1574559495263\tTYPE_WAYPOINT\t81.3\tnope\n")
    with pytest.raises(InputError, match=r"trace\.txt:2"):
        load("ms-indoor", ms)
    ed = tmp_path / "tracks.01Jul.txt"
    ed.write_text("TRACK.R1=[[1 2 3];[4 x 6]];\n")
    with pytest.raises(InputError, match=r"tracks\.01Jul\.txt:1"):
        load("edinburgh", ed)
    with pytest.raises(InputError, match="unknown format"):
        load("bat", ms)
    with pytest.raises(InputError, match="no such"):
        load("thor", tmp_path / "missing.csv")


def test_juelich_units_from_header(tmp_path: Path) -> None:
    cm = tmp_path / "cm.txt"
    cm.write_text("# framerate: 10\n# id frame x/cm y/cm z/cm\n3 0 100 200 170\n3 10 150 200 170\n")
    t = load("juelich", cm)
    assert t.column("x").to_pylist() == [1.0, 1.5]
    assert t.column("z").to_pylist() == [1.7, 1.7]
    ts = t.column("t").to_pylist()
    assert (ts[1] - ts[0]).total_seconds() == 1.0
    assert t.column("person").to_pylist() == ["juelich:cm:3", "juelich:cm:3"]


def test_cli_convert(tmp_path: Path) -> None:
    src = shared_path("trajectories", "thor", "exp-1-run-2.csv")
    out = tmp_path / "thor.parquet"
    res = CliRunner().invoke(app, ["convert", "--format", "thor", str(src), "--out", str(out)])
    assert res.exit_code == 0, res.output
    table = pq.read_table(out)
    assert table.num_rows == 2180 and table.schema.equals(SCHEMA)
    res = CliRunner().invoke(app, ["convert", "--format", "nope", str(src), "--out", str(out)])
    assert res.exit_code != 0
