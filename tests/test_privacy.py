"""Privacy scan: no person identifier, raw or pseudonymised, reaches the graph, the exports, the
alerts or the derived state (vote tables, epochs, runs, changes)."""

from __future__ import annotations

import json
import logging
import socket
from pathlib import Path

import duckdb
import pyarrow.parquet as pq
import pytest

from test_alerts import _Hook
from test_faults import make_archive
from treadmap import pipeline, schedule, server, state
from treadmap.config import Settings
from treadmap.export import dumps, to_geojson

RAW_PREFIX = "employee-4711-"


def _identifiers(settings: Settings) -> set[str]:
    """Every pseudonym in the archive plus the raw ids that were ingested."""
    ids: set[str] = set()
    for f in (settings.state / "archive").glob("day=*/sightings.parquet"):
        ids.update(pq.read_table(f, columns=["person"])["person"].to_pylist())
    assert ids and all(len(i) == 16 for i in ids)  # keyed-hash pseudonyms
    return ids | {f"{RAW_PREFIX}{k}" for k in range(10)}


def _scan(text: str, ids: set[str], where: str) -> None:
    found = sorted(i for i in ids if i in text)
    assert not found, f"person identifiers in {where}: {found[:3]}"


def _derived_state_text(settings: Settings) -> str:
    """All tables of the DuckDB state except the input quarantine, plus the vote files."""
    parts = []
    seen: set[str] = set()
    for db in (state.db_path(settings.state), schedule.runs_db_path(settings)):
        with duckdb.connect(str(db), read_only=True) as con:
            tables = [r[0] for r in con.execute("SHOW TABLES").fetchall()]
            seen.update(tables)
            for t in tables:
                if t.startswith("quarantine"):
                    continue
                rows = con.execute(f'SELECT * FROM "{t}"').fetchall()
                parts.append(json.dumps(rows, default=str))
    assert {"epochs", "runs", "changes"} <= seen
    for f in sorted((settings.state / "votes").rglob("*")):
        if f.suffix == ".parquet":
            parts.append(json.dumps(pq.read_table(f).to_pylist(), default=str))
        elif f.is_file():
            parts.append(f.read_text())
    return "\n".join(parts)


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_no_person_ids_in_state_exports_and_alerts(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    import threading
    from http.server import HTTPServer

    s = make_archive(tmp_path, days=2, people=4, hours=0.4, prefix=RAW_PREFIX)
    ids = _identifiers(s)
    handler = type("Hook", (_Hook,), {"calls": [], "fail_first": 0, "status_fail": 503})
    httpd = HTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    s.alerts.jsonl = "alerts.jsonl"
    s.alerts.webhook = f"http://127.0.0.1:{httpd.server_address[1]}/hook"
    s.drift.persist_epochs = 1
    s.neo4j.uri = f"bolt://127.0.0.1:{_closed_port()}"  # graph down: an operational alert
    try:
        with caplog.at_level(logging.INFO):
            pipeline.refresh(s, until="2026-03-02", epoch_days=1, publish=True)
            result = pipeline.refresh(s, until="2026-03-03", epoch_days=1, publish=True)
    finally:
        httpd.shutdown()
        httpd.server_close()
    assert result.pending  # the alert path was really exercised
    alerts = (s.state / "alerts.jsonl").read_text()
    assert "graph_unavailable" in alerts and handler.calls
    _scan(alerts, ids, "the JSON Lines alerts")
    _scan("\n".join(b.decode() for b in handler.calls), ids, "the webhook bodies")
    _scan("\n".join(r.getMessage() + json.dumps(getattr(r, "event", None)) for r in
                    caplog.records), ids, "the logs")
    for epoch in ("2026-03-02..2026-03-02", "2026-03-03..2026-03-03"):
        _scan(dumps(to_geojson(pipeline.load_topology(s, epoch))), ids, f"the export of {epoch}")
    _scan(_derived_state_text(s), ids, "the derived state")


@pytest.mark.neo4j
def test_no_person_ids_in_the_graph(tmp_path: Path, neo4j_settings: Settings,
                                    world_client: object) -> None:
    info = server.status(neo4j_settings)
    assert info is not None
    s = make_archive(tmp_path, days=2, people=4, hours=0.4, prefix=RAW_PREFIX)
    s.neo4j.uri = info.uri
    ids = _identifiers(s)
    result = pipeline.refresh(s, publish=True)
    assert result.published and not result.pending
    dump = "\n".join(world_client.dump())  # type: ignore[attr-defined]
    assert result.epoch is not None and result.epoch in dump
    _scan(dump, ids, "the graph")
