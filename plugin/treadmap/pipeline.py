"""The nightly job: archive → daily votes → epoch Linkage Diagram → topology → state → graph.

:func:`refresh` runs it: lock, run record, votes, epoch, topology, drift, publish, alerts,
retention, in that order, each step a function of this module (or of :mod:`treadmap.schedule`
for the lock, the run record and retention).

Daily votes are computed once per archive day file and kept as Parquet next to the archive
(``<state>/votes/day=YYYY-MM-DD/{edges,cells}.parquet`` plus ``meta.json``); a day whose file
changed (late data re-ingested) or whose linkage parameters changed is recomputed, and only
that day. The vote files hold no person data, so they survive archive retention and keep every
epoch reproducible.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow.compute as pc

from treadmap import alignment, ingest, schedule, state
from treadmap.config import Settings
from treadmap.errors import ArchiveError, GraphError, InputError
from treadmap.model import LinkageDiagram, Topology

if TYPE_CHECKING:
    from treadmap.drift import ChangeEvent
    from treadmap.linkage import NoiseEstimate

Progress = Callable[[str, int, int], None]


@dataclass(slots=True)
class RefreshResult:
    """What one refresh did."""

    epoch: str | None = None
    valid_from: str | None = None
    valid_to: str | None = None
    days_processed: list[str] = field(default_factory=list)
    days_in_epoch: list[str] = field(default_factory=list)
    sightings: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    #: What the refresh decided on its own, for the operator (the cells' angle pinned).
    notes: list[str] = field(default_factory=list)
    published: bool = False
    pending: list[str] = field(default_factory=list)
    digest: str | None = None
    changed: bool = False
    changes: list[Any] = field(default_factory=list)  # ChangeEvents this epoch confirmed


def votes_dir(state_dir: Path, day: str, phase: int = 0) -> Path:
    """Directory of one day's vote tables (cell *phase* k > 0: its ``phase=k`` subfolder)."""
    base = state_dir / "votes" / f"day={day}"
    return base / f"phase={phase}" if phase else base


def _linkage_params(settings: Settings) -> dict[str, float]:
    lk = settings.linkage
    params = {
        "cell": lk.cell,
        "ox": lk.origin_x,
        "oy": lk.origin_y,
        "lt": lk.lt,
        "ll": lk.ll,
        "max_speed": settings.ingest.max_speed,
    }
    if lk.angle_deg:  # only when set, so the votes of sites that never set it stay current
        params["angle_deg"] = lk.angle_deg
    if lk.phases != 1:
        params["phases"] = lk.phases
    return params


def _fingerprint(path: Path) -> dict[str, int]:
    st = path.stat()
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns}


def _votes_current(settings: Settings, day: str) -> bool:
    meta_path = votes_dir(settings.state, day) / "meta.json"
    if not meta_path.is_file():
        return False
    try:
        meta = json.loads(meta_path.read_text())
    except ValueError:
        return False
    source = ingest.day_file(settings.state, day)
    if meta.get("params") != _linkage_params(settings):
        return False
    if not source.is_file():  # raw data retired by retention: the votes are the record now
        return True
    if "noise_triples" not in meta:  # votes from before the noise estimate: estimate it now
        return False
    return bool(meta.get("source") == _fingerprint(source))


def vote_days(settings: Settings) -> list[str]:
    """Days that have daily vote tables, sorted."""
    base = settings.state / "votes"
    if not base.is_dir():
        return []
    return sorted(
        p.name.removeprefix("day=") for p in base.glob("day=*") if (p / "meta.json").is_file()
    )


def _votes_of_day(
    settings: Settings, day: str
) -> tuple[list[tuple[Any, Any]], dict[str, int], NoiseEstimate] | str:
    """Vote tables (edges, cells) of one archive day at every cell phase and its positioning
    noise, or a problem message when its file is unreadable."""
    from treadmap import linkage

    lk = settings.linkage
    source = ingest.day_file(settings.state, day)
    try:
        fp = _fingerprint(source)
        tables = linkage.day_votes_on_grids(
            source, grids=[lk.phase_grid(k) for k in range(max(1, lk.phases))], lt=lk.lt,
            ll=lk.ll, max_speed=None, single_thread=True)
        noise = linkage.day_noise(source)
    except (InputError, ArchiveError, OSError) as exc:
        return f"{source}: skipped: {exc}"
    except Exception as exc:
        if damaged_file_error(exc):
            return f"{source}: unreadable day file, skipped: {exc}"
        raise
    return tables, fp, noise


def damaged_file_error(exc: BaseException) -> bool:
    """Whether *exc* is how a damaged Parquet file surfaces: a library error (pyarrow,
    DuckDB), not a bug of ours."""
    return type(exc).__module__.split(".")[0] in ("pyarrow", "duckdb", "_duckdb")


def compute_daily_votes(
    settings: Settings, *, progress: Progress | None = None, workers: int = 2
) -> tuple[list[str], int, list[str]]:
    """(Re)compute the vote tables of every archive day that needs it.

    Days are independent, so *workers* of them are scanned at a time (the compiled kernel
    releases the GIL; one single-threaded DuckDB scan per day keeps each core busy).
    Returns the days processed, the sightings they held and the problems met (a corrupt day
    file is reported and skipped; the other days are still processed).
    """
    todo = [d for d in ingest.archived_days(settings.state) if not _votes_current(settings, d)]
    done: list[str] = []
    problems: list[str] = []
    sightings = 0
    with ThreadPoolExecutor(max_workers=max(1, workers), thread_name_prefix="votes") as pool:
        results = pool.map(lambda d: _votes_of_day(settings, d), todo)
        for k, (day, res) in enumerate(zip(todo, results, strict=True)):
            if progress:
                progress("daily votes", k, len(todo))
            if isinstance(res, str):
                problems.append(res)
                continue
            tables, fp, noise = res
            out = votes_dir(settings.state, day)
            for k, (edges_k, cells_k) in enumerate(tables):
                phase_out = votes_dir(settings.state, day, k)
                phase_out.mkdir(parents=True, exist_ok=True)
                ingest._write_atomic_parquet(edges_k, phase_out / "edges.parquet")
                ingest._write_atomic_parquet(cells_k, phase_out / "cells.parquet")
            edges, cells = tables[0]
            n = int(pc.sum(cells["sightings"]).as_py() or 0) if cells.num_rows else 0
            meta = {
                "day": day,
                "source": fp,
                "params": _linkage_params(settings),
                "sightings": n,
                "edges": edges.num_rows,
                # JSON has no NaN: a day without an even-rate triple has no estimate
                "noise_m": noise.sigma_m if noise.triples else None,
                "noise_triples": noise.triples,
            }
            tmp = out / ".meta.json.tmp"
            tmp.write_text(json.dumps(meta, sort_keys=True))
            os.replace(tmp, out / "meta.json")  # written last: marks the day complete
            sightings += n
            done.append(day)
    if progress:
        progress("daily votes", len(todo), len(todo))
    return done, sightings, problems


def epoch_window(days: list[str], *, until: str | None, epoch_days: int) -> list[str]:
    """The days of the epoch ending at *until* (default: the newest day), *epoch_days* long.

    >>> epoch_window(["2026-01-01", "2026-01-02", "2026-01-05"], until=None, epoch_days=3)
    ['2026-01-05']
    >>> epoch_window(["2026-01-01", "2026-01-02"], until="2026-01-02", epoch_days=2)
    ['2026-01-01', '2026-01-02']
    """
    if not days:
        return []
    end = dt.date.fromisoformat(until) if until else dt.date.fromisoformat(max(days))
    start = end - dt.timedelta(days=epoch_days - 1)
    return [d for d in days if start <= dt.date.fromisoformat(d) <= end]


def epoch_id(valid_from: str, valid_to: str) -> str:
    """Identifier of the epoch covering ``[valid_from, valid_to]``."""
    return f"{valid_from}..{valid_to}"


def day_meta_noise(settings: Settings, day: str) -> NoiseEstimate | None:
    """The positioning noise estimate the vote metadata of *day* hold, or None (no votes yet,
    votes from before the estimate, or a day without an even-rate triple)."""
    from treadmap import linkage

    try:
        meta = json.loads((votes_dir(settings.state, day) / "meta.json").read_text())
    except (OSError, ValueError):
        return None
    sigma, n = meta.get("noise_m"), meta.get("noise_triples")
    if isinstance(sigma, int | float) and isinstance(n, int) and n > 0:
        return linkage.NoiseEstimate(float(sigma), n)
    return None


def window_noise(settings: Settings, window: list[str]) -> float:
    """Positioning noise of the epoch *window* (metres per axis; NaN when unknown), from the
    estimates its days' vote metadata hold (:func:`treadmap.linkage.epoch_noise`)."""
    from treadmap import linkage

    days = [d for d in (day_meta_noise(settings, day) for day in window) if d is not None]
    return linkage.epoch_noise(days)


def window_phases(settings: Settings, window: list[str]) -> list[int]:
    """The cell phases (of ``[linkage] phases``) every day of *window* has vote tables for:
    phase 0 always; days voted before more phases were asked for (and whose raw sightings
    retention has since deleted) have fewer."""
    return [k for k in range(max(1, settings.linkage.phases))
            if k == 0 or all((votes_dir(settings.state, d, k) / "edges.parquet").is_file()
                             for d in window)]


def window_diagram(settings: Settings, window: list[str], phase: int = 0) -> LinkageDiagram:
    """The Linkage Diagram of *window* (at cell *phase*): its daily vote tables summed and
    thresholded, with the days' positioning noise (:func:`window_noise`)."""
    from treadmap import linkage

    ld = linkage.epoch_diagram(
        [votes_dir(settings.state, d, phase) / "edges.parquet" for d in window],
        [votes_dir(settings.state, d, phase) / "cells.parquet" for d in window],
        grid=settings.linkage.phase_grid(phase),
        keep=settings.linkage.keep,
        min_persons=settings.privacy.min_persons,
    )
    ld.noise_m = window_noise(settings, window)
    return ld


def build_epoch(settings: Settings, window: list[str]) -> Topology:
    """Linkage Diagrams of *window* (summed daily tables, thresholded) at each of its cell
    phases (:func:`window_phases`) → the topology most of them agree on
    (:func:`treadmap.topology.build_consensus_topology`).

    The topology's ``meta`` names its epoch (``epoch``, ``valid_from``, ``valid_to``, ``days``).
    """
    from treadmap import topology

    lds = [window_diagram(settings, window, k) for k in window_phases(settings, window)]
    ld = lds[0]
    topo = topology.build_consensus_topology(lds, settings=settings.topology)
    topo.meta.update(
        {
            "epoch": epoch_id(window[0], window[-1]),
            "valid_from": window[0],
            "valid_to": window[-1],
            "days": len(window),
        }
    )
    if math.isfinite(ld.noise_m):
        topo.meta["position_noise_m"] = round(ld.noise_m, 4)
    return topo


def _apply_decisions(settings: Settings, topo: Topology) -> list[str]:
    """Re-apply the operators' stored decisions (paper §5) to a new epoch, in place.

    Returns one line per decision that no longer matches anything (reported, not dropped).
    """
    from treadmap import operators

    decided, report = operators.apply_stored_decisions(settings, topo)
    topo.regions, topo.doorways, topo.objects = decided.regions, decided.doorways, decided.objects
    topo.waypoints, topo.paths = decided.waypoints, decided.paths
    return [str(r) for r in report if getattr(r, "status", "") == "unmatched"]


def publish_pending(settings: Settings, result: RefreshResult) -> None:
    """Publish every stored epoch whose current content is not yet in the graph, oldest first."""
    from treadmap import world

    with state.connect(settings.state) as con:
        pending = [e for e in state.epochs(con) if not e.published]
        if not pending:
            result.published = True
            return
        try:
            client = world.connect(settings)
        except GraphError as exc:
            result.pending = [e.epoch for e in pending]
            result.problems.append(f"graph unavailable, epoch kept pending: {exc}")
            return
        try:
            for rec in pending:
                topo = state.load_epoch(con, rec.epoch)
                client.publish(
                    topo, epoch=rec.epoch, valid_from=rec.valid_from, valid_to=rec.valid_to
                )
                state.mark_published(con, rec.epoch, rec.digest)
        except GraphError as exc:
            result.pending = [e.epoch for e in state.epochs(con) if not e.published]
            result.problems.append(f"publishing failed, epoch kept pending: {exc}")
            return
        finally:
            client.close()
    result.published = True


def select_window(settings: Settings, *, until: str | None, epoch_days: int | None) -> list[str]:
    """The voted days of the epoch ending at *until* (see :func:`epoch_window`).

    Raises
    ------
    ArchiveError
        No voted day falls in the window.
    """
    window = epoch_window(
        vote_days(settings),
        until=until,
        epoch_days=epoch_days if epoch_days is not None else settings.linkage.epoch_days,
    )
    if not window:
        raise ArchiveError(
            f"no sightings archived in {settings.state} for the epoch window; "
            "ingest some with `treadmap ingest FILE`"
        )
    return window


def store_epoch(
    settings: Settings, topo: Topology, window: list[str], result: RefreshResult
) -> str:
    """Save *topo* as the epoch of *window* in the DuckDB state; from here it is current.

    Fills the epoch fields of *result* (``epoch``, ``valid_from``, ``valid_to``,
    ``days_in_epoch``, ``digest``, ``changed``, ``counts``) and returns the epoch id.
    """
    epoch = epoch_id(window[0], window[-1])
    result.epoch, result.valid_from, result.valid_to = epoch, window[0], window[-1]
    result.days_in_epoch = window
    with state.connect(settings.state) as con:
        before = {e.epoch: e.digest for e in state.epochs(con)}
        result.digest = state.save_epoch(
            con, topo, epoch=epoch, valid_from=window[0], valid_to=window[-1]
        )
    result.changed = before.get(result.epoch) != result.digest
    result.counts = {
        "regions": len(topo.regions),
        "doorways": len(topo.doorways),
        "objects": len(topo.objects),
        "waypoints": len(topo.waypoints),
    }
    return epoch


def detect_drift(settings: Settings, epoch: str) -> list[ChangeEvent]:
    """Diff the stored *epoch* against the hysteresis baseline; return the changes it confirms.

    The confirmed changes are stored (undelivered, not yet in the graph) in the same DuckDB
    transaction as the hysteresis state (:func:`treadmap.drift.observe_epoch`).
    """
    from treadmap import drift

    with state.connect(settings.state) as con:
        return drift.observe_epoch(settings, con, epoch)


def deliver_alerts(settings: Settings, result: RefreshResult) -> int:
    """Hand every stored change not yet delivered to the ``[alerts]`` sinks; return how many.

    That includes changes confirmed by an earlier run killed before delivering them. A failing
    sink is reported in ``result.problems``.
    """
    from treadmap import alerts, drift

    with state.connect(settings.state) as con:
        todo = drift.undelivered(con)
    if not todo:
        return 0
    report = alerts.dispatch(settings, [e for _, e in todo])
    result.problems.extend(f"alert sink {k} failed: {v}" for k, v in report.failed.items())
    with state.connect(settings.state) as con:
        drift.mark_delivered(con, [i for i, _ in todo])
    return len(todo)


def alert_graph_unavailable(settings: Settings, result: RefreshResult) -> None:
    """Raise the operational ``graph_unavailable`` alert for the epochs kept pending."""
    from treadmap import alerts

    event = alerts.operational_event(
        "graph_unavailable", epoch=str(result.epoch),
        message=f"the world model could not be updated; epoch(s) "
                f"{', '.join(result.pending)} kept pending and published on the next run",
        pending=list(result.pending))
    alerts.dispatch(settings, [event])


def graph_changes(settings: Settings, result: RefreshResult) -> int:
    """Write the stored changes of published epochs that are not yet in the graph as
    ``(:Change)`` nodes; return how many were written.

    When the graph cannot take them they stay pending (reported in ``result.problems``) and the
    next run writes them.
    """
    from treadmap import drift, world

    with state.connect(settings.state) as con:
        todo = drift.ungraphed(con)
        published = {e.epoch for e in state.epochs(con) if e.published}
    todo = [(i, e) for i, e in todo if e.epoch in published]
    if not todo:
        return 0
    try:
        client = world.connect(settings)
        try:
            with client.session() as session:
                written = drift.record_changes_in_graph(session, [e for _, e in todo])
        finally:
            client.close()
    except GraphError as exc:
        result.problems.append(f"change nodes kept pending: {exc}")
        return 0
    except Exception as exc:  # the driver's own errors (server went away mid-write)
        if type(exc).__module__.split(".")[0] != "neo4j":
            raise
        result.problems.append(f"change nodes kept pending: {exc}")
        return 0
    ids = {drift.change_id(e): i for i, e in todo}
    with state.connect(settings.state) as con:
        drift.mark_graphed(con, [ids[w] for w in written if w in ids])
    return len(written)


def _run_counts(result: RefreshResult, retired: schedule.RetentionReport) -> dict[str, int]:
    """The counts recorded in the run's row: the epoch's, changes, pending, retired days."""
    counts = dict(result.counts)
    counts.update({"changes": len(result.changes), "pending": len(result.pending)})
    if retired.deleted:
        counts["retired_days"] = len(retired.deleted)
    return counts


def refresh(
    settings: Settings,
    *,
    until: str | None = None,
    epoch_days: int | None = None,
    publish: bool = True,
    progress: Progress | None = None,
) -> RefreshResult:
    """Run the nightly job once (``treadmap refresh``, the scheduler's subprocess, the plugin).

    The whole job, in order:

    1. hold the refresh lock ``<state>/refresh.lock`` (:func:`treadmap.schedule.refresh_lock`),
       waiting up to ``[schedule] lock_timeout`` seconds for another holder (0: fail at once
       naming the holder, negative: wait for ever) — a manual and a scheduled refresh never
       overlap;
    2. record the run in the ``runs`` table (:func:`treadmap.schedule.record_run`: ``ok``,
       ``failed`` with the error, or left ``running`` by a killed process);
    3. the cells' angle, once per state (:func:`treadmap.alignment.align`: with
       ``linkage.auto_angle``, estimated on the window's days and pinned), then the daily
       votes of the archive days that are new or changed (:func:`compute_daily_votes`);
    4. the epoch window (:func:`select_window`), its Linkage Diagram and topology
       (:func:`build_epoch`) with the operators' stored decisions re-applied (paper §5);
    5. store the epoch in the DuckDB state (:func:`store_epoch`): it is current from here;
    6. drift against the hysteresis baseline (:func:`detect_drift`);
    7. publish the epochs not yet in the graph (:func:`publish_pending`; kept pending when Neo4j
       is down);
    8. deliver the undelivered changes to the alert sinks (:func:`deliver_alerts`);
    9. with publishing: the ``graph_unavailable`` alert when epochs were kept pending
       (:func:`alert_graph_unavailable`), else the ``(:Change)`` nodes (:func:`graph_changes`);
    10. retention of old raw sightings (:func:`treadmap.schedule.apply_retention`).

    Every step after 5 is idempotent and keeps its progress in the state, so a refresh killed
    at any point is completed by the next one.

    Parameters
    ----------
    until : str, optional
        Last day (``YYYY-MM-DD``) of the epoch window; default the newest archived day.
    epoch_days : int, optional
        Window length W in days (default ``[linkage] epoch_days``, 27 as in the paper, §5).
    publish : bool
        Publish the epoch to the configured (or managed) Neo4j; ``False`` skips it.
    progress : callable, optional
        Called with (stage, done, total).

    Raises
    ------
    LockHeldError
        Another refresh holds the lock (named in the message) and the wait ran out.
    ArchiveError
        No sightings in the epoch window.
    """
    wait_s = settings.schedule.lock_timeout
    with schedule.refresh_lock(settings, wait=wait_s != 0, timeout=wait_s), \
            schedule.record_run(settings) as run:
        settings, notes, warnings = alignment.align(settings, epoch_window(
            ingest.archived_days(settings.state), until=until,
            epoch_days=epoch_days if epoch_days is not None else settings.linkage.epoch_days))
        days, sightings, problems = compute_daily_votes(settings, progress=progress)
        result = RefreshResult(days_processed=days, sightings=sightings,
                               problems=warnings + problems, notes=notes)
        window = select_window(settings, until=until, epoch_days=epoch_days)
        if progress:
            progress("topology", 0, 1)
        topo = build_epoch(settings, window)
        result.problems.extend(_apply_decisions(settings, topo))
        epoch = store_epoch(settings, topo, window, result)
        if progress:
            progress("topology", 1, 1)
        run.update(days=result.days_processed, sightings=result.sightings, epoch=epoch,
                   counts=result.counts)
        result.changes = detect_drift(settings, epoch)
        if publish:
            publish_pending(settings, result)
        deliver_alerts(settings, result)
        if publish and result.pending:
            alert_graph_unavailable(settings, result)
        elif publish and result.published:
            graph_changes(settings, result)
        retired = schedule.apply_retention(settings)
        run.update(counts=_run_counts(result, retired),
                   note="; ".join(result.problems)[:2000] or None)
    return result


def load_topology(settings: Settings, epoch: str | None = None) -> Topology:
    """The stored topology of *epoch* (default the newest) — what ``treadmap export`` writes."""
    with state.connect(settings.state, read_only=True) as con:
        return state.load_epoch(con, epoch)


def summary(result: RefreshResult) -> dict[str, Any]:
    """A JSON-ready one-line summary of *result*."""
    return {
        "epoch": result.epoch,
        "days_processed": len(result.days_processed),
        "days_in_epoch": len(result.days_in_epoch),
        "sightings": result.sightings,
        **result.counts,
        "published": result.published,
        "pending": result.pending,
        "problems": len(result.problems),
        "changes": len(result.changes),
    }
