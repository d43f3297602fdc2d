"""Alert sinks: log, JSON Lines, a real loopback webhook, entry points, subscribers."""

from __future__ import annotations

import json
import logging
import sys
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path

import pytest

from treadmap import alerts
from treadmap.alerts import JsonlSink, LogSink, WebhookError, WebhookSink, dispatch, subscribe
from treadmap.config import load_settings
from treadmap.drift import ChangeEvent, Subject


def _event(kind: str = "doorway_closed") -> ChangeEvent:
    return ChangeEvent(
        kind, "2026-01-02..2026-01-28", "2026-01-01..2026-01-27",
        (Subject("d7", "doorway", None, "2026-01-01..2026-01-27"),
         Subject("r1", "space", "Kitchen", "2026-01-01..2026-01-27")),
        (4.0, 2.5), {"message": "the doorway between Kitchen and Room 12 is no longer used",
                     "widthM": 0.9},
    )


class _Hook(BaseHTTPRequestHandler):
    fail_first = 0
    status_fail = 503
    calls: list[bytes] = []
    lock = threading.Lock()

    def do_POST(self) -> None:  # noqa: N802
        body = self.rfile.read(int(self.headers["Content-Length"]))
        with self.lock:
            type(self).calls.append(body)
            n = len(type(self).calls)
        code = self.status_fail if n <= self.fail_first else 200
        self.send_response(code)
        self.send_header("Content-Length", "0")
        self.end_headers()

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002
        pass


@pytest.fixture
def hook() -> Iterator[tuple[str, type[_Hook]]]:
    handler = type("Hook", (_Hook,), {"calls": [], "fail_first": 0, "status_fail": 503})
    server = HTTPServer(("127.0.0.1", 0), handler)
    t = threading.Thread(target=server.serve_forever, daemon=True)
    t.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/hook", handler
    finally:
        server.shutdown()
        server.server_close()


def test_jsonl_sink_writes_one_object_per_event_with_exact_keys(tmp_path: Path) -> None:
    path = tmp_path / "a" / "alerts.jsonl"
    JsonlSink(path).deliver([_event(), _event("object_moved")])
    JsonlSink(path).deliver([_event("space_vanished")])
    lines = path.read_text().splitlines()
    assert len(lines) == 3
    objs = [json.loads(line) for line in lines]
    assert [o["type"] for o in objs] == ["doorway_closed", "object_moved", "space_vanished"]
    for o in objs:
        assert set(o) == {"type", "epoch", "previousEpoch", "subjects", "position", "detail"}
    assert objs[0]["previousEpoch"] == "2026-01-01..2026-01-27"
    assert objs[0]["subjects"][1] == {"id": "r1", "kind": "space", "label": "Kitchen",
                                      "epoch": "2026-01-01..2026-01-27"}
    assert objs[0]["position"] == [4.0, 2.5]


def test_log_sink_is_structured(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="treadmap.alerts"):
        LogSink().deliver([_event()])
    (rec,) = [r for r in caplog.records if r.name == "treadmap.alerts"]
    assert rec.getMessage().startswith("doorway_closed: the doorway between Kitchen")
    assert rec.event["type"] == "doorway_closed"  # type: ignore[attr-defined]


def test_webhook_retries_with_backoff_until_success(hook: tuple[str, type[_Hook]]) -> None:
    url, handler = hook
    handler.fail_first = 2
    delays: list[float] = []
    sink = WebhookSink(url, retries=3, backoff=0.05, sleep=delays.append)
    sink.deliver([_event()])
    assert len(handler.calls) == 3
    assert delays == [0.05, 0.1]
    assert all(json.loads(b) == _event().to_json() for b in handler.calls)


def test_webhook_gives_up_after_retries(hook: tuple[str, type[_Hook]]) -> None:
    url, handler = hook
    handler.fail_first = 100
    delays: list[float] = []
    with pytest.raises(WebhookError, match="failed after 3 attempts: HTTP 503"):
        WebhookSink(url, retries=2, backoff=0.01, sleep=delays.append).post(b"{}")
    assert len(handler.calls) == 3 and delays == [0.01, 0.02]


def test_webhook_client_error_is_not_retried(hook: tuple[str, type[_Hook]]) -> None:
    url, handler = hook
    handler.fail_first, handler.status_fail = 100, 400
    with pytest.raises(WebhookError, match="HTTP 400"):
        WebhookSink(url, retries=3, backoff=0.01, sleep=lambda s: None).post(b"{}")
    assert len(handler.calls) == 1


def test_webhook_connection_refused_is_retried_then_reported(tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    delays: list[float] = []
    sink = WebhookSink(f"http://127.0.0.1:{port}/hook", retries=2, backoff=0.01,
                       sleep=delays.append, timeout=2)
    with pytest.raises(WebhookError, match="1 of 1 events not delivered"):
        sink.deliver([_event()])
    assert delays == [0.01, 0.02]


def test_dispatch_uses_configured_sinks_and_survives_a_failing_one(
    tmp_path: Path, hook: tuple[str, type[_Hook]]
) -> None:
    url, handler = hook
    handler.fail_first = 1
    s = load_settings(None, env={"TREADMAP_ALERTS_JSONL": "alerts.jsonl",
                                 "TREADMAP_ALERTS_WEBHOOK": url}, state=tmp_path)
    got: list[ChangeEvent] = []
    unsubscribe = subscribe(got.append)

    def broken(e: ChangeEvent) -> None:
        raise RuntimeError("subscriber bug")

    un2 = subscribe(broken)
    try:
        report = dispatch(s, [_event()], entry_points=False)
    finally:
        unsubscribe()
        un2()
    assert (tmp_path / "alerts.jsonl").read_text().count("\n") == 1
    assert len(handler.calls) == 2  # one failure, one retry that succeeded
    assert got == [_event()]
    assert "log" in report.delivered and "jsonl" in report.delivered
    assert "webhook" in report.delivered
    assert list(report.failed.values()) == ["subscriber bug"]
    assert not report.ok
    # unsubscribed: no more calls
    dispatch(s, [_event()], sinks=[], entry_points=False)
    assert len(got) == 1


def test_entry_point_subscriber_is_loaded(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A real installed-distribution entry point (a .dist-info on sys.path)."""
    pkg = tmp_path / "site"
    (pkg / "mwsub").mkdir(parents=True)
    (pkg / "mwsub" / "__init__.py").write_text(
        "RECEIVED = []\n\ndef on_change(event):\n    RECEIVED.append(event.to_json())\n")
    dist = pkg / "mwsub-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: mwsub\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[treadmap.alerts]\nmw = mwsub:on_change\n")
    monkeypatch.syspath_prepend(str(pkg))
    found = alerts.entry_point_subscribers()
    assert [n for n, _ in found] == ["entry point mw"]
    s = load_settings(None, env={}, state=tmp_path)
    report = dispatch(s, [_event()], sinks=[])
    assert report.delivered == ["entry point mw"]
    received = sys.modules["mwsub"].RECEIVED
    monkeypatch.delitem(sys.modules, "mwsub")
    assert received == [_event().to_json()]


def test_person_subjects_never_reach_sinks(tmp_path: Path) -> None:
    bad = ChangeEvent("space_vanished", "e2", "e1",
                      (Subject("a1b2c3d4e5f60718", "person", None, "e1"),),  # type: ignore[arg-type]
                      None, {"message": "x"})
    s = load_settings(None, env={"TREADMAP_ALERTS_JSONL": "alerts.jsonl"}, state=tmp_path)
    with pytest.raises(ValueError, match="only spaces"):
        dispatch(s, [bad], entry_points=False)
    assert not (tmp_path / "alerts.jsonl").exists()


def test_operational_event_has_the_same_shape() -> None:
    e = alerts.operational_event("graph_unavailable", epoch="e3", message="Neo4j down",
                                 pending=["e3"])
    o = e.to_json()
    assert set(o) == {"type", "epoch", "previousEpoch", "subjects", "position", "detail"}
    assert o["previousEpoch"] is None and o["subjects"] == [] and o["detail"]["pending"] == ["e3"]
