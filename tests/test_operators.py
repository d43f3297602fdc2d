"""Operator decisions (paper §5): pure re-application, storage, and survival across refreshes."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from shapely.affinity import translate
from shapely.geometry import LineString, box

from treadmap import operators as op
from treadmap import world
from treadmap.config import Settings, load_settings
from treadmap.errors import InputError, NotFoundError
from treadmap.model import Doorway, Region, Topology, Waypoint


def row(*, shift: float = 0.0, prefix: str = "r") -> Topology:
    """A | B | C in a row (4 m squares) joined by doorways; ids get *prefix* (new each epoch)."""
    def rid(n: str) -> str:
        return f"{prefix}{n}"

    regions = [Region(rid(n), translate(box(i * 4, 0, i * 4 + 4, 4), shift, shift), 16.0, "room")
               for i, n in enumerate("ABC")]
    doorways = [
        Doorway(f"{prefix}d1", LineString([(4 + shift, 1.5), (4 + shift, 2.5)]), 1.0, 0.5,
                (rid("A"), rid("B"))),
        Doorway(f"{prefix}d2", LineString([(8 + shift, 1.5), (8 + shift, 2.5)]), 1.0, 0.5,
                (rid("B"), rid("C"))),
    ]
    waypoints = [Waypoint(f"{prefix}w{i}", i * 4 + 2, 2, 1.0, rid(n)) for i, n in enumerate("ABC")]
    return Topology(regions, doorways, [], waypoints, [],
                    meta={"epoch": f"ep-{prefix}", "valid_from": "2026-01-01",
                          "valid_to": "2026-01-27"})


def numbered(ds: list[op.Decision]) -> list[op.Decision]:
    return [dataclasses.replace(d, id=i + 1) for i, d in enumerate(ds)]


def test_label_follows_the_region_into_a_new_epoch() -> None:
    t1 = row()
    d = numbered([op.label_decision(t1, "rB", "Kitchen", kind="corridor")])
    t2 = row(shift=0.4, prefix="q")  # new ids, slightly moved polygons
    new, report = op.apply_decisions(t2, d)
    assert [(r.id, r.label, r.kind) for r in new.regions] == [
        ("qA", None, "room"), ("qB", "Kitchen", "corridor"), ("qC", None, "room")]
    assert report[0].status == "applied" and report[0].targets == ("qB",)
    assert t2.regions[1].label is None  # the input is not modified


def test_unmatched_decision_is_reported_not_dropped() -> None:
    d = numbered([op.label_decision(row(), "rB", "Kitchen")])
    far = row(shift=30.0, prefix="z")
    new, report = op.apply_decisions(far, d)
    assert report[0].status == "unmatched" and "IoU" in report[0].detail
    assert all(r.label is None for r in new.regions)
    assert "unmatched" in str(report[0])


def test_merge_split_and_doors() -> None:
    t = row()
    ds = numbered([
        op.merge_decision(t, ["rA", "rB"]),
        op.split_decision(t, "rC", (10.0, -1.0, 10.0, 5.0)),
        op.door_decision(t, "rd2", confirm=True),
    ])
    new, report = op.apply_decisions(t, ds)
    assert [r.status for r in report] == ["applied", "applied", "applied"]
    assert [r.id for r in new.regions] == ["rA+rB", "rC/1", "rC/2"]
    merged = new.regions[0]
    assert merged.area_m2 == pytest.approx(32.0)
    # the A–B doorway became internal; B–C now leaves the merged region into the left half of C
    by_id = {d.id: d for d in new.doorways}
    assert set(by_id) == {"rd2", "rC/cut"}
    assert by_id["rd2"].connects == ("rA+rB", "rC/1") and by_id["rd2"].confidence == 1.0
    assert by_id["rC/cut"].connects == ("rC/1", "rC/2")
    assert by_id["rC/cut"].width_m == pytest.approx(4.0)
    assert [w.region for w in new.waypoints] == ["rA+rB", "rA+rB", "rC/1"]
    # applying the same decisions again changes nothing
    again, report2 = op.apply_decisions(new, ds)
    assert world.epoch_content(again) == world.epoch_content(new)
    assert [r.status for r in report2] == ["satisfied", "satisfied", "applied"]


def test_reject_removes_the_doorway() -> None:
    t = row()
    new, report = op.apply_decisions(t, numbered([op.door_decision(t, "rd1", confirm=False)]))
    assert [d.id for d in new.doorways] == ["rd2"] and report[0].status == "applied"
    t2 = row(shift=0.3, prefix="n")
    new2, _ = op.apply_decisions(t2, numbered([op.door_decision(t, "rd1", confirm=False)]))
    assert [d.id for d in new2.doorways] == ["nd2"]


def test_bad_decisions_are_clear_errors() -> None:
    t = row()
    with pytest.raises(NotFoundError) as exc:
        op.label_decision(t, "rX", "Kitchen")
    assert exc.value.candidates
    with pytest.raises(InputError, match="at least two"):
        op.merge_decision(t, ["rA", "rA"])
    with pytest.raises(InputError, match="does not cut"):
        op.split_decision(t, "rA", (20.0, 0.0, 20.0, 1.0))
    with pytest.raises(InputError, match="kind"):
        op.label_decision(t, "rA", "Kitchen", kind="cellar")


def test_decisions_are_stored_in_duckdb(tmp_path: Path) -> None:
    settings = load_settings(None, env={}, state=tmp_path / "state")
    t = row()
    a = op.record(settings, op.label_decision(t, "rA", "Kitchen", kind="room"))
    b = op.record(settings, op.merge_decision(t, ["rB", "rC"]))
    assert (a.id, b.id) == (1, 2) and a.created_at
    stored = op.load_decisions(settings)
    assert [(d.kind, d.label, d.subject) for d in stored] == [("label", "Kitchen", "rA"),
                                                            ("merge", None, "rB+rC")]
    assert len(stored[1].parts) == 2
    assert (settings.state / "treadmap.duckdb").is_file()
    assert op.withdraw(settings, 2) and not op.withdraw(settings, 2)
    assert [d.id for d in op.load_decisions(settings)] == [1]
    assert [d.active for d in op.load_decisions(settings, include_inactive=True)] == [True, False]


@pytest.mark.neo4j
def test_labels_survive_a_re_refresh(world_client: world.WorldClient,
                                     neo4j_settings: Settings, tmp_path: Path) -> None:
    """Name a space in epoch 1; epoch 2 (new ids, shifted geometry) still carries the name."""
    settings = _with_decision_state(neo4j_settings, tmp_path)
    t1 = row()
    world_client.publish(t1, epoch="ep-r", valid_from="2026-01-01", valid_to="2026-01-27")
    topo_now = op.current_topology(settings)
    op.record(settings, op.label_decision(topo_now, "rC", "Kitchen", kind="room"))
    op.record(settings, op.door_decision(topo_now, "rd1", confirm=False))
    epoch, report = op.reapply_to_current(settings)
    assert epoch == "ep-r" and [r.status for r in report] == ["applied", "applied"]
    assert world_client.resolve("Kitchen").id == "rC"
    assert not world_client.can_reach("rA", "Kitchen").reachable

    # the nightly refresh: a new epoch from the topology stage, decisions re-applied
    t2 = row(shift=0.5, prefix="s")
    t2_decided, report2 = op.apply_stored_decisions(settings, t2)
    assert [r.status for r in report2] == ["applied", "applied"]
    world_client.publish(t2_decided, epoch="ep-s", valid_from="2026-01-02",
                         valid_to="2026-01-28")
    assert world_client.current_epoch()["epoch"] == "ep-s"
    assert world_client.resolve("Kitchen").id == "sC"
    assert world_client.can_reach("sB", "Kitchen").path == ["sB", "sC"]
    assert not world_client.can_reach("sA", "Kitchen").reachable

    # withdrawing the door decision and re-applying restores the doorway (from the base)
    assert op.withdraw(settings, 2)
    op.reapply_to_current(settings)
    assert world_client.can_reach("sA", "Kitchen").doorways == ["sd1", "sd2"]


@pytest.mark.neo4j
def test_name_regions_at(world_client: world.WorldClient, neo4j_settings: Settings,
                         tmp_path: Path) -> None:
    settings = _with_decision_state(neo4j_settings, tmp_path)
    world_client.publish(row(), epoch="ep-r", valid_from="2026-01-01", valid_to="2026-01-27")
    named = op.name_regions_at(settings, {"Office 1": (1.0, 1.0), "Kitchen": (9.0, 3.0),
                                          "Nowhere": (50.0, 50.0)})
    assert named == {"Kitchen": "rC", "Office 1": "rA"}
    op.reapply_to_current(settings)
    assert world_client.can_reach("Office 1", "Kitchen").path == ["rA", "rB", "rC"]


def _with_decision_state(neo: Settings, tmp_path: Path) -> Settings:
    """Settings that reach the session's server but keep decisions in *tmp_path*.

    The managed server is found through its state dir, so point the client at its URI instead.
    """
    from treadmap import server

    info = server.status(neo)
    assert info is not None
    s = load_settings(None, env={}, state=tmp_path / "ops-state")
    s.neo4j.uri = info.uri
    return s
