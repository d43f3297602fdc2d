"""Figures of the Linkage Diagram stage as PNGs (paper Figures 4, 6 and 8).

* Figure 4 — the plain occupancy grid, linear and logarithmic shading (black = maximum,
  white = zero, as in the paper).
* Figure 6 — the maximum link vote against the Linkage Length, with the settle point of
  :func:`treadmap.linkage.settle_ll` marked.
* Figure 8 — the thresholded Linkage Diagram: every linked edge drawn as a line between the
  centres of the two cells it joins, over the (log) occupancy.

Figures 9–12 belong to the topology stage; :func:`render` hands a topology to
``treadmap.topology.figures.render_topology`` when that module is present.

All output is deterministic: fixed sizes and DPI, no timestamps in the PNG metadata.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402

from treadmap.model import DIR_E, LinkageDiagram  # noqa: E402

__all__ = [
    "occupancy_raster",
    "render",
    "render_diagram",
    "render_occupancy",
    "render_sweep",
]

_PNG_META = {"Software": None}
_DPI = 120


Extent = tuple[float, float, float, float]


def occupancy_raster(ld: LinkageDiagram, *, pad: int = 2) -> tuple[npt.NDArray[np.int64], Extent]:
    """Dense sightings-per-cell raster of *ld* (rows = y, bottom row first) and its metric extent.

    The raster spans every occupied cell and every cell touched by a voted edge, plus *pad*
    cells on each side. Returns ``(raster, (x0, x1, y0, y1))`` for ``imshow(origin="lower")``.
    """
    xs = [ld.cell_ix, ld.ix, ld.ix + (ld.dir == DIR_E)]
    ys = [ld.cell_iy, ld.iy, ld.iy + (ld.dir != DIR_E)]
    allx = np.concatenate([np.asarray(a, np.int64) for a in xs])
    ally = np.concatenate([np.asarray(a, np.int64) for a in ys])
    if allx.size == 0:
        allx = ally = np.zeros(1, np.int64)
    x0, x1 = int(allx.min()) - pad, int(allx.max()) + pad
    y0, y1 = int(ally.min()) - pad, int(ally.max()) + pad
    raster = np.zeros((y1 - y0 + 1, x1 - x0 + 1), np.int64)
    if ld.cell_ix.size:
        np.add.at(raster, (ld.cell_iy.astype(np.int64) - y0, ld.cell_ix.astype(np.int64) - x0),
                  ld.sightings)
    g = ld.grid
    extent = (g.ox + x0 * g.cell, g.ox + (x1 + 1) * g.cell, g.oy + y0 * g.cell,
              g.oy + (y1 + 1) * g.cell)
    return raster, extent


def _figure(raster: npt.NDArray[Any]) -> tuple[Any, Any]:
    h, w = raster.shape
    aspect = h / max(w, 1)
    width = 8.0
    fig, ax = plt.subplots(figsize=(width, max(2.5, min(12.0, width * aspect + 1.0))), dpi=_DPI)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    return fig, ax


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=_DPI, metadata=_PNG_META, bbox_inches="tight")
    plt.close(fig)
    return path


def render_occupancy(ld: LinkageDiagram, out_dir: Path | str) -> list[Path]:
    """Write Figure 4 (a) linear and (b) logarithmic occupancy grids; return the two paths."""
    out = Path(out_dir)
    raster, extent = occupancy_raster(ld)
    paths = []
    for name, norm, title in (
        ("fig4a_occupancy_linear.png", None, "Occupancy grid, linear scale (paper Fig. 4a)"),
        ("fig4b_occupancy_log.png", "log", "Occupancy grid, logarithmic scale (paper Fig. 4b)"),
    ):
        fig, ax = _figure(raster)
        data = np.ma.masked_equal(raster, 0) if norm else raster
        kw: dict[str, Any] = {"cmap": "gray_r", "origin": "lower", "extent": extent,
                              "interpolation": "nearest"}
        if norm and raster.max() > 0:
            kw["norm"] = LogNorm(vmin=1, vmax=max(int(raster.max()), 2))
        im = ax.imshow(data, **kw)
        fig.colorbar(im, ax=ax, label="sightings per cell", shrink=0.8)
        ax.set_title(f"{title}\n{int(ld.sightings.sum()):,} sightings, cell {ld.grid.cell:g} m"
                     f"{_frame_note(ld)}")
        paths.append(_save(fig, out / name))
    return paths


def render_sweep(curve: Sequence[tuple[float, int]], out_dir: Path | str, *,
                 settle: float | None = None, lt: float | None = None,
                 cell: float | None = None) -> Path:
    """Write Figure 6: maximum link vote against Linkage Length, settle point marked."""
    pts = sorted(curve)
    fig, ax = plt.subplots(figsize=(7.0, 4.5), dpi=_DPI)
    ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color="black", lw=1.5, ms=4)
    if settle is not None:
        ax.axvline(settle, color="tab:red", ls="--", lw=1)
        ax.annotate(f"settles at LL = {settle:g} m", (settle, ax.get_ylim()[1]),
                    xytext=(6, -14), textcoords="offset points", color="tab:red")
    ax.set_xlabel("Linkage Length LL (m)")
    ax.set_ylabel("maximum link vote")
    sub = ", ".join(s for s in (f"cell {cell:g} m" if cell else "",
                                f"LT = {lt:g} s" if lt else "") if s)
    ax.set_title("Maximum link vote vs Linkage Length (paper Fig. 6)" + (f"\n{sub}" if sub else ""))
    ax.grid(True, alpha=0.3)
    return _save(fig, Path(out_dir) / "fig6_max_vote_vs_ll.png")


def _link_segments(ld: LinkageDiagram) -> npt.NDArray[np.float64]:
    sel = ld.linked
    ix = ld.ix[sel].astype(np.float64)
    iy = ld.iy[sel].astype(np.float64)
    east = ld.dir[sel] == DIR_E
    g = ld.grid
    x0 = g.ox + (ix + 0.5) * g.cell
    y0 = g.oy + (iy + 0.5) * g.cell
    x1 = x0 + np.where(east, g.cell, 0.0)
    y1 = y0 + np.where(east, 0.0, g.cell)
    return np.stack([np.stack([x0, y0], axis=1), np.stack([x1, y1], axis=1)], axis=1)


def render_diagram(ld: LinkageDiagram, out_dir: Path | str) -> Path:
    """Write Figure 8: linked edges between cell centres over the log occupancy."""
    raster, extent = occupancy_raster(ld)
    fig, ax = _figure(raster)
    if raster.max() > 0:
        ax.imshow(np.ma.masked_equal(raster, 0), cmap="Greys", origin="lower", extent=extent,
                  interpolation="nearest", norm=LogNorm(vmin=1, vmax=max(int(raster.max()), 2)),
                  alpha=0.35)
    segs = _link_segments(ld)
    ax.add_collection(LineCollection(list(segs), colors="tab:blue", linewidths=0.8))
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    n_voted = int((ld.votes > 0).sum())
    ax.set_title("Thresholded Linkage Diagram (paper Fig. 8)\n"
                 f"{int(ld.linked.sum()):,} of {n_voted:,} voted edges linked, "
                 f"cell {ld.grid.cell:g} m{_frame_note(ld)}")
    return _save(fig, Path(out_dir) / "fig8_linkage_diagram.png")


def _frame_note(ld: LinkageDiagram) -> str:
    """A caption's note when the cells (and so the figure's axes) are turned against the
    positioning frame (``linkage.angle_deg``)."""
    a = ld.grid.angle_deg
    return f", axes of the cells, at {a:g}° to the positioning frame" if a else ""


def render(ld: LinkageDiagram, out_dir: Path | str, *,
           curve: Sequence[tuple[float, int]] | None = None, settle: float | None = None,
           lt: float | None = None, topology: Any = None,
           consensus: Any = None) -> list[Path]:
    """Write every figure of this stage into *out_dir*; return the paths written.

    Parameters
    ----------
    ld : LinkageDiagram
        The (thresholded) diagram with its occupancy.
    out_dir : path
    curve : sequence of (LL, max vote), optional
        The Figure 6 sweep; skipped when absent.
    settle, lt : float, optional
        Marked/annotated on Figure 6.
    topology : optional
        **Topology hook**: when given and ``treadmap.topology.figures`` exists, its
        ``render_topology(topology, out_dir, ld=ld)`` writes Figures 9–12 into the same folder.
    consensus : Topology, optional
        The rooms and doorways the cell phases agree on (what ``refresh`` stores), drawn over
        Figure 11's raster as one more figure.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = render_occupancy(ld, out)
    if curve:
        paths.append(render_sweep(curve, out, settle=settle, lt=lt, cell=ld.grid.cell))
    paths.append(render_diagram(ld, out))
    if topology is not None:
        try:
            figures = importlib.import_module("treadmap.topology.figures")
        except ImportError:
            figures = None
        if figures is not None and hasattr(figures, "render_topology"):
            paths.extend(Path(p) for p in figures.render_topology(topology, out, ld=ld,
                                                                   consensus=consensus))
    return paths
