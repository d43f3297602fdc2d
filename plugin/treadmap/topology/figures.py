"""Figures 9–12 of the paper as PNGs: skeleton with clearance, pruned/refined graph, regions with
doorway candidates, objects.

:func:`render_topology` takes a :class:`~treadmap.topology.pipeline.TopologyResult` (or a
:class:`~treadmap.model.Topology` plus the ``ld=`` or ``plan=`` it came from, to recompute the
raster products) and writes ``fig09_skeleton.png``, ``fig10_backbone.png``,
``fig11_regions.png`` and ``fig12_objects.png`` into *out_dir*; given the topology the
refresh stores (the consensus of the cell phases, :mod:`treadmap.topology.consensus`), also
``fig11_consensus.png``: its rooms and doorways over the same raster.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from treadmap.errors import TopologyError  # noqa: E402
from treadmap.floorplan import FloorPlan  # noqa: E402
from treadmap.model import LinkageDiagram, Topology  # noqa: E402
from treadmap.topology.critical import line_pixels  # noqa: E402
from treadmap.topology.pipeline import TopologyResult  # noqa: E402

FIGURES = ("fig09_skeleton.png", "fig10_backbone.png", "fig11_regions.png", "fig12_objects.png")
CONSENSUS_FIGURE = "fig11_consensus.png"


def _extent(res: TopologyResult) -> tuple[float, float, float, float]:
    s = res.space
    ny, nx_ = s.shape
    return (s.x0, s.x0 + nx_ * s.res, s.y0, s.y0 + ny * s.res)


def _base(res: TopologyResult, title: str) -> tuple[Any, Any]:
    fig, ax = plt.subplots(figsize=(9, 9 * res.space.shape[0] / max(res.space.shape[1], 1) + 0.8))
    ax.imshow(np.where(res.space.free, 0.93, 0.25), cmap="gray", vmin=0, vmax=1, origin="lower",
              extent=_extent(res), interpolation="nearest")
    ax.set_title(title)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if res.grid is not None and res.grid.angle_deg:
        # the rasters lie on the cells' axes (linkage.angle_deg), not the positioning frame's
        ax.set_xlabel(f"x along the cells (m), at {res.grid.angle_deg:g}° to the positioning "
                      "frame")
        ax.set_ylabel("y along the cells (m)")
    ax.set_aspect("equal")
    return fig, ax


def _xy(res: TopologyResult, pix: Any) -> tuple[Any, Any]:
    arr = np.asarray(pix)
    js, is_ = np.divmod(arr, res.space.shape[1])
    return res.space.to_xy(js, is_)


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return path


def render_topology(
    topology: TopologyResult | Topology, out_dir: Path | str, *, ld: LinkageDiagram | None = None,
    plan: FloorPlan | None = None, prefix: str = "", consensus: Topology | None = None,
) -> list[Path]:
    """Write Figures 9–12 as PNGs into *out_dir*; return the paths written.

    Parameters
    ----------
    topology : TopologyResult or Topology
        A result of :func:`treadmap.topology.analyse_diagram` / ``analyse_plan``; a plain
        :class:`Topology` needs *ld* or *plan* to recompute the raster products.
    out_dir : path
    ld, plan : keyword-only
        Source of a plain :class:`Topology`.
    prefix : str, keyword-only
        Prepended to every file name.
    consensus : Topology, keyword-only
        In the positioning frame, as stored: drawn as :data:`CONSENSUS_FIGURE` (turned onto
        the raster's axes when the cells lie at an angle).
    """
    if isinstance(topology, TopologyResult):
        res = topology
    elif ld is not None:
        from treadmap.topology import analyse_diagram

        res = analyse_diagram(ld)
    elif plan is not None:
        from treadmap.topology import analyse_plan

        res = analyse_plan(plan)
    else:
        raise TopologyError("render_topology needs a TopologyResult, or ld= / plan= to rebuild it")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    # Figure 9: skeleton coloured by clearance
    fig, ax = _base(res, "Fig. 9 — Voronoi skeleton of linked space, clearance (m)")
    sk = np.flatnonzero(res.skeleton.mask.ravel())
    xs, ys = _xy(res, sk)
    sc = ax.scatter(xs, ys, c=res.skeleton.clearance.ravel()[sk], s=1.5, cmap="viridis",
                    marker="s", linewidths=0)
    fig.colorbar(sc, ax=ax, shrink=0.7, label="clearance (m)")
    paths.append(_save(fig, out / f"{prefix}{FIGURES[0]}"))
    # Figure 10: refine, prune, refine
    fig, ax = _base(res, "Fig. 10 — pruned and refined skeleton graph")
    for _, _, d in res.backbone.edges(data=True):
        x, y = _xy(res, d["pixels"])
        ax.plot(x, y, "-", color="tab:blue", lw=1.2)
    for n in res.backbone.nodes:
        x, y = res.space.to_xy(res.backbone.nodes[n]["j"], res.backbone.nodes[n]["i"])
        ax.plot(x, y, "o", color="tab:red", ms=3)
    paths.append(_save(fig, out / f"{prefix}{FIGURES[1]}"))
    # Figure 11: regions with doorway candidates
    fig, ax = _base(res, "Fig. 11 — regions; critical lines (grey), doorways (red)")
    rooms = res.partition.rooms
    n = int(rooms.max()) + 1
    rng = np.random.default_rng(11)
    colours = rng.uniform(0.35, 0.95, size=(n, 3))
    img = np.ones((*rooms.shape, 4))
    img[..., :3] = colours[rooms]
    img[..., 3] = np.where(rooms > 0, 0.85, 0.0)
    ax.imshow(img, origin="lower", extent=_extent(res), interpolation="nearest")
    doors = set(res.partition.doors)
    for k, c in enumerate(res.partition.cuts):
        rr, cc = line_pixels(c.point, res.space.shape)
        x, y = res.space.to_xy(rr, cc)
        ax.plot(x, y, ".", color="red" if k in doors else "0.4", ms=1.5)
    paths.append(_save(fig, out / f"{prefix}{FIGURES[2]}"))
    # Figure 12: objects
    fig, ax = _base(res, "Fig. 12 — objects (tables in orange)")
    for o in res.objects:
        x, y = o.polygon.exterior.coords.xy
        ax.fill(x, y, color="tab:orange" if o.kind == "table" else "tab:purple", alpha=0.6)
        label = o.kind if o.mean_height_m is None else f"{o.kind} z={o.mean_height_m:.2f}"
        ax.text(o.centre[0], o.centre[1], label, fontsize=6, ha="center")
    for _, _, d in res.graph.edges(data=True):
        x, y = _xy(res, d["pixels"])
        ax.plot(x, y, "-", color="tab:blue", lw=0.5)
    paths.append(_save(fig, out / f"{prefix}{FIGURES[3]}"))
    if consensus is not None:
        paths.append(_render_consensus(res, consensus, out / f"{prefix}{CONSENSUS_FIGURE}"))
    return paths


def _render_consensus(res: TopologyResult, topo: Topology, path: Path) -> Path:
    """The consensus regions (filled) and doorways (red) over *res*'s raster."""
    from shapely.affinity import rotate

    def onto_raster(g: Any) -> Any:
        grid = res.grid
        if grid is None or not grid.angle_deg:
            return g
        return rotate(g, -grid.angle_deg, origin=(grid.ox, grid.oy))

    phases = topo.meta.get("phases", 1)
    fig, ax = _base(res, f"Fig. 11 — rooms and doorways the {phases} cell phases agree on "
                         "(as stored)")
    rng = np.random.default_rng(11)
    for region in topo.regions:
        geom = onto_raster(region.polygon)
        colour = rng.uniform(0.35, 0.95, size=3)
        for part in getattr(geom, "geoms", [geom]):
            x, y = part.exterior.coords.xy
            ax.fill(x, y, color=colour, alpha=0.85, lw=0)
            for hole in part.interiors:
                hx, hy = hole.coords.xy
                ax.fill(hx, hy, color="0.93", lw=0)
    for door in topo.doorways:
        x, y = onto_raster(door.line).coords.xy
        ax.plot(x, y, "-", color="red", lw=1.5)
    return _save(fig, path)
