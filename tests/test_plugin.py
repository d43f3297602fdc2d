"""The middleware's face: entry point, start/stop, refresh, subscribe, world (treadmap.plugin)."""

from __future__ import annotations

import time
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from test_alerts import _event
from test_faults import make_archive
from treadmap import drift, schedule, state
from treadmap.config import Settings, load_settings
from treadmap.drift import ChangeEvent
from treadmap.errors import GraphError
from treadmap.plugin import TreadmapPlugin


def _wait_for_run(settings: Settings, *, trigger: str, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        runs = [r for r in schedule.last_runs(settings) if r.trigger == trigger]
        if runs and runs[0].status != "running":
            assert runs[0].status == "ok", runs[0].error
            return
        time.sleep(0.5)
    raise AssertionError(f"no finished {trigger} run within {timeout} s")


def test_entry_point_loads_the_plugin(tmp_path: Path) -> None:
    (ep,) = entry_points(group="worldmodel.plugins", name="treadmap")
    cls = ep.load()
    assert cls is TreadmapPlugin
    plugin = cls(state=tmp_path / "state")
    assert plugin.settings.state == tmp_path / "state" and not plugin.running
    assert "subscribe" in (cls.__doc__ or "") + (cls.__module__ and __import__(
        cls.__module__, fromlist=["x"]).__doc__ or "")


def test_subscribers_get_new_events_only(tmp_path: Path) -> None:
    s = load_settings(None, env={}, state=tmp_path / "state")
    with state.connect(s.state) as con:
        drift.store_changes(con, [_event("space_vanished")])  # before subscribing: not replayed
    plugin = TreadmapPlugin(s)
    got: list[ChangeEvent] = []
    unsubscribe = plugin.subscribe(got.append)
    with state.connect(s.state) as con:
        drift.store_changes(con, [_event("doorway_closed")])
    assert [e.type for e in plugin.deliver_new_events()] == ["doorway_closed"]
    assert [e.type for e in got] == ["doorway_closed"]
    assert plugin.deliver_new_events() == []  # delivered once
    unsubscribe()
    with state.connect(s.state) as con:
        drift.store_changes(con, [_event("object_moved")])
    plugin.deliver_new_events()
    assert len(got) == 1


def test_refresh_in_process_is_recorded(tmp_path: Path) -> None:
    s = make_archive(tmp_path, days=1, people=3, hours=0.3)
    plugin = TreadmapPlugin(s)
    result = plugin.refresh(publish=False)
    assert result.epoch == "2026-03-02..2026-03-02"
    (run,) = schedule.last_runs(s)
    assert run.status == "ok" and run.epoch == result.epoch


def test_world_without_a_server_is_a_clear_error(tmp_path: Path) -> None:
    s = load_settings(None, env={}, state=tmp_path / "state")
    with pytest.raises(GraphError, match="no Neo4j server"):
        _ = TreadmapPlugin(s).world


def test_start_thread_runs_a_scheduled_refresh_subprocess_and_stops(tmp_path: Path) -> None:
    s = make_archive(tmp_path, days=1, people=3, hours=0.3)
    with schedule.record_run(s):  # a recent run: no catch-up, only the run_now one
        pass
    plugin = TreadmapPlugin(s, mode="thread")
    plugin.start(run_now=True)
    try:
        assert plugin.running
        _wait_for_run(s, trigger="plugin")
    finally:
        plugin.stop()
    assert not plugin.running
    runs = schedule.last_runs(s)
    assert runs[0].trigger == "plugin" and runs[0].pid is not None
    import os

    assert runs[0].pid != os.getpid()  # the refresh ran in a subprocess


@pytest.mark.slow
def test_start_process_mode_serves_and_stops_on_sigterm(tmp_path: Path) -> None:
    s = make_archive(tmp_path, days=1, people=3, hours=0.3)
    plugin = TreadmapPlugin(s, mode="process", poll_seconds=0.5)
    plugin.start(run_now=True)
    try:
        _wait_for_run(s, trigger="schedule")
        assert plugin.running
    finally:
        plugin.stop(timeout=60)
    assert not plugin.running
