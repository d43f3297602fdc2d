"""Scheduler, refresh lock, run records and retention (treadmap.schedule)."""

from __future__ import annotations

import datetime as dt
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from treadmap import schedule
from treadmap.config import Settings, load_settings
from treadmap.errors import LockHeldError

UTC = dt.UTC


def _settings(tmp_path: Path, **env: str) -> Settings:
    return load_settings(None, env={f"TREADMAP_{k.upper()}": v for k, v in env.items()},
                         state=tmp_path / "state")


def _hold_lock_in_child(settings: Settings, *, seconds: float) -> subprocess.Popen[str]:
    """Another process takes the refresh lock and says so on stdout."""
    code = textwrap.dedent(f"""
        import sys, time
        from treadmap.config import load_settings
        from treadmap.schedule import refresh_lock
        s = load_settings(None, env={{}}, state={str(settings.state)!r})
        with refresh_lock(s, command="treadmap refresh (test child)"):
            print("held", flush=True)
            time.sleep({seconds})
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_second_caller_is_told_who_holds_the_lock(tmp_path: Path) -> None:
    s = _settings(tmp_path)
    with _hold_lock_in_child(s, seconds=30) as child:  # closes its stdout, waits
        try:
            holder = schedule.lock_holder(s)
            assert holder is not None and holder["pid"] == child.pid
            who = rf"pid {child.pid} on .* running `treadmap refresh \(test child\)` since"
            with pytest.raises(LockHeldError, match=who), schedule.refresh_lock(s, wait=False):
                pass
            t0 = time.monotonic()
            with pytest.raises(LockHeldError, match="gave up after waiting 0.5 s"), \
                    schedule.refresh_lock(s, wait=True, timeout=0.5):
                pass
            assert time.monotonic() - t0 >= 0.45
        finally:
            child.kill()
    # killed holder (SIGKILL): the OS released the lock; the stale holder file is not a holder
    assert schedule.lock_holder(s) is None
    with schedule.refresh_lock(s, wait=False, command="me") as h:
        assert h["pid"] == os.getpid()
        assert schedule.lock_holder(s) == h
    assert schedule.lock_holder(s) is None


def test_waiting_caller_gets_the_lock_when_released(tmp_path: Path) -> None:
    s = _settings(tmp_path)
    with _hold_lock_in_child(s, seconds=0.8):
        t0 = time.monotonic()
        with schedule.refresh_lock(s, wait=True, timeout=20):
            waited = time.monotonic() - t0
        assert 0.2 < waited < 20


def test_record_run_ok_failed_and_interrupted(tmp_path: Path) -> None:
    s = _settings(tmp_path)
    with schedule.record_run(s, trigger="manual") as run:
        run.update(days=["2026-01-01", "2026-01-02"], sightings=1234)
        run.update(epoch="2026-01-01..2026-01-02", counts={"regions": 3, "doorways": 2})
    with pytest.raises(ValueError, match="boom"), schedule.record_run(s) as run:
        run.update(days=1)
        raise ValueError("boom")
    # a run whose process is killed -9 in the middle
    code = textwrap.dedent(f"""
        import os, signal
        from treadmap.config import load_settings
        from treadmap.schedule import record_run
        s = load_settings(None, env={{}}, state={str(s.state)!r})
        with record_run(s, trigger="schedule") as run:
            run.update(days=5)
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    r = subprocess.run([sys.executable, "-c", code], check=False)
    assert r.returncode == -signal.SIGKILL
    runs = schedule.last_runs(s)
    assert [x.status for x in runs] == ["running", "failed", "ok"]
    assert schedule.mark_interrupted(s) == 1
    runs = schedule.last_runs(s)
    assert [x.status for x in runs] == ["interrupted", "failed", "ok"]
    killed, failed, ok = runs
    assert killed.trigger == "schedule" and killed.days == 5 and "killed" in (killed.error or "")
    assert failed.error == "ValueError: boom" and failed.days == 1
    assert ok.days == 2 and ok.sightings == 1234 and ok.epoch == "2026-01-01..2026-01-02"
    assert ok.counts == {"doorways": 2, "regions": 3} and ok.error is None
    assert ok.ended is not None and ok.ended >= ok.started


def _write_day(state: Path, day: str, *, votes: bool) -> None:
    a = state / "archive" / f"day={day}"
    a.mkdir(parents=True)
    pq.write_table(pa.table({"person": ["0123456789abcdef"], "x": [1.0]}), a / "sightings.parquet")
    if votes:
        v = state / "votes" / f"day={day}"
        v.mkdir(parents=True)
        pq.write_table(pa.table({"ix": [1]}), v / "edges.parquet")
        pq.write_table(pa.table({"ix": [1]}), v / "cells.parquet")
        (v / "meta.json").write_text("{}")


def test_retention_deletes_old_raw_days_keeps_votes(tmp_path: Path) -> None:
    s = _settings(tmp_path, retention_raw_days="10")
    for day, votes in [("2026-01-01", True), ("2026-01-05", False), ("2026-01-20", True),
                       ("2026-01-25", True)]:
        _write_day(s.state, day, votes=votes)
    rep = schedule.apply_retention(s, today=dt.date(2026, 1, 25))
    assert rep.cutoff == "2026-01-15"
    assert rep.deleted == ["2026-01-01"]
    assert rep.kept_without_votes == ["2026-01-05"]
    assert not (s.state / "archive" / "day=2026-01-01").exists()
    assert (s.state / "votes" / "day=2026-01-01" / "edges.parquet").is_file()
    assert (s.state / "archive" / "day=2026-01-20" / "sightings.parquet").is_file()
    # raw_days = 0 keeps everything
    s0 = _settings(tmp_path)
    assert schedule.apply_retention(s0, today=dt.date(2030, 1, 1)).deleted == []


def test_missed_fire_is_found_within_grace_only() -> None:
    s = load_settings(None, env={"TREADMAP_SCHEDULE_MISFIRE_GRACE_HOURS": "6"})
    now = dt.datetime(2026, 3, 10, 5, 0, tzinfo=UTC)
    assert schedule.missed_fire(s, last_run=None, now=now) == dt.datetime(2026, 3, 10, 2, 0,
                                                                          tzinfo=UTC)
    ran = dt.datetime(2026, 3, 10, 2, 0, 3, tzinfo=UTC)
    assert schedule.missed_fire(s, last_run=ran, now=now) is None
    yesterday = dt.datetime(2026, 3, 9, 2, 0, tzinfo=UTC)
    assert schedule.missed_fire(s, last_run=yesterday, now=now) is not None
    late = dt.datetime(2026, 3, 10, 9, 0, tzinfo=UTC)  # 7 h after 02:00: beyond the grace
    assert schedule.missed_fire(s, last_run=yesterday, now=late) is None
    assert schedule.next_fire(s, now=now) == dt.datetime(2026, 3, 11, 2, 0, tzinfo=UTC)


def test_bad_cron_is_a_config_error() -> None:
    from treadmap.errors import ConfigError

    s = load_settings(None, env={"TREADMAP_SCHEDULE_CRON": "every night"})
    with pytest.raises(ConfigError, match="schedule"):
        schedule.cron_trigger(s)


def test_scheduler_options_and_catch_up(tmp_path: Path) -> None:
    s = _settings(tmp_path, schedule_cron="0 2 * * *", schedule_misfire_grace_hours="48")
    calls: list[float] = []
    before = dt.datetime.now(UTC)
    sched = schedule.build_scheduler(s, blocking=False, job=lambda: calls.append(1.0))
    # no run recorded yet, and a 02:00 within the last 48 h was missed: catch up once now, as
    # the first run time of the one cron job
    (j,) = sched.get_jobs()
    assert j.id == "refresh"
    assert before <= j.next_run_time <= dt.datetime.now(UTC)
    assert j.coalesce is True and j.max_instances == 1 and j.misfire_grace_time == 48 * 3600
    assert str(j.trigger.timezone) == "UTC"
    sched.start()
    try:
        deadline = time.monotonic() + 10
        while not calls and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        sched.shutdown(wait=True)
    assert calls == [1.0]
    # after a recorded run, nothing is missed
    with schedule.record_run(s):
        pass
    sched = schedule.build_scheduler(s, blocking=False, job=lambda: None)
    (j,) = sched.get_jobs()
    assert j.id == "refresh" and not hasattr(j, "next_run_time")  # the cron trigger decides


def test_stopping_right_after_a_run_now_raises_nothing_in_the_scheduler_thread(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run that ends at once, then shutdown() (the plugin's stop): no JobLookupError in the
    scheduler's thread (a one-off "run now" job used to be removed while shutting down)."""
    import threading

    s = _settings(tmp_path)
    errors: list[BaseException | None] = []
    monkeypatch.setattr(threading, "excepthook", lambda a: errors.append(a.exc_value))
    for _ in range(20):
        ran = threading.Event()
        sched = schedule.build_scheduler(s, blocking=False, job=ran.set, run_now=True,
                                         catch_up=False)
        sched.start()
        assert ran.wait(10)
        sched.shutdown(wait=True)
    assert errors == []


def test_serve_blocking_runs_now_and_stops(tmp_path: Path) -> None:
    s = _settings(tmp_path, schedule_cron="0 2 * * *")
    with schedule.record_run(s):  # nothing missed
        pass
    seen: list[int] = []
    n = schedule.serve(s, run_now=True, max_runs=1, job=lambda: seen.append(os.getpid()))
    assert n == 1 and seen == [os.getpid()]


def test_refresh_command_is_a_module_subprocess(tmp_path: Path) -> None:
    s = _settings(tmp_path)
    cmd = schedule.refresh_command(s, extra=["--no-publish"])
    assert cmd[:3] == [sys.executable, "-m", "treadmap"]
    assert cmd[-3:] == ["refresh", "--json", "--no-publish"]
    assert "--state" in cmd and str(s.state) in cmd


@pytest.mark.slow
def test_cli_serve_runs_a_refresh_and_status_shows_it(tmp_path: Path) -> None:
    """`treadmap serve --now --max-runs 1` really schedules a refresh subprocess."""
    import json as _json

    from test_faults import make_archive

    s = make_archive(tmp_path, days=1, people=2, hours=0.2)
    env = {k: v for k, v in os.environ.items() if not k.startswith("TREADMAP_")}
    env["COLUMNS"] = "200"
    base = [sys.executable, "-m", "treadmap", "--state", str(s.state)]
    served = subprocess.run([*base, "serve", "--now", "--max-runs", "1", "--cron", "0 3 * * *"],
                            env=env, capture_output=True, text=True, timeout=600, check=False)
    assert served.returncode == 0, served.stderr
    assert "scheduler stopped after 1 run(s); last run ok" in served.stdout
    assert "refresh done in" in served.stderr  # structured log line of the job
    st = subprocess.run([*base, "status", "--json"], env=env, capture_output=True, text=True,
                        timeout=120, check=True)
    status = _json.loads(st.stdout)
    (run,) = status["runs"]
    assert run["status"] == "ok" and run["trigger"] == "schedule" and run["days"] == 1
    assert status["epoch"]["epoch"] == run["epoch"] == "2026-03-02..2026-03-02"
    assert status["lock"] is None and status["nextRun"].endswith("T02:00:00+00:00")
    table = subprocess.run([*base, "status"], env=env,
                           capture_output=True, text=True, timeout=120, check=True).stdout
    assert "current epoch: 2026-03-02..2026-03-02" in table and "schedule" in table
