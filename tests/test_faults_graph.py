"""Neo4j down or refusing: the epoch is computed and kept pending, an alert is raised, and it is
published (with its change nodes) on the next run — against the REAL managed Neo4j."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from test_drift import building
from test_faults import make_archive
from treadmap import drift, pipeline, schedule, server, state
from treadmap.config import Settings

pytestmark = pytest.mark.neo4j


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_graph_down_keeps_epoch_pending_alerts_and_publishes_next_run(
    tmp_path: Path, neo4j_settings: Settings, world_client: object
) -> None:
    info = server.status(neo4j_settings)
    assert info is not None
    s = make_archive(tmp_path, days=2, people=4, hours=0.4)
    s.alerts.jsonl = "alerts.jsonl"
    s.neo4j.uri = f"bolt://127.0.0.1:{_closed_port()}"
    first = pipeline.refresh(s, publish=True)
    assert first.epoch is not None and first.pending == [first.epoch] and not first.published
    assert any("kept pending" in p for p in first.problems)
    alerts = [json.loads(x) for x in (s.state / "alerts.jsonl").read_text().splitlines()]
    assert [a["type"] for a in alerts] == ["graph_unavailable"]
    assert alerts[0]["detail"]["pending"] == [first.epoch]
    with state.connect(s.state) as con:
        (rec,) = state.epochs(con)
        assert rec.epoch == first.epoch and not rec.published
        # a change confirmed for this epoch while the graph was down waits for the graph too
        ev = drift.diff_epochs(building("e0"), building(first.epoch, doors=("AC", "BC")),
                               min_overlap=0.5)
        drift.store_changes(con, ev)
        drift.mark_delivered(con, [drift.change_id(e) for e in ev])
    runs = schedule.last_runs(s)
    assert runs[0].status == "ok" and runs[0].counts["pending"] == 1

    # the graph is back: the next run publishes the pending epoch and its change nodes
    s.neo4j.uri = info.uri
    second = pipeline.refresh(s, publish=True)
    assert second.published and second.pending == []
    cur = world_client.current_epoch()  # type: ignore[attr-defined]
    assert cur is not None and cur["epoch"] == first.epoch
    with world_client.session(read=True) as session:  # type: ignore[attr-defined]
        rows = drift.graph_changes(session)
    assert [(r["type"], r["epoch"], r["previousEpoch"]) for r in rows] \
        == [("doorway_closed", first.epoch, None)]  # e0 is not an epoch of this graph
    assert rows[0]["subjects"][0]["id"] == "dAB" and "Kitchen" in rows[0]["message"]
    with state.connect(s.state) as con:
        assert drift.ungraphed(con) == []
        assert all(e.published for e in state.epochs(con))
    # nothing lost, nothing twice: a third run changes nothing in the graph
    before = world_client.dump()  # type: ignore[attr-defined]
    pipeline.refresh(s, publish=True)
    assert world_client.dump() == before  # type: ignore[attr-defined]
