"""Operator decisions: name, merge and split spaces, confirm or reject doorways (paper §5).

The paper stops at candidate partitions and leaves the rest to people: "present the options to
human operators, who can assign semantics and confirm and merge the correct partitions" (§5).
An operator's decision is stored **outside the graph**, in the DuckDB state file
(``<state>/treadmap.duckdb``, table ``decisions``, DDL ``schemas/decisions.sql``), together with
the geometry it was made on (the region polygon, or a doorway's midpoint), because region and
doorway ids are not stable across epochs. Every later epoch gets the decisions re-applied by
:func:`apply_decisions` — a pure function the pipeline calls before publishing — which matches the
new regions to the decided geometry by overlap (IoU ≥ threshold) and doorways by position. A
decision that no longer matches anything is reported (status ``unmatched``), never dropped.

Semantics
---------
label
    The best-overlapping region gets the label (and kind, if given).
merge
    The regions best covering each of the merged parts become one region (id ``"A+B"``, polygon
    the union); doorways between them become internal and are removed, others are re-pointed.
    If all parts already lie in one region, the decision is ``satisfied``.
split
    The matched region is cut by the operator's line into the two sides (ids ``"R/1"`` left of
    the line, ``"R/2"`` right); the cut becomes an opening (doorway ``"R/cut"``) joining them.
    If the region is already split that way, the decision is ``satisfied``. (``treadmap split``
    without a line undoes a merge decision instead.)
door_confirm / door_reject
    The doorway whose midpoint is nearest (within a tolerance) is confirmed (confidence 1.0) or
    removed from the model (so no route goes through it).

Decisions are applied in the order they were made; applying them twice gives the same result.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from shapely import wkt as shapely_wkt
from shapely.geometry import LineString, MultiPolygon, Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import split as shapely_split
from shapely.ops import unary_union

from treadmap import resources
from treadmap.config import Settings
from treadmap.errors import InputError, NotFoundError
from treadmap.model import Doorway, Region, Topology

DecisionKind = Literal["label", "merge", "split", "door_confirm", "door_reject"]
Status = Literal["applied", "satisfied", "unmatched"]

#: Default IoU a new region needs with a decided polygon to inherit the decision.
MIN_IOU = 0.5
#: Default distance (m) between doorway midpoints for a door decision to carry over.
DOOR_TOLERANCE_M = 1.0


@dataclass(frozen=True, slots=True)
class Decision:
    """One operator decision with the geometry it was made on (see the module docstring)."""

    kind: DecisionKind
    geometry: str
    parts: tuple[str, ...] = ()
    label: str | None = None
    space_kind: str | None = None
    subject: str = ""
    epoch: str | None = None
    id: int | None = None
    created_at: str | None = None
    active: bool = True

    def describe(self) -> str:
        """A one-line human description."""
        what = {
            "label": f"label {self.subject} as {self.label!r}"
                     + (f" ({self.space_kind})" if self.space_kind else ""),
            "merge": f"merge {self.subject}",
            "split": f"split {self.subject}",
            "door_confirm": f"confirm doorway {self.subject}",
            "door_reject": f"reject doorway {self.subject}",
        }[self.kind]
        return f"#{self.id} {what}" if self.id is not None else what


@dataclass(frozen=True, slots=True)
class Applied:
    """What re-applying one decision to an epoch did."""

    decision: Decision
    status: Status
    targets: tuple[str, ...] = ()
    detail: str = ""

    def __str__(self) -> str:
        tgt = f" -> {', '.join(self.targets)}" if self.targets else ""
        det = f" ({self.detail})" if self.detail else ""
        return f"decision {self.decision.describe()}: {self.status}{tgt}{det}"

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready rendering."""
        return {"id": self.decision.id, "kind": self.decision.kind,
                "subject": self.decision.subject, "status": self.status,
                "targets": list(self.targets), "detail": self.detail}


@dataclass(slots=True)
class _Work:
    regions: list[Region]
    doorways: list[Doorway]
    topo: Topology
    report: list[Applied] = field(default_factory=list)


# --------------------------------------------------------------------------- geometry


def _iou(a: BaseGeometry, b: BaseGeometry) -> float:
    if a.is_empty or b.is_empty or not _bbox_overlap(a, b):
        return 0.0
    inter = a.intersection(b).area
    return float(inter / a.union(b).area) if inter > 0 else 0.0


def _bbox_overlap(a: BaseGeometry, b: BaseGeometry) -> bool:
    ax0, ay0, ax1, ay1 = a.bounds
    bx0, by0, bx1, by1 = b.bounds
    return not (ax0 > bx1 or bx0 > ax1 or ay0 > by1 or by0 > ay1)


def _covered(part: BaseGeometry, by: BaseGeometry) -> float:
    """Fraction of *part*'s area inside *by*."""
    if part.is_empty or part.area <= 0 or not _bbox_overlap(part, by):
        return 0.0
    return float(part.intersection(by).area / part.area)


def _best_region(regions: Sequence[Region], geom: BaseGeometry, *, min_iou: float,
                 allow_cover: bool = False) -> Region | None:
    """The region overlapping *geom* best (IoU; with *allow_cover*, also coverage of *geom*).

    ``None`` when no region reaches *min_iou*, or when two tie for best (an ambiguous match,
    e.g. a label given before its region was split in half, is not guessed).
    """
    scored = []
    for r in regions:
        score = _iou(r.polygon, geom)
        if allow_cover:
            score = max(score, _covered(geom, r.polygon))
        if score >= min_iou:
            scored.append((score, r))
    if not scored:
        return None
    scored.sort(key=lambda t: (-t[0], t[1].id))
    if len(scored) > 1 and scored[0][0] - scored[1][0] < 1e-9:
        return None
    return scored[0][1]


def _extend(line: LineString, by: float) -> LineString:
    (x0, y0), (x1, y1) = line.coords[0], line.coords[-1]
    length = math.hypot(x1 - x0, y1 - y0)
    if length == 0:
        raise InputError("a split line needs two distinct end points")
    ux, uy = (x1 - x0) / length, (y1 - y0) / length
    return LineString([(x0 - ux * by, y0 - uy * by), (x1 + ux * by, y1 + uy * by)])


def _side(line: LineString, p: Point) -> float:
    (x0, y0), (x1, y1) = line.coords[0], line.coords[-1]
    return (x1 - x0) * (p.y - y0) - (y1 - y0) * (p.x - x0)


def cut_polygon(polygon: Polygon | MultiPolygon,
                line: LineString) -> tuple[BaseGeometry, BaseGeometry, LineString] | None:
    """Cut *polygon* by the (extended) *line* into its left and right sides.

    Returns ``(left, right, opening)`` — the opening is the longest piece of the line inside the
    polygon — or ``None`` when the line does not cut the polygon in two.
    """
    minx, miny, maxx, maxy = polygon.bounds
    ext = _extend(line, math.hypot(maxx - minx, maxy - miny) + 1.0)
    pieces = list(shapely_split(polygon, ext).geoms)
    left = [g for g in pieces if _side(ext, g.representative_point()) > 0]
    right = [g for g in pieces if _side(ext, g.representative_point()) <= 0]
    if not left or not right:
        return None
    inside = polygon.intersection(ext)
    segs = [g for g in getattr(inside, "geoms", [inside]) if isinstance(g, LineString)]
    if not segs:
        return None
    opening = max(segs, key=lambda s: (s.length, s.coords[0]))
    return unary_union(left), unary_union(right), opening


# --------------------------------------------------------------------------- applying


def _remap(work: _Work, mapping: Mapping[str, str], *, doorway_parts: Mapping[str, Any] | None
           = None) -> None:
    """Point doorways, waypoints and objects of old region ids at new ones."""
    kept = []
    for d in work.doorways:
        a, b = d.connects
        if doorway_parts is not None:
            a = doorway_parts.get(f"{d.id}|{a}", mapping.get(a, a))
            b = doorway_parts.get(f"{d.id}|{b}", mapping.get(b, b))
        else:
            a, b = mapping.get(a, a), mapping.get(b, b)
        if a == b:
            continue  # became internal to a merged region
        d.connects = (a, b)
        kept.append(d)
    work.doorways = kept
    for w in work.topo.waypoints:
        if w.region is not None and w.region in mapping:
            w.region = mapping[w.region]
    for o in work.topo.objects:
        if o.region is not None and o.region in mapping:
            o.region = mapping[o.region]


def _apply_label(work: _Work, d: Decision, min_iou: float) -> Applied:
    geom = shapely_wkt.loads(d.geometry)
    r = _best_region(work.regions, geom, min_iou=min_iou)
    if r is None:
        return Applied(d, "unmatched", detail=f"no single region overlaps it by IoU >= {min_iou}")
    r.label = d.label
    if d.space_kind in ("room", "corridor", "unknown"):
        r.kind = d.space_kind  # type: ignore[assignment]
    return Applied(d, "applied", (r.id,))


def _apply_merge(work: _Work, d: Decision, min_iou: float) -> Applied:
    parts = [shapely_wkt.loads(p) for p in d.parts] or [shapely_wkt.loads(d.geometry)]
    members: list[Region] = []
    for p in parts:
        r = _best_region(work.regions, p, min_iou=min_iou, allow_cover=True)
        if r is not None and r not in members:
            members.append(r)
    if not members:
        return Applied(d, "unmatched", detail="none of the merged parts matches a region")
    if len(members) == 1:
        return Applied(d, "satisfied", (members[0].id,), "already one region")
    members.sort(key=lambda r: (-r.polygon.area, r.id))
    poly = unary_union([m.polygon for m in members])
    new_id = "+".join(sorted(m.id for m in members))
    head = members[0]
    merged = Region(
        id=new_id, polygon=poly, area_m2=float(poly.area), kind=head.kind,
        label=next((m.label for m in members if m.label), None),
        confidence=min(m.confidence for m in members), stats=dict(head.stats),
    )
    ids = {m.id for m in members}
    idx = min(i for i, r in enumerate(work.regions) if r.id in ids)
    rest = [r for r in work.regions if r.id not in ids]
    rest.insert(min(idx, len(rest)), merged)
    work.regions = rest
    _remap(work, {m: new_id for m in ids})
    return Applied(d, "applied", (new_id,), f"{len(members)} of {len(parts)} parts merged")


def _apply_split(work: _Work, d: Decision, min_iou: float) -> Applied:
    geom = shapely_wkt.loads(d.geometry)
    if not d.parts:
        return Applied(d, "unmatched", detail="no split line recorded")
    line = shapely_wkt.loads(d.parts[0])
    r = _best_region(work.regions, geom, min_iou=min_iou)
    cut = cut_polygon(r.polygon, line) if r is not None else None
    if r is not None and cut is not None:
        left, right, opening = cut
        # a region that is already one side of an earlier identical cut is "satisfied"
        if min(left.area, right.area) > 1e-9 * max(r.polygon.area, 1e-12) and \
                min(left.area, right.area) / r.polygon.area > 0.02:
            ids = (f"{r.id}/1", f"{r.id}/2")
            new = [Region(ids[0], left, float(left.area), r.kind, None, r.confidence,
                          dict(r.stats)),
                   Region(ids[1], right, float(right.area), r.kind, None, r.confidence,
                          dict(r.stats))]
            i = work.regions.index(r)
            work.regions[i:i + 1] = new

            def part_of(p: Point) -> str:
                return ids[0] if left.distance(p) <= right.distance(p) else ids[1]

            door_parts = {}
            for dw in work.doorways:
                if r.id in dw.connects:
                    door_parts[f"{dw.id}|{r.id}"] = part_of(Point(dw.midpoint))
            for w in work.topo.waypoints:
                if w.region == r.id:
                    w.region = part_of(Point(w.x, w.y))
            for o in work.topo.objects:
                if o.region == r.id:
                    o.region = part_of(o.polygon.centroid)
            _remap(work, {}, doorway_parts=door_parts)
            work.doorways.append(Doorway(
                id=f"{r.id}/cut", line=opening, width_m=float(opening.length),
                clearance_m=float(opening.length) / 2.0, connects=ids, confidence=1.0,
                found_by="operator",
            ))
            return Applied(d, "applied", ids)
    inside = [x for x in work.regions if _covered(x.polygon, geom) >= 0.9]
    if len(inside) >= 2 and _iou(unary_union([x.polygon for x in inside]), geom) >= min_iou:
        return Applied(d, "satisfied", tuple(sorted(x.id for x in inside)), "already split")
    if r is None:
        return Applied(d, "unmatched", detail=f"no single region overlaps it by IoU >= {min_iou}")
    return Applied(d, "unmatched", (r.id,), "the line does not cut the region in two")


def _nearest_door(doorways: Sequence[Doorway], p: Point, tol: float) -> Doorway | None:
    best = None
    for dw in doorways:
        dist = math.hypot(dw.midpoint[0] - p.x, dw.midpoint[1] - p.y)
        if dist <= tol and (best is None or (dist, dw.id) < best[0]):
            best = ((dist, dw.id), dw)
    return None if best is None else best[1]


def _apply_door(work: _Work, d: Decision, tol: float) -> Applied:
    p = shapely_wkt.loads(d.geometry)
    dw = _nearest_door(work.doorways, p, tol)
    if d.kind == "door_confirm":
        if dw is None:
            return Applied(d, "unmatched", detail=f"no doorway within {tol} m")
        dw.confidence = 1.0
        return Applied(d, "applied", (dw.id,))
    if dw is None:
        return Applied(d, "satisfied", detail=f"no doorway within {tol} m")
    work.doorways = [x for x in work.doorways if x is not dw]
    return Applied(d, "applied", (dw.id,), "doorway removed")


def apply_decisions(
    topology: Topology,
    decisions: Sequence[Decision],
    *,
    min_iou: float = MIN_IOU,
    door_tolerance_m: float = DOOR_TOLERANCE_M,
) -> tuple[Topology, list[Applied]]:
    """Re-apply operator decisions to an epoch's topology (pure; the input is not changed).

    Parameters
    ----------
    topology : Topology
        The topology stage's output for the epoch.
    decisions : sequence of Decision
        In the order they were made (inactive ones are skipped).
    min_iou : float
        Overlap a region needs with a decided polygon.
    door_tolerance_m : float
        Distance within which a doorway midpoint matches a decided one.

    Returns
    -------
    (Topology, list of Applied)
        The new topology and one report entry per active decision.
    """
    topo = copy.deepcopy(topology)
    work = _Work(regions=topo.regions, doorways=topo.doorways, topo=topo)
    for d in decisions:
        if not d.active:
            continue
        if d.kind == "label":
            res = _apply_label(work, d, min_iou)
        elif d.kind == "merge":
            res = _apply_merge(work, d, min_iou)
        elif d.kind == "split":
            res = _apply_split(work, d, min_iou)
        elif d.kind in ("door_confirm", "door_reject"):
            res = _apply_door(work, d, door_tolerance_m)
        else:  # pragma: no cover - guarded by the table's CHECK
            res = Applied(d, "unmatched", detail=f"unknown kind {d.kind!r}")
        work.report.append(res)
    topo.regions, topo.doorways = work.regions, work.doorways
    return topo, work.report


# --------------------------------------------------------------------------- making decisions


def _wkt(geom: BaseGeometry) -> str:
    return shapely_wkt.dumps(geom, rounding_precision=6)


def find_region(topology: Topology, name: str) -> Region:
    """The region of *topology* with id or (case-insensitive) label *name*."""
    for r in topology.regions:
        if r.id == name:
            return r
    hits = [r for r in topology.regions if r.label and r.label.lower() == name.lower()]
    if len(hits) == 1:
        return hits[0]
    if len(hits) > 1:
        raise InputError(f"{name!r} names several spaces ({', '.join(h.id for h in hits)}); "
                         "use an id")
    import difflib

    pool = [r.id for r in topology.regions] + [r.label for r in topology.regions if r.label]
    near = difflib.get_close_matches(name, pool, n=5, cutoff=0.5)
    hint = f"; did you mean {', '.join(repr(n) for n in near)}?" if near else ""
    raise NotFoundError(f"no space {name!r} in the current epoch{hint}", candidates=near)


def find_doorway(topology: Topology, name: str) -> Doorway:
    """The doorway of *topology* with id *name*."""
    for dw in topology.doorways:
        if dw.id == name:
            return dw
    import difflib

    near = difflib.get_close_matches(name, [d.id for d in topology.doorways], n=5, cutoff=0.4)
    hint = f"; did you mean {', '.join(repr(n) for n in near)}?" if near else ""
    raise NotFoundError(f"no doorway {name!r} in the current epoch{hint}", candidates=near)


def label_decision(topology: Topology, space: str, label: str, *,
                   kind: str | None = None) -> Decision:
    """A decision naming *space* (id or label) of *topology*."""
    if not label.strip():
        raise InputError("a label must not be empty")
    if kind not in (None, "room", "corridor", "unknown"):
        raise InputError(f"--kind must be room, corridor or unknown, not {kind!r}")
    r = find_region(topology, space)
    return Decision("label", _wkt(r.polygon), label=label.strip(), space_kind=kind,
                    subject=r.id, epoch=topology.meta.get("epoch"))


def merge_decision(topology: Topology, spaces: Sequence[str]) -> Decision:
    """A decision merging two or more *spaces* of *topology* into one."""
    regions = []
    for s in spaces:
        r = find_region(topology, s)
        if r not in regions:
            regions.append(r)
    if len(regions) < 2:
        raise InputError("merge needs at least two different spaces")
    union = unary_union([r.polygon for r in regions])
    return Decision("merge", _wkt(union), parts=tuple(_wkt(r.polygon) for r in regions),
                    subject="+".join(r.id for r in regions), epoch=topology.meta.get("epoch"))


def split_decision(topology: Topology, space: str,
                   line: tuple[float, float, float, float]) -> Decision:
    """A decision cutting *space* of *topology* along the line (x1, y1)–(x2, y2)."""
    r = find_region(topology, space)
    seg = LineString([(line[0], line[1]), (line[2], line[3])])
    if cut_polygon(r.polygon, seg) is None:
        raise InputError(f"the line {line} does not cut space {r.id} in two")
    return Decision("split", _wkt(r.polygon), parts=(_wkt(seg),), subject=r.id,
                    epoch=topology.meta.get("epoch"))


def door_decision(topology: Topology, doorway: str, *, confirm: bool) -> Decision:
    """A decision confirming or rejecting *doorway* of *topology*."""
    dw = find_doorway(topology, doorway)
    return Decision("door_confirm" if confirm else "door_reject", _wkt(Point(dw.midpoint)),
                    parts=(_wkt(dw.line),), subject=dw.id, epoch=topology.meta.get("epoch"))


# --------------------------------------------------------------------------- storage


def _connect(settings: Settings) -> Any:
    from treadmap import state

    return state.connect(settings.state)


def _row_to_decision(row: Sequence[Any]) -> Decision:
    return Decision(
        id=int(row[0]), kind=row[1], geometry=row[2], parts=tuple(json.loads(row[3] or "[]")),
        label=row[4], space_kind=row[5], subject=row[6], epoch=row[7], created_at=row[8],
        active=bool(row[9]),
    )


def record(settings: Settings, decision: Decision) -> Decision:
    """Store *decision* in the state's ``decisions`` table; return it with id and time."""
    with _connect(settings) as con:
        con.execute(resources.schema("decisions", ".sql"))
        row = con.execute(resources.sql("decisions_insert"), [
            decision.kind, decision.geometry, json.dumps(list(decision.parts)), decision.label,
            decision.space_kind, decision.subject, decision.epoch,
        ]).fetchone()
    return Decision(decision.kind, decision.geometry, decision.parts, decision.label,
                    decision.space_kind, decision.subject, decision.epoch, int(row[0]), row[1])


def load_decisions(settings: Settings, *, include_inactive: bool = False) -> list[Decision]:
    """The stored decisions in the order they were made."""
    with _connect(settings) as con:
        con.execute(resources.schema("decisions", ".sql"))
        rows = con.execute(resources.sql("decisions_list"), [include_inactive]).fetchall()
    return [_row_to_decision(r) for r in rows]


def withdraw(settings: Settings, decision_id: int) -> bool:
    """Deactivate decision *decision_id*; return whether it was active."""
    with _connect(settings) as con:
        con.execute(resources.schema("decisions", ".sql"))
        return bool(con.execute(resources.sql("decisions_deactivate"), [decision_id]).fetchall())


def save_base(settings: Settings, topology: Topology) -> None:
    """Keep *topology* (undecided) as the base of its epoch (``topology.meta["epoch"]``)."""
    from treadmap import state

    epoch = topology.meta.get("epoch")
    if not epoch:
        return
    with _connect(settings) as con:
        con.execute(resources.schema("decisions", ".sql"))
        con.execute(resources.sql("decisions_base_put"), [str(epoch),
                                                          state.topology_json(topology)])


def load_base(settings: Settings, epoch: str) -> Topology | None:
    """The undecided topology kept for *epoch*, or ``None``."""
    from treadmap import state

    with _connect(settings) as con:
        con.execute(resources.schema("decisions", ".sql"))
        row = con.execute(resources.sql("decisions_base_get"), [epoch]).fetchone()
    if row is None:
        return None
    topo = state.topology_from_dict(json.loads(row[0]))
    topo.meta.setdefault("epoch", epoch)
    return topo


def apply_stored_decisions(settings: Settings,
                           topology: Topology) -> tuple[Topology, list[Applied]]:
    """:func:`apply_decisions` with the decisions stored in the state (the pipeline's hook).

    The undecided *topology* is kept as its epoch's base (when ``meta["epoch"]`` is set) so a
    decision made or withdrawn later is applied from scratch by :func:`reapply_to_current`.
    """
    save_base(settings, topology)
    return apply_decisions(topology, load_decisions(settings),
                           min_iou=max(settings.drift.min_overlap, 0.3))


def undo_merge(settings: Settings, topology: Topology, space: str) -> list[Decision]:
    """Withdraw the merge decisions that produced *space* (``treadmap split`` without a line)."""
    r = find_region(topology, space)
    undone = []
    for d in load_decisions(settings):
        if d.kind == "merge" and _iou(shapely_wkt.loads(d.geometry), r.polygon) >= MIN_IOU:
            withdraw(settings, int(d.id or 0))
            undone.append(d)
    if not undone:
        raise InputError(f"space {r.id} is not the result of a merge decision; give --line "
                         "X1,Y1,X2,Y2 to split it along a line")
    return undone


def reapply_to_current(settings: Settings) -> tuple[str, list[Applied]]:
    """Re-apply all decisions to the current epoch in the graph and re-publish it atomically.

    Returns the epoch id and the report. Needs a running world model (see
    :func:`treadmap.world.connect`).
    """
    from treadmap import world

    with world.connect(settings) as client:
        cur = client.current_epoch()
        if cur is None:
            raise NotFoundError("no epoch is published yet: run `treadmap refresh` first")
        topo = load_base(settings, str(cur["epoch"]))
        if topo is None:  # published without the pipeline: its graph content is the base
            topo = client.epoch_topology(cur["epoch"])
            save_base(settings, topo)
        new, report = apply_decisions(topo, load_decisions(settings),
                                      min_iou=max(settings.drift.min_overlap, 0.3))
        client.publish(new, epoch=cur["epoch"], valid_from=cur["validFrom"],
                       valid_to=cur["validTo"])
    return str(cur["epoch"]), report


def current_topology(settings: Settings) -> Topology:
    """The current epoch's topology as published in the graph."""
    from treadmap import world

    with world.connect(settings) as client:
        return client.epoch_topology()


def name_regions_at(settings: Settings, names: Mapping[str, tuple[float, float]]) -> dict[str, str]:
    """Label the spaces of the current epoch that hold the given points (the demo's operator).

    Parameters
    ----------
    names : mapping name -> (x, y)
        A point in metres inside each room to be named.

    Returns
    -------
    dict name -> space id
        The names that landed in a space (a point in no space is skipped). The decisions are
        stored; the next refresh (or :func:`reapply_to_current`) puts them in the graph.
    """
    topo = current_topology(settings)
    out: dict[str, str] = {}
    for name, (x, y) in sorted(names.items()):
        p = Point(float(x), float(y))
        hits = sorted((r for r in topo.regions if r.polygon.covers(p)),
                      key=lambda r: (r.polygon.area, r.id))
        if not hits:
            continue
        record(settings, label_decision(topo, hits[0].id, name))
        out[name] = hits[0].id
    return out
