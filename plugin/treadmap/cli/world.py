"""CLI commands of the world area: the managed Neo4j, questions to the world model, operators.

``treadmap neo4j start|stop|status|build``, ``treadmap ask reach|where|route|neighbours|spaces``,
``treadmap cypher`` (read-only), and the operator decisions of paper §5: ``treadmap label``,
``treadmap merge``, ``treadmap split``, ``treadmap door confirm|reject``, ``treadmap decisions``.
"""

from __future__ import annotations

import json
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from treadmap.errors import GraphError, InputError

console = Console()

JsonOpt = Annotated[bool, typer.Option("--json", help="Machine-readable JSON output.")]
FromSpace = Annotated[str, typer.Argument(help="From space: label or id.")]
ToSpace = Annotated[str, typer.Argument(help="To space: label or id.")]
DoorwayArg = Annotated[str, typer.Argument(help="Doorway id.")]


def _settings(ctx: typer.Context) -> Any:
    from treadmap.cli import settings_of

    return settings_of(ctx)


def _emit(data: Any) -> None:
    typer.echo(json.dumps(data, indent=1, sort_keys=False, default=str))


# --------------------------------------------------------------------------- neo4j

neo4j_app = typer.Typer(
    help="Run the managed Neo4j Community 5.26 world-model server.\n\n"
         "Example: treadmap neo4j start && treadmap neo4j status",
    no_args_is_help=True,
)


@neo4j_app.command("start")
def neo4j_start(
    ctx: typer.Context,
    timeout: Annotated[float, typer.Option(help="Seconds to wait for Bolt to answer.")] = 180.0,
    as_json: JsonOpt = False,
) -> None:
    """Start the managed Neo4j (building its launcher once per machine) and wait until ready.

    Bolt on 127.0.0.1 and a free port (or [neo4j] bind/port), data under <state>/neo4j/.

    Example: treadmap neo4j start
    """
    from treadmap import server

    settings = _settings(ctx)
    info = server.start(settings, timeout=timeout)
    if as_json:
        _emit({"running": True, "uri": info.uri, "pid": info.pid, "port": info.port,
               "home": info.home, "neo4j": info.neo4j})
    else:
        console.print(f"Neo4j {info.neo4j} running at {info.uri} (pid {info.pid})",
                      highlight=False)


@neo4j_app.command("stop")
def neo4j_stop(ctx: typer.Context, as_json: JsonOpt = False) -> None:
    """Stop the managed Neo4j cleanly (SIGTERM; the store is closed by its shutdown hook).

    Example: treadmap neo4j stop
    """
    from treadmap import server

    info = server.stop(_settings(ctx))
    if as_json:
        _emit({"stopped": info is not None, "pid": None if info is None else info.pid})
    else:
        console.print("Neo4j stopped" if info else "Neo4j was not running", highlight=False)


@neo4j_app.command("status")
def neo4j_status(ctx: typer.Context, as_json: JsonOpt = False) -> None:
    """Show whether the managed Neo4j runs (and answers Bolt), its URI and the current epoch.

    Exit code 1 when it is not running.

    Example: treadmap neo4j status --json
    """
    from treadmap import server, world

    settings = _settings(ctx)
    info = server.status(settings)
    out: dict[str, Any] = {"running": info is not None, "built": server.is_built()}
    if settings.neo4j.uri:
        out["external"] = settings.neo4j.uri
    if info is not None:
        out.update({"uri": info.uri, "pid": info.pid, "port": info.port, "home": info.home,
                    "neo4j": info.neo4j})
        with world.connect(settings) as client:
            out["epoch"] = client.current_epoch()
    if as_json:
        _emit(out)
    elif info is None:
        console.print(f"Neo4j is not running for state {settings.state} "
                      f"(launcher built: {out['built']})", highlight=False)
    else:
        ep = out.get("epoch") or {}
        console.print(f"Neo4j {info.neo4j} running at {info.uri} (pid {info.pid}); current "
                      f"epoch {ep.get('epoch', 'none')}", highlight=False)
    if info is None:
        raise typer.Exit(1)


@neo4j_app.command("build")
def neo4j_build(
    force: Annotated[bool, typer.Option("--force", help="Rebuild even if built.")] = False,
) -> None:
    """Build the launcher now (Maven resolves org.neo4j:neo4j:5.26.30 into the cache once).

    Example: treadmap neo4j build
    """
    from treadmap import server

    path = server.build(force=force)
    console.print(f"launcher built in {path}", highlight=False)


# --------------------------------------------------------------------------- ask

ask_app = typer.Typer(
    help="Ask the world model (the current epoch in Neo4j).\n\n"
         "Example: treadmap ask reach \"Kitchen\" \"Room 12\"",
    no_args_is_help=True,
)


def _client(ctx: typer.Context) -> Any:
    from treadmap import world

    return world.connect(_settings(ctx))


@ask_app.command("reach")
def ask_reach(ctx: typer.Context, source: FromSpace, target: ToSpace,
              as_json: JsonOpt = False) -> None:
    """Can one get from one space to another? Prints the path of spaces and doorways.

    Example: treadmap ask reach "Kitchen" "Room 12" --json
    """
    with _client(ctx) as client:
        ans = client.can_reach(source, target)
    if as_json:
        _emit(ans.to_json())
        return
    if not ans.reachable:
        console.print(f"no: {target} cannot be reached from {source}", highlight=False)
        return
    steps = [f"{sid}" + (f" ({lab})" if lab else "") for sid, lab in zip(ans.path, ans.labels,
                                                                          strict=False)]
    via = f" via doorway(s) {', '.join(ans.doorways)}" if ans.doorways else ""
    console.print(f"yes: {' -> '.join(steps)}{via}", highlight=False)


@ask_app.command("where")
def ask_where(
    ctx: typer.Context,
    x: Annotated[float, typer.Argument(help="x in metres.")],
    y: Annotated[float, typer.Argument(help="y in metres.")],
    as_json: JsonOpt = False,
) -> None:
    """Which space holds the point (x, y)?

    Example: treadmap ask where 12.3 4.5
    """
    with _client(ctx) as client:
        ans = client.where_am_i(x, y)
    if as_json:
        _emit(ans)
    elif ans["space"] is None:
        console.print(f"({x:g}, {y:g}) is in no known space", highlight=False)
    else:
        lab = f" ({ans['label']})" if ans["label"] else ""
        console.print(f"({x:g}, {y:g}) is in {ans['space']}{lab}, a {ans['kind']}",
                      highlight=False)


@ask_app.command("route")
def ask_route(ctx: typer.Context, source: FromSpace, target: ToSpace,
              as_json: JsonOpt = False) -> None:
    """The backbone route (waypoints, length) from one space to another (paper §5).

    Example: treadmap ask route Kitchen "Room 12"
    """
    with _client(ctx) as client:
        ans = client.route(source, target)
    if as_json:
        _emit(ans.to_json())
    elif not ans.reachable:
        console.print(f"no route from {ans.source} to {ans.target}", highlight=False)
    else:
        pts = " -> ".join(f"{w['id']}({w['x']:.1f},{w['y']:.1f})" for w in ans.waypoints)
        console.print(f"{ans.length_m:.1f} m through {' -> '.join(ans.spaces)}: {pts}",
                      highlight=False)


@ask_app.command("neighbours")
def ask_neighbours(
    ctx: typer.Context,
    space: Annotated[str, typer.Argument(help="Space: label or id.")],
    as_json: JsonOpt = False,
) -> None:
    """The spaces joined to a space by a doorway.

    Example: treadmap ask neighbours Kitchen
    """
    with _client(ctx) as client:
        rows = client.neighbours(space)
    if as_json:
        _emit(rows)
        return
    table = Table("space", "label", "kind", "doorway", "width m")
    for r in rows:
        table.add_row(r["id"], r["label"] or "", r["kind"] or "", r["doorway"],
                      f"{r['widthM']:.2f}" if r["widthM"] is not None else "")
    console.print(table)


@ask_app.command("spaces")
def ask_spaces(ctx: typer.Context, as_json: JsonOpt = False) -> None:
    """List the spaces of the current epoch.

    Example: treadmap ask spaces --json
    """
    with _client(ctx) as client:
        rows = client.spaces()
    if as_json:
        _emit(rows)
        return
    table = Table("space", "label", "kind", "area m²", "centroid", "doorways")
    for r in rows:
        table.add_row(r["id"], r["label"] or "", r["kind"] or "", f"{r['areaM2']:.1f}",
                      f"({r['x']:.1f}, {r['y']:.1f})", str(r["doorways"]))
    console.print(table)


def cypher_cmd(
    ctx: typer.Context,
    query: Annotated[str, typer.Argument(help="A read-only Cypher query.")],
    param: Annotated[list[str] | None, typer.Option(
        "--param", "-p", help="Query parameter NAME=VALUE (VALUE parsed as JSON if it can be).",
    )] = None,
    limit: Annotated[int, typer.Option(help="Maximum rows.")] = 1000,
    as_json: JsonOpt = False,
) -> None:
    """Run a read-only Cypher query on the world model (write clauses are refused).

    Example: treadmap cypher "MATCH (s:Room) RETURN s.id AS id, s.label AS label"
    """
    params: dict[str, Any] = {}
    for p in param or []:
        name, sep, value = p.partition("=")
        if not sep or not name:
            raise InputError(f"--param {p!r}: expected NAME=VALUE")
        try:
            params[name] = json.loads(value)
        except ValueError:
            params[name] = value
    with _client(ctx) as client:
        cols, rows = client.cypher(query, params, limit=limit)
    if as_json:
        _emit(rows)
        return
    table = Table(*cols)
    for r in rows:
        table.add_row(*[json.dumps(r[c], default=str) if not isinstance(r[c], str) else r[c]
                        for c in cols])
    console.print(table)


# --------------------------------------------------------------------------- operators


def _decide(ctx: typer.Context, make: Any, as_json: bool) -> None:
    """Record the decision *make(topology)* and re-apply all decisions to the current epoch."""
    from treadmap import operators

    settings = _settings(ctx)
    topo = operators.current_topology(settings)
    decision = operators.record(settings, make(topo))
    epoch, report = operators.reapply_to_current(settings)
    mine = [r for r in report if r.decision.id == decision.id]
    if as_json:
        _emit({"decision": decision.id, "kind": decision.kind, "epoch": epoch,
               "report": [r.to_json() for r in report]})
        return
    console.print(f"recorded {decision.describe()}; re-published epoch {epoch}",
                  highlight=False)
    for r in mine:
        console.print(f"  {r}", highlight=False)
    others = [r for r in report if r.status == "unmatched" and r.decision.id != decision.id]
    for r in others:
        console.print(f"  [yellow]{r}[/]", highlight=False)


def label_cmd(
    ctx: typer.Context,
    space: Annotated[str, typer.Argument(help="Space: id or current label.")],
    label: Annotated[str, typer.Argument(help="The name to give it.")],
    kind: Annotated[str | None, typer.Option(help="room, corridor or unknown.")] = None,
    as_json: JsonOpt = False,
) -> None:
    """Name a space (an operator decision kept across refreshes, paper §5).

    Example: treadmap label r7 "Kitchen" --kind room
    """
    from treadmap import operators

    _decide(ctx, lambda t: operators.label_decision(t, space, label, kind=kind), as_json)


def merge_cmd(
    ctx: typer.Context,
    spaces: Annotated[list[str], typer.Argument(help="Two or more spaces (ids or labels).")],
    as_json: JsonOpt = False,
) -> None:
    """Merge spaces into one (e.g. a room the topology stage cut in two).

    Example: treadmap merge r3 r4
    """
    from treadmap import operators

    _decide(ctx, lambda t: operators.merge_decision(t, spaces), as_json)


def split_cmd(
    ctx: typer.Context,
    space: Annotated[str, typer.Argument(help="Space: id or label.")],
    line: Annotated[str | None, typer.Option(
        help="Cut line X1,Y1,X2,Y2 (metres); without it, undo the merge that made the space.",
    )] = None,
    as_json: JsonOpt = False,
) -> None:
    """Split a space along a line into two (joined by an opening), or undo a merge.

    Example: treadmap split r5 --line 10,0,10,8 ; treadmap split r3+r4
    """
    from treadmap import operators

    if line is None:
        settings = _settings(ctx)
        undone = operators.undo_merge(settings, operators.current_topology(settings), space)
        epoch, report = operators.reapply_to_current(settings)
        if as_json:
            _emit({"undone": [d.id for d in undone], "epoch": epoch,
                   "report": [r.to_json() for r in report]})
        else:
            for d in undone:
                console.print(f"withdrew {d.describe()}; re-published epoch {epoch}",
                              highlight=False)
        return
    try:
        coords = tuple(float(v) for v in line.split(","))
    except ValueError:
        raise InputError(f"--line {line!r}: expected X1,Y1,X2,Y2") from None
    if len(coords) != 4:
        raise InputError(f"--line {line!r}: expected four numbers X1,Y1,X2,Y2")
    c4 = (coords[0], coords[1], coords[2], coords[3])
    _decide(ctx, lambda t: operators.split_decision(t, space, c4), as_json)


door_app = typer.Typer(
    help="Confirm or reject a doorway candidate (paper §5).\n\nExample: treadmap door reject d12",
    no_args_is_help=True,
)


def _door_command(*, confirm: bool, doc: str) -> Any:
    """The ``treadmap door confirm|reject`` command (*doc* is its help text)."""

    def command(ctx: typer.Context, doorway: DoorwayArg, as_json: JsonOpt = False) -> None:
        from treadmap import operators

        _decide(ctx, lambda t: operators.door_decision(t, doorway, confirm=confirm), as_json)

    command.__doc__ = doc
    return command


door_confirm = door_app.command("confirm")(_door_command(confirm=True, doc="""
    Confirm a doorway (confidence 1.0 from now on).

    Example: treadmap door confirm d3
    """))
door_reject = door_app.command("reject")(_door_command(confirm=False, doc="""
    Reject a doorway: it is removed from the model, so no route goes through it.

    Example: treadmap door reject d3
    """))


def decisions_cmd(
    ctx: typer.Context,
    withdraw: Annotated[int | None, typer.Option(help="Withdraw decision ID.")] = None,
    all_: Annotated[bool, typer.Option("--all", help="Include withdrawn decisions.")] = False,
    as_json: JsonOpt = False,
) -> None:
    """List the operator decisions (or withdraw one with --withdraw ID).

    Example: treadmap decisions ; treadmap decisions --withdraw 3
    """
    from treadmap import operators

    settings = _settings(ctx)
    if withdraw is not None:
        ok = operators.withdraw(settings, withdraw)
        if not ok:
            raise InputError(f"no active decision #{withdraw}")
        try:
            epoch, _ = operators.reapply_to_current(settings)
        except GraphError as exc:
            console.print(f"withdrew decision #{withdraw}; the graph was not updated ({exc}); "
                          "it applies from the next refresh", highlight=False)
        else:
            console.print(f"withdrew decision #{withdraw}; re-published epoch {epoch}",
                          highlight=False)
        return
    ds = operators.load_decisions(settings, include_inactive=all_)
    if as_json:
        _emit([{"id": d.id, "kind": d.kind, "subject": d.subject, "label": d.label,
                "spaceKind": d.space_kind, "epoch": d.epoch, "createdAt": d.created_at,
                "active": d.active, "geometry": d.geometry} for d in ds])
        return
    table = Table("id", "kind", "subject", "label", "epoch", "made", "active")
    for d in ds:
        table.add_row(str(d.id), d.kind, d.subject, d.label or "", d.epoch or "",
                      d.created_at or "", "yes" if d.active else "no")
    console.print(table)


def register(app: typer.Typer) -> None:
    """Register this area's commands on *app*."""
    app.add_typer(neo4j_app, name="neo4j")
    app.add_typer(ask_app, name="ask")
    app.command("cypher")(cypher_cmd)
    app.command("label")(label_cmd)
    app.command("merge")(merge_cmd)
    app.command("split")(split_cmd)
    app.add_typer(door_app, name="door")
    app.command("decisions")(decisions_cmd)
