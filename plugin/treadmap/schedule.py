"""The scheduled refresh: one lock, one run at a time, every run recorded.

* :func:`refresh_lock` — the file lock ``<state>/refresh.lock`` shared by ``treadmap refresh``,
  ``treadmap serve`` and the plugin; the holder (pid, host, command, start time) is written to
  ``<state>/refresh.lock.holder.json`` so a second caller can say who holds it, and then waits or
  raises :class:`~treadmap.errors.LockHeldError`. It is an OS lock (``flock``): a killed holder
  releases it with its last file descriptor.
* :func:`record_run` — the ``runs`` table of the DuckDB state (``schemas/runs.sql``): start, end,
  status, days processed, sightings, counts, error. :func:`treadmap.pipeline.refresh` runs its
  steps inside it, and inside the refresh lock.
* :func:`serve` — an APScheduler 3 ``BlockingScheduler`` in UTC with a cron trigger
  (``[schedule] cron``, default nightly 02:00), ``misfire_grace_time`` of hours, ``coalesce`` and
  ``max_instances=1``. Each run is a subprocess (``python -m treadmap refresh``) so the
  scheduler's memory stays small and a crash of the job cannot take the scheduler down. Because
  the job store is in memory, a refresh missed while the machine was off is found from the
  ``runs`` table at start-up and run once (coalesced) when still within the grace time.
* :func:`apply_retention` — deletes raw day partitions older than ``[retention] raw_days`` whose
  daily vote tables exist (the vote tables hold no person data and are kept, so every epoch
  stays reproducible).
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import filelock

from treadmap.config import Settings
from treadmap.errors import ConfigError, LockHeldError

log = logging.getLogger("treadmap.schedule")

UTC = dt.UTC

#: Environment variable telling a refresh subprocess what started it (recorded in ``runs``).
TRIGGER_ENV = "TREADMAP_RUN_TRIGGER"


# --------------------------------------------------------------------------------------------
# The refresh lock
# --------------------------------------------------------------------------------------------


def lock_path(settings: Settings) -> Path:
    """``<state>/refresh.lock``."""
    return settings.state / "refresh.lock"


def holder_path(settings: Settings) -> Path:
    """``<state>/refresh.lock.holder.json``: who holds the refresh lock."""
    return settings.state / "refresh.lock.holder.json"


def lock_holder(settings: Settings) -> dict[str, Any] | None:
    """The recorded holder of the refresh lock, or ``None`` when it is free.

    The lock itself is probed (non-blocking) so a holder file left by a killed process is not
    reported as a live holder.
    """
    path = lock_path(settings)
    if not path.exists():
        return None
    probe = filelock.FileLock(str(path), timeout=0)
    try:
        probe.acquire(timeout=0)
    except filelock.Timeout:
        return _read_holder(settings) or {"pid": None, "host": None, "command": "unknown",
                                          "since": None}
    probe.release()
    return None


def _read_holder(settings: Settings) -> dict[str, Any] | None:
    try:
        data = json.loads(holder_path(settings).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def describe_holder(holder: dict[str, Any] | None) -> str:
    """``pid 123 on host h running `treadmap refresh` since 2026-…`` (or ``unknown``)."""
    if not holder:
        return "an unknown process"
    return (f"pid {holder.get('pid')} on {holder.get('host')} running "
            f"`{holder.get('command')}` since {holder.get('since')}")


def _command_line() -> str:
    argv = [Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "python", *sys.argv[1:]]
    return " ".join(argv)


@contextmanager
def refresh_lock(
    settings: Settings, *, wait: bool = False, timeout: float = -1.0, command: str | None = None
) -> Iterator[dict[str, Any]]:
    """Hold ``<state>/refresh.lock`` for the duration of the block.

    Parameters
    ----------
    wait : bool
        Wait for a holder to finish (up to *timeout* seconds; negative waits for ever) instead
        of failing at once.
    timeout : float
        Longest wait in seconds when *wait* is true.
    command : str, optional
        What to record as the holder's command (default the process's command line).

    Raises
    ------
    LockHeldError
        The lock is held by another refresh (named in the message) and *wait* is false or the
        wait timed out.

    Yields
    ------
    dict
        The holder record written next to the lock.
    """
    settings.state.mkdir(parents=True, exist_ok=True)
    path = lock_path(settings)
    lock = filelock.FileLock(str(path))
    try:
        if wait:
            held = lock_holder(settings)
            if held:
                log.info("refresh lock held by %s; waiting", describe_holder(held))
            lock.acquire(timeout=timeout if timeout >= 0 else -1, poll_interval=0.2)
        else:
            lock.acquire(timeout=0)
    except filelock.Timeout:
        who = describe_holder(_read_holder(settings))
        how = f"gave up after waiting {timeout:g} s" if wait else "not waiting"
        raise LockHeldError(
            f"another refresh holds {path}: {who}; {how} (retry later, or wait for it)"
        ) from None
    holder = {
        "pid": os.getpid(), "host": socket.gethostname(),
        "command": command or _command_line(),
        "since": dt.datetime.now(UTC).isoformat(timespec="seconds"),
    }
    try:
        tmp = holder_path(settings).with_suffix(".tmp")
        tmp.write_text(json.dumps(holder, sort_keys=True), encoding="utf-8")
        os.replace(tmp, holder_path(settings))
        yield holder
    finally:
        try:
            if _read_holder(settings) == holder:
                holder_path(settings).unlink()
        except OSError:
            pass
        lock.release()


# --------------------------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------------------------


def _retrying(open_: Callable[[], Any], *, attempts: int) -> tuple[ExitStack, Any]:
    """Enter the connection context *open_* returns, retrying on DuckDB's cross-process file
    lock (one writing process at a time) with back-off. (The epoch state's
    :func:`treadmap.state.connect` waits for that lock itself.)"""
    import duckdb

    delay = 0.05
    for i in range(attempts):
        stack = ExitStack()
        try:
            return stack, stack.enter_context(open_())
        except duckdb.IOException as exc:
            stack.close()
            if "lock" not in str(exc).lower() or i == attempts - 1:
                raise
        time.sleep(delay)
        delay = min(delay * 1.5, 0.5)
    raise AssertionError("unreachable")


def runs_db_path(settings: Settings) -> Path:
    """``<state>/runs.duckdb``: the run records, apart from the epoch state so that
    ``treadmap status`` never has to open the file a running refresh writes."""
    return settings.state / "runs.duckdb"


@contextmanager
def _runs_db(settings: Settings, *, attempts: int = 80) -> Iterator[Any]:
    """A connection to the runs database with the ``runs`` table (``schemas/runs.sql``)."""
    import duckdb

    from treadmap import resources

    settings.state.mkdir(parents=True, exist_ok=True)

    @contextmanager
    def open_() -> Iterator[Any]:
        con = duckdb.connect(str(runs_db_path(settings)))
        try:
            yield con
        finally:
            con.close()

    stack, con = _retrying(open_, attempts=attempts)
    with stack:
        con.execute(resources.schema("runs", ".sql"))
        yield con


@dataclass
class Run:
    """One refresh run being recorded (see :func:`record_run`)."""

    settings: Settings
    id: str
    started: dt.datetime
    trigger: str
    fields: dict[str, Any] = field(default_factory=dict)

    def update(
        self,
        *,
        days: int | Sequence[str] | None = None,
        sightings: int | None = None,
        epoch: str | None = None,
        counts: dict[str, int] | None = None,
        note: str | None = None,
    ) -> None:
        """Record progress (kept in memory; written when the run ends, and right away)."""
        if days is not None:
            self.fields["days"] = days if isinstance(days, int) else len(days)
        if sightings is not None:
            self.fields["sightings"] = int(sightings)
        if epoch is not None:
            self.fields["epoch"] = epoch
        if counts is not None:
            self.fields["counts"] = dict(counts)
        if note is not None:
            self.fields["note"] = note
        self._write("running", None, None)

    def _write(self, status: str, ended: dt.datetime | None, error: str | None) -> None:
        from treadmap.resources import statement

        f = self.fields
        with _runs_db(self.settings) as con:
            con.execute(statement("runs", "update"), {
                "id": self.id, "status": status, "ended": ended,
                "days": f.get("days"), "sightings": f.get("sightings"),
                "epoch": f.get("epoch"),
                "counts": json.dumps(f.get("counts") or {}, sort_keys=True),
                "note": f.get("note"), "error": error,
            })


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def mark_interrupted(settings: Settings) -> int:
    """Mark runs left ``running`` by a dead process on this host as ``interrupted``.

    Returns how many were marked.
    """
    from treadmap.resources import statement

    host = socket.gethostname()
    n = 0
    with _runs_db(settings) as con:
        rows = con.execute(statement("runs", "running")).fetchall()
        for run_id, pid, run_host in rows:
            if run_host == host and pid is not None and not _pid_alive(int(pid)):
                con.execute(statement("runs", "interrupt"),
                            {"id": run_id, "ended": dt.datetime.now(UTC),
                             "error": f"process {pid} ended without finishing (killed?)"})
                n += 1
    return n


@contextmanager
def record_run(settings: Settings, *, trigger: str | None = None) -> Iterator[Run]:
    """Record one refresh in the ``runs`` table.

    Usage in the pipeline::

        with record_run(settings) as run:
            ...
            run.update(days=days, sightings=n, epoch=epoch, counts=counts)

    The row is inserted as ``running`` when the block starts and finished as ``ok`` or
    ``failed`` (with the error) when it ends; a process killed in between leaves ``running``,
    which the next run turns into ``interrupted``. *trigger* defaults to the
    ``TREADMAP_RUN_TRIGGER`` environment variable (``schedule`` for scheduled runs), else
    ``manual``.
    """
    from treadmap.resources import statement

    mark_interrupted(settings)
    started = dt.datetime.now(UTC)
    run = Run(settings, f"{started:%Y%m%dT%H%M%S%f}-{os.getpid()}", started,
              trigger or os.environ.get(TRIGGER_ENV) or "manual")
    with _runs_db(settings) as con:
        con.execute(statement("runs", "insert"), {
            "id": run.id, "started": started, "trigger": run.trigger, "pid": os.getpid(),
            "host": socket.gethostname(), "command": _command_line(),
        })
    try:
        yield run
    except BaseException as exc:
        msg = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        run._write("failed", dt.datetime.now(UTC), msg)
        raise
    run._write("ok", dt.datetime.now(UTC), None)


@dataclass(slots=True)
class RunRecord:
    """One row of the ``runs`` table."""

    id: str
    started: dt.datetime
    ended: dt.datetime | None
    status: str
    trigger: str
    pid: int | None
    host: str | None
    days: int | None
    sightings: int | None
    epoch: str | None
    counts: dict[str, int]
    note: str | None
    error: str | None

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form (times ISO-8601 UTC)."""
        return {
            "id": self.id, "started": self.started.isoformat(),
            "ended": None if self.ended is None else self.ended.isoformat(),
            "status": self.status, "trigger": self.trigger, "days": self.days,
            "sightings": self.sightings, "epoch": self.epoch, "counts": self.counts,
            "note": self.note, "error": self.error,
        }


def last_runs(settings: Settings, *, limit: int = 10) -> list[RunRecord]:
    """The newest *limit* runs, newest first."""
    from treadmap.resources import statement

    with _runs_db(settings) as con:
        rows = con.execute(statement("runs", "last"), {"limit": limit}).fetchall()
    out = []
    for r in rows:
        out.append(RunRecord(
            id=r[0], started=r[1].astimezone(UTC), ended=None if r[2] is None else
            r[2].astimezone(UTC), status=r[3], trigger=r[4], pid=r[5], host=r[6], days=r[7],
            sightings=r[8], epoch=r[9], counts=json.loads(r[10]) if r[10] else {},
            note=r[11], error=r[12]))
    return out


# --------------------------------------------------------------------------------------------
# Retention
# --------------------------------------------------------------------------------------------


@dataclass(slots=True)
class RetentionReport:
    """What :func:`apply_retention` did."""

    deleted: list[str] = field(default_factory=list)
    kept_without_votes: list[str] = field(default_factory=list)
    cutoff: str | None = None


def apply_retention(settings: Settings, *, today: dt.date | None = None) -> RetentionReport:
    """Delete raw sightings older than ``[retention] raw_days`` days, keep the vote tables.

    A day ``D`` is deleted when ``D < today - raw_days`` (UTC) and its daily vote tables
    (``<state>/votes/day=D/edges.parquet``, ``cells.parquet`` and the completion marker
    ``meta.json``) exist; a day not yet voted is kept and reported. ``raw_days = 0`` keeps all.
    """
    report = RetentionReport()
    keep = settings.retention.raw_days
    if keep <= 0:
        return report
    today = today or dt.datetime.now(UTC).date()
    cutoff = today - dt.timedelta(days=keep)
    report.cutoff = cutoff.isoformat()
    archive = settings.state / "archive"
    if not archive.is_dir():
        return report
    for part in sorted(archive.glob("day=*")):
        day = part.name.removeprefix("day=")
        try:
            when = dt.date.fromisoformat(day)
        except ValueError:
            continue
        if when >= cutoff:
            continue
        votes = settings.state / "votes" / f"day={day}"
        if not all((votes / n).is_file() for n in ("edges.parquet", "cells.parquet", "meta.json")):
            report.kept_without_votes.append(day)
            continue
        shutil.rmtree(part)
        report.deleted.append(day)
        log.info("retention: deleted raw sightings of %s (votes kept)", day)
    return report


# --------------------------------------------------------------------------------------------
# The scheduler
# --------------------------------------------------------------------------------------------


def cron_trigger(settings: Settings) -> Any:
    """The APScheduler cron trigger of ``[schedule] cron`` (UTC)."""
    from apscheduler.triggers.cron import CronTrigger

    try:
        return CronTrigger.from_crontab(settings.schedule.cron, timezone=UTC)
    except ValueError as exc:
        raise ConfigError(f"[schedule] cron = {settings.schedule.cron!r}: {exc}") from None


def next_fire(settings: Settings, *, now: dt.datetime | None = None) -> dt.datetime | None:
    """When the scheduled refresh fires next."""
    now = now or dt.datetime.now(UTC)
    t: dt.datetime | None = cron_trigger(settings).get_next_fire_time(None, now)
    return t


def missed_fire(
    settings: Settings, *, last_run: dt.datetime | None, now: dt.datetime | None = None
) -> dt.datetime | None:
    """The latest scheduled time within the misfire grace before *now* with no run since.

    That is the refresh a machine that was off missed; it is run once (coalesced).
    """
    now = now or dt.datetime.now(UTC)
    grace = dt.timedelta(hours=settings.schedule.misfire_grace_hours)
    trig = cron_trigger(settings)
    t = trig.get_next_fire_time(None, now - grace)
    latest = None
    while t is not None and t <= now:
        latest = t
        t = trig.get_next_fire_time(t, t + dt.timedelta(seconds=1))
    if latest is None or (last_run is not None and last_run >= latest):
        return None
    return latest


def refresh_command(settings: Settings, *, extra: Sequence[str] = ()) -> list[str]:
    """The command line of one refresh subprocess: ``python -m treadmap ... refresh --json``."""
    cmd = [sys.executable, "-m", "treadmap"]
    if settings.source is not None:
        cmd += ["--config", str(settings.source)]
    cmd += ["--state", str(settings.state), "refresh", "--json", *extra]
    return cmd


@dataclass(slots=True)
class JobOutcome:
    """What one scheduled refresh subprocess did."""

    returncode: int
    summary: dict[str, Any] | None
    stderr: str
    seconds: float


def run_refresh_subprocess(
    settings: Settings,
    *,
    extra: Sequence[str] = (),
    trigger: str = "schedule",
    lock_timeout: float | None = None,
    env: dict[str, str] | None = None,
    on_start: Callable[[subprocess.Popen[str]], None] | None = None,
) -> JobOutcome:
    """Run ``treadmap refresh`` as a child process and wait for it.

    Parameters
    ----------
    extra : sequence of str
        Further ``refresh`` options (e.g. ``--no-publish``, ``--epoch-days 7``).
    trigger : str
        Recorded in the run's row (``TREADMAP_RUN_TRIGGER``).
    lock_timeout : float, optional
        Seconds the child waits for a refresh lock held by someone else
        (``TREADMAP_SCHEDULE_LOCK_TIMEOUT``; default the misfire grace time).
    on_start : callable, optional
        Called with the :class:`subprocess.Popen` once started (the plugin uses it to stop).
    """
    cmd = refresh_command(settings, extra=extra)
    child_env = dict(os.environ if env is None else env)
    child_env[TRIGGER_ENV] = trigger
    wait_s = settings.schedule.misfire_grace_hours * 3600 if lock_timeout is None else lock_timeout
    child_env["TREADMAP_SCHEDULE_LOCK_TIMEOUT"] = str(wait_s)
    t0 = time.monotonic()
    log.info("refresh started: %s", " ".join(cmd))
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=child_env, start_new_session=True)
    if on_start is not None:
        on_start(proc)
    out, err = proc.communicate()
    seconds = time.monotonic() - t0
    summary = None
    for line in reversed(out.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                summary = json.loads(line)
            except ValueError:
                continue
            break
    if proc.returncode < 0:
        mark_interrupted(settings)
        log.error("refresh killed by signal %d after %.1f s", -proc.returncode, seconds)
    elif proc.returncode:
        log.error("refresh failed (exit %d) after %.1f s: %s", proc.returncode, seconds,
                  err.strip().splitlines()[-1] if err.strip() else "no message")
    else:
        log.info("refresh done in %.1f s: %s", seconds, json.dumps(summary, sort_keys=True))
    return JobOutcome(proc.returncode, summary, err, seconds)


def _last_start(settings: Settings) -> dt.datetime | None:
    runs = last_runs(settings, limit=1)
    return runs[0].started if runs else None


def build_scheduler(
    settings: Settings,
    *,
    blocking: bool = True,
    job: Callable[[], Any] | None = None,
    run_now: bool = False,
    catch_up: bool = True,
) -> Any:
    """An APScheduler 3 scheduler with the nightly refresh job (not yet started).

    Parameters
    ----------
    blocking : bool
        ``BlockingScheduler`` (``treadmap serve``) or ``BackgroundScheduler`` (the plugin's
        in-process thread).
    job : callable, optional
        What to run (default :func:`run_refresh_subprocess` with *settings*).
    run_now : bool
        Also run once right away.
    catch_up : bool
        Run once right away when a scheduled time within the misfire grace was missed (machine
        off), judged from the ``runs`` table.
    """
    from apscheduler.schedulers.background import BackgroundScheduler
    from apscheduler.schedulers.blocking import BlockingScheduler

    fn = job or (lambda: run_refresh_subprocess(settings))
    grace = max(1, int(settings.schedule.misfire_grace_hours * 3600))
    options = {"misfire_grace_time": grace, "coalesce": True, "max_instances": 1}
    sched = (BlockingScheduler if blocking else BackgroundScheduler)(
        timezone=UTC, job_defaults=options)
    now = dt.datetime.now(UTC)
    missed = missed_fire(settings, last_run=_last_start(settings), now=now) if catch_up else None
    if missed is not None:
        log.info("the refresh scheduled for %s was missed; running it now", missed)
    # "Run now" is the first run time of the one cron job, not a second one-off job: APScheduler
    # removes a one-off job right after submitting it, and when that races a shutdown() (a run
    # that ends at once, the plugin's stop) the removal fails with JobLookupError in the
    # scheduler's thread.
    first = {"next_run_time": now} if run_now or missed is not None else {}
    sched.add_job(fn, cron_trigger(settings), id="refresh", name="treadmap refresh",
                  replace_existing=True, **options, **first)
    return sched


def serve(
    settings: Settings,
    *,
    run_now: bool = False,
    max_runs: int | None = None,
    job: Callable[[], Any] | None = None,
) -> int:
    """Run the scheduler in the foreground until SIGINT/SIGTERM (``treadmap serve``).

    Parameters
    ----------
    run_now : bool
        Refresh once right away (demo, tests).
    max_runs : int, optional
        Stop after this many finished runs (demo, tests).

    Returns
    -------
    int
        The number of runs finished.
    """
    done = 0
    lock = threading.Lock()
    finished = threading.Event()
    base = job or (lambda: run_refresh_subprocess(settings))

    def counted() -> Any:
        nonlocal done
        try:
            return base()
        finally:
            with lock:
                done += 1
                if max_runs is not None and done >= max_runs:
                    finished.set()

    sched = build_scheduler(settings, blocking=True, job=counted, run_now=run_now)

    def watcher() -> None:
        finished.wait()
        sched.shutdown(wait=False)

    if max_runs is not None:
        threading.Thread(target=watcher, name="treadmap-serve-watcher", daemon=True).start()

    def stop(signum: int, frame: Any) -> None:
        log.info("signal %d: stopping the scheduler", signum)
        sched.shutdown(wait=False)

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        log.info("scheduler started (cron %r UTC); next refresh %s", settings.schedule.cron,
                 next_fire(settings))
        sched.start()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return done
