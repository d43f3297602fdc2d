"""The nightly job: archive → daily votes → epoch Linkage Diagram → topology → state → graph.

Daily votes are computed once per archive day file and kept as Parquet next to the archive
(``<state>/votes/day=YYYY-MM-DD/{edges,cells}.parquet`` plus ``meta.json``); a day whose file
changed (late data re-ingested) or whose linkage parameters changed is recomputed, and only
that day. The vote files hold no person data, so they survive archive retention and keep every
epoch reproducible.
"""

from __future__ import annotations

import datetime as dt
import json
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow.compute as pc

from treadmap import ingest, state
from treadmap.config import Settings
from treadmap.errors import ArchiveError, GraphError, InputError
from treadmap.model import Topology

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
    published: bool = False
    pending: list[str] = field(default_factory=list)
    digest: str | None = None
    changed: bool = False
    changes: list[Any] = field(default_factory=list)  # drift hook: alerted ChangeEvents


def votes_dir(state_dir: Path, day: str) -> Path:
    """Directory of one day's vote tables."""
    return state_dir / "votes" / f"day={day}"


def _linkage_params(settings: Settings) -> dict[str, float]:
    lk = settings.linkage
    return {
        "cell": lk.cell,
        "ox": lk.origin_x,
        "oy": lk.origin_y,
        "lt": lk.lt,
        "ll": lk.ll,
        "max_speed": settings.ingest.max_speed,
    }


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
    return bool(meta.get("source") == _fingerprint(source))


def vote_days(settings: Settings) -> list[str]:
    """Days that have daily vote tables, sorted."""
    base = settings.state / "votes"
    if not base.is_dir():
        return []
    return sorted(
        p.name.removeprefix("day=") for p in base.glob("day=*") if (p / "meta.json").is_file()
    )


def _votes_of_day(settings: Settings, day: str) -> tuple[Any, Any, dict[str, int]] | str:
    """Vote tables of one archive day, or a problem message when its file is unreadable."""
    from treadmap import linkage

    lk = settings.linkage
    source = ingest.day_file(settings.state, day)
    try:
        fp = _fingerprint(source)
        edges, cells = linkage.day_votes(
            source, grid=lk.grid, lt=lk.lt, ll=lk.ll, max_speed=None, single_thread=True
        )
    except (InputError, ArchiveError, OSError) as exc:
        return f"{source}: skipped: {exc}"
    except Exception as exc:  # a damaged Parquet file surfaces as a library error
        if type(exc).__module__.split(".")[0] in ("pyarrow", "duckdb", "_duckdb"):
            return f"{source}: unreadable day file, skipped: {exc}"
        raise
    return edges, cells, fp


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
            edges, cells, fp = res
            out = votes_dir(settings.state, day)
            out.mkdir(parents=True, exist_ok=True)
            ingest._write_atomic_parquet(edges, out / "edges.parquet")
            ingest._write_atomic_parquet(cells, out / "cells.parquet")
            n = int(pc.sum(cells["sightings"]).as_py() or 0) if cells.num_rows else 0
            meta = {
                "day": day,
                "source": fp,
                "params": _linkage_params(settings),
                "sightings": n,
                "edges": edges.num_rows,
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


def build_epoch(settings: Settings, window: list[str]) -> Topology:
    """Linkage Diagram of *window* (summed daily tables, thresholded) → topology."""
    from treadmap import linkage, topology

    edge_files = [votes_dir(settings.state, d) / "edges.parquet" for d in window]
    cell_files = [votes_dir(settings.state, d) / "cells.parquet" for d in window]
    ld = linkage.epoch_diagram(
        edge_files,
        cell_files,
        grid=settings.linkage.grid,
        keep=settings.linkage.keep,
        min_persons=settings.privacy.min_persons,
    )
    return topology.build_topology(ld, settings=settings.topology)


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


def refresh(
    settings: Settings,
    *,
    until: str | None = None,
    epoch_days: int | None = None,
    publish: bool = True,
    progress: Progress | None = None,
) -> RefreshResult:
    """Run the nightly job once (``treadmap refresh``).

    Parameters
    ----------
    until : str, optional
        Last day (``YYYY-MM-DD``) of the epoch window; default the newest archived day.
    epoch_days : int, optional
        Window length W in days (default ``[linkage] epoch_days``, 27 as in the paper, §5).
    publish : bool
        Publish the epoch to the configured (or managed) Neo4j; ``False`` skips it.
    """
    result = RefreshResult()
    days, sightings, problems = compute_daily_votes(settings, progress=progress)
    result.days_processed, result.sightings, result.problems = days, sightings, problems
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
    if progress:
        progress("topology", 0, 1)
    topo = build_epoch(settings, window)
    result.valid_from, result.valid_to = window[0], window[-1]
    result.epoch = epoch_id(window[0], window[-1])
    result.days_in_epoch = window
    topo.meta.update(
        {
            "epoch": result.epoch,
            "valid_from": window[0],
            "valid_to": window[-1],
            "days": len(window),
        }
    )
    result.problems.extend(_apply_decisions(settings, topo))
    with state.connect(settings.state) as con:
        before = {e.epoch: e.digest for e in state.epochs(con)}
        result.digest = state.save_epoch(
            con, topo, epoch=result.epoch, valid_from=window[0], valid_to=window[-1]
        )
    result.changed = before.get(result.epoch) != result.digest
    result.counts = {
        "regions": len(topo.regions),
        "doorways": len(topo.doorways),
        "objects": len(topo.objects),
        "waypoints": len(topo.waypoints),
    }
    if progress:
        progress("topology", 1, 1)
    if publish:
        publish_pending(settings, result)
    return result


# drift hook: refresh lock, `runs` record, drift → alerts → (:Change) nodes, retention
from treadmap.schedule import guarded as _guarded  # noqa: E402  # drift hook

refresh = _guarded(refresh)  # drift hook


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
