"""The face treadmap shows the context-aware middleware: one small object.

The middleware finds it through the entry point group ``worldmodel.plugins`` (name
``treadmap``) and gets:

* :meth:`TreadmapPlugin.start` / :meth:`TreadmapPlugin.stop` — the refresh scheduler (cron from
  ``[schedule]``, UTC), either as a thread in the middleware's process (``mode="thread"``, the
  refresh itself still runs as a subprocess) or as a child process ``treadmap serve``
  (``mode="process"``);
* :meth:`TreadmapPlugin.refresh` — one refresh now, in this process, under the shared refresh
  lock;
* :attr:`TreadmapPlugin.world` — the world-model query client (:mod:`treadmap.world`), opened on
  first use;
* :meth:`TreadmapPlugin.subscribe` — a callback for every change event (:mod:`treadmap.drift`)
  that a refresh alerts, whichever process ran it (events are read back from the state).

Examples
--------
>>> from importlib.metadata import entry_points
>>> (ep,) = entry_points(group="worldmodel.plugins", name="treadmap")
>>> Plugin = ep.load()
>>> plugin = Plugin(state="/var/lib/treadmap")                     # doctest: +SKIP
>>> unsubscribe = plugin.subscribe(lambda e: print(e.type, e.message))  # doctest: +SKIP
>>> plugin.start()                         # nightly refresh at 02:00 UTC  # doctest: +SKIP
>>> plugin.world.can_reach("Kitchen", "Room 12").reachable        # doctest: +SKIP
True
>>> plugin.refresh(publish=True)            # or refresh right now      # doctest: +SKIP
>>> plugin.stop()                                                  # doctest: +SKIP
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import logging
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

from treadmap.config import Settings, load_settings
from treadmap.drift import ChangeEvent

log = logging.getLogger("treadmap.plugin")

Callback = Callable[[ChangeEvent], Any]


class TreadmapPlugin:
    """treadmap as a world-model plugin of the middleware.

    Parameters
    ----------
    settings : Settings, optional
        Loaded settings; default ``load_settings(config, state=state)``.
    config : path, optional
        ``treadmap.toml`` to read (default ``./treadmap.toml`` when present).
    state : path, optional
        State directory (default from the configuration / ``TREADMAP_STATE``).
    mode : {"thread", "process"}
        Where :meth:`start` runs the scheduler.
    poll_seconds : float
        In ``process`` mode, how often new change events are looked for.
    """

    name = "treadmap"

    def __init__(
        self,
        settings: Settings | None = None,
        *,
        config: str | Path | None = None,
        state: str | Path | None = None,
        mode: Literal["thread", "process"] = "thread",
        poll_seconds: float = 5.0,
    ) -> None:
        if settings is None:
            settings = load_settings(config if config is not None else "treadmap.toml",
                                     state=state)
        elif state is not None:
            settings.state = Path(state)
        if mode not in ("thread", "process"):
            raise ValueError(f"mode must be 'thread' or 'process', not {mode!r}")
        self.settings = settings
        self.mode = mode
        self.poll_seconds = poll_seconds
        self._subscribers: list[Callback] = []
        self._lock = threading.RLock()
        self._seen: set[str] = set()
        self._since: dt.datetime | None = None
        self._scheduler: Any = None
        self._child: subprocess.Popen[bytes] | None = None
        self._job: subprocess.Popen[str] | None = None
        self._poller: threading.Thread | None = None
        self._stop = threading.Event()
        self._world: Any = None

    # ---- events ------------------------------------------------------------------------------

    def subscribe(self, callback: Callback) -> Callable[[], None]:
        """Call *callback* with every change event alerted from now on; returns an unsubscribe.

        Events recorded before the first subscription (or before :meth:`start`) are not
        replayed.
        """
        with self._lock:
            self._mark_start()
            self._subscribers.append(callback)

        def unsubscribe() -> None:
            with self._lock:
                if callback in self._subscribers:
                    self._subscribers.remove(callback)

        return unsubscribe

    def _mark_start(self) -> None:
        if self._since is None:
            self._since = dt.datetime.now(dt.UTC)

    def _changes(self) -> list[tuple[str, ChangeEvent]] | None:
        """Stored changes recorded since the first subscription; ``None`` while a refresh holds
        the refresh lock (the epoch state is not opened under a running refresh)."""
        from treadmap import drift, resources, state
        from treadmap.schedule import lock_holder

        if not state.db_path(self.settings.state).exists():
            return []
        if lock_holder(self.settings) is not None:
            return None
        with state.connect(self.settings.state) as con:
            drift.ensure_tables(con)
            rows = con.execute(resources.statement("drift", "changes_all")).fetchall()
        since = self._since
        return [(str(i), ChangeEvent.from_json(json.loads(e))) for i, e, at in rows
                if since is None or at is None or at >= since]

    def deliver_new_events(self) -> list[ChangeEvent]:
        """Pass change events stored since the last call to the subscribers; return them.

        Nothing is delivered (and nothing lost) while a refresh is running; the events come
        with the next call.
        """
        with self._lock:
            self._mark_start()
            found = self._changes()
            if not found:
                return []
            new = [(i, e) for i, e in found if i not in self._seen]
            self._seen.update(i for i, _ in new)
            subs = list(self._subscribers)
        for _, e in new:
            for cb in subs:
                try:
                    cb(e)
                except Exception as exc:  # a subscriber's bug must not stop the others
                    log.error("change subscriber %r failed: %s", cb, exc)
        return [e for _, e in new]

    # ---- refresh -----------------------------------------------------------------------------

    def refresh(self, **options: Any) -> Any:
        """Run one refresh now in this process (``pipeline.refresh``) and deliver its events.

        Keyword options are those of :func:`treadmap.pipeline.refresh` (``until``,
        ``epoch_days``, ``publish``). Raises :class:`~treadmap.errors.LockHeldError` when a
        refresh is already running and ``[schedule] lock_timeout`` is 0.
        """
        from treadmap import pipeline

        with self._lock:
            self._mark_start()
        result = pipeline.refresh(self.settings, **options)
        self.deliver_new_events()
        return result

    def _scheduled_job(self) -> Any:
        from treadmap.schedule import run_refresh_subprocess

        def keep(proc: subprocess.Popen[str]) -> None:
            self._job = proc

        try:
            return run_refresh_subprocess(self.settings, trigger="plugin", on_start=keep)
        finally:
            self._job = None
            self.deliver_new_events()

    # ---- scheduler ---------------------------------------------------------------------------

    @property
    def running(self) -> bool:
        """Whether the scheduler is running."""
        if self.mode == "thread":
            return self._scheduler is not None and bool(self._scheduler.running)
        return self._child is not None and self._child.poll() is None

    def start(self, *, run_now: bool = False) -> None:
        """Start the refresh scheduler (no-op when running).

        Parameters
        ----------
        run_now : bool
            Also refresh once right away.
        """
        from treadmap.schedule import build_scheduler

        with self._lock:
            if self.running:
                return
            self._mark_start()
            self._stop.clear()
            if self.mode == "thread":
                self._scheduler = build_scheduler(self.settings, blocking=False,
                                                  job=self._scheduled_job, run_now=run_now)
                self._scheduler.start()
                return
            cmd = [sys.executable, "-m", "treadmap"]
            if self.settings.source is not None:
                cmd += ["--config", str(self.settings.source)]
            cmd += ["--state", str(self.settings.state), "serve"]
            if run_now:
                cmd.append("--now")
            self._child = subprocess.Popen(cmd, start_new_session=True)
            self._poller = threading.Thread(target=self._poll, name="treadmap-events",
                                            daemon=True)
            self._poller.start()

    def _poll(self) -> None:
        while not self._stop.wait(self.poll_seconds):
            try:
                self.deliver_new_events()
            except Exception as exc:  # the state may be busy; try again next time
                log.debug("event poll failed: %s", exc)

    def stop(self, *, timeout: float = 30.0) -> None:
        """Stop the scheduler; a refresh in progress is terminated (SIGTERM) and left to the
        next run to redo (a refresh is safe to interrupt)."""
        with self._lock:  # take the handles; wait outside the lock (the job thread needs it)
            self._stop.set()
            sched, self._scheduler = self._scheduler, None
            child, self._child = self._child, None
            poller, self._poller = self._poller, None
        if sched is not None:
            job = self._job
            if job is not None and job.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(job.pid, signal.SIGTERM)
            sched.shutdown(wait=True)
        if child is not None and child.poll() is None:
            child.send_signal(signal.SIGTERM)
            try:
                child.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
        if poller is not None:
            poller.join(timeout=timeout)
        self.deliver_new_events()

    # ---- the world model --------------------------------------------------------------------

    @property
    def world(self) -> Any:
        """The world-model query client (:class:`treadmap.world.WorldClient`), opened lazily."""
        with self._lock:
            if self._world is None:
                from treadmap import world

                self._world = world.connect(self.settings)
            return self._world

    def close(self) -> None:
        """Stop the scheduler and close the world client."""
        self.stop()
        with self._lock:
            if self._world is not None:
                self._world.close()
                self._world = None

    def __enter__(self) -> TreadmapPlugin:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
