"""Drift between epochs: hand-built topologies with known changes (treadmap.drift)."""

from __future__ import annotations

import json

import duckdb
import pytest
from shapely.geometry import LineString, box

from treadmap.drift import (
    ChangeEvent,
    Hysteresis,
    diff_epochs,
    load_hysteresis,
    match_regions,
    save_hysteresis,
    store_changes,
    stored_changes,
)
from treadmap.model import Doorway, Region, SpaceObject, Topology


def _region(rid: str, x0: float, y0: float, x1: float, y1: float, *, label: str | None = None,
            kind: str = "room") -> Region:
    p = box(x0, y0, x1, y1)
    return Region(rid, p, p.area, kind, label)  # type: ignore[arg-type]


def _door(did: str, a: str, b: str, x0: float, y0: float, x1: float, y1: float) -> Doorway:
    return Doorway(did, LineString([(x0, y0), (x1, y1)]), 1.0, 0.5, (a, b))


def _table(oid: str, cx: float, cy: float, region: str, *, w: float = 2.0, h: float = 1.0
           ) -> SpaceObject:
    return SpaceObject(oid, box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2), "table", (w, h),
                       0.0, region)


#: The walls between the fixture's spaces: linked space ends at a wall, and only a doorway's
#: bridge joins the floors either side of it (as in movement mode's linked space).
WALL = 0.2


def building(epoch: str, *, prefix: str = "", dx: float = 0.0,
             doors: tuple[str, ...] = ("AC", "BC", "AB"),
             table_at: tuple[float, float] | None = (7.0, 4.0), labels: bool = True,
             extra_room: bool = False) -> Topology:
    """Corridor C along the bottom, rooms A (left) and B (right) above it, walls between them,
    doors A–C, B–C, A–B, a table in B (a hole in B's walked floor). *prefix* renames every id
    (ids are not stable between epochs); *dx* jitters."""
    p = prefix
    w = WALL
    regions = [
        _region(p + "C", 0 + dx, 0, 10 + dx, 2, kind="corridor",
                label="Corridor" if labels else None),
        _region(p + "A", 0 + dx, 2 + w, 4 + dx, 6, label="Kitchen" if labels else None),
        _region(p + "B", 4 + w + dx, 2 + w, 10 + dx, 6, label="Room 12" if labels else None),
    ]
    all_doors = {
        "AC": _door(p + "dAC", p + "A", p + "C", 1.5 + dx, 2 + w / 2, 2.5 + dx, 2 + w / 2),
        "BC": _door(p + "dBC", p + "B", p + "C", 6.5 + dx, 2 + w / 2, 7.5 + dx, 2 + w / 2),
        "AB": _door(p + "dAB", p + "A", p + "B", 4 + w / 2 + dx, 3.5, 4 + w / 2 + dx, 4.5),
    }
    doorways = [all_doors[k] for k in doors]
    if extra_room:
        regions.append(_region(p + "D", 10 + w + dx, 0, 14 + dx, 4))
        doorways.append(_door(p + "dCD", p + "C", p + "D", 10 + w / 2 + dx, 0.5,
                              10 + w / 2 + dx, 1.5))
    objects = []
    if table_at is not None:
        t = _table(p + "t1", table_at[0] + dx, table_at[1], p + "B")
        objects.append(t)
        b = regions[2]
        b.polygon = b.polygon.difference(t.polygon)
        b.area_m2 = b.polygon.area
    return Topology(regions=regions, doorways=doorways, objects=objects, meta={"epoch": epoch})


def types(events: list[ChangeEvent]) -> list[str]:
    return [e.type for e in events]


def test_identical_epochs_have_no_events() -> None:
    assert diff_epochs(building("e1"), building("e2"), min_overlap=0.5) == []


def test_renamed_ids_and_jitter_are_not_changes() -> None:
    ev = diff_epochs(building("e1"), building("e2", prefix="x", dx=0.2), min_overlap=0.5)
    assert ev == []


def test_closed_doorway_between_rooms_only_that_event() -> None:
    ev = diff_epochs(building("e1"), building("e2", doors=("AC", "BC")), min_overlap=0.5)
    assert types(ev) == ["doorway_closed"]
    e = ev[0]
    assert e.epoch == "e2" and e.previous_epoch == "e1"
    assert [s.id for s in e.subjects] == ["dAB", "A", "B"]
    assert e.position == pytest.approx((4.0 + WALL / 2, 4.0))
    assert "Kitchen" in e.message and "Room 12" in e.message


def test_opened_doorway() -> None:
    ev = diff_epochs(building("e1", doors=("AC", "BC")), building("e2", prefix="n"),
                     min_overlap=0.5)
    assert types(ev) == ["doorway_opened"]
    assert ev[0].subjects[0].id == "ndAB" and ev[0].subjects[0].epoch == "e2"


def test_unreachable_labelled_space() -> None:
    ev = diff_epochs(building("e1"), building("e2", doors=("BC",)), min_overlap=0.5)
    assert types(ev) == ["doorway_closed", "doorway_closed",
                         "reachability_changed", "reachability_changed"]
    reach = [e for e in ev if e.type == "reachability_changed"]
    msgs = sorted(e.message for e in reach)
    assert msgs == ["Kitchen is no longer reachable from Corridor",
                    "Room 12 is no longer reachable from Kitchen"]
    assert all(e.detail["reachable"] is False and e.detail["wasReachable"] for e in reach)
    # and back: reachable again
    back = diff_epochs(building("e2", doors=("BC",)), building("e3"), min_overlap=0.5)
    assert types(back).count("reachability_changed") == 2
    assert all(e.detail["reachable"] for e in back if e.type == "reachability_changed")


def test_unlabelled_spaces_raise_no_reachability_events() -> None:
    ev = diff_epochs(building("e1", labels=False), building("e2", doors=("BC",), labels=False),
                     min_overlap=0.5)
    assert types(ev) == ["doorway_closed", "doorway_closed"]
    ev = diff_epochs(building("e1"), building("e2", doors=("BC",)), min_overlap=0.5,
                     labelled_reach=False)
    assert types(ev) == ["doorway_closed", "doorway_closed"]


def test_labels_inherited_through_match() -> None:
    # current epoch carries no labels (fresh ids): labels follow the one-to-one region match
    ev = diff_epochs(building("e1"), building("e2", prefix="n", doors=("BC",), labels=False),
                     min_overlap=0.5)
    assert types(ev).count("reachability_changed") == 2


def test_merge_absorbs_inner_doorway() -> None:
    prev = building("e1")
    curr = building("e2", prefix="n")
    ab = box(0, 2 + WALL, 10, 6)  # the wall between A and B is gone: one room
    curr.regions = [r for r in curr.regions if r.id == "nC"] + [Region("nAB", ab, ab.area, "room")]
    curr.doorways = [_door("n1", "nAB", "nC", 1.5, 2.1, 2.5, 2.1),
                     _door("n2", "nAB", "nC", 6.5, 2.1, 7.5, 2.1)]
    curr.objects = [_table("nt", 7, 4, "nAB")]
    ev = diff_epochs(prev, curr, min_overlap=0.5)
    assert types(ev) == ["spaces_merged"]
    e = ev[0]
    assert e.detail["from"] == ["A", "B"] and e.detail["into"] == "nAB"
    assert e.detail["doorways"] == ["dAB"]
    assert "Kitchen, Room 12 merged" in e.message


def test_split_is_the_inverse_of_merge() -> None:
    prev = building("e1")
    ab = box(0, 2 + WALL, 10, 6)  # one room, then a wall with a door is built across it
    prev.regions = [r for r in prev.regions if r.id == "C"] + [Region("AB", ab, ab.area, "room")]
    prev.doorways = [_door("d1", "AB", "C", 1.5, 2.1, 2.5, 2.1),
                     _door("d2", "AB", "C", 6.5, 2.1, 7.5, 2.1)]
    prev.objects = [_table("t", 7, 4, "AB")]
    ev = diff_epochs(prev, building("e2", prefix="n", labels=False), min_overlap=0.5)
    assert types(ev) == ["space_split"]
    assert ev[0].detail["into"] == ["nA", "nB"] and ev[0].detail["doorways"] == ["ndAB"]


def test_vanished_room_explains_its_doorways_and_objects() -> None:
    prev = building("e1")
    curr = building("e2", doors=("AC",), table_at=None)
    curr.regions = [r for r in curr.regions if r.id != "B"]
    ev = diff_epochs(prev, curr, min_overlap=0.5)
    assert types(ev) == ["space_vanished"]
    assert ev[0].subjects[0].id == "B"
    assert ev[0].detail["doorways"] == ["dAB", "dBC"]


def test_appeared_room_explains_its_doorway() -> None:
    ev = diff_epochs(building("e1"), building("e2", extra_room=True), min_overlap=0.5)
    assert types(ev) == ["space_appeared"]
    assert ev[0].subjects[0].id == "D" and ev[0].detail["doorways"] == ["dCD"]
    assert ev[0].position == pytest.approx((12.0 + WALL / 2, 2.0))


def test_object_moved_removed_appeared() -> None:
    moved = diff_epochs(building("e1"), building("e2", table_at=(8.0, 5.0)), min_overlap=0.5)
    assert types(moved) == ["object_moved"]
    assert moved[0].detail["distanceM"] == pytest.approx(2 ** 0.5)
    assert moved[0].detail["from"] == [7.0, 4.0] and moved[0].detail["to"] == [8.0, 5.0]
    jitter = diff_epochs(building("e1"), building("e2", table_at=(7.2, 4.1)), min_overlap=0.5)
    assert jitter == []
    removed = diff_epochs(building("e1"), building("e2", table_at=None), min_overlap=0.5)
    assert types(removed) == ["object_removed"]
    appeared = diff_epochs(building("e1", table_at=None), building("e2"), min_overlap=0.5)
    assert types(appeared) == ["object_appeared"]


def test_object_moved_to_another_room_is_removal_plus_appearance() -> None:
    curr = building("e2", table_at=None)  # people walk where it stood
    curr.objects = [_table("t1", 2.0, 4.0, "A")]  # where they walked before
    ev = diff_epochs(building("e1"), curr, min_overlap=0.5)
    assert types(ev) == ["object_removed", "object_appeared"]


# ---- the floor's evidence: the same floor cut differently is no change ---------------------


def lanes(epoch: str, *, cut_at: float | None = None, door_y: float = 2.0,
          prefix: str = "") -> Topology:
    """Movement-mode floor: a corridor walked as a 1 m lane (y 0.5–1.5, x 0–10), a 0.8 m lane
    from it up to room B (x 7.6–8.4), B's walked floor (x 6–10, y 4.2–7) above its wall. The
    doorway B–corridor is cut across the up lane at *door_y*; the corridor lane is one region,
    or two when *cut_at* (a clearance minimum on the lane) is given."""
    p = prefix
    corridor = box(0, 0.5, 10, 1.5).union(box(7.6, 1.5, 8.4, door_y))
    b = box(6, 4.2, 10, 7).union(box(7.6, door_y, 8.4, 4.2))
    regions = [_region(p + "B", 0, 0, 1, 1)]
    regions[0].polygon, regions[0].area_m2 = b, b.area
    doorways = [_door(p + "dB", p + "B", p + "C", 7.6, door_y, 8.4, door_y)]
    if cut_at is None:
        pieces = [(p + "C", corridor)]
    else:
        pieces = [(p + "C", corridor.intersection(box(cut_at, 0, 10, 10))),
                  (p + "C2", corridor.intersection(box(0, 0, cut_at, 10)))]
        doorways.append(_door(p + "dC", p + "C", p + "C2", cut_at, 0.5, cut_at, 1.5))
    for rid, poly in pieces:
        regions.append(Region(rid, poly, poly.area, "corridor"))
    return Topology(regions=regions, doorways=doorways, objects=[], meta={"epoch": epoch})


def test_corridor_cut_or_whole_is_no_merge_or_split() -> None:
    # a clearance minimum on the lane cuts the corridor in one epoch and not the next:
    # the same walked floor, through the same passage — no spaces_merged, no space_split
    cut, whole = lanes("e1", cut_at=4.0), lanes("e2", prefix="n")
    assert diff_epochs(cut, whole, min_overlap=0.5) == []
    assert diff_epochs(whole, cut, min_overlap=0.5) == []


def test_doorway_placed_further_along_the_same_lane_is_no_change() -> None:
    # the critical line across the lane to B sits 1.5 m further up: people still walk there
    ev = diff_epochs(lanes("e1", door_y=2.0), lanes("e2", door_y=3.5, prefix="n"),
                     min_overlap=0.5)
    assert ev == []


def test_a_corridor_end_cut_off_is_no_new_space() -> None:
    # the corridor's end, walked in both epochs, is cut off as a piece of its own: it was
    # entered through its doorway before, so no space appeared
    ev = diff_epochs(lanes("e1"), lanes("e2", cut_at=2.0, prefix="n"), min_overlap=0.5)
    assert ev == []


def test_a_wider_passage_where_a_doorway_was_is_a_merge() -> None:
    # the same cut corridor, but the lane now runs 3 m wide past the old cut: a wall is gone
    prev = lanes("e1", cut_at=4.0)
    curr = lanes("e2", prefix="n")
    wide = curr.regions[1].polygon.union(box(2.0, 1.5, 6.0, 3.5))
    curr.regions[1] = Region("nC", wide, wide.area, "corridor")
    assert types(diff_epochs(prev, curr, min_overlap=0.5)) == ["spaces_merged"]


def test_a_table_no_longer_enclosed_is_not_removed() -> None:
    # nobody walks where the table stands, but the lanes round it no longer close: no object
    # is found, yet its footprint is still unwalked — no object_removed
    curr = building("e2", table_at=None)
    open_hole = box(6.0, 3.5, 8.0, 6.0)  # the table's hole, open to B's unwalked wall side
    curr.regions[2].polygon = curr.regions[2].polygon.difference(open_hole)
    assert diff_epochs(building("e1"), curr, min_overlap=0.5) == []


def test_match_regions_many_to_many_uses_assignment() -> None:
    # two rooms shift by half their width: every prev overlaps two currents by half
    prev = [_region("p1", 0, 0, 4, 4), _region("p2", 4, 0, 8, 4)]
    curr = [_region("c1", 0.5, 0, 4.5, 4), _region("c2", 4.5, 0, 8.5, 4), _region("c3", 3, 0, 5, 4)]
    m = match_regions(prev, curr, min_overlap=0.5)
    assert m.forward["p1"] == ["c1"] and m.forward["p2"] == ["c2"]
    assert m.backward["c3"] == []


def test_event_json_has_exact_keys_and_is_deterministic() -> None:
    ev = diff_epochs(building("e1"), building("e2", doors=("BC",), table_at=(8.0, 5.0)),
                     min_overlap=0.5)
    objs = [e.to_json() for e in ev]
    for o in objs:
        assert set(o) == {"type", "epoch", "previousEpoch", "subjects", "position", "detail"}
        for s in o["subjects"]:
            assert set(s) == {"id", "kind", "label", "epoch"}
    again = [e.to_json() for e in diff_epochs(building("e1"),
             building("e2", doors=("BC",), table_at=(8.0, 5.0)), min_overlap=0.5)]
    assert json.dumps(objs, sort_keys=True) == json.dumps(again, sort_keys=True)
    assert [ChangeEvent.from_json(o).to_json() for o in objs] == objs


# ---- hysteresis -------------------------------------------------------------------------------


def _run(h: Hysteresis, epochs: list[Topology], baselines: dict[str, Topology]) -> list[list[str]]:
    """Feed epochs through the hysteresis, diffing each against the current baseline."""
    alerted = []
    for topo in epochs:
        epoch = topo.meta["epoch"]
        baselines[epoch] = topo
        events = [] if h.baseline is None else diff_epochs(baselines[h.baseline], topo,
                                                           min_overlap=0.5)
        alerted.append([e.type for e in h.observe(events, epoch=epoch)])
    return alerted


def test_hysteresis_suppresses_one_epoch_noise() -> None:
    h = Hysteresis(persist_epochs=2)
    seq = [building("e1"), building("e2", doors=("AC", "BC")), building("e3"), building("e4")]
    assert _run(h, seq, {}) == [[], [], [], []]
    assert h.baseline == "e4" and h.pending == []


def test_hysteresis_alerts_once_after_persisting_then_alerts_reversal() -> None:
    h = Hysteresis(persist_epochs=2)
    closed = ("AC", "BC")
    seq = [building("e1"), building("e2", doors=closed), building("e3", doors=closed, prefix="x"),
           building("e4", doors=closed), building("e5"), building("e6", prefix="y")]
    out = _run(h, seq, {})
    assert out == [[], [], ["doorway_closed"], [], [], ["doorway_opened"]]


def test_hysteresis_three_epochs_and_immediate() -> None:
    closed = ("AC", "BC")
    seq = [building("e1"), building("e2", doors=closed), building("e3", doors=closed),
           building("e4", doors=closed)]
    assert _run(Hysteresis(persist_epochs=3), seq, {}) == [[], [], [], ["doorway_closed"]]
    assert _run(Hysteresis(persist_epochs=1), seq, {}) == [[], ["doorway_closed"], [], []]


def test_hysteresis_keeps_baseline_while_a_difference_is_unconfirmed() -> None:
    h = Hysteresis(persist_epochs=2)
    b: dict[str, Topology] = {}
    _run(h, [building("e1"), building("e2", doors=("AC", "BC"))], b)
    assert h.baseline == "e1" and len(h.pending) == 1 and h.pending[0].count == 1
    # observing the same epoch twice (a re-run) changes nothing
    again = h.observe(diff_epochs(b["e1"], b["e2"], min_overlap=0.5), epoch="e2")
    assert again == [] and h.pending[0].count == 1


def test_confirmed_event_carries_first_seen_epoch() -> None:
    h = Hysteresis(persist_epochs=2)
    b: dict[str, Topology] = {}
    closed = ("AC", "BC")
    _run(h, [building("e1"), building("e2", doors=closed)], b)
    b["e3"] = building("e3", doors=closed)
    (e,) = h.observe(diff_epochs(b["e1"], b["e3"], min_overlap=0.5), epoch="e3")
    assert e.detail["firstSeenEpoch"] == "e2" and e.detail["persistedEpochs"] == 2
    assert e.epoch == "e3" and e.previous_epoch == "e1"


def test_hysteresis_and_changes_persist_in_duckdb(tmp_path) -> None:  # type: ignore[no-untyped-def]
    db = tmp_path / "state.duckdb"
    h = Hysteresis(persist_epochs=2)
    b: dict[str, Topology] = {}
    _run(h, [building("e1"), building("e2", doors=("AC", "BC"))], b)
    with duckdb.connect(str(db)) as con:
        save_hysteresis(con, h)
    with duckdb.connect(str(db)) as con:
        h2 = load_hysteresis(con, persist_epochs=2)
    assert h2.baseline == "e1" and h2.last_epoch == "e2"
    assert [p.event.to_json() for p in h2.pending] == [p.event.to_json() for p in h.pending]
    b["e3"] = building("e3", doors=("AC", "BC"))
    alerts = h2.observe(diff_epochs(b["e1"], b["e3"], min_overlap=0.5), epoch="e3")
    assert types(alerts) == ["doorway_closed"]
    with duckdb.connect(str(db)) as con:
        save_hysteresis(con, h2)
        store_changes(con, alerts)
        store_changes(con, alerts)  # idempotent
        got = stored_changes(con)
        assert [e.to_json() for e in got] == [e.to_json() for e in alerts]
        assert stored_changes(con, epoch="e2") == []
        h3 = load_hysteresis(con, persist_epochs=2)
    assert h3.baseline == "e3" and h3.pending == []


def test_empty_state_loads_empty(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with duckdb.connect(str(tmp_path / "s.duckdb")) as con:
        h = load_hysteresis(con, persist_epochs=3)
    assert h.baseline is None and h.persist_epochs == 3


def test_invalid_polygons_read_back_are_repaired() -> None:
    # a bow-tie region (self-intersecting, as a polygon read back from elsewhere may be) must
    # not break the comparison: the floor's evidence repairs it first
    from shapely.geometry import Polygon

    prev = building("e1")
    curr = building("e2", doors=("AC", "BC"))
    bow = Polygon([(0, 2.2), (4, 6), (4, 2.2), (0, 6)])
    assert not bow.is_valid
    curr.regions[1] = Region("A", bow, 8.0, "room", "Kitchen")
    assert types(diff_epochs(prev, curr, min_overlap=0.3)) == ["doorway_closed"]
