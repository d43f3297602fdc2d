"""The topology stage (paper §5): from linked cells to rooms, doorways, routes and objects.

Public API
----------
build_topology(ld, *, settings=None) -> Topology
    Movement mode: Linkage Diagram → filled linked space → skeleton → doorways where the
    lanes hang off the rest (bridges, pairs, dead-spot gaps) → regions, split further where
    the lanes closed into walked floor narrow as a map does (:mod:`.walked`) → rooms.
analyse_diagram(ld, *, settings=None) -> TopologyResult
    The same, returning every intermediate product (raster, skeleton, graphs, critical points,
    partition) for figures and routes; ``result.topology`` is what :func:`build_topology` returns.
build_consensus_topology(lds, *, settings=None) -> Topology
    Movement mode on one week's diagrams at several cell phases, combined into what most of them
    agree on (:mod:`.consensus`).
segment_plan(plan, *, settings=None) -> Topology / analyse_plan(plan, ...) -> TopologyResult
    Map mode: the same stages on an occupancy-map image.
shortest_cell_route(ld, start_xy, goal_xy) -> Route
    Dijkstra over linked edges (§5).
backbone_route(result, start_xy, goal_xy) -> Route
    Point → skeleton → along it → destination, clear of obstacles (§5).

:attr:`Topology.meta` holds only JSON-safe summary values (mode, resolution, counts); the raster
products live on :class:`TopologyResult`. ``treadmap.topology.figures.render_topology`` accepts a
:class:`TopologyResult` (or recomputes it from ``ld=`` / ``plan=``).
"""

from __future__ import annotations

from collections.abc import Sequence

from shapely.affinity import translate

from treadmap.config import TopologySettings
from treadmap.errors import TopologyError
from treadmap.model import LinkageDiagram, Topology
from treadmap.topology.consensus import consensus_topology
from treadmap.topology.linked import free_space_estimate, linked_space
from treadmap.topology.mapmode import analyse_plan, plan_space, segment_plan
from treadmap.topology.movement import movement_space
from treadmap.topology.pipeline import TopologyResult, analyse, in_positioning_frame, moved
from treadmap.topology.routes import Route, backbone_route, shortest_cell_route
from treadmap.topology.space import Space

__all__ = [
    "Route",
    "Space",
    "TopologyResult",
    "analyse",
    "analyse_diagram",
    "analyse_plan",
    "backbone_route",
    "build_consensus_topology",
    "build_topology",
    "consensus_topology",
    "free_space_estimate",
    "linked_space",
    "movement_space",
    "plan_space",
    "segment_plan",
    "shortest_cell_route",
]


def analyse_diagram(ld: LinkageDiagram, *,
                    settings: TopologySettings | None = None) -> TopologyResult:
    """Every product of the topology stage in movement mode (see :class:`TopologyResult`).

    The rasters lie in the frame of the diagram's grid (cells along their axes); the
    topology is turned back into the positioning frame (:func:`in_positioning_frame`)."""
    space = movement_space(ld)
    res = analyse(space, settings=settings, mode="movement")
    res.grid = ld.grid
    res.topology = in_positioning_frame(res.topology, ld.grid)
    return res


def build_topology(ld: LinkageDiagram, *, settings: TopologySettings | None = None) -> Topology:
    """Rooms, doorways, objects and backbone from a thresholded Linkage Diagram (paper §5)."""
    return analyse_diagram(ld, settings=settings).topology


def _shifted(topo: Topology, dx: float, dy: float) -> Topology:
    """*topo* with every geometry moved by ``(dx, dy)`` metres."""
    return moved(topo, lambda g: translate(g, dx, dy), lambda x, y: (x + dx, y + dy))


def build_consensus_topology(lds: Sequence[LinkageDiagram], *,
                             settings: TopologySettings | None = None) -> Topology:
    """Rooms, doorways, objects and backbone from one week's diagrams at several cell phases
    (the same cells' size and angle, their origins a fraction of a cell apart): each analysed
    as :func:`build_topology` does, then combined by :func:`consensus_topology` in the first
    diagram's grid frame, which also gives the objects and the backbone."""
    if not lds:
        raise TopologyError("consensus of cell phases: no Linkage Diagram given")
    base = lds[0].grid
    if any((ld.grid.cell, ld.grid.angle_deg) != (base.cell, base.angle_deg) for ld in lds):
        raise TopologyError("consensus of cell phases: the diagrams' cells differ in size "
                            "or angle (only their origins may differ)")
    if len(lds) == 1:
        return build_topology(lds[0], settings=settings)
    phases = []
    for ld in lds:
        topo = analyse(movement_space(ld), settings=settings, mode="movement").topology
        # a grid turns about its own origin, so two phases' grid frames differ by a shift:
        # where this phase's origin lies in the base's grid frame, less that origin
        u, v = base.to_grid(ld.grid.ox, ld.grid.oy)
        dx, dy = float(u) - ld.grid.ox, float(v) - ld.grid.oy
        phases.append(_shifted(topo, dx, dy) if dx or dy else topo)
    res = settings.resolution if settings is not None else 0.05
    return in_positioning_frame(consensus_topology(phases, resolution=res), base)
