"""Integration tests of the world model against a REAL managed Neo4j (tests/neo4j_fixture.py)."""

from __future__ import annotations

import json
import threading

import pytest
from shapely.geometry import LineString, box

from treadmap import world
from treadmap.errors import GraphError, NotFoundError
from treadmap.model import BackbonePath, Doorway, Region, SpaceObject, Topology, Waypoint

pytestmark = pytest.mark.neo4j


def corridor_building(*, door_b_c: bool = True, table_at: float = 1.0) -> Topology:
    """Three 4 m × 4 m spaces in a row, A | B | C, plus a closet D with no door.

    A (Kitchen) —d1— B (corridor) —d2— C; waypoints at the centres joined along the row.
    """
    regions = [
        Region("A", box(0, 0, 4, 4), 16.0, "room", "Kitchen", stats={"dwell": 3.5}),
        Region("B", box(4, 0, 8, 4), 16.0, "corridor"),
        Region("C", box(8, 0, 12, 4), 16.0, "room", "Room 12"),
        Region("D", box(0, 6, 2, 8), 4.0, "room"),
    ]
    doorways = [Doorway("d1", LineString([(4, 1.5), (4, 2.5)]), 1.0, 0.5, ("A", "B"), 0.9)]
    if door_b_c:
        doorways.append(Doorway("d2", LineString([(8, 1.4), (8, 2.6)]), 1.2, 0.6, ("B", "C")))
    objects = [SpaceObject("t1", box(table_at, 1, table_at + 1, 2), "table", (1.0, 1.0), 0.0,
                           "A", 0.75)]
    waypoints = [Waypoint("w1", 2, 2, 1.5, "A"), Waypoint("w2", 6, 2, 1.5, "B"),
                 Waypoint("w3", 10, 2, 1.5, "C"), Waypoint("w4", 1, 7, 0.8, "D")]
    paths = [BackbonePath("w1", "w2", 4.0, 0.5, [(2, 2), (6, 2)]),
             BackbonePath("w2", "w3", 4.0, 0.6, [(6, 2), (10, 2)]),
             BackbonePath("w1", "w2", 4.5, 0.4, [(2, 2), (4, 3), (6, 2)])]
    return Topology(regions, doorways, objects, waypoints, paths,
                    meta={"persons": ["0123456789abcdef"]})


def publish(client: world.WorldClient, topo: Topology, epoch: str = "2026-01-01_2026-01-27",
            frm: str = "2026-01-01", to: str = "2026-01-27") -> world.PublishResult:
    return client.publish(topo, epoch=epoch, valid_from=frm, valid_to=to)


def stable_dump(client: world.WorldClient) -> list[str]:
    """The dump without the publication timestamp (it records when, not what)."""
    out = []
    for line in client.dump():
        row = json.loads(line)
        row["props"].pop("publishedAt", None)
        out.append(json.dumps(row, sort_keys=True))
    return sorted(out)


def test_publish_and_reach(world_client: world.WorldClient) -> None:
    res = publish(world_client, corridor_building())
    assert res.changed and res.counts == {"spaces": 4, "doorways": 2, "objects": 1,
                                          "waypoints": 4, "paths": 3}
    ans = world_client.can_reach("Kitchen", "Room 12")
    assert ans.reachable and ans.path == ["A", "B", "C"] and ans.doorways == ["d1", "d2"]
    assert ans.to_json()["reachable"] is True
    # reverse direction of the CONNECTS_TO relationships
    back = world_client.can_reach("Room 12", "A")
    assert back.path == ["C", "B", "A"] and back.doorways == ["d2", "d1"]
    closet = world_client.can_reach("A", "D")
    assert closet.to_json() == {"reachable": False, "path": [], "doorways": [], "labels": [],
                                "from": "A", "to": "D"}
    same = world_client.can_reach("A", "Kitchen")
    assert same.reachable and same.path == ["A"] and same.doorways == []


def test_unknown_space_lists_near_matches(world_client: world.WorldClient) -> None:
    publish(world_client, corridor_building())
    with pytest.raises(NotFoundError) as exc:
        world_client.can_reach("Kitchn", "C")
    assert "Kitchen" in exc.value.candidates and "Kitchen" in str(exc.value)
    with pytest.raises(NotFoundError):
        world_client.resolve("c")  # ids are case-sensitive; labels are not
    assert world_client.resolve("room 12").id == "C"


def test_empty_world_is_a_clear_error(world_client: world.WorldClient) -> None:
    with pytest.raises(GraphError, match="no epoch has been published"):
        world_client.spaces()


def test_republish_same_epoch_changes_nothing(world_client: world.WorldClient) -> None:
    topo = corridor_building()
    publish(world_client, topo)
    before = world_client.dump()
    again = publish(world_client, corridor_building())
    assert not again.changed
    assert world_client.dump() == before  # byte-identical, timestamps included


def test_republish_changed_content_replaces_it(world_client: world.WorldClient) -> None:
    publish(world_client, corridor_building())
    first = world_client.current_epoch()
    topo = corridor_building(door_b_c=False)
    res = publish(world_client, topo)
    assert res.changed and res.version != first["key"].split("#")[1]
    assert not world_client.can_reach("A", "C").reachable
    assert len(world_client.epochs()) == 1

    def versions() -> set[str]:
        rows = (json.loads(line)["props"] for line in world_client.dump())
        return {r["version"] for r in rows if "version" in r and "id" in r and "key" in r}

    v1, v2 = first["key"].split("#")[1], res.version
    # the replaced version is kept whole for reads that took it just before the flip
    assert versions() == {v1, v2}
    # publishing it back reuses it (only the pointer flips) and keeps the one it replaces
    back = publish(world_client, corridor_building())
    assert back.changed and back.version == v1 and versions() == {v1, v2}
    assert world_client.can_reach("A", "C").reachable
    # a third content: the oldest superseded version is deleted
    publish(world_client, corridor_building(table_at=1.5))
    assert versions() == {v1, world_client.current_epoch()["key"].split("#")[1]}


def test_interrupted_publish_is_invisible_and_recovers(world_client: world.WorldClient) -> None:
    """A publish killed after some batches: readers see the old content; the next publish
    yields exactly the graph of an undisturbed one."""
    new = corridor_building(door_b_c=False)
    publish(world_client, corridor_building())
    publish(world_client, new)
    undisturbed = stable_dump(world_client)
    world_client.wipe()

    publish(world_client, corridor_building())
    # Replay the first steps of publishing `new` (stage + some batches), then "crash".
    content = world.epoch_content(new)
    info = world.EpochInfo("2026-01-01_2026-01-27", "2026-01-01", "2026-01-27")
    version = world.content_version(content, info)
    rows = world.wire_rows(content)
    base = {"epoch": info.epoch, "version": version, "validFrom": info.valid_from,
            "validTo": info.valid_to, "prefix": f"{info.epoch}#{version}"}
    with world_client.session() as session:
        world_client._write(session, "publish_spaces", rows=rows["spaces"], **base)
        world_client._write(session, "publish_doorways", rows=rows["doorways"], **base)
    assert world_client.can_reach("A", "C").reachable  # still the old, complete content
    assert len(world_client.spaces()) == 4
    publish(world_client, new)
    assert stable_dump(world_client) == undisturbed


def test_two_epochs_chain_and_diff(world_client: world.WorldClient) -> None:
    publish(world_client, corridor_building(), "e1", "2026-01-01", "2026-01-27")
    publish(world_client, corridor_building(door_b_c=False, table_at=1.5), "e2",
            "2026-01-02", "2026-01-28")
    eps = world_client.epochs()
    assert [(e["epoch"], e["current"], e["next"]) for e in eps] == [
        ("e1", False, "e2"), ("e2", True, None)]
    assert world_client.current_epoch()["epoch"] == "e2"
    # e1's elements are still there under their own epoch-scoped keys
    assert len(world_client.epoch_elements("e1")["spaces"]) == 4
    diff = world_client.epoch_diff("e1", "e2")
    assert diff["doorways"]["closed"] == ["d2"] and diff["doorways"]["opened"] == []
    assert diff["spaces"]["appeared"] == [] and diff["spaces"]["vanished"] == []
    assert [m["a"] for m in diff["spaces"]["matched"]] == ["A", "B", "C", "D"]
    assert diff["objects"]["matched"][0]["distanceM"] == pytest.approx(0.5)
    far = world_client.epoch_diff("e1", "e2", max_shift_m=0.2)["objects"]
    assert far["removed"] == ["t1"] and far["appeared"] == ["t1"]
    with pytest.raises(NotFoundError):
        world_client.epoch_diff("e1", "e3")
    # republishing the older epoch (even with new content) neither forks the chain nor makes
    # it current again: the current epoch is the newest published
    before = world_client.dump()
    assert not publish(world_client, corridor_building(), "e1", "2026-01-01",
                       "2026-01-27").changed
    assert world_client.dump() == before
    publish(world_client, corridor_building(table_at=0.5), "e1", "2026-01-01", "2026-01-27")
    assert [(e["epoch"], e["next"], e["current"]) for e in world_client.epochs()] == [
        ("e1", "e2", False), ("e2", None, True)]
    assert world_client.epoch_elements("e1")["objects"][0]["x"] == pytest.approx(1.0)
    # a late epoch published after a newer one is complete but not current
    publish(world_client, corridor_building(), "e0", "2025-12-31", "2026-01-26")
    assert world_client.current_epoch()["epoch"] == "e2"


def test_where_am_i(world_client: world.WorldClient) -> None:
    publish(world_client, corridor_building())
    assert world_client.where_am_i(1.0, 1.0) == {"space": "A", "label": "Kitchen",
                                                 "kind": "room"}
    assert world_client.where_am_i(9.5, 3.9)["space"] == "C"
    assert world_client.where_am_i(1.0, 5.0) == {"space": None, "label": None, "kind": None}
    assert world_client.where_am_i(-3.0, 50.0)["space"] is None


def test_route_neighbours_spaces(world_client: world.WorldClient) -> None:
    publish(world_client, corridor_building())
    r = world_client.route("Kitchen", "Room 12")
    assert r.reachable and [w["id"] for w in r.waypoints] == ["w1", "w2", "w3"]
    assert r.length_m == pytest.approx(8.0)  # the shorter of the two parallel A–B paths
    assert r.spaces == ["A", "B", "C"]
    assert not world_client.route("A", "D").reachable
    nb = world_client.neighbours("B")
    assert [(n["id"], n["doorway"], n["widthM"]) for n in nb] == [("A", "d1", 1.0),
                                                                  ("C", "d2", 1.2)]
    assert world_client.neighbours("D") == []
    sp = world_client.spaces()
    assert [s["id"] for s in sp] == ["A", "B", "C", "D"]
    assert sp[0]["label"] == "Kitchen" and sp[0]["x"] == pytest.approx(2.0)


def test_graph_vocabulary(world_client: world.WorldClient) -> None:
    publish(world_client, corridor_building())
    cols, rows = world_client.cypher(
        "MATCH (a:Room)-[c:CONNECTS_TO]->(b:Corridor) RETURN a.id AS a, b.id AS b, "
        "c.doorway AS d, c.widthM AS w")
    assert cols == ["a", "b", "d", "w"] and rows == [{"a": "A", "b": "B", "d": "d1", "w": 1.0}]
    _, rows = world_client.cypher(
        "MATCH (s:Space {id: 'A'})-[:CONTAINS]->(o:Object) "
        "RETURN o.kind AS kind, o.position.x AS x")
    assert rows == [{"kind": "table", "x": 1.5}]
    _, rows = world_client.cypher(
        "MATCH (s:Space)-[r:IN_EPOCH]->(e:Epoch) RETURN DISTINCT r.validFrom AS f, "
        "r.validTo AS t")
    assert rows == [{"f": "2026-01-01", "t": "2026-01-27"}]
    _, rows = world_client.cypher(
        "MATCH (:Waypoint)-[p:PATH]->(:Waypoint) RETURN count(p) AS n, min(p.minClearanceM) AS c")
    assert rows == [{"n": 3, "c": 0.4}]
    _, rows = world_client.cypher("MATCH (s:Space)-[:HAS_DOORWAY]->(d:Doorway {id: 'd1'}) "
                                  "RETURN s.id AS s ORDER BY s")
    assert rows == [{"s": "A"}, {"s": "B"}]


def test_cypher_is_read_only(world_client: world.WorldClient) -> None:
    publish(world_client, corridor_building())
    before = world_client.dump()
    for q in ("CREATE (n:X)", "MATCH (n) DETACH DELETE n", "MATCH (s:Space) SET s.label = 'x'",
              "MERGE (n:X {a: 1})", "CALL db.createLabel('Evil')",
              "MATCH (n) WITH n CALL (n) { SET n.x = 1 } RETURN 1"):
        with pytest.raises(GraphError, match="read-only"):
            world_client.cypher(q)
    assert world_client.dump() == before
    _, rows = world_client.cypher("MATCH (s:Space) WHERE s.label = 'CREATE' RETURN count(s) AS n")
    assert rows == [{"n": 0}]


def test_no_person_identifier_reaches_the_graph(world_client: world.WorldClient) -> None:
    topo = corridor_building()
    publish(world_client, topo)
    text = "\n".join(world_client.dump())
    assert "0123456789abcdef" not in text and "persons" not in text


def test_readers_never_see_half_an_epoch(world_client: world.WorldClient) -> None:
    small = corridor_building()
    publish(world_client, small)
    big = Topology(
        regions=[Region(f"s{i:04d}", box(i * 3, 0, i * 3 + 3, 3), 9.0, "room")
                 for i in range(600)],
        doorways=[Doorway(f"d{i:04d}", LineString([(i * 3 + 3, 1), (i * 3 + 3, 2)]), 1.0, 0.5,
                          (f"s{i:04d}", f"s{i + 1:04d}")) for i in range(599)],
    )
    seen: set[int] = set()
    stop = threading.Event()
    errors: list[BaseException] = []

    def reader() -> None:
        client = world.WorldClient(world_client.uri)
        try:
            while not stop.is_set():
                seen.add(len(client.spaces()))
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)
        finally:
            client.close()

    t = threading.Thread(target=reader)
    t.start()
    try:
        # flips both ways, twice: the second round publishes back the kept previous version
        for _ in range(2):
            world_client.publish(big, epoch="2026-01-01_2026-01-27", valid_from="2026-01-01",
                                 valid_to="2026-01-27", batch=50)
            publish(world_client, small)
    finally:
        stop.set()
        t.join(timeout=60)
    assert not errors
    assert seen <= {4, 600} and 4 in seen


def test_bad_topology_is_refused(world_client: world.WorldClient) -> None:
    topo = corridor_building()
    topo.doorways.append(Doorway("dx", LineString([(0, 0), (0, 1)]), 1.0, 0.5, ("A", "Z")))
    with pytest.raises(GraphError, match="unknown region"):
        publish(world_client, topo)
    with pytest.raises(GraphError, match="invalid epoch"):
        publish(world_client, corridor_building(), epoch="a#b")


def test_name_cache_follows_a_new_epoch(world_client: world.WorldClient) -> None:
    publish(world_client, corridor_building())
    assert world_client.can_reach("Kitchen", "B").path == ["A", "B"]
    moved = corridor_building()
    moved.regions[0].label, moved.regions[3].label = None, "Kitchen"
    with world.WorldClient(world_client.uri) as other:  # another process re-publishes
        publish(other, moved)
    ans = world_client.can_reach("Kitchen", "B")
    assert ans.source == "D" and not ans.reachable


def test_where_am_i_far_from_the_centroid(world_client: world.WorldClient) -> None:
    from shapely.geometry import Polygon

    ell = Polygon([(0, 0), (20, 0), (20, 2), (2, 2), (2, 20), (0, 20)])
    topo = Topology([Region("L", ell, ell.area, "corridor"),
                     Region("R", box(3, 3, 5, 5), 4.0, "room")])
    publish(world_client, topo)
    assert world_client.where_am_i(19.5, 1.0)["space"] == "L"
    assert world_client.where_am_i(1.0, 19.5)["space"] == "L"
    assert world_client.where_am_i(4.0, 4.0)["space"] == "R"
    assert world_client.where_am_i(10.0, 10.0)["space"] is None  # in the bbox, not the L
