"""``treadmap votes`` / ``tune`` contracts (issue 2): exact CSV columns, order and values."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from test_linkage import ref_prepare, ref_votes
from treadmap.cli import app
from treadmap.errors import ConfigError, InputError
from treadmap.model import Grid

runner = CliRunner()

FIG7_CSV = """person,t,x,y,z
u,2026-01-01T00:00:00Z,0.15,0.15,1.2
u,2026-01-01T00:00:01Z,0.75,0.15,1.2
u,2026-01-01T00:00:02Z,0.90,0.30,
u,2026-01-01T00:00:03Z,1.45,0.15,1.1
w,2026-01-01T00:00:00Z,1.45,0.15,1.1
w,2026-01-01T00:00:01Z,0.15,0.15,1.1
"""


def _run(tmp_path: Path, *args: str) -> list[dict[str, str]]:
    out = tmp_path / "votes.csv"
    res = runner.invoke(app, ["--state", str(tmp_path / "state"), "votes", *args,
                              "--out", str(out)], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    with out.open() as fh:
        assert fh.readline().strip() == "ix,iy,dir,votes,persons,linked"
    with out.open() as fh:
        return list(csv.DictReader(fh))


def test_votes_csv_contract_figure7(tmp_path: Path) -> None:
    src = tmp_path / "s.csv"
    src.write_text(FIG7_CSV)
    rows = _run(tmp_path, str(src), "--cell", "0.3", "--lt", "5", "--ll", "0.4",
                "--origin=0,0", "--keep", "0.6")
    got = [(int(r["ix"]), int(r["iy"]), r["dir"], int(r["votes"]), int(r["persons"]), r["linked"])
           for r in rows]
    # u: P1–P2 and P2–P4 cross E edges (0..3, 0); w walks back over all four: 2 votes, 2 persons
    assert got == [(0, 0, "E", 2, 2, "true"), (1, 0, "E", 2, 2, "true"),
                   (2, 0, "E", 2, 2, "true"), (3, 0, "E", 2, 2, "true")]


def test_votes_equals_reference_and_threshold(tmp_path: Path) -> None:
    import numpy as np

    rng = np.random.default_rng(7)
    recs = []
    for p in ("a", "b", "c", "d"):
        x, y, t = 0.5, 0.5, 0
        for _ in range(300):
            t += int(rng.choice([1, 1, 2, 6]))
            x = float(np.clip(x + rng.normal(0, 0.6), -1.0, 2.0))  # roaming a 3 m room
            y = float(np.clip(y + rng.normal(0, 0.6), -1.0, 2.0))
            recs.append((p, t * 1_000_000, x, y))
    order = rng.permutation(len(recs))  # the file is unsorted; votes sorts per person by time
    src = tmp_path / "s.parquet"
    pq.write_table(pa.table({
        "person": [recs[i][0] for i in order],
        "t": [recs[i][1] / 1e6 for i in order],
        "x": [recs[i][2] for i in order],
        "y": [recs[i][3] for i in order]}), src)
    rows = _run(tmp_path, str(src), "--cell", "0.5", "--lt", "5", "--ll", "0.3",
                "--origin=-0.2,0.1", "--keep", "0.6")
    ref = ref_votes(ref_prepare(recs), Grid(0.5, -0.2, 0.1), 5_000_000, 0.3)
    assert {(int(r["ix"]), int(r["iy"]), 0 if r["dir"] == "E" else 1):
            (int(r["votes"]), int(r["persons"])) for r in rows} == ref
    keys = [(int(r["ix"]), int(r["iy"]), r["dir"]) for r in rows]
    assert keys == sorted(keys)
    votes = sorted((v for v, _ in ref.values()), reverse=True)
    cut = votes[int(np.ceil(0.6 * len(votes))) - 1]
    assert all((r["linked"] == "true") == (int(r["votes"]) >= cut) for r in rows)
    assert {r["linked"] for r in rows} == {"true", "false"}


def test_votes_jsonl_epoch_seconds_and_settings_defaults(tmp_path: Path) -> None:
    src = tmp_path / "s.jsonl"
    src.write_text("\n".join(json.dumps(r) for r in [
        {"person": 1, "t": 0, "x": 0.1, "y": 0.1}, {"person": 1, "t": 1, "x": 1.0, "y": 0.1},
    ]) + "\n")
    rows = _run(tmp_path, str(src))  # cell 0.3, LT 5, LL 0.4, origin 0,0, keep 0.6
    assert [(r["ix"], r["iy"], r["dir"]) for r in rows] == [("0", "0", "E"), ("1", "0", "E"),
                                                            ("2", "0", "E")]


def test_votes_errors(tmp_path: Path) -> None:
    src = tmp_path / "s.csv"
    src.write_text(FIG7_CSV)
    res = runner.invoke(app, ["votes", str(src), "--origin=1", "--out", str(tmp_path / "o.csv")])
    assert isinstance(res.exception, ConfigError)
    bad = tmp_path / "bad.csv"
    bad.write_text("person,t,x\nu,0,1\n")
    res = runner.invoke(app, ["votes", str(bad), "--out", str(tmp_path / "o.csv")])
    assert isinstance(res.exception, InputError)
    assert "y" in str(res.exception)
    res = runner.invoke(app, ["votes", str(src), "--keep", "1.5", "--out",
                              str(tmp_path / "o.csv")])
    assert isinstance(res.exception, ConfigError)


def test_tune_reports_settle_point(tmp_path: Path) -> None:
    import numpy as np

    rng = np.random.default_rng(3)
    lines = ["person,t,x,y"]
    # a seated person jittering 0.1 m at a desk for 20 min, then walking 1.2 m/s to a door
    for t in range(1200):
        lines.append(f"a,{t},{1.0 + rng.normal(0, 0.1):.4f},{1.0 + rng.normal(0, 0.1):.4f}")
    for k in range(1, 20):
        lines.append(f"a,{1200 + k},{1.0 + 1.2 * k:.4f},1.0")
    src = tmp_path / "s.csv"
    src.write_text("\n".join(lines) + "\n")
    out = tmp_path / "sweep.csv"
    res = runner.invoke(app, ["tune", str(src), "--lls", "0,0.1,0.2,0.3,0.4,0.6,0.8",
                              "--out", str(out)], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    with out.open() as fh:
        curve = [(float(r["ll"]), int(r["max_vote"])) for r in csv.DictReader(fh)]
    assert curve[0][1] > 10 * curve[-1][1]  # desk jitter dominates at LL = 0
    assert "settles at LL = " in res.output
    settle = float(res.output.split("settles at LL = ")[1].split()[0])
    assert 0.2 <= settle <= 0.6
    # the walk runs along x: the cells already lie along it
    said = " ".join(res.output.split())
    heading = float(said.split("people walk mostly at ")[1].split("°")[0])
    assert abs(heading) < 2.0 and "linkage.angle_deg is 0." in said, said


@pytest.mark.parametrize("text", ["0,0.x", "-1,0.2", ""])
def test_tune_rejects_bad_lls(tmp_path: Path, text: str) -> None:
    src = tmp_path / "s.csv"
    src.write_text(FIG7_CSV)
    res = runner.invoke(app, ["tune", str(src), "--lls", text])
    assert isinstance(res.exception, ConfigError)
