"""Ingest: contract validation, quarantine, pseudonymisation, day archive, idempotency."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from treadmap.cli import app
from treadmap.config import IngestSettings, load_settings
from treadmap.errors import InputError
from treadmap.ingest import (
    archived_days,
    day_file,
    ingest_paths,
    quarantine_table,
    read_sightings,
    speed_outliers,
)

CSV = """person,t,x,y,z
alice,2026-01-05T09:00:00Z,1.0,1.0,1.2
alice,2026-01-05T09:00:01Z,1.1,1.0,1.2
alice,2026-01-05T09:00:03Z,1.3,1.0,1.2
alice,2026-01-05T09:00:03Z,1.3,1.0,1.2
bob,1767603600,2,2,
bob,abc,2,2,
bob,2026-01-05T09:00:00,2,2,
bob,1767603601,x,2,
bob,1767603602,nan,2,
bob,1767603603,,2,
bob,1767603604,2,2,3,4
,1767603605,2,2,
carol,2026-01-05T23:59:59+01:00,5,5,0.9
carol,2026-01-06T00:30:00Z,5,5,0.9
"""


@pytest.fixture
def settings(tmp_path: Path):
    return load_settings(None, env={}, state=tmp_path / "state")


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_every_bad_row_is_quarantined_with_row_and_reason(tmp_path: Path) -> None:
    res = read_sightings(write(tmp_path, "a.csv", CSV))
    got = {q["row"]: q["reason"] for q in res.quarantine}
    assert got == {
        4: "duplicate",
        6: "unparsable_time",
        7: "time_without_zone",
        8: "wrong_type",
        9: "non_finite",
        10: "missing_value",
        11: "malformed_row",
        12: "missing_value",
    }
    assert res.table.num_rows == 6
    assert res.rows_read == 14
    details = {q["row"]: q["detail"] for q in res.quarantine}
    assert "x" in details[8] and "x" in details[10] and "person" in details[12]


def test_times_are_utc_with_offsets_and_epoch_seconds(tmp_path: Path) -> None:
    res = read_sightings(write(tmp_path, "a.csv", CSV))
    rows = {(r["person"], r["row"]): r["t"] for r in res.table.to_pylist()}
    assert rows[("carol", 13)].isoformat() == "2026-01-05T22:59:59+00:00"
    assert rows[("bob", 5)].timestamp() == 1767603600


def test_archive_is_partitioned_by_utc_day_sorted_and_pseudonymised(
    settings, tmp_path: Path
) -> None:
    report = ingest_paths(settings, [write(tmp_path, "a.csv", CSV)])
    assert report.accepted == 6
    assert archived_days(settings.state) == ["2026-01-05", "2026-01-06"]
    day = pq.read_table(day_file(settings.state, "2026-01-05"))
    persons = day["person"].to_pylist()
    assert all(len(p) == 16 and p not in ("alice", "bob", "carol") for p in persons)
    keys = list(zip(persons, day["t"].to_pylist(), strict=True))
    assert keys == sorted(keys)
    # raw identifiers are never written anywhere in the state directory
    for path in settings.state.rglob("*"):
        if path.is_file() and path.name != "pseudonym.key":
            blob = path.read_bytes()
            for raw in (b"alice", b"carol"):
                assert raw not in blob, f"raw id in {path}"
    mode = stat.S_IMODE(os.stat(settings.state / "pseudonym.key").st_mode)
    assert mode == 0o600


def test_ingesting_twice_adds_nothing(settings, tmp_path: Path) -> None:
    p = write(tmp_path, "a.csv", CSV)
    ingest_paths(settings, [p])
    before = pq.read_table(day_file(settings.state, "2026-01-05"))
    q_before = quarantine_table(settings.state).num_rows
    again = ingest_paths(settings, [p])
    assert again.accepted == 0 and again.skipped_files == [str(p)]
    assert pq.read_table(day_file(settings.state, "2026-01-05")).equals(before)
    assert quarantine_table(settings.state).num_rows == q_before
    # The same rows under another file name are refused as already archived.
    copy = write(tmp_path, "copy.csv", CSV + "dave,2026-01-05T10:00:00Z,1,1,1\n")
    third = ingest_paths(settings, [copy])
    assert third.accepted == 1
    assert third.reasons["duplicate"] >= 6


def test_late_data_merges_into_its_day(settings, tmp_path: Path) -> None:
    ingest_paths(settings, [write(tmp_path, "a.csv", "person,t,x,y\np,2026-02-01T10:00:00Z,1,1\n")])
    ingest_paths(settings, [write(tmp_path, "b.csv", "person,t,x,y\np,2026-02-01T09:00:00Z,2,2\n")])
    day = pq.read_table(day_file(settings.state, "2026-02-01"))
    assert day.num_rows == 2
    assert day["x"].to_pylist() == [2.0, 1.0]  # sorted by time


def test_speed_outliers_catch_reflections_not_relocations() -> None:
    t = pa.array(
        [0, 1_000_000, 2_000_000, 3_000_000, 60_000_000, 61_000_000], pa.timestamp("us", tz="UTC")
    )
    table = pa.table(
        {"person": ["a"] * 6, "t": t, "x": [0.0, 0.5, 30.0, 1.0, 200.0, 200.5], "y": [0.0] * 6}
    )
    bad = speed_outliers(table, max_speed=10.0)
    # 30 m in 1 s then back: a reflection. 199 m in 57 s is 3.5 m/s: fine.
    assert bad.tolist() == [False, False, True, False, False, False]
    jump = table.set_column(2, "x", pa.array([0.0, 0.5, 30.0, 30.5, 31.0, 31.5]))
    # The track stays at the new place: a genuine relocation (e.g. out of a dead spot).
    assert not speed_outliers(jump, max_speed=10.0).any()


def test_speed_outliers_are_quarantined(settings, tmp_path: Path) -> None:
    text = "person,t,x,y\n" + "".join(
        f"p,{1767603600 + i},{30.0 if i == 5 else i * 0.5},0\n" for i in range(10)
    )
    report = ingest_paths(settings, [write(tmp_path, "s.csv", text)])
    assert report.reasons["speed_outlier"] == 1
    q = quarantine_table(settings.state).to_pylist()
    assert [r["row"] for r in q if r["reason"] == "speed_outlier"] == [6]


def test_jsonl_and_parquet_inputs_and_custom_columns(settings, tmp_path: Path) -> None:
    lines = [
        json.dumps({"who": 7, "when": 1767603600 + i, "px": i * 0.5, "py": 0.0}) for i in range(3)
    ]
    lines.insert(1, "{not json")
    p = write(tmp_path, "a.jsonl", "\n".join(lines) + "\n")
    cols = IngestSettings(person="who", t="when", x="px", y="py")
    res = read_sightings(p, columns=cols)
    assert res.table.num_rows == 3
    assert [(q["row"], q["reason"]) for q in res.quarantine] == [(2, "malformed_row")]
    assert set(res.table["person"].to_pylist()) == {"7"}
    pq_path = tmp_path / "a.parquet"
    pq.write_table(
        pa.table(
            {
                "person": [1, 1],
                "t": pa.array([0, 1_000_000], pa.timestamp("us")),
                "x": [0.0, float("inf")],
                "y": [0.0, 0.0],
            }
        ),
        pq_path,
    )
    res = read_sightings(pq_path)
    assert res.table.num_rows == 1
    assert [q["reason"] for q in res.quarantine] == ["non_finite"]
    assert pc.min(res.table["t"]).as_py().timestamp() == 0


def test_missing_column_and_unreadable_file_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"a\.csv: missing column 'y'"):
        read_sightings(write(tmp_path, "a.csv", "person,t,x\np,1,2\n"))
    broken = tmp_path / "b.parquet"
    broken.write_bytes(b"PAR1 this is not parquet")
    with pytest.raises(InputError, match=r"b\.parquet: unreadable parquet file"):
        read_sightings(broken)
    with pytest.raises(InputError, match="no such file"):
        read_sightings(tmp_path / "none.csv")


def test_cli_exit_codes(tmp_path: Path) -> None:
    runner = CliRunner()
    state = str(tmp_path / "st")
    good = write(tmp_path, "a.csv", CSV)
    ok = runner.invoke(app, ["--state", state, "ingest", str(good)])
    assert ok.exit_code == 0, ok.output
    assert "duplicate" in ok.output and "archived 6 sightings" in ok.output
    bad = runner.invoke(app, ["--state", state, "ingest", str(tmp_path / "missing.csv")])
    assert bad.exit_code != 0
    mixed = runner.invoke(
        app,
        [
            "--state",
            state,
            "ingest",
            str(tmp_path / "missing.csv"),
            str(write(tmp_path, "c.csv", "person,t,x,y\nq,5,1,1\n")),
        ],
    )
    assert mixed.exit_code == 0 and "missing.csv" in mixed.output
    assert "Example" in runner.invoke(app, ["ingest", "--help"]).output


def test_reflection_spikes_out_and_back_but_not_walking() -> None:
    from treadmap.ingest import reflection_spikes

    t = pa.array([i * 1_000_000 for i in range(8)], pa.timestamp("us", tz="UTC"))
    # seated at (0,0) with a 3 m reflection at index 3; then walking away at 1.4 m/s
    x = [0.0, 0.01, 0.0, 3.0, 0.02, 1.4, 2.8, 4.2]
    table = pa.table({"person": ["a"] * 8, "t": t, "x": x, "y": [0.0] * 8})
    assert reflection_spikes(table, spike_m=1.0, window_s=2.5).tolist() == [
        False, False, False, True, False, False, False, False,
    ]
    # a long gap around the odd sighting is no evidence of a reflection
    secs = [0, 1, 2, 30, 60, 61, 62, 63]
    slow = table.set_column(
        1, "t", pa.array([s * 1_000_000 for s in secs], pa.timestamp("us", tz="UTC"))
    )
    assert not reflection_spikes(slow, spike_m=1.0, window_s=2.5).any()
    assert not reflection_spikes(table, spike_m=0.0, window_s=2.5).any()


def test_reflection_spikes_are_quarantined(settings, tmp_path: Path) -> None:
    xs = [0.0, 0.01, 0.0, 3.0, 0.02, 0.0]
    text = "person,t,x,y\n" + "".join(f"p,{1767603600 + i},{x},0\n" for i, x in enumerate(xs))
    report = ingest_paths(settings, [write(tmp_path, "r.csv", text)])
    assert report.reasons["reflection_spike"] == 1 and report.accepted == 5


def test_wrong_unit_file_is_refused_and_scale_fixes_it(tmp_path: Path) -> None:
    rows = "".join(f"p,{1767603600 + i},{i * 1200.0},{500.0}\n" for i in range(20))
    f = write(tmp_path, "mm.csv", "person,t,x,y\n" + rows)
    s = load_settings(None, env={}, state=tmp_path / "st")
    rep = ingest_paths(s, [f])
    assert rep.accepted == 0 and rep.reasons["wrong_unit"] == 20
    assert "millimetres" in quarantine_table(s.state)["detail"][0].as_py()
    s2 = load_settings(None, env={"TREADMAP_INGEST_SCALE": "0.001"}, state=tmp_path / "st2")
    rep2 = ingest_paths(s2, [f])
    assert rep2.accepted == 20
    assert pq.read_table(day_file(s2.state, "2026-01-05"))["x"][1].as_py() == pytest.approx(1.2)


def test_large_parquet_is_ingested_in_batches_like_a_whole_file(tmp_path: Path) -> None:
    """A Parquet file above ``[ingest] batch_rows`` is read a batch at a time (bounded memory)
    and archives and quarantines exactly what the whole file does: file row numbers kept, a
    repeat of an earlier batch's sighting refused as a duplicate, bad rows in any batch."""
    t0 = 1767603600  # 2026-01-05T09:00:00Z
    rows = []
    for k in range(40):
        rows.append(("alice", t0 + k, 1.0 + 0.1 * k, 1.0))
        rows.append(("bob", t0 + 86400 + k, 2.0, 2.0 + 0.05 * k))  # the next day
    rows.insert(25, ("alice", t0 + 3, 1.3, 1.0))  # repeats row 7, in the next batch of 10
    rows.insert(33, ("bob", t0 + 86400 + 5, float("nan"), 2.0))
    rows.insert(47, ("alice", t0 + 20.5, 90.0, 1.0))  # 90 m out in 0.5 s: a speed outlier
    table = pa.table({"person": [r[0] for r in rows], "t": [float(r[1]) for r in rows],
                      "x": [r[2] for r in rows], "y": [r[3] for r in rows]})
    path = tmp_path / "month.parquet"
    pq.write_table(table, path)

    whole = load_settings(None, env={}, state=tmp_path / "whole")
    batched = load_settings(None, env={"TREADMAP_INGEST_BATCH_ROWS": "10"},
                            state=tmp_path / "batched")
    assert batched.ingest.batch_rows == 10
    a = ingest_paths(whole, [path])
    (tmp_path / "batched").mkdir()
    (tmp_path / "batched" / "pseudonym.key").write_bytes(
        (tmp_path / "whole" / "pseudonym.key").read_bytes())
    b = ingest_paths(batched, [path])
    assert (b.rows_read, b.accepted, b.days) == (a.rows_read, a.accepted, a.days)
    assert a.accepted == 80 and b.failed_files == {}
    assert dict(b.reasons) == dict(a.reasons) == {"duplicate": 1, "non_finite": 1,
                                                 "speed_outlier": 1}
    for day in a.days:
        assert pq.read_table(day_file(batched.state, day)).equals(
            pq.read_table(day_file(whole.state, day)))

    def refused(state: Path) -> list[tuple[int, str]]:
        q = quarantine_table(state)
        return sorted(zip(q["row"].to_pylist(), q["reason"].to_pylist(), strict=True))

    assert refused(batched.state) == refused(whole.state) == [
        (26, "duplicate"), (34, "non_finite"), (48, "speed_outlier")]
    # the manifest records the file once: ingesting it again adds nothing
    again = ingest_paths(batched, [path])
    assert again.skipped_files == [str(path)] and again.accepted == 0
