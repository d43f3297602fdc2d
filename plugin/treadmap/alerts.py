"""Deliver change events to the sinks configured in ``[alerts]``.

Sinks
-----
* **log** (``log = true``): one structured record per event on the ``treadmap.alerts`` logger
  (the event object is attached as ``record.event``; the message is its one-line text).
* **JSON Lines** (``jsonl = "alerts.jsonl"``, relative paths are under the state directory): one
  object per line with exactly the keys ``type``, ``epoch``, ``previousEpoch``, ``subjects``,
  ``position``, ``detail``.
* **webhook** (``webhook = "http://127.0.0.1:9000/hook"``): one HTTP ``POST`` per event with the
  same JSON object, retried ``webhook_retries`` times with exponential back-off on connection
  errors, time-outs, HTTP 429 and 5xx.
* **in-process subscribers**: callables registered with :func:`subscribe`, and those advertised
  by installed packages under the entry point group ``treadmap.alerts`` (loaded with
  :mod:`importlib.metadata`), each called with every :class:`~treadmap.drift.ChangeEvent`.

A failing sink never stops the others nor the refresh: :func:`dispatch` returns a
:class:`DeliveryReport` naming what failed.

Privacy: events carry only space, doorway and object ids, labels and positions (see
:mod:`treadmap.drift`); :func:`dispatch` refuses events whose subjects are anything else.

Examples
--------
>>> from treadmap.alerts import subscribe
>>> seen = []
>>> unsubscribe = subscribe(seen.append)
>>> unsubscribe()
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Protocol

from treadmap.config import Settings
from treadmap.drift import ChangeEvent

log = logging.getLogger("treadmap.alerts")

#: The entry point group of in-process alert subscribers.
ENTRY_POINT_GROUP = "treadmap.alerts"

Callback = Callable[[ChangeEvent], Any]

_subscribers: list[Callback] = []
_lock = threading.Lock()


class Sink(Protocol):
    """Something that accepts change events."""

    name: str

    def deliver(self, events: Sequence[ChangeEvent]) -> None:
        """Deliver *events*; raise on failure."""


def event_line(event: ChangeEvent) -> str:
    """The canonical JSON text of *event* (sorted keys, no newline)."""
    return json.dumps(event.to_json(), sort_keys=True, ensure_ascii=False)


@dataclass
class LogSink:
    """Structured log records on the ``treadmap.alerts`` logger."""

    logger: logging.Logger = log
    name: str = "log"

    def deliver(self, events: Sequence[ChangeEvent]) -> None:
        """Log each event at WARNING with the event object in ``record.event``."""
        for e in events:
            self.logger.warning("%s: %s", e.type, e.message,
                                extra={"event": e.to_json(), "event_type": e.type})


@dataclass
class JsonlSink:
    """Append one JSON object per event to a file (flushed and fsynced per batch)."""

    path: Path
    name: str = "jsonl"

    def deliver(self, events: Sequence[ChangeEvent]) -> None:
        """Append *events* to :attr:`path`."""
        if not events:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        text = "".join(event_line(e) + "\n" for e in events)
        with self.path.open("a", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())


class WebhookError(Exception):
    """A webhook POST failed after every retry."""


@dataclass
class WebhookSink:
    """POST each event as JSON to a URL, with retries and exponential back-off.

    Attributes
    ----------
    url : str
    retries : int
        Further attempts after the first (so ``retries + 1`` attempts at most).
    backoff : float
        Delay before the first retry in seconds; doubled for every further retry.
    timeout : float
        Seconds to wait for each response.
    """

    url: str
    retries: int = 3
    backoff: float = 0.5
    timeout: float = 10.0
    name: str = "webhook"
    sleep: Callable[[float], None] = field(default=time.sleep, repr=False)

    def post(self, body: bytes) -> int:
        """POST *body* with retries; return the final HTTP status. Raises :class:`WebhookError`."""
        last: str = ""
        for attempt in range(self.retries + 1):
            if attempt:
                self.sleep(self.backoff * 2 ** (attempt - 1))
            req = urllib.request.Request(
                self.url, data=body, method="POST",
                headers={"Content-Type": "application/json", "User-Agent": "treadmap-alerts"},
            )
            try:
                with urllib.request.urlopen(req, timeout=self.timeout) as resp:  # noqa: S310
                    return int(resp.status)
            except urllib.error.HTTPError as exc:
                last = f"HTTP {exc.code}"
                if exc.code != 429 and exc.code < 500:
                    raise WebhookError(f"{self.url}: {last} (not retried)") from None
            except (urllib.error.URLError, TimeoutError, ConnectionError, OSError) as exc:
                last = str(getattr(exc, "reason", exc))
            log.info("webhook attempt %d of %d failed: %s", attempt + 1, self.retries + 1, last)
        raise WebhookError(f"{self.url}: failed after {self.retries + 1} attempts: {last}")

    def deliver(self, events: Sequence[ChangeEvent]) -> None:
        """POST every event; raise :class:`WebhookError` naming how many failed."""
        failed: list[str] = []
        for e in events:
            try:
                self.post(event_line(e).encode("utf-8"))
            except WebhookError as exc:
                failed.append(str(exc))
        if failed:
            raise WebhookError(f"{len(failed)} of {len(events)} events not delivered: {failed[0]}")


@dataclass
class CallbackSink:
    """Call a Python callable with each event."""

    callback: Callback
    name: str = "callback"

    def deliver(self, events: Sequence[ChangeEvent]) -> None:
        """Call :attr:`callback` for every event."""
        for e in events:
            self.callback(e)


def subscribe(callback: Callback) -> Callable[[], None]:
    """Register *callback* to be called in-process with every delivered event.

    Returns a function that unsubscribes it again.
    """
    with _lock:
        _subscribers.append(callback)

    def unsubscribe() -> None:
        with _lock:
            if callback in _subscribers:
                _subscribers.remove(callback)

    return unsubscribe


def entry_point_subscribers() -> list[tuple[str, Callback]]:
    """Subscribers advertised by installed packages in the ``treadmap.alerts`` group.

    An entry point may name a callable taking one event, or a class/factory returning such a
    callable (anything with a ``__call__`` taking no argument is called once to make it).
    """
    found: list[tuple[str, Callback]] = []
    for ep in sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        try:
            obj = ep.load()
        except Exception as exc:  # a broken third-party plugin must not stop alerts
            log.error("cannot load alert subscriber %s (%s): %s", ep.name, ep.value, exc)
            continue
        if isinstance(obj, type):
            obj = obj()
        found.append((f"entry point {ep.name}", obj))
    return found


def configured_sinks(settings: Settings) -> list[Sink]:
    """The sinks named in ``[alerts]`` (log, jsonl, webhook), in that order."""
    a = settings.alerts
    sinks: list[Sink] = []
    if a.log:
        sinks.append(LogSink())
    if a.jsonl:
        p = Path(a.jsonl)
        sinks.append(JsonlSink(p if p.is_absolute() else settings.state / p))
    if a.webhook:
        sinks.append(WebhookSink(a.webhook, retries=a.webhook_retries))
    return sinks


@dataclass
class DeliveryReport:
    """What :func:`dispatch` delivered."""

    events: int = 0
    delivered: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Whether every sink accepted every event."""
        return not self.failed


_ALLOWED_SUBJECTS = ("space", "doorway", "object")


def _check_privacy(events: Sequence[ChangeEvent]) -> None:
    for e in events:
        for s in e.subjects:
            if s.kind not in _ALLOWED_SUBJECTS:
                raise ValueError(f"alert {e.type} has a {s.kind!r} subject; only spaces, "
                                 "doorways and objects may reach alerts")


def dispatch(
    settings: Settings,
    events: Sequence[ChangeEvent],
    *,
    sinks: Sequence[Sink] | None = None,
    entry_points: bool = True,
) -> DeliveryReport:
    """Deliver *events* to every configured sink and subscriber.

    Parameters
    ----------
    settings : Settings
        ``[alerts]`` selects the sinks (unless *sinks* is given).
    events : sequence of ChangeEvent
    sinks : sequence of Sink, optional
        Use these instead of the configured ones (subscribers are still called).
    entry_points : bool
        Also call the ``treadmap.alerts`` entry point subscribers.
    """
    report = DeliveryReport(events=len(events))
    if not events:
        return report
    _check_privacy(events)
    chosen: list[Sink] = list(configured_sinks(settings) if sinks is None else sinks)
    with _lock:
        subs = list(_subscribers)
    chosen.extend(CallbackSink(cb, name=f"subscriber {getattr(cb, '__qualname__', cb)!s}")
                  for cb in subs)
    if entry_points:
        chosen.extend(CallbackSink(cb, name=name) for name, cb in entry_point_subscribers())
    for sink in chosen:
        try:
            sink.deliver(events)
        except Exception as exc:  # every sink is tried; failures are reported, not raised
            report.failed[sink.name] = str(exc)
            log.error("alert sink %s failed: %s", sink.name, exc)
        else:
            report.delivered.append(sink.name)
    return report


def operational_event(kind: str, *, epoch: str, message: str, **detail: Any) -> ChangeEvent:
    """An alert about the refresh itself (e.g. ``graph_unavailable``) in the event format."""
    return ChangeEvent(kind, epoch, None, (), None, {"message": message, **detail})
