"""Benchmark of the topology stage (issue 4): a 100 m × 100 m floor at 0.3 m cells in < 2 s.

A synthetic office floor (corridors, rows of 4 m × 5 m rooms with 0.9 m doors, tables in the
meeting rooms) is turned into a Linkage Diagram with a vote on every edge between free cells
(heavier along walking lines, a random share unlinked as the 60 % threshold leaves it), then
``build_topology`` is timed end to end. The refresh combines the week at ``[linkage] phases``
cell phases (:mod:`treadmap.topology.consensus`): ``build_consensus_topology`` is timed on the
floor's diagrams at four phases (the cells sampled a quarter cell further along both axes
each). Map mode is timed on the same floor as a 0.05 m image.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from scipy import ndimage as ndi

from treadmap.config import LinkageSettings
from treadmap.floorplan import FloorPlan
from treadmap.linkage import threshold_cut
from treadmap.model import Grid, LinkageDiagram, Topology
from treadmap.topology import build_consensus_topology, build_topology, segment_plan

SIZE_M = 100.0
CELL = 0.3


def office_floor(res: float) -> np.ndarray:
    """``free[row, col]`` of a 100 m × 100 m office floor at *res* m/px (row 0 at the top)."""
    n = int(round(SIZE_M / res))
    free = np.zeros((n, n), dtype=bool)

    def box(x0: float, y0: float, x1: float, y1: float, val: bool = True) -> None:
        free[int(y0 / res):int(y1 / res), int(x0 / res):int(x1 / res)] = val

    for k in range(9):  # horizontal corridors every 11 m, 2 m wide
        y = 2 + k * 11
        box(1, y, 99, y + 2)
        for r in range(19):  # rooms above and below each corridor
            x = 2 + r * 5
            box(x, y + 2.15, x + 4.85, y + 6.5)
            box(x + 2.0, y + 2.0, x + 2.9, y + 2.15)
            box(x, y - 4.35, x + 4.85, y - 0.15)
            box(x + 2.0, y - 0.15, x + 2.9, y)
            if r % 6 == 3:  # a meeting table
                box(x + 1.5, y + 3.6, x + 3.3, y + 4.6, False)
    box(1, 1, 3, 99)
    box(97, 1, 99, 99)
    return free


def diagram(free_cells: np.ndarray, seed: int = 0, grid: Grid | None = None) -> LinkageDiagram:
    rng = np.random.default_rng(seed)
    ny, nx_ = free_cells.shape
    e = free_cells[:, :-1] & free_cells[:, 1:]
    nn = free_cells[:-1, :] & free_cells[1:, :]
    ej, ei = np.nonzero(e)
    nj, ni = np.nonzero(nn)
    ix = np.concatenate([ei, ni]).astype(np.int32)
    iy = np.concatenate([ej, nj]).astype(np.int32)
    d = np.concatenate([np.zeros(len(ei)), np.ones(len(ni))]).astype(np.uint8)
    # walked space: every edge well voted; plus weak echoes (outlier links) scattered around
    votes = (20 + rng.poisson(30, len(ix))).astype(np.int64)
    persons = np.minimum(votes, rng.integers(2, 20, len(ix))).astype(np.int64)
    k = len(ix) // 2
    ix = np.concatenate([ix, rng.integers(0, nx_ - 1, k).astype(np.int32)])
    iy = np.concatenate([iy, rng.integers(0, ny - 1, k).astype(np.int32)])
    d = np.concatenate([d, rng.integers(0, 2, k).astype(np.uint8)])
    votes = np.concatenate([votes, rng.integers(1, 4, k).astype(np.int64)])
    persons = np.concatenate([persons, np.ones(k, np.int64)])
    key = (iy.astype(np.int64) * nx_ + ix) * 2 + d
    _, first = np.unique(key, return_index=True)
    ix, iy, d, votes, persons = ix[first], iy[first], d[first], votes[first], persons[first]
    cut = threshold_cut(votes, 0.6)
    cj, ci = np.nonzero(free_cells)
    return LinkageDiagram(grid=grid or Grid(CELL), ix=ix, iy=iy, dir=d, votes=votes,
                          persons=persons,
                          linked=votes >= cut, cell_ix=ci.astype(np.int32),
                          cell_iy=cj.astype(np.int32),
                          sightings=rng.poisson(50, len(ci)).astype(np.int64),
                          z_mean=np.full(len(ci), 1.2))


def cells_of(walk: np.ndarray, shift_m: float = 0.0) -> np.ndarray:
    """Cells (i, j), j up, of the 0.05 m floor *walk*, sampled at the cell centres of a grid
    whose origin lies *shift_m* along both axes."""
    n = int(round((SIZE_M - shift_m) / CELL)) - 1
    at = ((np.arange(n) + 0.5) * CELL + shift_m) / 0.05
    rows = walk.shape[0] - 1 - at.astype(int)
    return walk[np.ix_(rows, at.astype(int))]


def timed(run: Callable[[], Topology], *, runs: int) -> tuple[list[float], Topology]:
    """Wall times (s) of *runs* calls of *run*, and the last call's topology."""
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        topo = run()
        times.append(time.perf_counter() - t0)
    return times, topo


def main() -> None:
    fine = office_floor(0.05)
    # people keep ~0.25 m from walls: the cells they visit lie in the eroded floor
    walk = ndi.distance_transform_edt(fine) * 0.05 >= 0.25
    cells = cells_of(walk)
    ld = diagram(cells)
    print(f"floor {SIZE_M:.0f} m × {SIZE_M:.0f} m, {cells.sum()} free cells of {CELL} m, "
          f"{len(ld.ix)} voted edges, {int(ld.linked.sum())} linked")
    build_topology(ld)  # warm-up (imports, caches)
    times, topo = timed(lambda: build_topology(ld), runs=3)
    print(f"movement mode build_topology: best {min(times):.2f} s, median "
          f"{sorted(times)[1]:.2f} s (goal < 2 s) — {len(topo.regions)} regions, "
          f"{len(topo.doorways)} doorways, {len(topo.objects)} objects")
    lk = LinkageSettings()
    lds = [diagram(cells_of(walk, k * CELL / lk.phases), seed=k, grid=lk.phase_grid(k))
           for k in range(lk.phases)]
    times, topo = timed(lambda: build_consensus_topology(lds), runs=2)
    print(f"movement mode at {lk.phases} cell phases (the refresh's default) "
          f"build_consensus_topology: best {min(times):.2f} s — {len(topo.regions)} regions, "
          f"{len(topo.doorways)} doorways, {len(topo.objects)} objects")
    plan = FloorPlan(free=fine, resolution=0.05, name="bench")
    t0 = time.perf_counter()
    topo = segment_plan(plan)
    print(f"map mode segment_plan on the 2000 × 2000 px (0.05 m) image: "
          f"{time.perf_counter() - t0:.2f} s — {len(topo.regions)} regions, "
          f"{len(topo.doorways)} doorways, {len(topo.objects)} objects")


if __name__ == "__main__":
    main()
