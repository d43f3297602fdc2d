"""Drift inside the refresh: hysteresis state, stored changes, alert delivery (DuckDB state).

Epochs are hand-built topologies stored with :func:`treadmap.state.save_epoch`, so these tests
exercise the refresh's drift and alert steps (``treadmap.pipeline.detect_drift`` then
``deliver_alerts``, as ``pipeline.refresh`` calls them) exactly, independent of the topology
stage.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from test_drift import building
from treadmap import drift, pipeline, state
from treadmap.config import Settings, load_settings
from treadmap.model import Topology
from treadmap.pipeline import RefreshResult


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return load_settings(None, env={"TREADMAP_ALERTS_JSONL": "alerts.jsonl",
                                    "TREADMAP_DRIFT_PERSIST_EPOCHS": "2"},
                         state=tmp_path / "state")


def _store(settings: Settings, topo: Topology, n: int) -> RefreshResult:
    epoch = topo.meta["epoch"]
    with state.connect(settings.state) as con:
        state.save_epoch(con, topo, epoch=epoch, valid_from=f"2026-01-{n:02d}",
                         valid_to=f"2026-01-{n + 6:02d}")
    return RefreshResult(epoch=epoch)


def _drift_step(settings: Settings, result: RefreshResult) -> tuple[list[drift.ChangeEvent], int]:
    """The refresh's steps after storing an epoch (no graph): the changes it confirmed, and how
    many stored changes were delivered to the sinks."""
    assert result.epoch is not None
    changes = pipeline.detect_drift(settings, result.epoch)
    return changes, pipeline.deliver_alerts(settings, result)


def _alerts(settings: Settings) -> list[dict]:
    p = settings.state / "alerts.jsonl"
    return [json.loads(line) for line in p.read_text().splitlines()] if p.exists() else []


def test_change_alerted_once_after_persisting(settings: Settings) -> None:
    closed = ("AC", "BC")
    seq = [building("e1"), building("e2", doors=closed), building("e3", doors=closed, prefix="x"),
           building("e4", doors=closed), building("e5", doors=closed, dx=0.1)]
    got = []
    for n, topo in enumerate(seq, start=1):
        changes, _ = _drift_step(settings, _store(settings, topo, n))
        got.append([e.type for e in changes])
    assert got == [[], [], ["doorway_closed"], [], []]
    (a,) = _alerts(settings)
    assert a["type"] == "doorway_closed" and a["epoch"] == "e3" and a["previousEpoch"] == "e1"
    assert a["detail"]["firstSeenEpoch"] == "e2"
    with state.connect(settings.state) as con:
        stored = drift.stored_changes(con)
        assert [e.to_json() for e in stored] == [a]
        assert drift.undelivered(con) == []
        assert [e.type for _, e in drift.ungraphed(con)] == ["doorway_closed"]


def test_noise_for_one_epoch_is_not_alerted(settings: Settings) -> None:
    seq = [building("e1"), building("e2", table_at=(8.5, 4.5)), building("e3"), building("e4")]
    for n, topo in enumerate(seq, start=1):
        assert _drift_step(settings, _store(settings, topo, n))[0] == []
    assert _alerts(settings) == []


def test_rerun_of_the_same_epoch_changes_nothing(settings: Settings) -> None:
    closed = ("AC", "BC")
    for n, topo in enumerate([building("e1"), building("e2", doors=closed)], start=1):
        _drift_step(settings, _store(settings, topo, n))
    r3 = _store(settings, building("e3", doors=closed), 3)
    assert [e.type for e in _drift_step(settings, r3)[0]] == ["doorway_closed"]
    assert _drift_step(settings, r3) == ([], 0)
    assert len(_alerts(settings)) == 1


def test_confirmed_but_undelivered_changes_are_delivered_by_the_next_run(
    settings: Settings,
) -> None:
    """A refresh killed between storing a change and delivering it: the next run delivers."""
    closed = ("AC", "BC")
    for n, topo in enumerate([building("e1"), building("e2", doors=closed)], start=1):
        _drift_step(settings, _store(settings, topo, n))
    r3 = _store(settings, building("e3", doors=closed), 3)
    with state.connect(settings.state) as con:  # the drift step only (then "killed")
        confirmed = drift.observe_epoch(settings, con, "e3")
    assert [e.type for e in confirmed] == ["doorway_closed"]
    assert _alerts(settings) == []
    assert _drift_step(settings, r3) == ([], 1)  # the next run, same epoch
    assert [a["type"] for a in _alerts(settings)] == ["doorway_closed"]


def test_graph_unavailable_raises_an_operational_alert(settings: Settings) -> None:
    r = _store(settings, building("e1"), 1)
    r.pending = ["e1"]
    pipeline.alert_graph_unavailable(settings, r)
    (a,) = _alerts(settings)
    assert a["type"] == "graph_unavailable" and a["detail"]["pending"] == ["e1"]
    assert a["previousEpoch"] is None and a["subjects"] == []
