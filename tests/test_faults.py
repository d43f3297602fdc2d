"""Faults that really break things: kill -9 during a refresh, bad archive content, bad input.

The sightings come from :func:`office_day`, a small seeded generator of people walking between
two rooms joined by one door (our own geometry), so these tests do not depend on the simulator.
"""

from __future__ import annotations

import datetime as dt
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from treadmap import pipeline, schedule, state
from treadmap.config import Settings, load_settings
from treadmap.errors import LockHeldError
from treadmap.ingest import day_file, ingest_paths

#: Two rooms 5.4 m square with a 0.6 m wall between them and a door at (6, 3).
ROOMS = {"A": (0.3, 0.3, 5.7, 5.7), "B": (6.3, 0.3, 11.7, 5.7)}
DOOR = (6.0, 3.0)


def office_day(rng: np.random.Generator, *, people: int, hours: float, day: str,
               prefix: str = "p") -> pa.Table:
    """Sightings (1 Hz, 3 cm noise) of *people* walking at 1 m/s between random points of the
    two rooms, through the door, dwelling 5–60 s at each point."""
    cols: dict[str, list[float] | list[str]] = {"person": [], "t": [], "x": [], "y": []}
    person: list[str] = cols["person"]  # type: ignore[assignment]
    ts: list[float] = cols["t"]  # type: ignore[assignment]
    xs: list[float] = cols["x"]  # type: ignore[assignment]
    ys: list[float] = cols["y"]  # type: ignore[assignment]
    start = dt.datetime.fromisoformat(day + "T08:00:00+00:00").timestamp()
    names = sorted(ROOMS)

    def point(room: str) -> np.ndarray:
        x0, y0, x1, y1 = ROOMS[room]
        return np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])

    for p in range(people):
        pid = f"{prefix}{p}"
        t = start + rng.uniform(0, 60)
        room = names[int(rng.integers(len(names)))]
        pos = point(room)
        while t < start + hours * 3600:
            nxt = names[int(rng.integers(len(names)))]
            goal = point(nxt)
            for q in ([np.array(DOOR), goal] if nxt != room else [goal]):
                while True:
                    v = q - pos
                    n = float(np.hypot(*v))
                    if n < 1.0:
                        pos = q.copy()
                        break
                    pos = pos + v / n
                    t += 1.0
                    person.append(pid)
                    ts.append(t)
                    xs.append(float(pos[0] + rng.normal(0, 0.03)))
                    ys.append(float(pos[1] + rng.normal(0, 0.03)))
            for _ in range(int(rng.integers(5, 60))):
                t += 1.0
                person.append(pid)
                ts.append(t)
                xs.append(float(pos[0] + rng.normal(0, 0.05)))
                ys.append(float(pos[1] + rng.normal(0, 0.05)))
            room = nxt
    t_us = np.round(np.asarray(ts) * 1e6).astype(np.int64)
    return pa.table({
        "person": pa.array(person, pa.string()),
        "t": pa.array(t_us).cast(pa.timestamp("us", tz="UTC")),
        "x": pa.array(xs, pa.float64()), "y": pa.array(ys, pa.float64()),
    })


def make_archive(tmp: Path, *, days: int, people: int = 5, hours: float = 0.75, seed: int = 1,
                 first: str = "2026-03-02", prefix: str = "p") -> Settings:
    """Ingest *days* generated days into a fresh state under *tmp*."""
    rng = np.random.default_rng(seed)
    d0 = dt.date.fromisoformat(first)
    files = []
    for k in range(days):
        day = (d0 + dt.timedelta(days=k)).isoformat()
        f = tmp / "in" / f"{day}.parquet"
        f.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(office_day(rng, people=people, hours=hours, day=day, prefix=prefix), f)
        files.append(f)
    s = load_settings(None, env={}, state=tmp / "state")
    ingest_paths(s, files)
    return s


def _refresh_cmd(st: Path) -> list[str]:
    return [sys.executable, "-m", "treadmap", "--state", str(st), "refresh", "--no-publish",
            "--json"]


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("TREADMAP_")}
    env["TREADMAP_SCHEDULE_LOCK_TIMEOUT"] = "0"
    return env


def _snapshot(st: Path) -> dict[str, tuple[str, str]]:
    """Every stored epoch → (digest, canonical topology JSON)."""
    with state.connect(st) as con:
        return {e.epoch: (e.digest, state.topology_json(state.load_epoch(con, e.epoch)))
                for e in state.epochs(con)}


def _undisturbed(base: Path, dest: Path) -> tuple[dict[str, tuple[str, str]], float]:
    shutil.copytree(base, dest)
    t0 = time.monotonic()
    done = subprocess.run(_refresh_cmd(dest), env=_env(), capture_output=True, text=True,
                          check=False, timeout=600)
    assert done.returncode == 0, done.stderr
    return _snapshot(dest), time.monotonic() - t0


@pytest.mark.slow
def test_kill9_at_random_moments_never_leaves_a_partial_epoch(tmp_path: Path) -> None:
    base = make_archive(tmp_path / "base", days=2)
    reference, t_full = _undisturbed(base.state, tmp_path / "ref")
    assert len(reference) == 1
    rng = np.random.default_rng(20261214)
    killed_mid_run = 0
    for trial in range(4):
        st = tmp_path / f"trial{trial}"
        shutil.copytree(base.state, st)
        proc = subprocess.Popen(_refresh_cmd(st), env=_env(), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
        time.sleep(float(rng.uniform(0.1, t_full)))
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            killed_mid_run += 1
        proc.wait()
        # whatever was stored is complete: every epoch equals the undisturbed one
        for epoch, stored in _snapshot(st).items():
            assert stored == reference[epoch], f"trial {trial}: partial epoch {epoch}"
        for meta in (st / "votes").glob("day=*/meta.json"):
            for name in ("edges.parquet", "cells.parquet"):
                pq.read_table(meta.parent / name)  # a day marked complete is readable
        # the next run completes and gives the same result as an undisturbed run (computed
        # again now: the same code and input must give the same bytes)
        again = subprocess.run(_refresh_cmd(st), env=_env(), capture_output=True, text=True,
                               check=False, timeout=600)
        assert again.returncode == 0, f"trial {trial}: {again.stderr}"
        reference, _ = _undisturbed(base.state, tmp_path / f"ref{trial}")
        assert _snapshot(st) == reference, f"trial {trial}: result differs after recovery"
        s = load_settings(None, env={}, state=st)
        runs = schedule.last_runs(s)
        assert runs[0].status == "ok"
        assert all(r.status in ("ok", "interrupted") for r in runs), [r.status for r in runs]
        assert schedule.lock_holder(s) is None
    assert killed_mid_run >= 2  # the trials did interrupt refreshes


def test_lock_held_refresh_exits_naming_the_holder(tmp_path: Path) -> None:
    s = make_archive(tmp_path, days=1, people=2, hours=0.2)
    with schedule.refresh_lock(s, command="treadmap serve (scheduled refresh)"):
        r = subprocess.run(_refresh_cmd(s.state), env=_env(), capture_output=True, text=True,
                           check=False, timeout=300)
        assert r.returncode == LockHeldError.exit_code
        assert f"pid {os.getpid()}" in r.stderr and "treadmap serve (scheduled refresh)" in r.stderr
        assert "Traceback" not in r.stderr


def test_corrupt_and_truncated_archive_days_are_reported_rest_processed(tmp_path: Path) -> None:
    s = make_archive(tmp_path, days=4, people=4, hours=0.5)
    trunc = day_file(s.state, "2026-03-03")
    trunc.write_bytes(trunc.read_bytes()[: trunc.stat().st_size // 3])
    garbage = day_file(s.state, "2026-03-04")
    garbage.write_bytes(b"PAR1 this is not parquet at all" * 10)
    result = pipeline.refresh(s, publish=False)
    assert result.days_processed == ["2026-03-02", "2026-03-05"]
    assert result.days_in_epoch == ["2026-03-02", "2026-03-05"]
    text = "\n".join(result.problems)
    assert str(trunc) in text and str(garbage) in text
    assert result.epoch == "2026-03-02..2026-03-05" and result.counts["regions"] >= 1
    runs = schedule.last_runs(s)
    assert runs[0].status == "ok" and runs[0].days == 2 and "2026-03-03" in (runs[0].note or "")


def test_empty_day_and_gap_are_harmless(tmp_path: Path) -> None:
    s = make_archive(tmp_path, days=2, people=4, hours=0.5, first="2026-03-02")
    more = make_archive(tmp_path / "more", days=1, people=4, hours=0.5, first="2026-03-06", seed=5)
    ingest_paths(s, sorted((more.state.parent / "in").glob("*.parquet")))  # a 3-day gap
    empty = day_file(s.state, "2026-03-04")  # a day partition with no rows
    empty.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pq.read_table(day_file(s.state, "2026-03-02")).slice(0, 0), empty)
    result = pipeline.refresh(s, publish=False)
    assert result.epoch == "2026-03-02..2026-03-06"
    assert "2026-03-04" in result.days_processed
    assert result.counts["regions"] >= 1


def test_single_sighting_person_is_processed(tmp_path: Path) -> None:
    s = make_archive(tmp_path, days=1, people=4, hours=0.5)
    lone = tmp_path / "lone.csv"
    lone.write_text("person,t,x,y\nvisitor-7,2026-03-02T09:00:00Z,2.0,2.0\n")
    rep = ingest_paths(s, [lone])
    assert rep.accepted == 1
    result = pipeline.refresh(s, publish=False)
    assert result.epoch == "2026-03-02..2026-03-02" and not result.problems


def test_future_timestamps_are_quarantined_and_do_not_move_the_epoch(tmp_path: Path) -> None:
    s = make_archive(tmp_path, days=2, people=3, hours=0.3)
    skew = tmp_path / "skew.parquet"
    pq.write_table(office_day(np.random.default_rng(9), people=2, hours=0.1, day="2099-03-02"),
                   skew)
    rep = ingest_paths(s, [skew])
    assert rep.accepted == 0 and rep.reasons["future_time"] > 0
    assert pipeline.refresh(s, publish=False).epoch == "2026-03-02..2026-03-03"


def test_millimetre_coordinates_are_rejected_with_a_clear_reason(tmp_path: Path) -> None:
    s = make_archive(tmp_path, days=1, people=3, hours=0.3)
    t = office_day(np.random.default_rng(3), people=2, hours=0.2, day="2026-03-03")
    mm = t.set_column(2, "x", pa.compute.multiply(t["x"], 1000.0)) \
          .set_column(3, "y", pa.compute.multiply(t["y"], 1000.0))
    f = tmp_path / "mm.parquet"
    pq.write_table(mm, f)
    rep = ingest_paths(s, [f])
    assert rep.accepted == 0
    assert any("unit" in reason for reason in rep.reasons)
