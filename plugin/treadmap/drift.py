"""Drift between epochs: what changed in the building, and which changes persisted.

The paper builds one environment model from a fixed window of sightings and leaves the dynamic
case to future work (Harle & Hopper 2003, §1 and §7: "ways in which the algorithms can be extended
to cope with the dynamic case"). treadmap recomputes the model for every epoch (a sliding window
of daily vote tables, §4) and this module compares two epochs' :class:`~treadmap.model.Topology`:

* **Spaces** are matched by polygon overlap. Two regions are *linked* when the overlap covers at
  least ``min_overlap`` of the smaller one; the connected components of that bipartite
  relation are one-to-one matches (no event), a lone previous region (``space_vanished``), a lone
  current region (``space_appeared``), several previous regions inside one current region
  (``spaces_merged``) or one previous region covering several current ones (``space_split``).
  Tangled components (many-to-many) are resolved by a maximum-IoU assignment.
* **Doorways** are matched by midpoint distance among candidates whose connected spaces map onto
  each other; the unmatched ones are ``doorway_closed`` / ``doorway_opened`` unless the change is
  already explained by a space event (a doorway between two spaces that merged, or of a space that
  vanished, is listed in that event's ``detail`` instead, so one physical change raises one event).
* **Objects** (paper §5, Fig. 12) are paired by centroid distance (same kind, similar size);
  pairs further apart than ``move_tolerance`` are ``object_moved``; the rest ``object_appeared`` /
  ``object_removed``.
* **The floor's evidence.** Movement-mode segmentation jitters: a critical point moves along a
  lane, a corridor is cut at a clearance minimum in one epoch and not the next (paper §5's
  critical points follow the lanes people happen to walk). An event is raised only when the
  walked floor itself (:func:`floor_of`) changed there: a doorway is closed only when its line
  is no longer crossed (:func:`still_crossed`), opened only when it was not crossed before; a
  merge only when the spaces now join through more than the old doorways' passages, a split
  only when they joined through more before (:func:`through_same_passages`); a space appeared
  (vanished) only when none of its doorways was crossed in the other epoch; an object is gone
  only where people now walk, and new only where they walked (:func:`walked_share`).
* **Reachability** between *labelled* spaces (operator semantics, paper §5) on the region
  adjacency graph via doorways (networkx): ``reachability_changed`` ("Kitchen is no longer
  reachable from Room 12").

:class:`Hysteresis` then decides which events are *alerted*: every epoch is compared with a
*baseline* epoch (the last state everything was confirmed against) and an event is alerted once it
has been seen in ``persist_epochs`` consecutive epochs; an event that disappears before that was
noise and is forgotten. The baseline advances to the current epoch once no unconfirmed difference
is left. The state is persisted in the DuckDB state (``schemas/drift.sql``).

Everything here is pure except :func:`load_hysteresis`, :func:`save_hysteresis` and
:func:`store_changes` (DuckDB) and :func:`record_changes_in_graph` (Neo4j). No event ever carries
a person identifier: subjects are spaces, doorways and objects only.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import networkx as nx
import numpy as np
from scipy.optimize import linear_sum_assignment
from shapely import make_valid, shortest_line
from shapely.geometry import LineString
from shapely.ops import unary_union
from shapely.strtree import STRtree

from treadmap.model import Doorway, Region, SpaceObject, Topology

EventType = Literal[
    "space_appeared",
    "space_vanished",
    "spaces_merged",
    "space_split",
    "doorway_opened",
    "doorway_closed",
    "object_appeared",
    "object_moved",
    "object_removed",
    "reachability_changed",
]

#: All event types, in the order events are reported.
EVENT_TYPES: tuple[str, ...] = (
    "space_vanished",
    "space_appeared",
    "spaces_merged",
    "space_split",
    "doorway_closed",
    "doorway_opened",
    "object_removed",
    "object_appeared",
    "object_moved",
    "reachability_changed",
)

SubjectKind = Literal["space", "doorway", "object"]


@dataclass(frozen=True, slots=True)
class Subject:
    """A space, doorway or object an event is about.

    Attributes
    ----------
    id : str
        The element's id in ``epoch``.
    kind : {"space", "doorway", "object"}
    label : str or None
        The operator's label (spaces) or the object kind (objects).
    epoch : str
        The epoch the id belongs to (the previous or the current one).
    """

    id: str
    kind: SubjectKind
    label: str | None
    epoch: str

    def to_json(self) -> dict[str, Any]:
        """Return the JSON form ``{"id", "kind", "label", "epoch"}``."""
        return {"id": self.id, "kind": self.kind, "label": self.label, "epoch": self.epoch}

    @staticmethod
    def from_json(obj: Mapping[str, Any]) -> Subject:
        """Inverse of :meth:`to_json`."""
        return Subject(str(obj["id"]), obj["kind"], obj.get("label"), str(obj["epoch"]))


@dataclass(frozen=True, slots=True)
class ChangeEvent:
    """One difference between two epochs.

    Attributes
    ----------
    type : EventType
    epoch : str
        The current (newer) epoch.
    previous_epoch : str or None
        The epoch compared against (``None`` for operational alerts such as
        ``graph_unavailable``, which compare nothing).
    subjects : tuple of Subject
        The spaces, doorways and objects involved (previous-epoch ones first).
    position : (x, y) or None
        Where it happened, in metres.
    detail : mapping
        Type-specific facts; always holds ``message``, a sentence for people.
    """

    type: str
    epoch: str
    previous_epoch: str | None
    subjects: tuple[Subject, ...]
    position: tuple[float, float] | None
    detail: Mapping[str, Any] = field(default_factory=dict)

    @property
    def message(self) -> str:
        """A one-line description for people."""
        return str(self.detail.get("message", self.type))

    def subjects_in(self, epoch: str | None) -> tuple[str, ...]:
        """Return the sorted ids of the subjects that belong to *epoch*."""
        return tuple(sorted(s.id for s in self.subjects if s.epoch == epoch))

    def to_json(self) -> dict[str, Any]:
        """Return the alert object: exactly ``type``, ``epoch``, ``previousEpoch``, ``subjects``,
        ``position`` and ``detail``."""
        return {
            "type": self.type,
            "epoch": self.epoch,
            "previousEpoch": self.previous_epoch,
            "subjects": [s.to_json() for s in self.subjects],
            "position": None if self.position is None else [self.position[0], self.position[1]],
            "detail": _jsonable(dict(self.detail)),
        }

    @staticmethod
    def from_json(obj: Mapping[str, Any]) -> ChangeEvent:
        """Inverse of :meth:`to_json`."""
        pos = obj.get("position")
        return ChangeEvent(
            type=str(obj["type"]),
            epoch=str(obj["epoch"]),
            previous_epoch=None if obj.get("previousEpoch") is None else str(obj["previousEpoch"]),
            subjects=tuple(Subject.from_json(s) for s in obj.get("subjects", [])),
            position=None if pos is None else (float(pos[0]), float(pos[1])),
            detail=dict(obj.get("detail") or {}),
        )

    def same_change(self, other: ChangeEvent, *, tolerance: float) -> bool:
        """Whether *other* describes the same change (against the same previous epoch).

        The type and the previous-epoch subjects must be equal; subjects of the current epoch may
        have new ids in a later epoch, so those are compared by position (within *tolerance*
        metres) instead.
        """
        if self.type != other.type or self.previous_epoch != other.previous_epoch:
            return False
        if self.subjects_in(self.previous_epoch) != other.subjects_in(other.previous_epoch):
            return False
        if self.type == "reachability_changed":
            return (self.detail.get("from"), self.detail.get("to"), self.detail.get("reachable")) \
                == (other.detail.get("from"), other.detail.get("to"), other.detail.get("reachable"))
        if self.position is None or other.position is None:
            return self.position is other.position
        return math.dist(self.position, other.position) <= tolerance


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float):
        return round(value, 6)
    return value


# --------------------------------------------------------------------------------------------
# Matching
# --------------------------------------------------------------------------------------------


@dataclass(slots=True)
class SpaceMatch:
    """How the regions of two epochs correspond.

    Attributes
    ----------
    forward : dict
        Previous region id → the current region ids it became (empty: vanished).
    backward : dict
        Current region id → the previous region ids it came from (empty: appeared).
    groups : list of (list, list)
        The matched components: (previous ids, current ids).
    """

    forward: dict[str, list[str]]
    backward: dict[str, list[str]]
    groups: list[tuple[list[str], list[str]]]


def match_regions(
    prev: Sequence[Region], curr: Sequence[Region], *, min_overlap: float
) -> SpaceMatch:
    """Match regions of two epochs by overlap share.

    Parameters
    ----------
    prev, curr : sequences of Region
    min_overlap : float
        A pair is linked when ``area(p ∩ c) / min(area(p), area(c)) >= min_overlap``.

    Returns
    -------
    SpaceMatch
        Components of the linked-pair graph; many-to-many components are reduced to a
        maximum-IoU one-to-one assignment (leftovers appear/vanish).
    """
    g = nx.Graph()
    g.add_nodes_from(("p", r.id) for r in prev)
    g.add_nodes_from(("c", r.id) for r in curr)
    ious: dict[tuple[str, str], float] = {}
    if prev and curr:
        tree = STRtree([r.polygon for r in curr])
        for p in prev:
            if p.polygon.is_empty:
                continue
            for j in tree.query(p.polygon):
                c = curr[int(j)]
                inter = p.polygon.intersection(c.polygon).area
                if inter <= 0.0:
                    continue
                small = min(p.polygon.area, c.polygon.area)
                if small > 0.0 and inter / small >= min_overlap:
                    g.add_edge(("p", p.id), ("c", c.id))
                    union = p.polygon.area + c.polygon.area - inter
                    ious[(p.id, c.id)] = inter / union if union > 0 else 0.0
    forward: dict[str, list[str]] = {r.id: [] for r in prev}
    backward: dict[str, list[str]] = {r.id: [] for r in curr}
    groups: list[tuple[list[str], list[str]]] = []

    def link(ps: list[str], cs: list[str]) -> None:
        for p_id in ps:
            forward[p_id] = sorted(set(forward[p_id]) | set(cs))
        for c_id in cs:
            backward[c_id] = sorted(set(backward[c_id]) | set(ps))
        groups.append((sorted(ps), sorted(cs)))

    for comp in sorted(nx.connected_components(g), key=lambda s: sorted(s)):
        ps = sorted(n[1] for n in comp if n[0] == "p")
        cs = sorted(n[1] for n in comp if n[0] == "c")
        if len(ps) <= 1 or len(cs) <= 1:
            link(ps, cs)
            continue
        cost = np.array([[-ious.get((p_id, c_id), 0.0) for c_id in cs] for p_id in ps])
        rows, cols = linear_sum_assignment(cost)
        used_p: set[str] = set()
        used_c: set[str] = set()
        for i, j in zip(rows, cols, strict=True):
            if cost[i, j] < 0.0:
                link([ps[i]], [cs[j]])
                used_p.add(ps[i])
                used_c.add(cs[j])
        for p_id in ps:
            if p_id not in used_p:
                link([p_id], [])
        for c_id in cs:
            if c_id not in used_c:
                link([], [c_id])
    groups.sort()
    return SpaceMatch(forward, backward, groups)


# --------------------------------------------------------------------------------------------
# The floor's evidence: did the building change, or only how its floor was cut?
# --------------------------------------------------------------------------------------------

#: A crossing is walked floor that passes a doorway line and goes on at least this far (m) on
#: both sides (beyond the margin people keep from a door frame), within ``2 * CROSS_BEYOND_M``.
CROSS_BEYOND_M = 0.75
#: A passage at most this much (m) wider, at each end, than a doorway line is the same passage.
PASSAGE_SLACK_M = 1.0
#: Floor (m²) a piece must share with a space to count as part of it (a few cells).
SHARED_FLOOR_M2 = 0.25
#: Share of an object's footprint people must walk on before it counts as gone (or, walked
#: before, as new): a table's hole that is merely no longer enclosed is still unwalked floor.
OBJECT_WALKED_SHARE = 0.25
#: Gap (m) closed when the regions of one epoch are joined into its floor (polygon seams).
_SEAM_M = 0.01


def floor_of(topology: Topology) -> Any:
    """The walked floor of an epoch: the union of its regions' polygons (seams closed), bridged
    at every doorway.

    A doorway in a positioning dead spot joins two regions across floor nobody was seen on
    (:func:`~treadmap.topology.movement.gap_doors`); its bridge, the shortest gap between the two
    regions near the doorway as wide as the doorway, is floor people crossed all the same.
    """
    regions = {r.id: r.polygon for r in topology.regions if not r.polygon.is_empty}
    parts = [g.buffer(_SEAM_M) for g in regions.values()]
    for d in topology.doorways:
        a, b = (regions.get(s) for s in d.connects)
        if a is None or b is None or d.connects[0] == d.connects[1]:
            continue
        near = d.line.buffer(2.0 * CROSS_BEYOND_M)
        la, lb = a.intersection(near), b.intersection(near)
        if la.is_empty or lb.is_empty or la.distance(lb) <= 2.0 * _SEAM_M:
            continue
        parts.append(shortest_line(la, lb).buffer(max(0.5 * d.width_m, _SEAM_M)))
    return unary_union(parts)


def _repaired(topology: Topology) -> Topology:
    """*topology* itself, or a copy whose invalid region and object polygons are repaired (a
    polygon read back from elsewhere may self-touch); the comparison then needs no checks."""
    bad_r = [not r.polygon.is_valid for r in topology.regions]
    bad_o = [not o.polygon.is_valid for o in topology.objects]
    if not any(bad_r) and not any(bad_o):
        return topology
    regions = [replace(r, polygon=make_valid(r.polygon)) if bad else r
               for r, bad in zip(topology.regions, bad_r, strict=True)]
    objects = [replace(o, polygon=make_valid(o.polygon)) if bad else o
               for o, bad in zip(topology.objects, bad_o, strict=True)]
    return replace(topology, regions=regions, objects=objects)


def _parts(geom: Any) -> list[Any]:
    return [g for g in getattr(geom, "geoms", [geom]) if not g.is_empty and g.area > 0.0]


def _extended(line: Any, by: float) -> Any:
    """*line*'s chord from its first to its last point, lengthened by *by* at both ends."""
    (x0, y0), (x1, y1) = line.coords[0], line.coords[-1]
    n = math.hypot(x1 - x0, y1 - y0)
    if n <= 0.0:
        return line
    ux, uy = (x1 - x0) / n, (y1 - y0) / n
    return LineString([(x0 - by * ux, y0 - by * uy), (x1 + by * ux, y1 + by * uy)])


def still_crossed(floor: Any, line: Any, side_a: Any, side_b: Any) -> bool:
    """Whether people walk across *line* on *floor* — from *side_a* to *side_b*.

    The doorway of one epoch is still open in another when that epoch's *floor*, within
    ``2 * CROSS_BEYOND_M`` of the doorway's line, has one connected piece holding floor of both
    sides at least :data:`CROSS_BEYOND_M` beyond the line (the sides are the two spaces the
    doorway joined, in its own epoch). A door that was locked leaves the two rooms' floors apart
    by the wall and the margins people keep from it; a doorway that is merely placed elsewhere
    on the same walked path (segmentation jitter, paper §5's critical points move with the
    lanes) is still crossed.

    Examples
    --------
    >>> from shapely.geometry import LineString, box
    >>> line = LineString([(2.0, 0.0), (2.0, 1.0)])
    >>> a, b = box(0, 0, 2, 1), box(2, 0, 4, 1)
    >>> still_crossed(box(0, 0, 4, 1), line, a, b)
    True
    >>> still_crossed(box(0, 0, 1.9, 1).union(box(2.1, 0, 4, 1)), line, a, b)
    False
    """
    near = line.buffer(2.0 * CROSS_BEYOND_M)
    beyond = line.buffer(CROSS_BEYOND_M)
    sa = side_a.intersection(near).difference(beyond)
    sb = side_b.intersection(near).difference(beyond)
    for piece in _parts(floor.intersection(near)):
        if (piece.intersection(sa).area >= SHARED_FLOOR_M2
                and piece.intersection(sb).area >= SHARED_FLOOR_M2):
            return True
    return False


def walked_share(obj: SpaceObject, floor: Any) -> float:
    """Share of *obj*'s footprint (more than a seam inside its outline) that is walked *floor*.

    Examples
    --------
    >>> from shapely.geometry import box
    >>> from treadmap.model import SpaceObject
    >>> table = SpaceObject("O1", box(0, 0, 2, 1), "table", (2.0, 1.0), 0.0)
    >>> walked_share(table, box(-1, -1, 3, 0))       # people walk past it
    0.0
    >>> walked_share(table, box(-1, -1, 3, 2))       # people walk where it stood
    1.0
    """
    inner = obj.polygon.buffer(-2.0 * _SEAM_M)
    if inner.is_empty or inner.area <= 0.0:
        return 0.0
    return float(inner.intersection(floor).area / inner.area)


def through_same_passages(space: Any, lines: Sequence[Any], spaces: Sequence[Any]) -> bool:
    """Whether *space* (one epoch) joins the *spaces* (the other epoch) only through *lines*.

    *lines* are the doorways that separated the *spaces*. Cut along each, lengthened by
    :data:`PASSAGE_SLACK_M` at both ends: when no piece of *space* left holds floor of two of the
    *spaces*, the passages between them are no wider than the doorways were (plus the slack), so
    the same floor was only cut differently — not a wall removed (a merge) or built (a split),
    which leave a wide connection, or none, where the doorway was.

    Examples
    --------
    >>> from shapely.geometry import LineString, box
    >>> corridor = box(0, 0, 6, 1)
    >>> halves = [box(0, 0, 3, 1), box(3, 0, 6, 1)]
    >>> through_same_passages(corridor, [LineString([(3, 0.2), (3, 0.8)])], halves)
    True
    >>> hall = box(0, 0, 6, 4)       # the wall between two rooms is gone
    >>> through_same_passages(hall, [LineString([(3, 1.5), (3, 2.5)])],
    ...                       [box(0, 0, 3, 4), box(3, 0, 6, 4)])
    False
    """
    if not lines:
        return False
    cut = space
    for line in lines:
        cut = cut.difference(_extended(line, PASSAGE_SLACK_M).buffer(_SEAM_M))
    for piece in _parts(cut):
        held = sum(piece.intersection(s).area >= SHARED_FLOOR_M2 for s in spaces)
        if held >= 2:
            return False
    return True


def region_graph(topology: Topology) -> nx.Graph:
    """The region adjacency graph: regions as nodes, an edge per pair joined by a doorway."""
    g = nx.Graph()
    g.add_nodes_from(r.id for r in topology.regions)
    for d in topology.doorways:
        a, b = d.connects
        if a in g and b in g and a != b:
            g.add_edge(a, b)
    return g


def _components(g: nx.Graph) -> dict[str, int]:
    """Region id → index of its connected component (reachability via doorways)."""
    out: dict[str, int] = {}
    for k, comp in enumerate(nx.connected_components(g)):
        for n in comp:
            out[n] = k
    return out


def _centre(geom: Any) -> tuple[float, float]:
    """A point inside (or, failing that, the centroid of) *geom*."""
    if geom.is_empty:
        return (math.nan, math.nan)
    p = geom.representative_point() if not geom.centroid.within(geom) else geom.centroid
    return (round(float(p.x), 6), round(float(p.y), 6))


def _space(r: Region, epoch: str) -> Subject:
    return Subject(r.id, "space", r.label, epoch)


def _door(d: Doorway, epoch: str) -> Subject:
    return Subject(d.id, "doorway", None, epoch)


def _obj(o: SpaceObject, epoch: str) -> Subject:
    return Subject(o.id, "object", o.kind, epoch)


def _name(r: Region) -> str:
    return r.label if r.label else r.id


def _epoch_of(topology: Topology, given: str | None, default: str) -> str:
    if given is not None:
        return given
    for key in ("epoch", "epoch_id", "id"):
        v = topology.meta.get(key)
        if v is not None:
            return str(v)
    return default


def diff_epochs(
    prev: Topology,
    curr: Topology,
    *,
    min_overlap: float = 0.5,
    labelled_reach: bool = True,
    door_distance: float = 1.0,
    move_tolerance: float = 0.5,
    max_move: float = 15.0,
    prev_epoch: str | None = None,
    curr_epoch: str | None = None,
) -> list[ChangeEvent]:
    """Compare two epochs' topologies and list what changed.

    Parameters
    ----------
    prev, curr : Topology
        The earlier and the later epoch. Their ids are taken from ``meta["epoch"]`` unless
        *prev_epoch* / *curr_epoch* are given.
    min_overlap : float
        Region link threshold (see :func:`match_regions`); ``[drift] min_overlap``.
    labelled_reach : bool
        Report ``reachability_changed`` between labelled spaces.
    door_distance : float
        Largest midpoint distance (m) at which two doorways are the same doorway.
    move_tolerance : float
        Objects whose centroids moved less than this (m) are unchanged (estimation jitter).
    max_move : float
        Objects further apart than this (m) are never paired (a removal and an appearance).

    Returns
    -------
    list of ChangeEvent
        Sorted by type (see :data:`EVENT_TYPES`), then by subjects; deterministic.
    """
    pe = _epoch_of(prev, prev_epoch, "previous")
    ce = _epoch_of(curr, curr_epoch, "current")
    prev, curr = _repaired(prev), _repaired(curr)
    match = match_regions(prev.regions, curr.regions, min_overlap=min_overlap)
    preg = {r.id: r for r in prev.regions}
    creg = {r.id: r for r in curr.regions}
    events: list[ChangeEvent] = []

    vanished = {p for p, cs in match.forward.items() if not cs}
    appeared = {c for c, ps in match.backward.items() if not ps}
    merged_groups = [(ps, cs) for ps, cs in match.groups if len(ps) > 1 and len(cs) == 1]
    split_groups = [(ps, cs) for ps, cs in match.groups if len(ps) == 1 and len(cs) > 1]

    def doors_of(topo: Topology, ids: Iterable[str]) -> list[Doorway]:
        s = set(ids)
        return sorted((d for d in topo.doorways if s & set(d.connects)), key=lambda d: d.id)

    # ---- doorways: match by mapped spaces and midpoint distance --------------------------
    def explained_by_spaces(
        doors: Sequence[Doorway], lone: set[str], groups: Iterable[tuple[tuple[str, ...], Any]]
    ) -> tuple[set[str], dict[tuple[str, ...], list[str]]]:
        """The doorways a space event already explains: those of a *lone* (vanished or
        appeared) space, and those inside a group's spaces (listed under the group's key)."""
        explained: set[str] = set()
        inner: dict[tuple[str, ...], list[str]] = {}
        for d in doors:
            a, b = d.connects
            if a in lone or b in lone:
                explained.add(d.id)
            for key, inside in groups:
                if a in inside and b in inside:
                    explained.add(d.id)
                    inner.setdefault(key, []).append(d.id)
        return explained, inner

    # a merge is explained on the previous side, a split on the current side; both are keyed
    # by the previous spaces
    explained_prev, inner_prev = explained_by_spaces(
        prev.doorways, vanished, [(tuple(ps), ps) for ps, _cs in merged_groups])
    explained_curr, inner_curr = explained_by_spaces(
        curr.doorways, appeared, [(tuple(ps), cs) for ps, cs in split_groups])

    # a merge or split through the very passages the doorways were is the same floor cut
    # differently (segmentation jitter): its doorways stay explained, but no event is raised
    floor_p, floor_c = floor_of(prev), floor_of(curr)

    pdoor = {d.id: d for d in prev.doorways}
    cdoor = {d.id: d for d in curr.doorways}

    def cut_differently(whole: Region, doors: Mapping[str, Doorway], ids: Iterable[str],
                        parts: Iterable[Region]) -> bool:
        """Whether *whole* joins *parts* only through the doorways *ids* (those inside the
        group that cross it, :func:`through_same_passages`)."""
        lines = [doors[i].line for i in ids
                 if doors[i].connects[0] != doors[i].connects[1]
                 and doors[i].line.intersects(whole.polygon)]
        return through_same_passages(whole.polygon, lines, [r.polygon for r in parts])

    merged_groups = [(ps, cs) for ps, cs in merged_groups if not cut_differently(
        creg[cs[0]], pdoor, inner_prev.get(tuple(ps), []), [preg[p] for p in ps])]
    split_groups = [(ps, cs) for ps, cs in split_groups if not cut_differently(
        preg[ps[0]], cdoor, inner_curr.get(tuple(ps), []), [creg[c] for c in cs])]

    def entered(r: Region, topo: Topology, regions: Mapping[str, Region], floor: Any) -> bool:
        """Whether people crossed one of *r*'s doorways (of *topo*) on the other epoch's
        *floor*: then *r* was in use there too, only cut differently."""
        for d in doors_of(topo, [r.id]):
            other = regions.get(d.connects[1] if d.connects[0] == r.id else d.connects[0])
            if (other is not None and other.id != r.id
                    and still_crossed(floor, d.line, r.polygon, other.polygon)):
                return True
        return False

    lone_prev = sorted(p for p in vanished if not entered(preg[p], prev, preg, floor_c))
    lone_curr = sorted(c for c in appeared if not entered(creg[c], curr, creg, floor_p))

    cand_p = [d for d in prev.doorways if d.id not in explained_prev]
    cand_c = [d for d in curr.doorways if d.id not in explained_curr]
    big = 1e9
    matched_p: set[str] = set()
    matched_c: set[str] = set()
    if cand_p and cand_c:
        cost = np.full((len(cand_p), len(cand_c)), big)
        for i, dp in enumerate(cand_p):
            img = [set(match.forward.get(s, [])) for s in dp.connects]
            for j, dc in enumerate(cand_c):
                a, b = dc.connects
                ok = (a in img[0] and b in img[1]) or (a in img[1] and b in img[0])
                if not ok:
                    continue
                dist = math.dist(dp.midpoint, dc.midpoint)
                if dist <= door_distance:
                    cost[i, j] = dist
        rows, cols = linear_sum_assignment(cost)
        for i, j in zip(rows, cols, strict=True):
            if cost[i, j] < big:
                matched_p.add(cand_p[i].id)
                matched_c.add(cand_c[j].id)

    # ---- space events -----------------------------------------------------------------------
    for p_id in lone_prev:
        r = preg[p_id]
        events.append(ChangeEvent(
            "space_vanished", ce, pe, (_space(r, pe),), _centre(r.polygon),
            {"message": f"{_name(r)} is no longer seen",
             "areaM2": r.area_m2, "kind": r.kind,
             "doorways": [d.id for d in doors_of(prev, [p_id])]},
        ))
    for c_id in lone_curr:
        r = creg[c_id]
        events.append(ChangeEvent(
            "space_appeared", ce, pe, (_space(r, ce),), _centre(r.polygon),
            {"message": f"a new {r.kind if r.kind != 'unknown' else 'space'} "
                        f"of {r.area_m2:.1f} m² appeared",
             "areaM2": r.area_m2, "kind": r.kind,
             "doorways": [d.id for d in doors_of(curr, [c_id])]},
        ))
    for ps, cs in merged_groups:
        c = creg[cs[0]]
        names = ", ".join(_name(preg[p]) for p in ps)
        events.append(ChangeEvent(
            "spaces_merged", ce, pe,
            tuple(_space(preg[p], pe) for p in ps) + (_space(c, ce),), _centre(c.polygon),
            {"message": f"{names} merged into one space",
             "from": list(ps), "into": c.id, "areaM2": c.area_m2,
             "doorways": sorted(inner_prev.get(tuple(ps), []))},
        ))
    for ps, cs in split_groups:
        p = preg[ps[0]]
        events.append(ChangeEvent(
            "space_split", ce, pe,
            (_space(p, pe),) + tuple(_space(creg[c], ce) for c in cs), _centre(p.polygon),
            {"message": f"{_name(p)} split into {len(cs)} spaces",
             "from": p.id, "into": list(cs), "areasM2": [creg[c].area_m2 for c in cs],
             "doorways": sorted(inner_curr.get(tuple(ps), []))},
        ))

    # ---- doorway events -------------------------------------------------------------------
    def door_events(kind: EventType, doors: list[Doorway], matched: set[str],
                    regions: Mapping[str, Region], epoch: str, other: Any, message: str) -> None:
        """One *kind* event per unmatched doorway of *epoch*; *message* has a ``{}`` for the
        names of the two spaces the doorway connects. A doorway still crossed on the *other*
        epoch's floor raises nothing."""
        for d in sorted(doors, key=lambda d: d.id):
            if d.id in matched:
                continue
            sides = [regions[s].polygon for s in d.connects if s in regions]
            if len(sides) == 2 and still_crossed(other, d.line, *sides):
                continue  # the same path is walked across it in the other epoch
            names = [_name(regions[s]) if s in regions else s for s in d.connects]
            events.append(ChangeEvent(
                kind, ce, pe,
                (_door(d, epoch),) + tuple(_space(regions[s], epoch) for s in d.connects
                                           if s in regions),
                d.midpoint,
                {"message": message.format(f"{names[0]} and {names[1]}"),
                 "widthM": d.width_m, "connects": list(d.connects)},
            ))

    door_events("doorway_closed", cand_p, matched_p, preg, pe, floor_c,
                "the doorway between {} is no longer used")
    door_events("doorway_opened", cand_c, matched_c, creg, ce, floor_p,
                "a new doorway between {} is in use")

    # ---- objects --------------------------------------------------------------------------
    events.extend(_object_events(
        prev, curr, match, vanished=vanished, appeared=appeared, pe=pe, ce=ce,
        move_tolerance=move_tolerance, max_move=max_move, floor_p=floor_p, floor_c=floor_c,
    ))

    # ---- reachability between labelled spaces -------------------------------------------
    if labelled_reach:
        events.extend(_reach_events(prev, curr, match, pe=pe, ce=ce))

    order = {t: i for i, t in enumerate(EVENT_TYPES)}
    events.sort(key=lambda e: (order[e.type], [s.id for s in e.subjects], e.position or ()))
    return events


def _object_events(
    prev: Topology,
    curr: Topology,
    match: SpaceMatch,
    *,
    vanished: set[str],
    appeared: set[str],
    pe: str,
    ce: str,
    move_tolerance: float,
    max_move: float,
    floor_p: Any,
    floor_c: Any,
) -> list[ChangeEvent]:
    out: list[ChangeEvent] = []
    po = [o for o in prev.objects if o.region not in vanished]
    co = [o for o in curr.objects if o.region not in appeared]
    big = 1e9
    pairs: list[tuple[SpaceObject, SpaceObject, float]] = []
    paired_p: set[str] = set()
    paired_c: set[str] = set()
    if po and co:
        cost = np.full((len(po), len(co)), big)
        for i, a in enumerate(po):
            ca = _centre(a.polygon)
            img = set(match.forward.get(a.region, [])) if a.region is not None else None
            for j, b in enumerate(co):
                if a.kind != b.kind:
                    continue
                if img is not None and b.region is not None and b.region not in img:
                    continue
                aa, ab = a.polygon.area, b.polygon.area
                if min(aa, ab) <= 0 or min(aa, ab) / max(aa, ab) < 0.5:
                    continue
                dist = math.dist(ca, _centre(b.polygon))
                if dist <= max_move:
                    cost[i, j] = dist
        rows, cols = linear_sum_assignment(cost)
        for i, j in zip(rows, cols, strict=True):
            if cost[i, j] < big:
                pairs.append((po[i], co[j], float(cost[i, j])))
                paired_p.add(po[i].id)
                paired_c.add(co[j].id)
    def unpaired(kind: EventType, objs: list[SpaceObject], paired: set[str], epoch: str,
                 message: str) -> None:
        """One *kind* event per object of *epoch* left unpaired; *message* is formatted with
        the object's ``kind`` and position ``at``."""
        for o in sorted(objs, key=lambda o: o.id):
            if o.id not in paired:
                at = _centre(o.polygon)
                out.append(ChangeEvent(
                    kind, ce, pe, (_obj(o, epoch),), at,
                    {"message": message.format(kind=o.kind, at=_fmt(at)),
                     "kind": o.kind, "sizeM": list(o.size_m), "region": o.region},
                ))

    # an object is gone only where people now walk, and new only where they walked before
    # (movement alone: a hole in linked space that is no longer closed is no evidence)
    unpaired("object_removed", [o for o in po if walked_share(o, floor_c) >= OBJECT_WALKED_SHARE],
             paired_p, pe, "the {kind} at {at} is gone")
    unpaired("object_appeared",
             [o for o in co if walked_share(o, floor_p) >= OBJECT_WALKED_SHARE],
             paired_c, ce, "a {kind} appeared at {at}")
    for a, b, dist in sorted(pairs, key=lambda t: t[0].id):
        if dist > move_tolerance:
            out.append(ChangeEvent(
                "object_moved", ce, pe, (_obj(a, pe), _obj(b, ce)), _centre(b.polygon),
                {"message": f"the {a.kind} moved {dist:.1f} m from {_fmt(_centre(a.polygon))} "
                            f"to {_fmt(_centre(b.polygon))}",
                 "kind": a.kind, "from": list(_centre(a.polygon)),
                 "to": list(_centre(b.polygon)), "distanceM": dist},
            ))
    return out


def _fmt(p: tuple[float, float]) -> str:
    return f"({p[0]:.1f}, {p[1]:.1f})"


def _reach_events(
    prev: Topology, curr: Topology, match: SpaceMatch, *, pe: str, ce: str
) -> list[ChangeEvent]:
    """``reachability_changed`` for every pair of labelled spaces whose reachability changed.

    A space is labelled when its region carries a label in the previous epoch; in the current
    epoch the label is the region's own or, failing that, inherited through the region match.
    """
    preg = {r.id: r for r in prev.regions}
    creg = {r.id: r for r in curr.regions}
    labels_prev: dict[str, str] = {}
    for r in prev.regions:
        if r.label:
            labels_prev.setdefault(r.label, r.id)
    labels_curr: dict[str, str] = {}
    for r in curr.regions:
        if r.label:
            labels_curr.setdefault(r.label, r.id)
    for label, p_id in labels_prev.items():
        if label not in labels_curr and len(match.forward.get(p_id, [])) == 1:
            labels_curr[label] = match.forward[p_id][0]
    common = sorted(set(labels_prev) & set(labels_curr))
    if len(common) < 2:
        return []
    comp_p = _components(region_graph(prev))
    comp_c = _components(region_graph(curr))
    out: list[ChangeEvent] = []
    for i, a in enumerate(common):
        for b in common[i + 1:]:
            was = comp_p[labels_prev[a]] == comp_p[labels_prev[b]]
            now = comp_c[labels_curr[a]] == comp_c[labels_curr[b]]
            if was == now:
                continue
            ra, rb = creg[labels_curr[a]], creg[labels_curr[b]]
            msg = (f"{b} is now reachable from {a}" if now
                   else f"{b} is no longer reachable from {a}")
            out.append(ChangeEvent(
                "reachability_changed", ce, pe,
                (_space(preg[labels_prev[a]], pe), _space(preg[labels_prev[b]], pe),
                 _space(ra, ce), _space(rb, ce)),
                _centre(rb.polygon),
                {"message": msg, "from": a, "to": b, "reachable": now, "wasReachable": was},
            ))
    return out


# --------------------------------------------------------------------------------------------
# Hysteresis
# --------------------------------------------------------------------------------------------


@dataclass(slots=True)
class Pending:
    """A difference from the baseline seen in ``count`` consecutive epochs."""

    event: ChangeEvent
    first_epoch: str
    count: int
    alerted: bool = False


@dataclass(slots=True)
class Hysteresis:
    """Which differences persisted long enough to be alerted.

    Every new epoch is diffed against :attr:`baseline` (use :meth:`observe`); a difference seen
    in ``persist_epochs`` consecutive epochs is alerted once. A difference that vanishes before
    was noise and is dropped without an alert. When every remaining difference has been alerted
    the baseline moves to the current epoch, so the next change is measured from there.

    Examples
    --------
    >>> h = Hysteresis(persist_epochs=2)
    >>> h.observe([], epoch="e1")        # the first epoch becomes the baseline
    []
    >>> h.baseline
    'e1'
    """

    persist_epochs: int
    baseline: str | None = None
    last_epoch: str | None = None
    pending: list[Pending] = field(default_factory=list)
    tolerance: float = 1.0

    def observe(self, events: Sequence[ChangeEvent], *, epoch: str) -> list[ChangeEvent]:
        """Record the differences of *epoch* from the baseline; return those to alert now.

        Parameters
        ----------
        events : sequence of ChangeEvent
            ``diff_epochs(baseline, epoch)`` (ignored when there is no baseline yet).
        epoch : str
            The epoch the events belong to. Observing the same epoch twice changes nothing.

        Returns
        -------
        list of ChangeEvent
            Newly confirmed events, with ``detail.firstSeenEpoch`` and
            ``detail.persistedEpochs`` added.
        """
        if self.baseline is None:
            self.baseline = epoch
            self.last_epoch = epoch
            self.pending = []
            return []
        if epoch in (self.last_epoch, self.baseline):
            return []
        new: list[Pending] = []
        for e in events:
            if e.previous_epoch != self.baseline:
                raise ValueError(
                    f"event of {e.previous_epoch!r} observed against baseline {self.baseline!r}")
            old = next((p for p in self.pending
                        if p.event.same_change(e, tolerance=self.tolerance)), None)
            if old is None:
                new.append(Pending(e, epoch, 1, False))
            else:
                new.append(Pending(e, old.first_epoch, old.count + 1, old.alerted))
        out: list[ChangeEvent] = []
        need = max(1, self.persist_epochs)
        for p in new:
            if not p.alerted and p.count >= need:
                p.alerted = True
                detail = dict(p.event.detail)
                detail["firstSeenEpoch"] = p.first_epoch
                detail["persistedEpochs"] = p.count
                out.append(replace(p.event, detail=detail))
        self.last_epoch = epoch
        if all(p.alerted for p in new):
            self.baseline = epoch
            self.pending = []
        else:
            self.pending = new
        return out


# --------------------------------------------------------------------------------------------
# Persistence (DuckDB state) and the graph
# --------------------------------------------------------------------------------------------


def ensure_tables(con: Any) -> None:
    """Create the drift tables (``schemas/drift.sql``) in DuckDB connection *con*."""
    from treadmap.resources import schema

    con.execute(schema("drift", ".sql"))


def load_hysteresis(con: Any, *, persist_epochs: int) -> Hysteresis:
    """Load the hysteresis state from the DuckDB state (empty when never saved)."""
    from treadmap.resources import statement

    ensure_tables(con)
    row = con.execute(statement("drift", "state_get")).fetchone()
    h = Hysteresis(persist_epochs=persist_epochs)
    if row is None:
        return h
    h.baseline, h.last_epoch = row[0], row[1]
    rows = con.execute(statement("drift", "pending_get")).fetchall()
    for event_json, first, count, alerted in rows:
        h.pending.append(Pending(ChangeEvent.from_json(json.loads(event_json)), first,
                                 int(count), bool(alerted)))
    return h


def save_hysteresis(con: Any, h: Hysteresis, *, transaction: bool = True) -> None:
    """Replace the stored hysteresis state by *h* (in one transaction unless the caller holds
    one: ``transaction=False``)."""
    from treadmap.resources import statement

    ensure_tables(con)
    if transaction:
        con.execute("BEGIN TRANSACTION")
    try:
        con.execute(statement("drift", "state_clear"))
        con.execute(statement("drift", "pending_clear"))
        con.execute(statement("drift", "state_put"), [h.baseline, h.last_epoch])
        for i, p in enumerate(h.pending):
            con.execute(statement("drift", "pending_put"),
                        [i, json.dumps(p.event.to_json(), sort_keys=True), p.first_epoch,
                         p.count, p.alerted])
        if transaction:
            con.execute("COMMIT")
    except BaseException:
        if transaction:
            con.execute("ROLLBACK")
        raise


def change_id(event: ChangeEvent) -> str:
    """A stable id of an alerted event: a hash of its JSON form."""
    import hashlib

    blob = json.dumps(event.to_json(), sort_keys=True).encode()
    return "chg-" + hashlib.sha256(blob).hexdigest()[:16]


def store_changes(con: Any, events: Sequence[ChangeEvent]) -> None:
    """Append alerted events to the ``changes`` table (idempotent by :func:`change_id`)."""
    from treadmap.resources import statement

    ensure_tables(con)
    for e in events:
        con.execute(statement("drift", "changes_put"),
                    [change_id(e), e.type, e.epoch, e.previous_epoch,
                     json.dumps(e.to_json(), sort_keys=True)])


def stored_changes(con: Any, *, epoch: str | None = None) -> list[ChangeEvent]:
    """Return stored events (all, or those of *epoch*), oldest first."""
    from treadmap.resources import statement

    ensure_tables(con)
    rows = con.execute(statement("drift", "changes_get"), [epoch, epoch]).fetchall()
    return [ChangeEvent.from_json(json.loads(r[0])) for r in rows]


def change_rows(events: Sequence[ChangeEvent]) -> list[dict[str, Any]]:
    """Parameters of ``queries/changes_record.cypher``: one map per event."""
    rows = []
    for e in events:
        j = e.to_json()
        rows.append({
            "id": change_id(e),
            "type": e.type,
            "epoch": e.epoch,
            "previousEpoch": e.previous_epoch,
            "message": e.message,
            "subjects": json.dumps(j["subjects"], sort_keys=True),
            "x": None if e.position is None else e.position[0],
            "y": None if e.position is None else e.position[1],
            "detail": json.dumps(j["detail"], sort_keys=True),
        })
    return rows


def record_changes_in_graph(session: Any, events: Sequence[ChangeEvent]) -> list[str]:
    """Write events as ``(:Change)`` nodes linked to both epochs (``queries/changes_record``).

    Parameters
    ----------
    session : neo4j.Session
        A write session of the world client (:meth:`treadmap.world.WorldClient.session`). The
        query is idempotent (MERGE by change id), so a retry after a failure writes nothing
        twice; events whose epoch is not in the graph are skipped.

    Returns
    -------
    list of str
        The change ids written.
    """
    from treadmap.resources import cypher

    if not events:
        return []
    rows = change_rows(events)
    text = cypher("changes_record")

    def work(tx: Any) -> list[str]:
        rec = tx.run(text, rows=rows).single()
        return [] if rec is None else [str(x) for x in rec["written"]]

    written: list[str] = session.execute_write(work)
    return written


def graph_changes(session: Any, *, epoch: str | None = None) -> list[dict[str, Any]]:
    """The ``(:Change)`` nodes in the graph (of *epoch*, or all), via ``queries/changes_list``.

    Each row has ``id``, ``type``, ``epoch``, ``previousEpoch``, ``message``, ``subjects`` and
    ``detail`` (decoded from JSON), ``x`` and ``y``.
    """
    from treadmap.resources import cypher

    rows = session.execute_read(
        lambda tx: [r.data() for r in tx.run(cypher("changes_list"), epoch=epoch)])
    for r in rows:
        r["subjects"] = json.loads(r["subjects"]) if r.get("subjects") else []
        r["detail"] = json.loads(r["detail"]) if r.get("detail") else {}
    return list(rows)


# --------------------------------------------------------------------------------------------
# The refresh's drift step (treadmap.pipeline.detect_drift, deliver_alerts, graph_changes)
# --------------------------------------------------------------------------------------------


def observe_epoch(settings: Any, con: Any, epoch: str) -> list[ChangeEvent]:
    """Diff stored *epoch* against the hysteresis baseline; store what is confirmed.

    The hysteresis state and the newly confirmed events (``changes``, not yet delivered) are
    written in one DuckDB transaction, so a refresh killed at any point either did this step
    completely or not at all (and the next run does it).

    Parameters
    ----------
    settings : Settings
        ``[drift] persist_epochs`` and ``min_overlap``.
    con : duckdb connection
        The state database (``treadmap.state.connect``).
    epoch : str
        An epoch stored in the state.

    Returns
    -------
    list of ChangeEvent
        The events confirmed by this epoch.
    """
    from treadmap import state
    from treadmap.errors import ArchiveError

    h = load_hysteresis(con, persist_epochs=settings.drift.persist_epochs)
    if h.last_epoch == epoch or h.baseline == epoch:
        return []
    curr = state.load_epoch(con, epoch)
    events: list[ChangeEvent] = []
    if h.baseline is not None:
        try:
            base = state.load_epoch(con, h.baseline)
        except ArchiveError:  # the baseline epoch is gone (state rebuilt): start afresh
            h = Hysteresis(persist_epochs=settings.drift.persist_epochs)
        else:
            events = diff_epochs(base, curr, min_overlap=settings.drift.min_overlap,
                                 prev_epoch=h.baseline, curr_epoch=epoch)
    confirmed = h.observe(events, epoch=epoch)
    con.execute("BEGIN TRANSACTION")
    try:
        save_hysteresis(con, h, transaction=False)
        store_changes(con, confirmed)
        con.execute("COMMIT")
    except BaseException:
        con.execute("ROLLBACK")
        raise
    return confirmed


#: The two hand-over steps of a stored change: (query of the changes not yet done, statement
#: marking one done) in ``jobs/drift.sql``.
_STEPS = {
    "delivered": ("changes_undelivered", "changes_mark_delivered"),
    "graphed": ("changes_ungraphed", "changes_mark_graphed"),
}
ChangeStep = Literal["delivered", "graphed"]


def _not_yet(con: Any, step: ChangeStep) -> list[tuple[str, ChangeEvent]]:
    """Stored changes whose *step* is not done yet, oldest first, with their ids."""
    from treadmap.resources import statement

    ensure_tables(con)
    rows = con.execute(statement("drift", _STEPS[step][0])).fetchall()
    return [(str(r[0]), ChangeEvent.from_json(json.loads(r[1]))) for r in rows]


def _mark(con: Any, step: ChangeStep, ids: Iterable[str]) -> None:
    """Mark *step* done for the changes *ids*."""
    from treadmap.resources import statement

    sql = statement("drift", _STEPS[step][1])
    for i in ids:
        con.execute(sql, [i])


def undelivered(con: Any) -> list[tuple[str, ChangeEvent]]:
    """Stored changes not yet handed to the alert sinks, oldest first, with their ids."""
    return _not_yet(con, "delivered")


def mark_delivered(con: Any, ids: Iterable[str]) -> None:
    """Mark changes as delivered to the sinks."""
    _mark(con, "delivered", ids)


def ungraphed(con: Any) -> list[tuple[str, ChangeEvent]]:
    """Stored changes not yet written to the graph, oldest first, with their ids."""
    return _not_yet(con, "graphed")


def mark_graphed(con: Any, ids: Iterable[str]) -> None:
    """Mark changes as written to the graph."""
    _mark(con, "graphed", ids)
