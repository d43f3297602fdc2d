"""The world-model CLI (`treadmap ask|cypher|label|merge|split|door|neo4j`) on a real Neo4j."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from test_world import corridor_building
from treadmap import server, world
from treadmap.cli import app
from treadmap.config import Settings
from treadmap.errors import GraphError, NotFoundError

pytestmark = pytest.mark.neo4j
runner = CliRunner()


@pytest.fixture
def cli(world_client: world.WorldClient, neo4j_settings: Settings, tmp_path: Path):  # type: ignore[no-untyped-def]
    """Invoke treadmap against the session's server with a fresh state dir for decisions."""
    world_client.publish(corridor_building(), epoch="e1", valid_from="2026-01-01",
                         valid_to="2026-01-27")
    info = server.status(neo4j_settings)
    assert info is not None
    env = {"TREADMAP_NEO4J_URI": info.uri}

    def run(*args: str, ok: bool = True) -> str:
        res = runner.invoke(app, ["--state", str(tmp_path / "state"), *args], env=env)
        if ok:
            assert res.exit_code == 0, (res.output, res.exception)
        return res.output if ok else res  # type: ignore[return-value]

    return run


def test_ask_reach_json(cli) -> None:  # type: ignore[no-untyped-def]
    out = json.loads(cli("ask", "reach", "Kitchen", "Room 12", "--json"))
    assert out["reachable"] is True and out["path"] == ["A", "B", "C"]
    assert out["doorways"] == ["d1", "d2"]
    assert json.loads(cli("ask", "reach", "A", "D", "--json"))["reachable"] is False
    assert "yes: A (Kitchen) -> B -> C (Room 12)" in cli("ask", "reach", "Kitchen", "Room 12")


def test_ask_where_route_neighbours_spaces(cli) -> None:  # type: ignore[no-untyped-def]
    assert json.loads(cli("ask", "where", "1", "1", "--json")) == {
        "space": "A", "label": "Kitchen", "kind": "room"}
    assert json.loads(cli("ask", "where", "--json", "--", "-5", "1"))["space"] is None
    route = json.loads(cli("ask", "route", "Kitchen", "C", "--json"))
    assert route["lengthM"] == pytest.approx(8.0) and route["spaces"] == ["A", "B", "C"]
    nb = json.loads(cli("ask", "neighbours", "B", "--json"))
    assert [n["id"] for n in nb] == ["A", "C"]
    sp = json.loads(cli("ask", "spaces", "--json"))
    assert [s["id"] for s in sp] == ["A", "B", "C", "D"]
    assert "Kitchen" in cli("ask", "spaces")


def test_unknown_name_and_read_only_cypher(cli) -> None:  # type: ignore[no-untyped-def]
    res = cli("ask", "reach", "Kitchn", "C", ok=False)
    assert isinstance(res.exception, NotFoundError) and "Kitchen" in str(res.exception)
    rows = json.loads(cli("cypher", "MATCH (s:Room) RETURN s.id AS id ORDER BY id", "--json"))
    assert rows == [{"id": "A"}, {"id": "C"}, {"id": "D"}]
    rows = json.loads(cli("cypher", "MATCH (s:Space {id: $id}) RETURN s.label AS l",
                          "-p", "id=A", "--json"))
    assert rows == [{"l": "Kitchen"}]
    res = cli("cypher", "MATCH (n) DETACH DELETE n", ok=False)
    assert isinstance(res.exception, GraphError) and "read-only" in str(res.exception)


def test_operator_commands(cli) -> None:  # type: ignore[no-untyped-def]
    out = json.loads(cli("label", "D", "Store", "--kind", "room", "--json"))
    assert out["report"][0]["status"] == "applied"
    assert json.loads(cli("ask", "where", "1", "7", "--json"))["label"] == "Store"
    cli("door", "reject", "d2")
    assert json.loads(cli("ask", "reach", "Kitchen", "Room 12", "--json"))["reachable"] is False
    cli("merge", "Room 12", "B")
    spaces = {s["id"]: s for s in json.loads(cli("ask", "spaces", "--json"))}
    assert "B+C" in spaces and spaces["B+C"]["label"] == "Room 12"
    assert json.loads(cli("ask", "reach", "Kitchen", "Room 12", "--json"))["reachable"] is True
    cli("split", "B+C")  # undo the merge
    spaces = {s["id"] for s in json.loads(cli("ask", "spaces", "--json"))}
    assert {"B", "C"} <= spaces and "B+C" not in spaces
    cli("split", "A", "--line", "2,-1,2,5")
    spaces = {s["id"] for s in json.loads(cli("ask", "spaces", "--json"))}
    assert {"A/1", "A/2"} <= spaces
    listed = json.loads(cli("decisions", "--json"))
    assert [d["kind"] for d in listed] == ["label", "door_reject", "split"]
    assert len(json.loads(cli("decisions", "--all", "--json"))) == 4
    assert "re-published" in cli("decisions", "--withdraw", "2")  # the door reject
    reach = json.loads(cli("ask", "reach", "A/1", "Room 12", "--json"))  # Kitchen was split
    assert reach["path"] == ["A/1", "A/2", "B", "C"] and reach["doorways"] == ["A/cut", "d1", "d2"]
    cli("door", "confirm", "d1")
    res = cli("door", "confirm", "d9", ok=False)
    assert isinstance(res.exception, NotFoundError)


def test_neo4j_status_command(neo4j_settings: Settings, tmp_path: Path) -> None:
    res = runner.invoke(app, ["--state", str(neo4j_settings.state), "neo4j", "status", "--json"],
                        env={"TREADMAP_NEO4J_URI": ""})
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    info = server.status(neo4j_settings)
    assert info is not None
    assert out["running"] and out["uri"] == info.uri and out["built"]
    res = runner.invoke(app, ["--state", str(tmp_path / "none"), "neo4j", "status"],
                        env={"TREADMAP_NEO4J_URI": ""})
    assert res.exit_code == 1 and "not running" in res.output
    res = runner.invoke(app, ["--state", str(tmp_path / "none"), "ask", "spaces"],
                        env={"TREADMAP_NEO4J_URI": ""})
    assert isinstance(res.exception, GraphError) and "treadmap neo4j start" in str(res.exception)
