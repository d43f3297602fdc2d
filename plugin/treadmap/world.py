"""The world model in Neo4j: a small typed client that publishes epochs and answers questions.

Applications ask the world model "can I get to Room X from here?", "which room is this point
in?", "how do I get from A to B?" (paper §5 and §6). This module writes each epoch's
:class:`~treadmap.model.Topology` to Neo4j and runs the queries in ``queries/*.cypher`` (parameters
only) against the *current* epoch.

Graph (schema ``schemas/neo4j.cypher``; vocabulary after OGC IndoorGML 2.0):
``(:Space:Room|:Corridor)-[:HAS_DOORWAY]->(:Doorway)``, derived
``(:Space)-[:CONNECTS_TO {doorway, widthM}]->(:Space)``,
``(:Waypoint)-[:PATH {lengthM, minClearanceM}]->(:Waypoint)``, ``(:Space)-[:CONTAINS]->(:Object)``,
every element ``-[:IN_EPOCH {validFrom, validTo}]->(:Epoch)``, epochs chained by ``[:NEXT]`` and
``(:Current {name: 'world'})-[:IS]->(:Epoch)`` naming the current one.

Publishing is atomic and idempotent. The content of an epoch has a *version* (a digest of what is
written); element nodes are keyed ``"<epoch>#<version>:<id>"``, written in batches (UNWIND MERGE)
while the epoch's live version is still the old one (or the epoch not yet current), then one
small transaction flips the epoch's live version and the ``Current`` pointer. Readers always go
through ``Current`` and the live version, so they never see half an epoch; publishing the same
content again finds the same version and changes nothing. Superseded versions are deleted after
the flip. No person identifier is ever written (only geometry and aggregate statistics).

Examples
--------
>>> client = connect(settings)                                  # doctest: +SKIP
>>> client.publish(topo, epoch="2026-11-16_2026-12-12",
...                valid_from="2026-11-16", valid_to="2026-12-12")  # doctest: +SKIP
>>> client.can_reach("Kitchen", "Room 12").reachable            # doctest: +SKIP
True
"""

from __future__ import annotations

import difflib
import hashlib
import heapq
import json
import math
import re
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Any

from shapely import wkt as shapely_wkt
from shapely.geometry import LineString, Point
from shapely.geometry.base import BaseGeometry

from treadmap import resources
from treadmap.config import Settings
from treadmap.errors import GraphError, NotFoundError
from treadmap.model import (
    BackbonePath,
    Doorway,
    Region,
    SpaceObject,
    Topology,
    Waypoint,
)

#: Rows per UNWIND batch when publishing.
BATCH = 5000
#: Length of the content digest used as the version of an epoch's content.
VERSION_LEN = 16


@dataclass(frozen=True, slots=True)
class EpochInfo:
    """Identity and validity of an epoch (the pipeline passes ``topology.meta`` values)."""

    epoch: str
    valid_from: str
    valid_to: str


@dataclass(frozen=True, slots=True)
class PublishResult:
    """What :meth:`WorldClient.publish` did."""

    epoch: str
    version: str
    changed: bool
    counts: dict[str, int]
    seconds: float


@dataclass(frozen=True, slots=True)
class SpaceRef:
    """A space of the current epoch."""

    id: str
    label: str | None
    kind: str | None


@dataclass(slots=True)
class ReachAnswer:
    """Answer of :meth:`WorldClient.can_reach` (JSON: ``{"reachable", "path", "doorways"}``)."""

    reachable: bool
    path: list[str]
    doorways: list[str]
    labels: list[str | None] = field(default_factory=list)
    source: str = ""
    target: str = ""

    def to_json(self) -> dict[str, Any]:
        """The machine-readable answer of ``treadmap ask reach --json``."""
        return {
            "reachable": self.reachable, "path": self.path, "doorways": self.doorways,
            "labels": self.labels, "from": self.source, "to": self.target,
        }


@dataclass(slots=True)
class RouteAnswer:
    """Answer of :meth:`WorldClient.route`: backbone waypoints from one space to another."""

    reachable: bool
    source: str
    target: str
    waypoints: list[dict[str, Any]]
    length_m: float | None
    spaces: list[str]

    def to_json(self) -> dict[str, Any]:
        """The machine-readable answer of ``treadmap ask route --json``."""
        return {
            "reachable": self.reachable, "from": self.source, "to": self.target,
            "waypoints": self.waypoints,
            "lengthM": None if self.length_m is None else round(self.length_m, 3),
            "spaces": self.spaces,
        }


# --------------------------------------------------------------------------- publish rows


def _r(v: float | None, nd: int = 6) -> float | None:
    if v is None:
        return None
    f = float(v)
    if not math.isfinite(f):
        return None
    return round(f, nd)


def _wkt(geom: BaseGeometry) -> str:
    return shapely_wkt.dumps(geom, rounding_precision=6)


def epoch_content(topology: Topology) -> dict[str, list[dict[str, Any]]]:
    """Return the rows to publish for *topology*, without keys (pure, deterministic).

    Only geometry, kinds, labels and aggregate numbers are taken: nothing that could identify a
    person (``Topology.meta`` is not published; ``Region.stats`` must hold aggregates only).

    Raises
    ------
    GraphError
        A doorway or object refers to a region that is not in the topology, or ids repeat.
    """
    regions = sorted(topology.regions, key=lambda r: r.id)
    ids = [r.id for r in regions]
    if len(set(ids)) != len(ids):
        raise GraphError("topology has repeated region ids; cannot publish")
    known = set(ids)
    spaces = []
    for r in regions:
        c = r.polygon.centroid if not r.polygon.is_empty else Point(0, 0)
        minx, miny, maxx, maxy = r.polygon.bounds
        spaces.append({
            "id": str(r.id), "kind": str(r.kind), "label": r.label,
            "areaM2": _r(r.area_m2), "confidence": _r(r.confidence),
            "polygon": _wkt(r.polygon), "cx": _r(c.x), "cy": _r(c.y),
            "minX": _r(minx), "minY": _r(miny), "maxX": _r(maxx), "maxY": _r(maxy),
            "stats": json.dumps({str(k): _r(v) for k, v in sorted(r.stats.items())},
                                sort_keys=True),
        })
    doorways = []
    for d in sorted(topology.doorways, key=lambda d: d.id):
        a, b = d.connects
        if a not in known or b not in known:
            raise GraphError(f"doorway {d.id} connects unknown region(s) {a!r}, {b!r}")
        mx, my = d.midpoint
        doorways.append({
            "id": str(d.id), "aId": str(a), "bId": str(b), "line": _wkt(d.line),
            "x": _r(mx), "y": _r(my), "widthM": _r(d.width_m), "clearanceM": _r(d.clearance_m),
            "confidence": _r(d.confidence), "flow": _r(d.flow),
        })
    objects = []
    for o in sorted(topology.objects, key=lambda o: o.id):
        c = o.polygon.centroid
        space = o.region if o.region in known else None
        objects.append({
            "id": str(o.id), "kind": str(o.kind), "polygon": _wkt(o.polygon),
            "x": _r(c.x), "y": _r(c.y), "sizeM": [_r(o.size_m[0]), _r(o.size_m[1])],
            "orientationDeg": _r(o.orientation_deg), "meanHeightM": _r(o.mean_height_m),
            "spaceId": space,
        })
    waypoints = []
    wids = set()
    for w in sorted(topology.waypoints, key=lambda w: w.id):
        wids.add(w.id)
        waypoints.append({
            "id": str(w.id), "x": _r(w.x), "y": _r(w.y), "clearanceM": _r(w.clearance_m),
            "space": w.region if w.region in known else None,
        })
    paths = []
    for i, p in enumerate(topology.paths):
        if p.source not in wids or p.target not in wids:
            raise GraphError(
                f"backbone path {i} joins unknown waypoint(s) {p.source!r}, {p.target!r}"
            )
        line = _wkt(LineString(p.coords)) if len(p.coords) >= 2 else None
        paths.append({
            "id": f"p{i}", "sourceId": str(p.source), "targetId": str(p.target),
            "lengthM": _r(p.length_m), "minClearanceM": _r(p.min_clearance_m), "line": line,
        })
    return {"spaces": spaces, "doorways": doorways, "objects": objects,
            "waypoints": waypoints, "paths": paths}


def content_version(content: Mapping[str, Any], info: EpochInfo) -> str:
    """Return the version (digest prefix) of an epoch's *content* — equal content, equal version."""
    blob = json.dumps({"info": asdict(info), "content": content}, sort_keys=True,
                      separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:VERSION_LEN]


#: Column order of the list rows sent to each ``queries/publish_<kind>.cypher``.
WIRE_COLUMNS: dict[str, tuple[str, ...]] = {
    "spaces": ("id", "kind", "label", "areaM2", "confidence", "polygon", "cx", "cy",
               "minX", "minY", "maxX", "maxY", "stats"),
    "doorways": ("id", "aId", "bId", "line", "x", "y", "widthM", "clearanceM", "confidence",
                 "flow"),
    "objects": ("id", "kind", "polygon", "x", "y", "sizeM", "orientationDeg", "meanHeightM",
                "spaceId"),
    "waypoints": ("id", "x", "y", "clearanceM", "space"),
    "paths": ("id", "sourceId", "targetId", "lengthM", "minClearanceM", "line"),
}


def wire_rows(content: Mapping[str, list[dict[str, Any]]]) -> dict[str, list[list[Any]]]:
    """The rows of :func:`epoch_content` as positional lists (``WIRE_COLUMNS``) for UNWIND.

    Lists instead of maps halve what the driver packs and sends; element keys are built in
    Cypher from ``$prefix`` and the id.
    """
    return {kind: [[r[c] for c in cols] for r in content[kind]]
            for kind, cols in WIRE_COLUMNS.items()}


def _batches(rows: Sequence[list[Any]], size: int) -> Iterator[Sequence[list[Any]]]:
    for i in range(0, len(rows), size):
        yield rows[i:i + size]


# --------------------------------------------------------------------------- read-only Cypher

_STRIP = re.compile(r"'(?:[^'\\]|\\.)*'|\"(?:[^\"\\]|\\.)*\"|`[^`]*`|//[^\n]*|/\*.*?\*/", re.S)
_WRITE = re.compile(
    r"\b(CREATE|MERGE|DELETE|DETACH|SET|REMOVE|DROP|FOREACH|LOAD\s+CSV|ALTER|GRANT|DENY|REVOKE|"
    r"RENAME|START|STOP|TERMINATE|IN\s+TRANSACTIONS)\b",
    re.I,
)


def check_read_only(query: str) -> None:
    """Reject a Cypher text that contains a write clause (outside strings and comments).

    Raises
    ------
    GraphError
        Naming the offending clause.
    """
    bare = _STRIP.sub(" ", query)
    m = _WRITE.search(bare)
    if m:
        raise GraphError(f"treadmap cypher is read-only: {m.group(1).upper()} is not allowed")


# --------------------------------------------------------------------------- geometry helpers


def _iou(a: BaseGeometry, b: BaseGeometry) -> float:
    if a.is_empty or b.is_empty:
        return 0.0
    inter = a.intersection(b).area
    if inter <= 0:
        return 0.0
    return float(inter / a.union(b).area)


def _match_greedy(pairs: Iterable[tuple[float, str, str]]) -> list[tuple[str, str, float]]:
    """One-to-one matching: best score first (ties by ids, deterministic)."""
    out: list[tuple[str, str, float]] = []
    used_a: set[str] = set()
    used_b: set[str] = set()
    for score, a, b in sorted(pairs, key=lambda t: (-t[0], t[1], t[2])):
        if a in used_a or b in used_b:
            continue
        used_a.add(a)
        used_b.add(b)
        out.append((a, b, score))
    return sorted(out)


def diff_elements(
    a: Mapping[str, Any],
    b: Mapping[str, Any],
    *,
    min_overlap: float = 0.5,
    max_shift_m: float = 1.0,
) -> dict[str, Any]:
    """Compare the content of two epochs (rows of ``epoch_elements``); pure.

    Spaces are matched one-to-one by polygon overlap (IoU ≥ *min_overlap*), doorways and objects
    by position (≤ *max_shift_m*). Returns matched / appeared / vanished lists per element type.
    """
    sa = {s["id"]: s for s in a["spaces"]}
    sb = {s["id"]: s for s in b["spaces"]}
    pa = {k: shapely_wkt.loads(v["polygon"]) for k, v in sa.items()}
    pb = {k: shapely_wkt.loads(v["polygon"]) for k, v in sb.items()}
    pairs = []
    for ka, ga in pa.items():
        for kb, gb in pb.items():
            if ga.bounds[0] > gb.bounds[2] or gb.bounds[0] > ga.bounds[2] \
                    or ga.bounds[1] > gb.bounds[3] or gb.bounds[1] > ga.bounds[3]:
                continue
            v = _iou(ga, gb)
            if v >= min_overlap:
                pairs.append((v, ka, kb))
    sm = _match_greedy(pairs)
    space_out = {
        "matched": [{"a": x, "b": y, "iou": round(v, 4), "labelA": sa[x].get("label"),
                     "labelB": sb[y].get("label")} for x, y, v in sm],
        "vanished": sorted(set(sa) - {x for x, _, _ in sm}),
        "appeared": sorted(set(sb) - {y for _, y, _ in sm}),
    }

    def by_position(rows_a: list[dict], rows_b: list[dict]) -> list[tuple[str, str, float]]:
        pr = []
        for ra in rows_a:
            for rb in rows_b:
                dist = math.hypot(ra["x"] - rb["x"], ra["y"] - rb["y"])
                if dist <= max_shift_m:
                    pr.append((-dist, ra["id"], rb["id"]))
        return [(x, y, -s) for x, y, s in _match_greedy(pr)]

    dm = by_position(list(a["doorways"]), list(b["doorways"]))
    om = by_position(list(a["objects"]), list(b["objects"]))
    return {
        "from": a.get("epoch"), "to": b.get("epoch"),
        "spaces": space_out,
        "doorways": {
            "matched": [{"a": x, "b": y, "distanceM": round(d, 3)} for x, y, d in dm],
            "closed": sorted({d["id"] for d in a["doorways"]} - {x for x, _, _ in dm}),
            "opened": sorted({d["id"] for d in b["doorways"]} - {y for _, y, _ in dm}),
        },
        "objects": {
            "matched": [{"a": x, "b": y, "distanceM": round(d, 3)} for x, y, d in om],
            "removed": sorted({o["id"] for o in a["objects"]} - {x for x, _, _ in om}),
            "appeared": sorted({o["id"] for o in b["objects"]} - {y for _, y, _ in om}),
        },
    }


def elements_to_topology(row: Mapping[str, Any]) -> Topology:
    """Rebuild a :class:`Topology` from an ``epoch_elements`` row (inverse of publishing)."""
    regions = []
    for s in sorted(row["spaces"], key=lambda s: s["id"]):
        poly = shapely_wkt.loads(s["polygon"])
        regions.append(Region(
            id=s["id"], polygon=poly, area_m2=float(s.get("areaM2") or poly.area),
            kind=s.get("kind") or "unknown", label=s.get("label"),
            confidence=float(s.get("confidence") if s.get("confidence") is not None else 1.0),
            stats={k: float(v) for k, v in json.loads(s.get("stats") or "{}").items()
                   if v is not None},
        ))
    doorways = []
    for d in sorted(row["doorways"], key=lambda d: d["id"]):
        a, b = d["spaces"]
        line = shapely_wkt.loads(d["line"])
        doorways.append(Doorway(
            id=d["id"], line=line, width_m=float(d["widthM"] or 0.0),
            clearance_m=float(d["clearanceM"] or 0.0), connects=(a, b),
            confidence=float(d["confidence"] if d["confidence"] is not None else 1.0),
            flow=float(d["flow"] or 0.0),
        ))
    objects = []
    for o in sorted(row["objects"], key=lambda o: o["id"]):
        size = o.get("sizeM") or [0.0, 0.0]
        objects.append(SpaceObject(
            id=o["id"], polygon=shapely_wkt.loads(o["polygon"]), kind=o.get("kind") or "object",
            size_m=(float(size[0] or 0.0), float(size[1] or 0.0)),
            orientation_deg=float(o.get("orientationDeg") or 0.0), region=o.get("space"),
            mean_height_m=o.get("meanHeightM"),
        ))
    waypoints = [
        Waypoint(id=w["id"], x=float(w["x"]), y=float(w["y"]),
                 clearance_m=float(w.get("clearanceM") or 0.0), region=w.get("space"))
        for w in sorted(row["waypoints"], key=lambda w: w["id"])
    ]

    def path_index(p: Mapping[str, Any]) -> int:
        tail = str(p.get("key") or "").rsplit(":p", 1)[-1]
        return int(tail) if tail.isdigit() else 0

    paths = []
    for p in sorted(row["paths"], key=path_index):
        coords = list(shapely_wkt.loads(p["line"]).coords) if p.get("line") else []
        paths.append(BackbonePath(
            source=p["source"], target=p["target"], length_m=float(p["lengthM"] or 0.0),
            min_clearance_m=float(p["minClearanceM"] or 0.0),
            coords=[(float(x), float(y)) for x, y, *_ in coords],
        ))
    return Topology(regions=regions, doorways=doorways, objects=objects, waypoints=waypoints,
                    paths=paths, meta={"epoch": row.get("epoch"),
                                       "valid_from": row.get("validFrom"),
                                       "valid_to": row.get("validTo")})


def _dijkstra(adj: Mapping[str, list[tuple[str, float]]], source: str,
              target: str) -> tuple[float, list[str]] | None:
    dist = {source: 0.0}
    prev: dict[str, str] = {}
    heap = [(0.0, source)]
    while heap:
        d, u = heapq.heappop(heap)
        if u == target:
            path = [u]
            while u in prev:
                u = prev[u]
                path.append(u)
            return d, path[::-1]
        if d > dist.get(u, math.inf):
            continue
        for v, w in adj.get(u, ()):
            nd = d + w
            if nd < dist.get(v, math.inf) - 1e-12 or (
                abs(nd - dist.get(v, math.inf)) <= 1e-12 and u < prev.get(v, u)
            ):
                dist[v] = nd
                prev[v] = u
                heapq.heappush(heap, (nd, v))
    return None


# --------------------------------------------------------------------------- the client


class WorldClient:
    """A typed client of the world model (one Neo4j database).

    Parameters
    ----------
    uri : str
        Bolt URI, e.g. ``bolt://127.0.0.1:7687``.
    auth : (user, password) or None
        ``None`` for a server without authentication (the managed one on loopback).
    database : str
        Database name (``neo4j``).
    """

    def __init__(self, uri: str, *, auth: tuple[str, str] | None = None,
                 database: str = "neo4j") -> None:
        from neo4j import GraphDatabase

        self.uri = uri
        self.database = database
        try:
            self._driver = GraphDatabase.driver(uri, auth=auth, connection_timeout=10.0,
                                                connection_acquisition_timeout=30.0,
                                                notifications_min_severity="OFF")
        except Exception as exc:  # noqa: BLE001 - invalid URI etc.
            raise GraphError(f"cannot create a Neo4j driver for {uri}: {exc}") from None
        self._schema_done = False
        self._route_cache: tuple[str, dict[str, Any]] | None = None
        # names of the spaces of epoch version `key` (validated by every query's answer)
        self._names: tuple[str, dict[str, Any]] = ("", {})

    # -- plumbing ---------------------------------------------------------------------------

    def close(self) -> None:
        """Close the driver and its connections."""
        self._driver.close()

    def __enter__(self) -> WorldClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def session(self, *, read: bool = False) -> Any:
        """A ``neo4j.Session`` on the world database (for callers with their own queries)."""
        from neo4j import READ_ACCESS, WRITE_ACCESS

        return self._driver.session(database=self.database,
                                    default_access_mode=READ_ACCESS if read else WRITE_ACCESS)

    def _read(self, name: str, **params: Any) -> list[dict[str, Any]]:
        from neo4j import RoutingControl
        from neo4j.exceptions import DriverError, Neo4jError

        try:
            records, _, _ = self._driver.execute_query(
                resources.cypher(name), params, database_=self.database,
                routing_=RoutingControl.READ,
            )
        except (DriverError, OSError) as exc:
            raise GraphError(f"Neo4j at {self.uri} is unreachable or failed: {exc}") from None
        except Neo4jError as exc:
            raise GraphError(f"query {name} failed: {exc.message or exc}") from None
        return [r.data() for r in records]

    def _write(self, session: Any, name: str, **params: Any) -> list[dict[str, Any]]:
        from neo4j.exceptions import DriverError, Neo4jError

        text = resources.cypher(name)
        try:
            return list(session.execute_write(lambda tx: [r.data() for r in tx.run(text, params)]))
        except (DriverError, OSError) as exc:
            raise GraphError(f"Neo4j at {self.uri} is unreachable or failed: {exc}") from None
        except Neo4jError as exc:
            raise GraphError(f"query {name} failed: {exc.message or exc}") from None

    def ping(self) -> bool:
        """Return whether the server answers ``RETURN 1``."""
        try:
            with self.session(read=True) as s:
                return bool(s.run("RETURN 1 AS ok").single(strict=True)["ok"] == 1)
        except Exception:  # noqa: BLE001
            return False

    def apply_schema(self) -> None:
        """Apply ``schemas/neo4j.cypher`` (idempotent: every statement is IF NOT EXISTS)."""
        from neo4j.exceptions import DriverError, Neo4jError

        if self._schema_done:
            return
        text = resources.schema("neo4j", ".cypher")
        statements = [s.strip() for s in re.split(r";\s*\n", text)]
        try:
            with self.session() as session:
                for stmt in statements:
                    body = "\n".join(ln for ln in stmt.splitlines()
                                     if not ln.strip().startswith("//")).strip()
                    if body:
                        session.run(body.rstrip(";")).consume()
                session.run("CALL db.awaitIndexes(300)").consume()
        except (DriverError, OSError) as exc:
            raise GraphError(f"Neo4j at {self.uri} is unreachable or failed: {exc}") from None
        except Neo4jError as exc:
            raise GraphError(
                f"applying schemas/neo4j.cypher failed: {exc.message or exc}"
            ) from None
        self._schema_done = True

    # -- publishing -------------------------------------------------------------------------

    def publish(
        self,
        topology: Topology,
        *,
        epoch: str | EpochInfo,
        valid_from: str | None = None,
        valid_to: str | None = None,
        batch: int = BATCH,
        parallel: bool = True,
    ) -> PublishResult:
        """Publish *topology* as *epoch* and make it current — atomically and idempotently.

        The content is written in batches under a new version key while readers still see the
        previous content, then one transaction flips the epoch's version and the ``Current``
        pointer. Every read query takes the live version once, so it sees one version whole; the
        version just replaced is kept until the epoch is published again (a read that took it just
        before the flip still finds all of it, and publishing it back only flips the pointer), and
        older superseded content is deleted. Publishing identical content again changes nothing
        (``changed`` is ``False``).

        Parameters
        ----------
        topology : Topology
        epoch : str or EpochInfo
            Epoch id (e.g. ``topology.meta["epoch"]``), or an :class:`EpochInfo`.
        valid_from, valid_to : str
            Validity of the epoch (ISO dates); required with a plain epoch id.
        batch : int
            Rows per UNWIND batch.
        parallel : bool
            Write the two independent chains (spaces → doorways → objects, waypoints → paths)
            in two concurrent transactions.
        """
        t0 = time.perf_counter()
        if isinstance(epoch, EpochInfo):
            info = epoch
        else:
            if valid_from is None or valid_to is None:
                raise GraphError("publish needs valid_from and valid_to with an epoch id")
            info = EpochInfo(str(epoch), str(valid_from), str(valid_to))
        if not info.epoch or any(c in info.epoch for c in "#:"):
            raise GraphError(f"invalid epoch id {info.epoch!r} (empty, or contains '#' or ':')")
        content = epoch_content(topology)
        version = content_version(content, info)
        counts = {k: len(v) for k, v in content.items()}
        max_radius = max(
            (math.hypot(max(r["cx"] - r["minX"], r["maxX"] - r["cx"]),
                        max(r["cy"] - r["minY"], r["maxY"] - r["cy"]))
             for r in content["spaces"]), default=0.0)
        self.apply_schema()
        base = {"epoch": info.epoch, "version": version, "validFrom": info.valid_from,
                "validTo": info.valid_to}
        with self.session() as session:
            state = self._write(session, "publish_epoch_get", epoch=info.epoch,
                                validTo=info.valid_to)
            if state and state[0]["version"] == version and state[0]["complete"] \
                    and (state[0]["current"] or not state[0]["newest"]):
                # the same content is live already (and would not become current): no-op
                return PublishResult(info.epoch, version, False, counts,
                                     time.perf_counter() - t0)
            # the content is written already when it is the live version (of an epoch that now
            # becomes current) or the previous one, kept whole for readers (see the commit)
            already = bool(state and state[0]["complete"]
                           and version in (state[0]["version"], state[0]["previousVersion"]))
            if not already:
                self._write(session, "publish_epoch_stage", **base)
                while self._write(session, "publish_epoch_purge", epoch=info.epoch,
                                  version=version, limit=5000)[0]["deleted"]:
                    pass
                rows = wire_rows(content)
                prefix = f"{info.epoch}#{version}"

                def chain(kinds: Sequence[str]) -> None:
                    with self.session() as own:
                        for kind in kinds:
                            for chunk in _batches(rows[kind], batch):
                                self._write(own, f"publish_{kind}", rows=list(chunk),
                                            prefix=prefix, **base)

                # two independent chains in parallel transactions (doorways and objects need
                # their spaces, paths their waypoints); Neo4j runs each on its own core
                with ThreadPoolExecutor(max_workers=2 if parallel else 1) as pool:
                    jobs = [pool.submit(chain, ("spaces", "doorways", "objects")),
                            pool.submit(chain, ("waypoints", "paths"))]
                    for job in jobs:
                        job.result()
            self._write(
                session, "publish_epoch_commit", **base, counts=counts,
                maxRadiusM=_r(max_radius),
                digest=version, publishedAt=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            )
            while self._write(session, "publish_epoch_cleanup", epoch=info.epoch,
                              limit=5000)[0]["deleted"]:
                pass
        self._route_cache = None
        self._names = ("", {})
        return PublishResult(info.epoch, version, True, counts, time.perf_counter() - t0)

    # -- reading ----------------------------------------------------------------------------

    def current_epoch(self) -> dict[str, Any] | None:
        """The current epoch (id, validity, counts) or ``None`` when nothing is published."""
        rows = self._read("current_epoch")
        return rows[0] if rows else None

    def _require_current(self) -> dict[str, Any]:
        cur = self.current_epoch()
        if cur is None:
            raise GraphError("the world model is empty: no epoch has been published yet "
                             "(run `treadmap refresh`)")
        return cur

    def epochs(self) -> list[dict[str, Any]]:
        """Every published epoch, oldest first."""
        return self._read("epochs")

    def spaces(self) -> list[dict[str, Any]]:
        """The spaces of the current epoch: id, label, kind, areaM2, centroid x/y, doorways."""
        self._require_current()
        return self._read("spaces")

    def resolve(self, name: str) -> SpaceRef:
        """Find a space of the current epoch by id or label (case-insensitive).

        Raises
        ------
        NotFoundError
            No such space; the message and ``candidates`` list near matches.
        GraphError
            The label names several spaces (use an id).
        """
        return self.resolve_many([name])[0]

    def _load_names(self) -> None:
        rows = self._read("space_names")
        if not rows:
            self._require_current()
        ids: dict[str, SpaceRef] = {}
        labels: dict[str, list[SpaceRef]] = {}
        for r in sorted(rows, key=lambda r: r["id"]):
            ref = SpaceRef(r["id"], r["label"], r["kind"])
            ids[ref.id] = ref
            if ref.label:
                labels.setdefault(ref.label.lower(), []).append(ref)
        self._names = (rows[0]["epochKey"] if rows else "", {"ids": ids, "labels": labels})

    def resolve_many(self, names: Sequence[str]) -> list[SpaceRef]:
        """Resolve several names (see :meth:`resolve`) against the current epoch.

        The current epoch's names are fetched once and reused until a query answers from a
        newer epoch version (or a name is missing, which triggers one reload).
        """
        out = []
        for name in names:
            ref = None
            for fresh in (False, True):
                if fresh or not self._names[0]:
                    self._load_names()
                table = self._names[1]
                ref = table["ids"].get(name)
                if ref is None:
                    hits = table["labels"].get(name.lower(), [])
                    if len(hits) > 1:
                        ids = ", ".join(h.id for h in hits)
                        raise GraphError(f"{name!r} names several spaces ({ids}); use an id")
                    ref = hits[0] if hits else None
                if ref is not None:
                    break
            if ref is None:
                table = self._names[1]
                pool = list(table["ids"]) + [refs[0].label for refs in table["labels"].values()
                                             if refs[0].label]
                near = difflib.get_close_matches(name, pool, n=5, cutoff=0.5)
                lowered = {p.lower(): p for p in pool}
                near += [lowered[k] for k in difflib.get_close_matches(
                    name.lower(), list(lowered), n=5, cutoff=0.5) if lowered[k] not in near]
                hint = f"; did you mean {', '.join(repr(n) for n in near[:5])}?" if near else ""
                raise NotFoundError(f"no space {name!r} in the current epoch{hint}",
                                    candidates=near[:5])
            out.append(ref)
        return out

    def can_reach(self, source: str, target: str) -> ReachAnswer:
        """Can one get from space *source* to *target*? With the path of spaces and doorways."""
        for _attempt in range(3):
            cached_key = self._names[0]
            a, b = self.resolve_many([source, target])
            if a.id == b.id:
                return ReachAnswer(True, [a.id], [], [a.label], a.id, b.id)
            rows = self._read("can_reach", **{"from": a.id, "to": b.id})
            if rows and (not cached_key or rows[0]["epochKey"] == cached_key):
                break
            self._names = ("", {})  # a new epoch (version) was published: resolve again
        else:
            raise GraphError("the current epoch kept changing during the query; ask again")
        r = rows[0]
        if not r["found"]:
            return ReachAnswer(False, [], [], [], a.id, b.id)
        return ReachAnswer(True, list(r["path"]), list(r["doorways"]), list(r["labels"]),
                           a.id, b.id)

    def neighbours(self, space: str) -> list[dict[str, Any]]:
        """The spaces joined to *space* by a doorway: id, label, kind, doorway, widthM."""
        self._names = ("", {})  # the neighbours query cannot validate a cached id: reload
        ref = self.resolve(space)
        return self._read("neighbours", space=ref.id)

    def where_am_i(self, x: float, y: float) -> dict[str, Any]:
        """The space holding point (*x*, *y*): ``{"space": id, "label", "kind"}``.

        ``{"space": None, "label": None, "kind": None}`` when the point is in no space.
        Candidates come from a bounding-box filter in Cypher; the exact test is shapely's.
        """
        self._require_current()
        pt = Point(float(x), float(y))
        for row in self._read("where_candidates", x=float(x), y=float(y)):
            if shapely_wkt.loads(row["polygon"]).covers(pt):
                return {"space": row["id"], "label": row["label"], "kind": row["kind"]}
        return {"space": None, "label": None, "kind": None}

    def _route_graph(self) -> dict[str, Any]:
        cur = self._require_current()
        if self._route_cache is not None and self._route_cache[0] == cur["key"]:
            return self._route_cache[1]
        rows = self._read("route_graph")
        if not rows:
            raise GraphError("the current epoch changed during the query; ask again")
        g = rows[0]
        adj: dict[str, list[tuple[str, float]]] = {}
        for p in g["paths"]:
            w = float(p["lengthM"] or 0.0)
            adj.setdefault(p["source"], []).append((p["target"], w))
            adj.setdefault(p["target"], []).append((p["source"], w))
        data = {
            "waypoints": {w["id"]: w for w in g["waypoints"]},
            "adj": adj,
            "spaces": {s["id"]: s for s in g["spaces"]},
        }
        self._route_cache = (g["key"], data)
        return data

    def route(self, source: str, target: str) -> RouteAnswer:
        """The backbone route (paper §5) from space *source* to *target*.

        From the centroid of *source* to its nearest waypoint (one inside the space if it has
        any), along the backbone (Dijkstra on ``PATH.lengthM``), to the waypoint nearest the
        centroid of *target*. ``lengthM`` includes both end legs.
        """
        a, b = self.resolve_many([source, target])
        g = self._route_graph()
        wps = g["waypoints"]
        if not wps:
            return RouteAnswer(False, a.id, b.id, [], None, [])

        def anchor(space: str) -> tuple[str, float]:
            """The waypoint nearest the space's centroid (preferring those inside it)."""
            c = g["spaces"][space]
            inside = [w for w in wps.values() if w["space"] == space] or list(wps.values())
            best = min(inside, key=lambda w: (math.hypot(w["x"] - c["x"], w["y"] - c["y"]),
                                              w["id"]))
            return best["id"], math.hypot(best["x"] - c["x"], best["y"] - c["y"])

        if a.id not in g["spaces"] or b.id not in g["spaces"]:
            self._route_cache = None
            self._names = ("", {})
            raise GraphError("the current epoch changed during the query; ask again")
        wa, da = anchor(a.id)
        wb, db = anchor(b.id)
        found = _dijkstra(g["adj"], wa, wb)
        if found is None:
            return RouteAnswer(False, a.id, b.id, [], None, [])
        length, ids = found
        pts = [{"id": i, "x": round(wps[i]["x"], 3), "y": round(wps[i]["y"], 3),
                "space": wps[i]["space"]} for i in ids]
        spaces: list[str] = [a.id]
        for p in pts:
            if p["space"] and p["space"] != spaces[-1]:
                spaces.append(p["space"])
        if spaces[-1] != b.id:
            spaces.append(b.id)
        return RouteAnswer(True, a.id, b.id, pts, length + da + db, spaces)

    def epoch_elements(self, epoch: str | None = None) -> dict[str, Any]:
        """The full live content of *epoch* (default the current one) as plain rows."""
        if epoch is None:
            epoch = self._require_current()["epoch"]
        rows = self._read("epoch_elements", epoch=epoch)
        if not rows:
            known = [e["epoch"] for e in self.epochs()]
            near = difflib.get_close_matches(epoch, known, n=5, cutoff=0.3)
            raise NotFoundError(f"no published epoch {epoch!r}", candidates=near)
        return rows[0]

    def epoch_topology(self, epoch: str | None = None) -> Topology:
        """Rebuild the :class:`Topology` of *epoch* (default current) from the graph."""
        return elements_to_topology(self.epoch_elements(epoch))

    def epoch_diff(self, a: str, b: str, *, min_overlap: float = 0.5,
                   max_shift_m: float = 1.0) -> dict[str, Any]:
        """Compare two published epochs (see :func:`diff_elements`); used by drift."""
        return diff_elements(self.epoch_elements(a), self.epoch_elements(b),
                             min_overlap=min_overlap, max_shift_m=max_shift_m)

    def cypher(self, query: str, params: Mapping[str, Any] | None = None,
               *, limit: int = 1000) -> tuple[list[str], list[dict[str, Any]]]:
        """Run a user's read-only Cypher query; returns (column names, rows).

        Write clauses are rejected before sending; the query runs in a READ transaction and
        must plan as a read-only query (``EXPLAIN`` query type ``r``).
        """
        from neo4j.exceptions import DriverError, Neo4jError

        check_read_only(query)
        try:
            with self.session(read=True) as session:
                plan = session.run("EXPLAIN " + query, dict(params or {})).consume()
                if plan.query_type not in ("r", None):
                    raise GraphError(f"treadmap cypher is read-only; this query is of type "
                                     f"{plan.query_type!r}")

                def work(tx: Any) -> tuple[list[str], list[dict[str, Any]]]:
                    res = tx.run(query, dict(params or {}))
                    keys = list(res.keys())
                    rows = []
                    for rec in res:
                        rows.append(rec.data())
                        if len(rows) >= limit:
                            break
                    return keys, rows

                return session.execute_read(work)
        except (DriverError, OSError) as exc:
            raise GraphError(f"Neo4j at {self.uri} is unreachable or failed: {exc}") from None
        except Neo4jError as exc:
            raise GraphError(f"query failed: {exc.message or exc}") from None

    def wipe(self) -> None:
        """Delete every node and relationship of the database (tests; irreversible)."""
        with self.session() as session:
            while self._write(session, "wipe_batch", limit=10000)[0]["deleted"]:
                pass
        self._route_cache = None

    def dump(self) -> list[str]:
        """Every node and relationship as sorted canonical JSON lines (tests, debugging)."""
        rows = self._read("dump")
        return sorted(json.dumps(r, sort_keys=True, default=str) for r in rows)


def connect(settings: Settings) -> WorldClient:
    """Return a client of the configured world model.

    An external server when ``[neo4j] uri`` / ``TREADMAP_NEO4J_URI`` is set, else the managed
    server of the state directory (``treadmap neo4j start``).

    Raises
    ------
    GraphError
        No server is configured or running, or it does not answer.
    """
    from treadmap import server

    n = settings.neo4j
    if n.uri:
        client = WorldClient(n.uri, auth=(n.user, n.password) if n.password else None,
                             database=n.database)
        if not client.ping():
            client.close()
            raise GraphError(f"the Neo4j server at {n.uri} does not answer (TREADMAP_NEO4J_URI)")
        return client
    info = server.status(settings, check=False)
    if info is None:
        raise GraphError(
            f"no Neo4j server: none configured (TREADMAP_NEO4J_URI) and the managed one of "
            f"{settings.state} is not running — start it with `treadmap neo4j start`"
        )
    auth = ("neo4j", n.password) if info.auth else None  # the launcher's user
    client = WorldClient(info.uri, auth=auth, database=n.database)
    if not client.ping():
        client.close()
        raise GraphError(f"the managed Neo4j at {info.uri} does not answer; "
                         "restart it with `treadmap neo4j stop && treadmap neo4j start`")
    return client
