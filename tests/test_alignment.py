"""The cells' angle found once per state (treadmap.alignment, linkage.auto_angle)."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from treadmap import alignment, pipeline
from treadmap.config import load_settings
from treadmap.errors import ConfigError
from treadmap.ingest import day_file, ingest_paths


def _corridors(deg: float, day: str, *, walks: int = 120, seed: int = 3) -> pa.Table:
    """People walking up and down two parallel 24 m corridors 4 m apart, laid at *deg*
    degrees to the frame, seen every second at 0.03 m noise."""
    rng = np.random.default_rng(seed)
    t = np.radians(deg)
    rows: list[dict[str, object]] = []
    t0 = dt.datetime.fromisoformat(f"{day}T09:00:00+00:00")
    for k in range(walks):
        along = np.arange(0.0, 24.0, 1.1)
        if k % 4 >= 2:
            along = along[::-1]
        # each walker drifts across the corridor, 1.4 m wide (people do not walk rails)
        drift = np.clip(rng.uniform(-0.5, 0.5) + np.cumsum(rng.normal(0, 0.2, len(along))),
                        -0.7, 0.7)
        for n, (a, c) in enumerate(zip(along, drift, strict=True)):
            across = (4.0 if k % 2 else 0.0) + c
            x = 20.0 + a * np.cos(t) - across * np.sin(t)
            y = 20.0 + a * np.sin(t) + across * np.cos(t)
            rows.append({"person": f"p{k % 6}", "t": t0 + dt.timedelta(minutes=2 * k, seconds=n),
                         "x": x + rng.normal(0, 0.03), "y": y + rng.normal(0, 0.03), "z": 1.2})
    return pa.Table.from_pylist(rows)


def _archive(tmp_path: Path, name: str, tables: list[pa.Table], env: dict[str, str] | None = None):
    import pyarrow.parquet as pq

    s = load_settings(None, env=env or {}, state=tmp_path / name)
    for k, table in enumerate(tables):
        path = tmp_path / f"{name}-{k}.parquet"
        pq.write_table(table, path)
        ingest_paths(s, [path])
    return s


def test_corridors_at_30_degrees_are_found_and_pinned_once(tmp_path: Path) -> None:
    s = _archive(tmp_path, "askew", [_corridors(30.0, "2026-02-02")])
    found = alignment.estimate(s, ["2026-02-02"])
    assert found is not None and abs(found.angle_deg - 30.0) < 1.0, found
    assert found.walls_m >= alignment.MIN_WALLS_M and found.walls_m >= 2 * found.axes_m
    settings, notes, warnings = alignment.align(s, ["2026-02-02"])
    assert settings.linkage.angle_deg == found.angle_deg and not warnings
    assert "laid at" in notes[0] and alignment.read_pinned(s.state) == found
    # pinned: read by every later command, not estimated again
    assert load_settings(None, env={}, state=s.state).linkage.angle_deg == found.angle_deg
    assert alignment.align(load_settings(None, env={}, state=s.state), ["2026-02-02"])[1] == []
    # and shown by treadmap status
    from typer.testing import CliRunner

    from treadmap.cli import app

    res = CliRunner().invoke(app, ["--state", str(s.state), "status"], catch_exceptions=False)
    said = " ".join(res.output.split())
    assert res.exit_code == 0 and f"cells: at {found.angle_deg:g}° to the positioning" in said
    assert "judged by linkage.auto_angle on days 2026-02-02..2026-02-02" in said, said
    res = CliRunner().invoke(app, ["--state", str(s.state), "status", "--json"])
    assert json.loads(res.output)["gridAngleDeg"] == found.angle_deg


def test_straight_corridors_and_too_little_walking_keep_the_axes(tmp_path: Path) -> None:
    s = _archive(tmp_path, "straight", [_corridors(0.0, "2026-02-02")])
    found = alignment.estimate(s, ["2026-02-02"])
    assert found is not None and found.angle_deg == 0.0 and found.walls_m == 0.0
    few = _archive(tmp_path, "few", [_corridors(30.0, "2026-02-02", walks=2)])
    assert alignment.estimate(few, ["2026-02-02"]) is None
    settings, notes, _ = alignment.align(few, ["2026-02-02"])
    assert settings.linkage.angle_deg == 0.0 and notes == []
    assert alignment.read_pinned(few.state) is None  # judged again when there is more


def test_a_configured_angle_or_auto_angle_off_is_left_alone(tmp_path: Path) -> None:
    for name, env in (("set", {"TREADMAP_LINKAGE_ANGLE_DEG": "12"}),
                      ("off", {"TREADMAP_LINKAGE_AUTO_ANGLE": "false"})):
        s = _archive(tmp_path, name, [_corridors(30.0, "2026-02-02")], env)
        settings, notes, warnings = alignment.align(s, ["2026-02-02"])
        assert settings.linkage.angle_deg == (12.0 if name == "set" else 0.0)
        assert notes == warnings == [] and alignment.read_pinned(s.state) is None


def test_no_new_grid_while_retired_days_hold_votes_on_the_old_one(tmp_path: Path) -> None:
    # voted on the frame's axes (auto_angle off), then a raw day retired, then auto turned on
    off = {"TREADMAP_LINKAGE_AUTO_ANGLE": "false"}
    s = _archive(tmp_path, "site", [_corridors(30.0, "2026-02-02"),
                                    _corridors(30.0, "2026-02-03", seed=4)], off)
    pipeline.compute_daily_votes(s)
    day_file(s.state, "2026-02-02").unlink()
    s = load_settings(None, env={}, state=s.state)
    settings, notes, warnings = alignment.align(s, ["2026-02-03"])
    assert settings.linkage.angle_deg == 0.0 and notes == []
    assert "2026-02-02" in warnings[0] and "linkage.angle_deg" in warnings[0]
    assert alignment.read_pinned(s.state) is None


def test_a_damaged_pin_is_an_error_naming_the_file(tmp_path: Path) -> None:
    (tmp_path / alignment.GRID_FILE).write_text('{"angle_deg": "east"}')
    with pytest.raises(ConfigError, match="grid.json"):
        load_settings(None, env={}, state=tmp_path)
    (tmp_path / alignment.GRID_FILE).write_text(json.dumps(
        {"angle_deg": 400, "walking_deg": 0, "walking_share": 0, "walked_m": 0, "walls_m": 0,
         "axes_m": 0, "days": ["2026-02-02", "2026-02-02"]}))
    with pytest.raises(ConfigError, match="within"):
        load_settings(None, env={}, state=tmp_path)
    # an explicit angle does not read the pin at all
    assert load_settings(None, env={"TREADMAP_LINKAGE_ANGLE_DEG": "5"},
                         state=tmp_path).linkage.angle_deg == 5.0
