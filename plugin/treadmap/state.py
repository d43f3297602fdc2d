"""The DuckDB state file: a rebuildable cache of epochs and their topology.

The Parquet archive and the daily vote files are the record; ``<state>/treadmap.duckdb`` holds
what is derived from them per epoch (regions, doorways, objects, the serialised topology) and
what the operators and the scheduler add (decisions, runs). Schema: ``schemas/state.sql``.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import duckdb
from shapely import wkt
from shapely.geometry import LineString

from treadmap import resources
from treadmap.errors import ArchiveError
from treadmap.model import (
    BackbonePath,
    Doorway,
    Region,
    SpaceObject,
    Topology,
    Waypoint,
)


def db_path(state: Path) -> Path:
    """Path of the state's DuckDB file."""
    return state / "treadmap.duckdb"


@contextmanager
def connect(
    state: Path, *, read_only: bool = False, wait_s: float = 30.0
) -> Iterator[duckdb.DuckDBPyConnection]:
    """Open the state's DuckDB file (created with its schema on first use).

    DuckDB lets one process at a time open the file; another holder is waited for up to
    *wait_s* seconds.
    """
    state.mkdir(parents=True, exist_ok=True)
    path = db_path(state)
    ro = read_only and path.exists()
    deadline = time.monotonic() + wait_s
    while True:
        try:
            con = duckdb.connect(str(path), read_only=ro)
            break
        except duckdb.IOException as exc:
            # Another process holds DuckDB's file lock for a moment (e.g. a refresh writing
            # its epoch): wait for it rather than fail.
            if "lock" not in str(exc).lower() or time.monotonic() > deadline:
                raise ArchiveError(f"{path}: cannot open the state database: {exc}") from None
            time.sleep(0.1)
        except duckdb.Error as exc:
            raise ArchiveError(f"{path}: cannot open the state database: {exc}") from None
    try:
        con.execute("SET TimeZone = 'UTC'")
        if not ro:
            con.execute(resources.schema("state", ".sql"))
        yield con
    finally:
        con.close()


# --------------------------------------------------------------------------------------------
# Topology (de)serialisation — geometry as WKT, everything else plain JSON.


def _r(v: float) -> float:
    return round(float(v), 6)


def topology_to_dict(topo: Topology) -> dict[str, Any]:
    """A JSON-ready, deterministic rendering of *topo* (geometry as WKT, 6 decimals)."""
    return {
        "regions": [
            {
                "id": r.id,
                "wkt": wkt.dumps(r.polygon, rounding_precision=6),
                "area_m2": _r(r.area_m2),
                "kind": r.kind,
                "label": r.label,
                "confidence": _r(r.confidence),
                "stats": {k: _r(v) for k, v in sorted(r.stats.items())},
            }
            for r in sorted(topo.regions, key=lambda r: r.id)
        ],
        "doorways": [
            {
                "id": d.id,
                "wkt": wkt.dumps(d.line, rounding_precision=6),
                "width_m": _r(d.width_m),
                "clearance_m": _r(d.clearance_m),
                "connects": list(d.connects),
                "confidence": _r(d.confidence),
                "flow": _r(d.flow),
                **({"found_by": d.found_by} if d.found_by else {}),
            }
            for d in sorted(topo.doorways, key=lambda d: d.id)
        ],
        "objects": [
            {
                "id": o.id,
                "wkt": wkt.dumps(o.polygon, rounding_precision=6),
                "kind": o.kind,
                "size_m": [_r(v) for v in o.size_m],
                "orientation_deg": _r(o.orientation_deg),
                "region": o.region,
                "mean_height_m": None if o.mean_height_m is None else _r(o.mean_height_m),
            }
            for o in sorted(topo.objects, key=lambda o: o.id)
        ],
        "waypoints": [
            {
                "id": w.id,
                "x": _r(w.x),
                "y": _r(w.y),
                "clearance_m": _r(w.clearance_m),
                "region": w.region,
            }
            for w in sorted(topo.waypoints, key=lambda w: w.id)
        ],
        "paths": [
            {
                "source": p.source,
                "target": p.target,
                "length_m": _r(p.length_m),
                "min_clearance_m": _r(p.min_clearance_m),
                "coords": [[_r(x), _r(y)] for x, y in p.coords],
            }
            for p in sorted(topo.paths, key=lambda p: (p.source, p.target, p.length_m))
        ],
        "meta": {k: v for k, v in sorted(topo.meta.items()) if _jsonable(v)},
    }


def _jsonable(v: Any) -> bool:
    try:
        json.dumps(v)
    except (TypeError, ValueError):
        return False
    return True


def topology_from_dict(data: dict[str, Any]) -> Topology:
    """Inverse of :func:`topology_to_dict`."""
    return Topology(
        regions=[
            Region(
                id=r["id"],
                polygon=wkt.loads(r["wkt"]),
                area_m2=r["area_m2"],
                kind=r["kind"],
                label=r["label"],
                confidence=r.get("confidence", 1.0),
                stats=r.get("stats", {}),
            )
            for r in data["regions"]
        ],
        doorways=[
            Doorway(
                id=d["id"],
                line=_as_line(wkt.loads(d["wkt"])),
                width_m=d["width_m"],
                clearance_m=d["clearance_m"],
                connects=(d["connects"][0], d["connects"][1]),
                confidence=d.get("confidence", 1.0),
                flow=d.get("flow", 0.0),
                found_by=d.get("found_by", ""),
            )
            for d in data["doorways"]
        ],
        objects=[
            SpaceObject(
                id=o["id"],
                polygon=wkt.loads(o["wkt"]),
                kind=o["kind"],
                size_m=(o["size_m"][0], o["size_m"][1]),
                orientation_deg=o["orientation_deg"],
                region=o.get("region"),
                mean_height_m=o.get("mean_height_m"),
            )
            for o in data["objects"]
        ],
        waypoints=[
            Waypoint(
                id=w["id"], x=w["x"], y=w["y"], clearance_m=w["clearance_m"], region=w.get("region")
            )
            for w in data["waypoints"]
        ],
        paths=[
            BackbonePath(
                source=p["source"],
                target=p["target"],
                length_m=p["length_m"],
                min_clearance_m=p["min_clearance_m"],
                coords=[(c[0], c[1]) for c in p.get("coords", [])],
            )
            for p in data["paths"]
        ],
        meta=dict(data.get("meta", {})),
    )


def _as_line(geom: Any) -> LineString:
    if not isinstance(geom, LineString):
        raise ArchiveError(f"stored doorway geometry is {geom.geom_type}, not a LineString")
    return geom


def topology_json(topo: Topology) -> str:
    """Canonical JSON text of *topo* (byte-identical for identical topologies)."""
    return json.dumps(topology_to_dict(topo), sort_keys=True, separators=(",", ":"))


def digest(text: str) -> str:
    """Short content digest used to tell whether an epoch changed."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


# --------------------------------------------------------------------------------------------
# Epochs


@dataclass(slots=True)
class EpochRecord:
    """One computed epoch as stored in the state."""

    epoch: str
    valid_from: str
    valid_to: str
    digest: str
    published: bool
    created: str


def save_epoch(
    con: duckdb.DuckDBPyConnection, topo: Topology, *, epoch: str, valid_from: str, valid_to: str
) -> str:
    """Store *topo* as *epoch* in one transaction; return its content digest.

    Re-saving an epoch with identical content keeps it (and its published flag) unchanged.
    """
    text = topology_json(topo)
    dig = digest(text)
    con.execute("BEGIN TRANSACTION")
    try:
        row = con.execute(resources.statement("state", "epoch_digest"), {"epoch": epoch}).fetchone()
        if row is not None and row[0] == dig:
            con.execute("COMMIT")
            return dig
        params = {"epoch": epoch}
        for name in (
            "delete_epoch_regions",
            "delete_epoch_doorways",
            "delete_epoch_objects",
            "delete_epoch",
        ):
            con.execute(resources.statement("state", name), params)
        con.execute(
            resources.statement("state", "insert_epoch"),
            {
                "epoch": epoch,
                "valid_from": valid_from,
                "valid_to": valid_to,
                "digest": dig,
                "topology": text,
            },
        )
        data = json.loads(text)
        if data["regions"]:
            con.executemany(
                resources.statement("state", "insert_region"),
                [
                    [epoch, r["id"], r["kind"], r["label"], r["area_m2"], r["wkt"]]
                    for r in data["regions"]
                ],
            )
        if data["doorways"]:
            con.executemany(
                resources.statement("state", "insert_doorway"),
                [
                    [
                        epoch,
                        d["id"],
                        d["connects"][0],
                        d["connects"][1],
                        d["width_m"],
                        d["clearance_m"],
                        d["confidence"],
                        d["wkt"],
                    ]
                    for d in data["doorways"]
                ],
            )
        if data["objects"]:
            con.executemany(
                resources.statement("state", "insert_object"),
                [
                    [epoch, o["id"], o["kind"], o["size_m"][0], o["size_m"][1], o["wkt"]]
                    for o in data["objects"]
                ],
            )
        con.execute("COMMIT")
    except BaseException:
        con.execute("ROLLBACK")
        raise
    return dig


def mark_published(con: duckdb.DuckDBPyConnection, epoch: str, digest_: str) -> None:
    """Record that *epoch* with content *digest_* is in the graph."""
    con.execute(resources.statement("state", "mark_published"), {"epoch": epoch, "digest": digest_})


def epochs(con: duckdb.DuckDBPyConnection) -> list[EpochRecord]:
    """All stored epochs, oldest first."""
    rows = con.execute(resources.statement("state", "list_epochs")).fetchall()
    return [
        EpochRecord(str(r[0]), str(r[1]), str(r[2]), str(r[3]), bool(r[4]), str(r[5])) for r in rows
    ]


def load_epoch(con: duckdb.DuckDBPyConnection, epoch: str | None = None) -> Topology:
    """The topology of *epoch* (default: the newest stored epoch)."""
    if epoch is None:
        row = con.execute(resources.statement("state", "latest_topology")).fetchone()
    else:
        row = con.execute(
            resources.statement("state", "epoch_topology"), {"epoch": epoch}
        ).fetchone()
    if row is None:
        what = f"epoch {epoch!r}" if epoch else "any epoch"
        raise ArchiveError(f"the state holds no {what}; run `treadmap refresh` first")
    topo = topology_from_dict(json.loads(row[0]))
    topo.meta.setdefault("epoch", row[1])
    return topo
