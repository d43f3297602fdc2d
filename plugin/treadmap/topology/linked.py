"""Linked space: the Linkage Diagram as a sub-cell raster (paper §5, Figures 5 and 8).

The raster is the *doubled lattice* of the cell grid, pixel size ``cell / 2``: pixel
``(2j+1, 2i+1)`` is cell ``(i, j)``, pixel ``(2j+1, 2i+2)`` the edge between cells ``(i, j)``
and ``(i+1, j)``, pixel ``(2j+2, 2i+1)`` the edge to ``(i, j+1)``, and even/even pixels the
corners between four cells. In :func:`linked_space` (the paper's construction) a cell is free
when it has a linked edge and an edge pixel is free only when its edge is linked, so a wall
between two visited cells with no link is an obstacle (Figure 5); unlinked space is occupied.

The thresholded links of a working week are not free space: they form a net of one-cell
tracks, and — worse — reflection outliers (a sighting metres off, linked out and back) radiate
links through walls from every busy place, more the more data there is. Before the skeleton,
:func:`free_space_estimate` builds a robust estimate instead:

* **Seen space.** A cell where people were sighted at least ``min_sightings`` times is free.
  Outliers scatter single sightings over tens of square metres, so repeated sightings are
  real; links through walls carry votes, not sightings.
* **Trusted links** — a linked edge carrying at least ``share`` of the strongest traffic within
  ``local_m`` — may bridge dead spots up to ``bridge_cells`` cells from seen space (default 0:
  on simulated weeks every bridge let echoes through walls merge rooms).
* **Walls** (Figure 5). An edge between two cells people walk through (trusted links) that no
  link crosses is a wall; seated people do not link neighbouring seats, so seen-only cells
  never make walls.
* **Closing** at half a cell fills the gaps between sightings inside lanes but never a whole
  cell, which is what a thin wall between two lanes looks like; walls are re-imposed after.

A room people seldom enter is seen only as specks: at walking pace its few visitors are sighted
further apart than a cell, and the links between their sightings — the Linkage Diagram's fill
of those gaps (paper §4) — carry too few votes for the thresholded diagram. Such a lane is
rejoined by :func:`rejoined_lanes`: the trusted links (``share`` of the strongest traffic
within ``local_m``) bridging gaps up to ``bridge_cells`` wide may join specks to each other and
to one piece of walked floor, never two pieces (a wall, or a doorway in a dead spot, lies
between those: :func:`treadmap.topology.movement.gap_doors` decides), nor two places of one
piece further apart along it than ``SHORTCUT_M``: such a chain closes a loop of rooms through
a doorway in a dead spot, where the doorways of the loop are to be found (by the lanes'
cuts, :func:`treadmap.topology.movement.triple_doors`, and the walked floor's), while a lane
of one room — walked through it, or beside a lane of the walked floor — meets the floor at
places a few metres apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage as ndi
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from treadmap.errors import TopologyError
from treadmap.model import DIR_E, LinkageDiagram
from treadmap.topology.space import FOUR, Space, closed_over


@dataclass(slots=True)
class CellLayers:
    """Dense per-cell and per-edge arrays of a Linkage Diagram, indexed ``[j, i]`` (y, x).

    ``i0``, ``j0`` are the cell indices of element ``[0, 0]``. ``e_*`` describe the edge from
    ``(i, j)`` to ``(i+1, j)``, ``n_*`` the edge to ``(i, j+1)``.
    """

    i0: int
    j0: int
    e_linked: npt.NDArray[np.bool_]
    n_linked: npt.NDArray[np.bool_]
    e_votes: npt.NDArray[np.float64]
    n_votes: npt.NDArray[np.float64]
    e_persons: npt.NDArray[np.float64]
    n_persons: npt.NDArray[np.float64]
    sightings: npt.NDArray[np.float64]
    z: npt.NDArray[np.float64]

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)`` cells."""
        return (int(self.sightings.shape[0]), int(self.sightings.shape[1]))


def cell_layers(ld: LinkageDiagram, *, margin: int = 2) -> CellLayers:
    """Scatter the sparse Linkage Diagram into dense arrays with *margin* empty cells around."""
    ix = np.asarray(ld.ix, dtype=np.int64)
    iy = np.asarray(ld.iy, dtype=np.int64)
    cx = np.asarray(ld.cell_ix, dtype=np.int64)
    cy = np.asarray(ld.cell_iy, dtype=np.int64)
    if len(ix) == 0 and len(cx) == 0:
        raise TopologyError("the Linkage Diagram is empty: no votes and no sightings")
    allx = np.concatenate([ix, ix + 1, cx])
    ally = np.concatenate([iy, iy + 1, cy])
    i0 = int(allx.min()) - margin
    j0 = int(ally.min()) - margin
    nx_ = int(allx.max()) - i0 + 1 + margin
    ny = int(ally.max()) - j0 + 1 + margin
    z = np.zeros((ny, nx_))
    layers = CellLayers(
        i0=i0, j0=j0,
        e_linked=np.zeros((ny, nx_), bool), n_linked=np.zeros((ny, nx_), bool),
        e_votes=z.copy(), n_votes=z.copy(), e_persons=z.copy(), n_persons=z.copy(),
        sightings=z.copy(), z=np.full((ny, nx_), np.nan),
    )
    d = np.asarray(ld.dir)
    e = d == DIR_E
    jj, ii = iy - j0, ix - i0
    votes = np.asarray(ld.votes, dtype=np.float64)
    persons = np.asarray(ld.persons, dtype=np.float64)
    linked = np.asarray(ld.linked, dtype=bool)
    layers.e_votes[jj[e], ii[e]] = votes[e]
    layers.n_votes[jj[~e], ii[~e]] = votes[~e]
    layers.e_persons[jj[e], ii[e]] = persons[e]
    layers.n_persons[jj[~e], ii[~e]] = persons[~e]
    layers.e_linked[jj[e], ii[e]] = linked[e]
    layers.n_linked[jj[~e], ii[~e]] = linked[~e]
    if len(cx):
        layers.sightings[cy - j0, cx - i0] = np.asarray(ld.sightings, dtype=np.float64)
        if len(ld.z_mean) == len(cx):
            layers.z[cy - j0, cx - i0] = np.asarray(ld.z_mean, dtype=np.float64)
    return layers


def _incident(e: npt.NDArray[np.bool_], n: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    """Cells touching at least one True edge."""
    out = e | n
    out[:, 1:] |= e[:, :-1]
    out[1:, :] |= n[:-1, :]
    return out


def _lattice(cells: npt.NDArray[np.bool_], e_open: npt.NDArray[np.bool_],
             n_open: npt.NDArray[np.bool_], corner: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    ny, nx_ = cells.shape
    lat = np.zeros((2 * ny + 1, 2 * nx_ + 1), dtype=bool)
    lat[1::2, 1::2] = cells
    lat[1::2, 2::2] = e_open
    lat[2::2, 1::2] = n_open
    lat[2::2, 2::2] = corner
    return lat


def _space_of(layers: CellLayers, ld: LinkageDiagram, free: npt.NDArray[np.bool_]) -> Space:
    c = ld.grid.cell
    res = c / 2.0
    # lattice pixel k has its centre at origin + k * c/2 relative to the first cell's corner
    x0 = ld.grid.ox + layers.i0 * c - res / 2.0
    y0 = ld.grid.oy + layers.j0 * c - res / 2.0
    ny, nx_ = layers.shape
    flow = np.zeros(free.shape)
    flow[1::2, 2::2] = layers.e_votes
    flow[2::2, 1::2] = layers.n_votes
    tot = layers.e_votes + layers.n_votes
    tot[:, 1:] += layers.e_votes[:, :-1]
    tot[1:, :] += layers.n_votes[:-1, :]
    flow[1::2, 1::2] = tot / 2.0
    dwell = np.zeros(free.shape)
    dwell[1::2, 1::2] = layers.sightings
    z = np.full(free.shape, np.nan)
    z[1::2, 1::2] = layers.z
    observed = np.zeros(free.shape, dtype=bool)
    observed[1::2, 1::2] = (layers.sightings > 0) | _incident(layers.e_votes > 0,
                                                              layers.n_votes > 0)
    noise = float(ld.noise_m) if np.isfinite(ld.noise_m) else 0.0
    return Space(free=free, res=res, x0=x0, y0=y0, flow=flow, dwell=dwell, z=z,
                 observed=observed, noise=noise)


def linked_space(ld: LinkageDiagram) -> Space:
    """The paper's linked space (Figure 5): free cells have a linked edge; edges open iff linked.

    A corner between four cells is free when at least three of its four edges are linked.
    """
    layers = cell_layers(ld)
    e, n = layers.e_linked, layers.n_linked
    cells = _incident(e, n)
    corner = np.zeros_like(cells)
    # edges around the corner (i+1/2, j+1/2): e[j, i], e[j+1, i], n[j, i], n[j, i+1]
    cnt = (e[:-1, :-1].astype(int) + e[1:, :-1] + n[:-1, :-1] + n[:-1, 1:])
    corner[:-1, :-1] = cnt >= 3
    return _space_of(layers, ld, _lattice(cells, e, n, corner))


def free_space_estimate(
    ld: LinkageDiagram, *, min_sightings: int = 3, share: float = 0.2, local_m: float = 1.0,
    bridge_cells: int = 0, close_m: float | None = None,
) -> Space:
    """Filled free-space estimate from the Linkage Diagram (see the module docstring).

    Parameters
    ----------
    ld : LinkageDiagram
    min_sightings : int, keyword-only
        Sightings that make a cell *seen*. Reflection outliers scatter single sightings over
        metres, so a cell seen repeatedly is occupied space, not an artefact.
    share, local_m : float, keyword-only
        A linked edge is trusted when its votes reach ``share`` of the strongest linked edge
        within ``local_m`` metres. A link through a wall (an outlier's out-and-back, a corner
        cut while unseen) is weak compared with the traffic it radiates from.
    bridge_cells : int, keyword-only
        How far (cells) from seen space trusted links may add free space.
    close_m : float, keyword-only
        Closing radius; default half a cell.
    """
    layers = cell_layers(ld)
    seen = layers.sightings >= min_sightings
    # a link is trusted when it carries a fair share of the strongest traffic near it: links
    # through walls (outliers' out-and-back lines, corners cut while unseen) are weak echoes of
    # the busy places they radiate from
    rad = max(1, int(round(local_m / ld.grid.cell)))
    yy, xx = np.mgrid[-rad:rad + 1, -rad:rad + 1]
    fp = (xx * xx + yy * yy) <= rad * rad
    ve = np.where(layers.e_linked, layers.e_votes, 0.0)
    vn = np.where(layers.n_linked, layers.n_votes, 0.0)
    local = ndi.maximum_filter(np.maximum(ve, vn), footprint=fp, mode="constant")
    e_tr = layers.e_linked & (ve >= share * local)
    n_tr = layers.n_linked & (vn >= share * local)
    walked = _incident(e_tr, n_tr)
    # links bridge dead spots next to seen space (a dead spot is ~1 m across: one or two cells
    # from either side), they do not make free space on their own far from any sighting
    near_seen = ndi.binary_dilation(seen, iterations=bridge_cells) if bridge_cells > 0 else seen
    cells = seen | (walked & near_seen)
    # keep only pieces holding seen cells (strong links alone far from any sighting are suspect)
    lab, nlab = ndi.label(cells)
    if nlab:
        keep = np.zeros(nlab + 1, dtype=bool)
        keep[np.unique(lab[seen])] = True
        keep[0] = False
        cells = keep[lab]
    # walls: people walk through both cells (trusted links), and nobody crossed the edge between
    # them (Fig. 5); seated people do not link neighbouring seats, so seen-only cells never wall
    any_e = layers.e_votes > 0
    any_n = layers.n_votes > 0
    e_wall = np.zeros_like(e_tr)
    n_wall = np.zeros_like(n_tr)
    e_wall[:, :-1] = walked[:, :-1] & walked[:, 1:] & ~any_e[:, :-1]
    n_wall[:-1, :] = walked[:-1, :] & walked[1:, :] & ~any_n[:-1, :]
    e_open = np.zeros_like(e_tr)
    n_open = np.zeros_like(n_tr)
    e_open[:, :-1] = cells[:, :-1] & cells[:, 1:] & ~e_wall[:, :-1]
    n_open[:-1, :] = cells[:-1, :] & cells[1:, :] & ~n_wall[:-1, :]
    corner = np.zeros_like(cells)
    quad = cells[:-1, :-1] & cells[:-1, 1:] & cells[1:, :-1] & cells[1:, 1:]
    walls_here = e_wall[:-1, :-1] | e_wall[1:, :-1] | n_wall[:-1, :-1] | n_wall[:-1, 1:]
    corner[:-1, :-1] = quad & ~walls_here
    lat = _lattice(cells, e_open, n_open, corner)
    wall_lat = _lattice(np.zeros_like(cells), e_wall, n_wall, np.zeros_like(cells))
    zero = np.zeros_like(cells)
    corners = _lattice(zero, zero, zero, np.ones_like(cells))
    wall_lat |= ndi.binary_dilation(wall_lat, structure=np.ones((3, 3), bool)) & corners
    res = ld.grid.cell / 2.0
    # a thin wall shows as a one-cell gap between the lanes on its two sides: the closing may
    # fill only narrower gaps (half a cell), never a whole cell
    r = max(1, int(np.floor((res if close_m is None else close_m) / res + 1e-9)))
    free = closed_over(lat, r) & ~wall_lat
    space = _space_of(layers, ld, free)
    space.links = _lattice(walked, e_tr, n_tr, np.zeros_like(walked)) & ~wall_lat
    return space


#: Contacts of rejoined specks with one piece of walked floor further apart than this along the
#: piece (metres) are a shortcut through a doorway in a dead spot, not a lane of one room
#: (:func:`rejoined_lanes`). Six rooms' extent: on the 14 dev plans (seeds 1 / 2) 1.5 m cost
#: recall 0.011 / 0.005 and mean best IoU against no limit (lanes beside a walked lane meet it
#: 2–5 m apart), 12 m none; the drift scenario's two rooms and corridor close a loop of about
#: 19 m, and 20 m lost its rooms.
SHORTCUT_M = 12.0


def rejoined_lanes(seen: Space, bridged: Space, *, min_area_m2: float) -> npt.NDArray[np.bool_]:
    """Pixels of *bridged* that rejoin specks of *seen* (see the module docstring).

    Parameters
    ----------
    seen : Space
        Free space without bridges (:func:`free_space_estimate`, ``bridge_cells=0``).
    bridged : Space
        The same diagram's estimate with bridges (``bridge_cells`` > 0), on the same raster.
    min_area_m2 : float, keyword-only
        A 4-connected piece of *seen* this large is walked floor; smaller ones are specks.

    Returns
    -------
    numpy.ndarray of bool
        The pixels free in *bridged* but not in *seen* whose 8-connected group touches a
        speck, where the groups and the specks they join meet walked floor on one piece, at
        places within ``SHORTCUT_M`` of each other along it: an island of specks stays out,
        and so do the groups of a chain of specks between two pieces, or between two places
        far apart on one (a shortcut through a doorway in a dead spot).

    Examples
    --------
    A corridor, a lane broken into two specks a pixel apart beyond it, and a speck between
    two corridors: the bridges of the lane are kept, the one joining the corridors is not.

    >>> import numpy as np
    >>> free = np.zeros((12, 20), dtype=bool)
    >>> free[0:3, :] = True                  # corridor 1
    >>> free[9:12, :] = True                 # corridor 2
    >>> free[4:6, 3] = free[7, 3] = True     # lane specks
    >>> free[6, 15] = True                   # speck between the corridors
    >>> wide = free.copy()
    >>> wide[3, 3] = wide[6, 3] = True       # bridges of the lane
    >>> wide[3:6, 15] = wide[7:9, 15] = True  # bridges from corridor to corridor
    >>> out = rejoined_lanes(Space(free=free, res=0.15), Space(free=wide, res=0.15),
    ...                      min_area_m2=0.5)
    >>> np.argwhere(out).tolist()
    [[3, 3], [6, 3]]

    Joined at their far end (metre pixels), the corridors are one piece, but 15 m apart along
    it at the speck: a chain across there is a shortcut, and stays out.

    >>> free[:, 19] = wide[:, 19] = True
    >>> out = rejoined_lanes(Space(free=free, res=1.0), Space(free=wide, res=1.0),
    ...                      min_area_m2=3.0)
    >>> np.argwhere(out).tolist()
    [[3, 3], [6, 3]]
    """
    if seen.free.shape != bridged.free.shape:
        raise TopologyError(
            f"rejoined_lanes: rasters differ ({seen.free.shape} vs {bridged.free.shape})")
    added = bridged.free & ~seen.free
    if not added.any():
        return added
    pieces, _ = ndi.label(seen.free, structure=FOUR)
    walked = np.bincount(pieces.ravel()) * seen.res ** 2 >= min_area_m2
    walked[0] = False
    eight = np.ones((3, 3), dtype=bool)
    groups, n = ndi.label(added, structure=eight)
    # (group, piece, piece pixel) for every piece pixel 4-adjacent to a group's pixel
    ny, nx_ = groups.shape
    padded = np.pad(groups, 1)
    grp, pcs, px = [], [], []
    for dj, di in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        beside = padded[1 + dj:1 + dj + ny, 1 + di:1 + di + nx_]
        at = np.flatnonzero((beside > 0) & (pieces > 0))
        grp.append(beside.ravel()[at])
        pcs.append(pieces.ravel()[at])
        px.append(at)
    g_of, p_of, px_of = (np.concatenate(a).astype(np.int64) for a in (grp, pcs, px))
    # groups and the specks they join as one graph (walked floor left out): a group is kept
    # when its part of that graph meets walked floor on one piece only (no piece: an island of
    # specks; two: a chain of specks across a wall) and there at one place — contacts further
    # apart along the piece's floor than SHORTCUT_M are a shortcut through a doorway in a dead
    # spot, not a lane hanging off its end
    n_pieces = len(walked)
    on_walked = walked[p_of]
    graph = coo_matrix((np.ones(int((~on_walked).sum())),
                        (g_of[~on_walked] + n_pieces, p_of[~on_walked])),
                       shape=(n_pieces + n + 1, n_pieces + n + 1))
    _, comp = connected_components(graph, directed=False)
    c_of = comp[g_of[on_walked] + n_pieces]
    met = np.unique(np.stack([c_of, p_of[on_walked]]), axis=1)
    walked_in = np.bincount(met[0], minlength=int(comp.max()) + 1)
    touches_speck = np.zeros(n + 1, dtype=bool)
    touches_speck[g_of[~on_walked]] = True
    ok = walked_in == 1
    grow = max(1, int(round(SHORTCUT_M / 2.0 / seen.res)))
    for c in np.flatnonzero(ok).tolist():
        at = px_of[on_walked][c_of == c]
        js, is_ = np.unravel_index(at, groups.shape)
        if len(at) < 2 or max(np.ptp(js), np.ptp(is_)) <= 2:
            continue  # one contact: a lane off the piece's end
        box = (slice(max(int(js.min()) - grow, 0), int(js.max()) + grow + 1),
               slice(max(int(is_.min()) - grow, 0), int(is_.max()) + grow + 1))
        floor = pieces[box] == int(met[1][met[0] == c][0])
        seeds = np.zeros(floor.shape, dtype=bool)
        seeds[js - box[0].start, is_ - box[1].start] = True
        # every contact spread SHORTCUT_M / 2 along the floor: one place if they all meet
        near = ndi.binary_dilation(seeds, structure=FOUR, iterations=grow, mask=floor)
        lab, _ = ndi.label(near, structure=eight)
        if len(np.unique(lab[seeds])) > 1:
            ok[c] = False
    keep = touches_speck & ok[comp[n_pieces:]]
    keep[0] = False
    return np.asarray(keep[groups], dtype=bool)
