"""The linkage kernel equals a slow obvious reference of the paper's rule (§4, Fig. 7)."""

from __future__ import annotations

import math
from collections import defaultdict
from fractions import Fraction
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from treadmap import linkage
from treadmap.errors import ConfigError, InputError
from treadmap.model import Grid

# ------------------------------------------------------------------------------------------
# The reference: the rule exactly as written in issue 2, traversal in rational arithmetic.
# ------------------------------------------------------------------------------------------

Row = tuple[str, int, float, float]  # person, t (µs), x, y


def ref_prepare(rows: list[Row]) -> list[Row]:
    """Sort by (person, t); of duplicates of (person, t) keep the first in input order."""
    seen: set[tuple[str, int]] = set()
    out = []
    for r in rows:
        if (r[0], r[1]) not in seen:
            seen.add((r[0], r[1]))
            out.append(r)
    return sorted(out, key=lambda r: (r[0].encode(), r[1]))


def ref_links(rows: list[Row], lt_us: int, ll: float) -> list[tuple[Row, Row]]:
    """The greedy anchor rule, literally."""
    links = []
    by_person: dict[str, list[Row]] = defaultdict(list)
    for r in rows:
        by_person[r[0]].append(r)
    for person in sorted(by_person, key=str.encode):
        seq = by_person[person]
        anchor = prev = seq[0]
        for s in seq[1:]:
            if s[1] - anchor[1] >= lt_us:
                anchor = prev
                if s[1] - anchor[1] >= lt_us:
                    anchor = prev = s
                    continue
            dx, dy = s[2] - anchor[2], s[3] - anchor[3]
            if math.sqrt(dx * dx + dy * dy) > ll:
                links.append((anchor, s))
                anchor = s
            prev = s
    return links


Edge = tuple[int, int, int]


def ref_edges(a: tuple[float, float], b: tuple[float, float], grid: Grid) -> list[Edge]:
    """Cell edges crossed by segment a→b: every grid-line crossing, sorted by exact parameter."""
    ua, va = (a[0] - grid.ox) / grid.cell, (a[1] - grid.oy) / grid.cell
    ub, vb = (b[0] - grid.ox) / grid.cell, (b[1] - grid.oy) / grid.cell
    ixa, iya, ixb, iyb = math.floor(ua), math.floor(va), math.floor(ub), math.floor(vb)
    assert (ixa, iya) == grid.cell_of(*a) and (ixb, iyb) == grid.cell_of(*b)
    fa, fva, fb, fvb = Fraction(ua), Fraction(va), Fraction(ub), Fraction(vb)
    events: list[tuple[Fraction, int, int]] = []  # (parameter, axis 0=x first, step)
    if ixb > ixa:
        events += [((k - fa) / (fb - fa), 0, +1) for k in range(ixa + 1, ixb + 1)]
    elif ixb < ixa:
        events += [((k - fa) / (fb - fa), 0, -1) for k in range(ixa, ixb, -1)]
    if iyb > iya:
        events += [((k - fva) / (fvb - fva), 1, +1) for k in range(iya + 1, iyb + 1)]
    elif iyb < iya:
        events += [((k - fva) / (fvb - fva), 1, -1) for k in range(iya, iyb, -1)]
    events.sort()
    ix, iy = ixa, iya
    out = []
    for _, axis, step in events:
        if axis == 0:
            out.append((min(ix, ix + step), iy, 0))
            ix += step
        else:
            out.append((ix, min(iy, iy + step), 1))
            iy += step
    assert (ix, iy) == (ixb, iyb)
    return out


def ref_votes(rows: list[Row], grid: Grid, lt_us: int, ll: float) -> dict[Edge, tuple[int, int]]:
    """Votes and distinct persons per edge."""
    votes: dict[Edge, int] = defaultdict(int)
    persons: dict[Edge, set[str]] = defaultdict(set)
    for a, b in ref_links(rows, lt_us, ll):
        for e in ref_edges((a[2], a[3]), (b[2], b[3]), grid):
            votes[e] += 1
            persons[e].add(a[0])
    return {e: (v, len(persons[e])) for e, v in votes.items()}


def ref_pmask(rows: list[Row], grid: Grid, lt_us: int, ll: float) -> dict[Edge, int]:
    """OR of ``1 << person_bit`` per edge, as a signed int64."""
    masks: dict[Edge, int] = defaultdict(int)
    for a, b in ref_links(rows, lt_us, ll):
        for e in ref_edges((a[2], a[3]), (b[2], b[3]), grid):
            masks[e] |= 1 << linkage.person_bit(a[0])
    return {e: (m - (1 << 64) if m >= 1 << 63 else m) for e, m in masks.items()}


def ref_cells(rows: list[Row], grid: Grid) -> dict[tuple[int, int], int]:
    cells: dict[tuple[int, int], int] = defaultdict(int)
    for r in rows:
        cells[grid.cell_of(r[2], r[3])] += 1
    return dict(cells)


# ------------------------------------------------------------------------------------------
# Helpers
# ------------------------------------------------------------------------------------------


def table_of(rows: list[Row], z: list[float | None] | None = None) -> pa.Table:
    return pa.table({
        "person": [r[0] for r in rows],
        "t": pa.array([r[1] for r in rows], pa.timestamp("us", tz="UTC")),
        "x": [r[2] for r in rows],
        "y": [r[3] for r in rows],
        "z": pa.array(z if z is not None else [None] * len(rows), pa.float64()),
    })


def kernel_votes(rows: list[Row], grid: Grid, lt: float, ll: float, batch: int | None = None):
    prepared = linkage.prepare_sightings(table_of(rows))
    acc = linkage.VoteAccumulator(grid=grid, lt=lt, ll=ll)
    for b in prepared.to_batches(max_chunksize=batch or linkage.BATCH_ROWS):
        acc.feed(b)
    edges, cells = acc.tables()
    return edges, cells, acc


def as_dict(edges: pa.Table) -> dict[tuple[int, int, int], tuple[int, int]]:
    d = edges.to_pydict()
    return {(a, b, c): (v, p) for a, b, c, v, p in
            zip(d["ix"], d["iy"], d["dir"], d["votes"], d["persons"], strict=True)}


# ------------------------------------------------------------------------------------------
# Strategies: persons, gaps, equal times, boundary/corner points, negative coordinates, origins
# ------------------------------------------------------------------------------------------

GRIDS = st.sampled_from([
    Grid(0.3, 0.0, 0.0), Grid(0.25, 0.0, 0.0), Grid(0.5, -1.0, 2.0), Grid(0.3, 0.45, -1.3),
    Grid(0.7, -0.35, 0.1), Grid(1.0, 0.0, 0.0),
])


@st.composite
def scenarios(draw: st.DrawFn) -> tuple[Grid, float, float, list[Row]]:
    grid = draw(GRIDS)
    lt = draw(st.sampled_from([0.5, 2.5, 5.0]))
    ll = draw(st.sampled_from([0.0, 0.25, 0.3, 0.4, 1.0]))
    # coordinates: on the lattice (exact boundaries and corners), half lattice, or anywhere
    lattice = st.integers(-8, 8).map(lambda k: k * grid.cell)
    half = st.integers(-16, 16).map(lambda k: k * grid.cell / 2)
    free = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
    coord = st.one_of(lattice, half, free)
    n = draw(st.integers(0, 40))
    rows = []
    for _ in range(n):
        person = draw(st.sampled_from(["p0", "p1", "p2", "ä"]))
        t = draw(st.integers(0, 30)) * 500_000 + draw(st.sampled_from([0, 0, 1, 250_000]))
        x = draw(coord) + grid.ox * draw(st.sampled_from([0, 1]))
        y = draw(coord) + grid.oy * draw(st.sampled_from([0, 1]))
        rows.append((person, t, x, y))
    return grid, lt, ll, rows


# ------------------------------------------------------------------------------------------
# Property tests
# ------------------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios(), st.sampled_from([None, 1, 3, 7]))
def test_kernel_equals_reference(case: tuple[Grid, float, float, list[Row]],
                                 batch: int | None) -> None:
    grid, lt, ll, rows = case
    lt_us = round(lt * 1e6)
    prepared = ref_prepare(rows)
    edges, cells, acc = kernel_votes(rows, grid, lt, ll, batch)
    assert as_dict(edges) == ref_votes(prepared, grid, lt_us, ll)
    d = edges.to_pydict()
    masks = {(a, b, c): m
             for a, b, c, m in zip(d["ix"], d["iy"], d["dir"], d["pmask"], strict=True)}
    assert masks == ref_pmask(prepared, grid, lt_us, ll)
    c = cells.to_pydict()
    assert dict(zip(zip(c["ix"], c["iy"], strict=True), c["sightings"], strict=True)) == ref_cells(
        prepared, grid)
    assert acc.stats.links == len(ref_links(prepared, lt_us, ll))
    # rows sorted by (ix, iy, dir)
    keys = list(zip(d["ix"], d["iy"], d["dir"], strict=True))
    assert keys == sorted(keys)


@settings(max_examples=100, deadline=None)
@given(scenarios())
def test_links_equal_reference(case: tuple[Grid, float, float, list[Row]]) -> None:
    grid, lt, ll, rows = case
    links, prepared = linkage.links_of_table(table_of(rows), grid=grid, lt=lt, ll=ll)
    persons = sorted({r[0] for r in rows}, key=str.encode)
    got = [(persons[p], a, b) for p, a, b in links.tolist()]
    want = [(a[0], a[1], b[1]) for a, b in ref_links(ref_prepare(rows), round(lt * 1e6), ll)]
    assert got == want


def _frac_sign(kx: float, ky: float, ua: float, va: float, ub: float, vb: float) -> int:
    f = Fraction
    d = (f(kx) - f(ua)) * (f(vb) - f(va)) - (f(ky) - f(va)) * (f(ub) - f(ua))
    return (d > 0) - (d < 0)


@settings(max_examples=500, deadline=None)
@given(st.integers(-50, 50), st.integers(-50, 50),
       st.floats(-60, 60), st.floats(-60, 60), st.floats(-1e-9, 1e-9),
       st.floats(0.01, 3), st.floats(0.01, 3), st.integers(0, 4))
def test_orientation_is_exact(kx: int, ky: int, ua: float, va: float, eps: float,
                              sx: float, sy: float, ulps: int) -> None:
    # a segment through (nearly) the corner (kx, ky): the near-degenerate cases need the fallback
    ub = kx + sx
    vb = ky + sy
    ua2 = kx - sx * 1.7
    va2 = ky - sy * 1.7 + eps
    for _ in range(ulps):
        va2 = math.nextafter(va2, math.inf)
    for a, b in ((ua, va), (ua2, va2)):
        got = linkage._orient_sign(float(kx), float(ky), a, b, ub, vb)
        assert got == _frac_sign(float(kx), float(ky), a, b, ub, vb)


# ------------------------------------------------------------------------------------------
# Figure 7 of the paper
# ------------------------------------------------------------------------------------------

# P1..P4 of Figure 7 with LL = 0.4 m, LT = 5 s, c = 0.3 m.
P1 = (0.15, 0.15)
P2 = (0.75, 0.15)  # 0.6 m from P1 > LL: linked
P3 = (0.90, 0.30)  # 0.21 m from P2 < LL: no link
P4 = (1.45, 0.15)  # 0.70 m from P2, 0.57 m from P3


def _fig7(t4: float) -> list[Row]:
    return [("u", 0, *P1), ("u", 1_000_000, *P2), ("u", 2_000_000, *P3),
            ("u", round(t4 * 1e6), *P4)]


def test_figure7_within_lt_links_p2_p4() -> None:
    links, _ = linkage.links_of_table(table_of(_fig7(3.0)), grid=Grid(0.3), lt=5.0, ll=0.4)
    assert links[:, 1:].tolist() == [[0, 1_000_000], [1_000_000, 3_000_000]]  # P1–P2, P2–P4
    edges, _, _ = kernel_votes(_fig7(3.0), Grid(0.3), 5.0, 0.4)
    # P1 (0,0) → P2 (2,0) → P4 (4,0): one continuous row of E edges, each crossed once
    assert as_dict(edges) == {(0, 0, 0): (1, 1), (1, 0, 0): (1, 1), (2, 0, 0): (1, 1),
                              (3, 0, 0): (1, 1)}


def test_figure7_beyond_lt_links_p3_p4_only() -> None:
    # P4 5.5 s after P2 (beyond LT) but 4.5 s after P3: re-anchor on P3, "only a disjoint link"
    links, _ = linkage.links_of_table(table_of(_fig7(6.5)), grid=Grid(0.3), lt=5.0, ll=0.4)
    assert links[:, 1:].tolist() == [[0, 1_000_000], [2_000_000, 6_500_000]]  # P1–P2, P3–P4
    edges, _, _ = kernel_votes(_fig7(6.5), Grid(0.3), 5.0, 0.4)
    # P3 is in cell (3, 1): y = 0.30 lies on a boundary, which belongs to the upper cell. P3→P4
    # leaves (3, 1) downwards at once (N edge of (3, 0)), then crosses x = 1.2 (E edge of (3, 0)).
    assert as_dict(edges) == {(0, 0, 0): (1, 1), (1, 0, 0): (1, 1), (3, 0, 1): (1, 1),
                              (3, 0, 0): (1, 1)}
    assert as_dict(edges) == ref_votes(_fig7(6.5), Grid(0.3), 5_000_000, 0.4)


def test_figure7_real_gap_starts_afresh() -> None:
    # P4 more than LT after P3 too: a real gap, no link to P4 at all
    links, _ = linkage.links_of_table(table_of(_fig7(7.0)), grid=Grid(0.3), lt=5.0, ll=0.4)
    assert links[:, 1:].tolist() == [[0, 1_000_000]]


def test_corner_takes_x_step_first() -> None:
    # diagonal through the corner (0.5, 0.5) of 0.5 m cells: E edge of (0,0) then N edge of (1,0)
    rows = [("a", 0, 0.25, 0.25), ("a", 1_000_000, 0.75, 0.75)]
    edges, _, _ = kernel_votes(rows, Grid(0.5), 5.0, 0.1)
    assert as_dict(edges) == {(0, 0, 0): (1, 1), (1, 0, 1): (1, 1)}
    # and going down-left through the same corner: x first again, E edge of (0,1), N of (0,0)
    rows = [("a", 0, 0.75, 0.75), ("a", 1_000_000, 0.25, 0.25)]
    edges, _, _ = kernel_votes(rows, Grid(0.5), 5.0, 0.1)
    assert as_dict(edges) == {(0, 1, 0): (1, 1), (0, 0, 1): (1, 1)}


# ------------------------------------------------------------------------------------------
# Persons, batches, order, parameters
# ------------------------------------------------------------------------------------------


def test_persons_count_distinct_and_pmask_bits() -> None:
    rows = [(p, t * 1_000_000, 0.1 + 0.5 * t, 0.1) for p in ("a", "b", "c") for t in range(3)]
    rows += [("a", 10_000_000 + t * 1_000_000, 0.1 + 0.5 * t, 0.1) for t in range(3)]  # a again
    edges, _, _ = kernel_votes(rows, Grid(0.3), 5.0, 0.4)
    d = as_dict(edges)
    assert d[(0, 0, 0)] == (4, 3)
    bits = {linkage.person_bit(p) for p in "abc"}
    mask = edges.filter(pa.compute.equal(edges["ix"], 0))["pmask"][0].as_py() & ((1 << 64) - 1)
    assert {b for b in range(64) if mask >> b & 1} == bits


def test_duplicates_keep_first_in_file_order() -> None:
    rows = [("a", 0, 0.1, 0.1), ("a", 1_000_000, 2.0, 0.1), ("a", 1_000_000, 0.2, 0.1),
            ("a", 1_000_000, 0.9, 0.1)]
    links, prepared = linkage.links_of_table(table_of(rows), grid=Grid(0.3), lt=5, ll=0.4)
    assert prepared.column("x").to_pylist() == [0.1, 2.0, 0.2, 0.9]  # ties in file order
    assert links.tolist() == [[0, 0, 1_000_000]]  # only to the first sighting at t = 1 s
    _, cells, acc = kernel_votes(rows, Grid(0.3), 5, 0.4)
    assert acc.stats.duplicates == 2 and acc.stats.sightings == 2
    assert cells.column("ix").to_pylist() == [0, 6]
    # also when the duplicate starts the next batch
    _, _, acc = kernel_votes(rows, Grid(0.3), 5, 0.4, batch=2)
    assert acc.stats.duplicates == 2 and acc.stats.links == 1


def test_epoch_seconds_and_unsorted_input() -> None:
    tab = pa.table({"person": [2, 1, 2, 1], "t": [1.0, 0.5, 0.0, 1.5],
                    "x": [1.0, 0.0, 0.0, 1.0], "y": [0.0, 0.0, 0.0, 0.0]})
    links, prepared = linkage.links_of_table(tab, grid=Grid(0.3), lt=5, ll=0.4)
    assert prepared.column("person").to_pylist() == ["1", "1", "2", "2"]
    assert prepared.column("t_us").to_pylist() == [500_000, 1_500_000, 0, 1_000_000]
    assert links.tolist() == [[0, 500_000, 1_500_000], [1, 0, 1_000_000]]


def test_unsorted_batch_is_refused() -> None:
    def batch(keys: list[int], ts: list[int]) -> pa.Table:
        n = len(keys)
        return pa.table({"pkey": pa.array(keys, pa.uint64()), "t_us": ts,
                         "x": [0.0] * n, "y": [0.0] * n, "z": pa.array([None] * n, pa.float64())})

    acc = linkage.VoteAccumulator(grid=Grid(0.3), lt=5, ll=0.4)
    with pytest.raises(InputError, match="not sorted.*row 1"):
        acc.feed(batch([1, 1], [2, 1]))  # time goes back within a person
    acc = linkage.VoteAccumulator(grid=Grid(0.3), lt=5, ll=0.4)
    acc.feed(batch([5, 7], [1, 1]))
    with pytest.raises(InputError, match="not sorted.*row 3"):
        acc.feed(batch([7, 5], [2, 2]))  # person 5 comes back: rows not contiguous
    acc = linkage.VoteAccumulator(grid=Grid(0.3), lt=5, ll=0.4)
    for k in range(1000):  # many persons (the seen-set grows) and hash 0 are fine
        acc.feed(batch([k, k], [0, 1]))
    assert acc.stats.persons == 1000


def test_bad_parameters_and_rows() -> None:
    tab = table_of([("a", 0, 0.0, 0.0)])
    with pytest.raises(ConfigError):
        linkage.votes_of_table(tab, grid=Grid(0.3), lt=0, ll=0.4, keep=0.6)
    with pytest.raises(ConfigError):
        linkage.votes_of_table(tab, grid=Grid(-1.0), lt=5, ll=0.4, keep=0.6)
    with pytest.raises(ConfigError):
        linkage.votes_of_table(tab, grid=Grid(0.3), lt=5, ll=0.4, keep=0.0)
    bad = pa.table({"person": ["a"], "t": [0.0], "x": [float("nan")], "y": [0.0]})
    with pytest.raises(InputError, match="row 0.*'x'"):
        linkage.votes_of_table(bad, grid=Grid(0.3), lt=5, ll=0.4, keep=0.6)
    with pytest.raises(InputError, match="lacks column"):
        linkage.votes_of_table(pa.table({"person": ["a"]}), grid=Grid(0.3), lt=5, ll=0.4,
                               keep=0.6)


def test_z_mean_and_occupancy_sql_agree() -> None:
    rows = [("a", t * 1_000_000, 0.1 + 0.05 * t, -0.2) for t in range(10)]
    z = [1.0 if t % 2 else None for t in range(10)]
    ld = linkage.votes_of_table(table_of(rows, z), grid=Grid(0.3), lt=5, ll=0.4, keep=0.6)
    assert ld.sightings.sum() == 10
    assert np.nanmax(ld.z_mean) == 1.0
    # the plain SQL occupancy grid (jobs/linkage_occupancy.sql) gives the same cells
    occ = linkage.occupancy_of_table(table_of(rows, z), grid=Grid(0.3))
    assert occ.column("sightings").to_pylist() == ld.sightings.tolist()
    assert occ.column("ix").to_pylist() == ld.cell_ix.tolist()


def test_max_speed_filter_uses_ingest_rule() -> None:
    rows = [("a", t * 1_000_000, 0.1 * t, 0.0) for t in range(8)]
    rows[3] = ("a", 3_000_000, 50.0, 0.0)  # a reflection 50 m away for one sighting
    grid = Grid(0.3)
    with_spike = linkage.votes_of_table(table_of(rows), grid=grid, lt=5, ll=0.25, keep=1.0)
    filtered = linkage.votes_of_table(table_of(rows), grid=grid, lt=5, ll=0.25, keep=1.0,
                                      max_speed=10.0)
    clean = linkage.votes_of_table(table_of(rows[:3] + rows[4:]), grid=grid, lt=5, ll=0.25,
                                   keep=1.0)
    assert with_spike.votes.sum() > filtered.votes.sum()
    assert filtered.votes.tolist() == clean.votes.tolist()
    assert filtered.ix.tolist() == clean.ix.tolist()


def test_segments_sql_matches_kernel_segments() -> None:
    rng = np.random.default_rng(4)
    n = 400
    t = np.cumsum(rng.choice([1, 1, 2, 7], size=n)) * 1_000_000
    rows = [(f"p{i % 3}", int(t[i]), float(rng.normal()), float(rng.normal())) for i in range(n)]
    segs = linkage.segments_of_table(table_of(rows), lt=5.0)
    _, _, acc = kernel_votes(rows, Grid(0.3), 5.0, 0.4)
    assert segs.num_rows == acc.stats.segments
    assert sum(segs.column("sightings").to_pylist()) == n


def test_day_votes_streams_parquet_like_table(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    rows = []
    for p in ("0aa", "1bb", "2cc"):
        x = y = 0.0
        for k in range(3000):
            x += float(rng.normal(0, 0.3))
            y += float(rng.normal(0, 0.3))
            rows.append((p, k * 1_000_000 + (7_000_000 if k % 500 == 0 else 0) * (k // 500), x, y))
    rows = ref_prepare(rows)
    tab = table_of(rows, [1.2] * len(rows))
    path = tmp_path / "sightings.parquet"
    pq.write_table(tab, path, row_group_size=1000)
    e1, c1 = linkage.day_votes(path, grid=Grid(0.3), lt=5, ll=0.4)
    prepared = linkage.prepare_sightings(tab)
    acc = linkage.VoteAccumulator(grid=Grid(0.3), lt=5, ll=0.4)
    for b in prepared.to_batches(max_chunksize=777):  # persons cut across batches
        acc.feed(b)
    e2, c2 = acc.tables()
    assert e1.equals(e2) and c1.equals(c2)
    assert as_dict(e1) == ref_votes(rows, Grid(0.3), 5_000_000, 0.4)
    assert e1.schema == linkage.EDGE_SCHEMA and c1.schema == linkage.CELL_SCHEMA
    both = linkage.days_votes([path, path], grid=Grid(0.3), lt=5, ll=0.4, workers=2)
    assert all(e.equals(e1) and c.equals(c1) for e, c in both)
    with pytest.raises(InputError, match="not found"):
        linkage.day_votes(tmp_path / "nope.parquet", grid=Grid(0.3), lt=5, ll=0.4)


# ------------------------------------------------------------------------------------------
# Threshold, epochs and the person sketch
# ------------------------------------------------------------------------------------------


def test_threshold_cut_examples() -> None:
    assert linkage.threshold_cut(np.array([5, 1, 3, 3, 0]), 0.6) == 3  # E = 4, edge ceil(2.4) = 3
    v = np.arange(1, 11)
    assert linkage.threshold_cut(v, 0.7) == 4  # edge 7 of 10 (0.7·10 is exactly 7)
    assert linkage.threshold_cut(v, 0.1) == 10
    assert linkage.threshold_cut(v, 1.0) == 1
    assert linkage.threshold_cut(np.zeros(3, np.int64), 0.6) == 0
    with pytest.raises(ConfigError):
        linkage.threshold_cut(v, 0.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 9), min_size=1, max_size=40),
       st.sampled_from([0.1, 0.25, 0.3, 0.5, 0.6, 0.7, 0.9, 1.0]),
       st.integers(1, 3))
def test_sql_threshold_equals_rule(votes: list[int], keep: float, min_persons: int) -> None:
    n = len(votes)
    persons = [(k % 3) + 1 for k in range(n)]
    edges = pa.table({"ix": pa.array(range(n), pa.int32()), "iy": pa.array([0] * n, pa.int32()),
                      "dir": pa.array([0] * n, pa.int8()), "votes": pa.array(votes, pa.int64()),
                      "persons": pa.array(persons, pa.int64())})
    ld = linkage.diagram_of_tables(edges, linkage.CELL_SCHEMA.empty_table(), grid=Grid(0.3),
                                   keep=keep, min_persons=min_persons)
    kept = [v for v, p in zip(votes, persons, strict=True) if p >= min_persons]
    cut = linkage.threshold_cut(np.array(kept, np.int64), keep)
    assert ld.votes.tolist() == kept
    assert ld.linked.tolist() == [v >= cut for v in kept]
    # and the rule from its definition: E sorted descending, edge number ceil(p·E)
    if kept:
        k = math.ceil(Fraction(str(keep)) * len(kept))
        assert cut == sorted(kept, reverse=True)[k - 1]


def _day(tmp_path: Path, name: str, rows: list[Row], *,
         grid: Grid | None = None) -> tuple[Path, Path]:
    tmp_path.mkdir(exist_ok=True)
    src = tmp_path / f"{name}.parquet"
    pq.write_table(table_of(ref_prepare(rows), [1.0] * len(rows)), src)
    e, c = linkage.day_votes(src, grid=grid or Grid(0.3), lt=5, ll=0.4)
    pq.write_table(e, tmp_path / f"{name}-edges.parquet")
    pq.write_table(c, tmp_path / f"{name}-cells.parquet")
    return tmp_path / f"{name}-edges.parquet", tmp_path / f"{name}-cells.parquet"


def _walk(person: str, t0: int, x0: float, x1: float) -> list[Row]:
    n = 6
    return [(person, t0 + k * 1_000_000, x0 + (x1 - x0) * k / (n - 1), 0.1) for k in range(n)]


def test_epoch_sums_days_and_estimates_persons(tmp_path: Path) -> None:
    # day 1: alice walks 0→3 m; day 2: alice again and bob (another sketch bit) 0→1.5 m
    a, b = "alice", "bob"
    assert linkage.person_bit(a) != linkage.person_bit(b)
    d1 = _day(tmp_path, "d1", _walk(a, 0, 0.05, 3.05))
    d2 = _day(tmp_path, "d2", _walk(a, 0, 0.05, 3.05) + _walk(b, 0, 0.05, 1.55))
    ld = linkage.epoch_diagram([d1[0], d2[0]], [d1[1], d2[1]], grid=Grid(0.3), keep=1.0)
    got = {(int(i), int(j)): (int(v), int(p)) for i, j, v, p in
           zip(ld.ix, ld.iy, ld.votes, ld.persons, strict=True)}
    assert got[(0, 0)] == (3, 2)  # a twice + b once; two distinct persons (not 3)
    assert got[(9, 0)] == (2, 1)  # only alice, on both days: one person
    assert ld.sightings.sum() == 18 and np.allclose(ld.z_mean, 1.0)
    # the privacy option drops edges seen by fewer than 2 persons before thresholding
    ld2 = linkage.epoch_diagram([d1[0], d2[0]], [d1[1], d2[1]], grid=Grid(0.3), keep=1.0,
                                min_persons=2)
    assert set(ld2.ix.tolist()) == {i for (i, _), (_, p) in got.items() if p >= 2}
    assert ld2.persons.min() >= 2
    # same epoch from one day alone equals day_votes' own numbers
    one = linkage.epoch_diagram([d1[0]], [d1[1]], grid=Grid(0.3), keep=0.6)
    assert one.votes.tolist() == pq.read_table(d1[0]).column("votes").to_pylist()
    with pytest.raises(InputError, match="not found"):
        linkage.epoch_diagram([tmp_path / "missing.parquet"], [], grid=Grid(0.3), keep=0.6)


def test_window_of_days_mixes_raw_days_and_stored_votes(tmp_path: Path) -> None:
    # day 1 still has its raw sightings, day 2 only its stored votes (retired): the window's
    # diagram is the one summed from both days' stored votes, and each day advances once
    a, b = "alice", "bob"
    d1 = _day(tmp_path, "d1", _walk(a, 0, 0.05, 3.05))
    d2 = _day(tmp_path, "d2", _walk(a, 0, 0.05, 3.05) + _walk(b, 0, 0.05, 1.55))
    ticks: list[int] = []
    got = linkage.window_of_days([tmp_path / "d1.parquet", d2], grid=Grid(0.3), lt=5, ll=0.4,
                                 keep=0.6, advance=lambda: ticks.append(1))
    want = linkage.epoch_diagram([d1[0], d2[0]], [d1[1], d2[1]], grid=Grid(0.3), keep=0.6)
    for name in ("ix", "iy", "dir", "votes", "persons", "linked", "sightings"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
    assert ticks == [1, 1]
    # a raw day named by a string is a raw day too
    again = linkage.window_of_days([str(tmp_path / "d1.parquet"), d2], grid=Grid(0.3), lt=5,
                                   ll=0.4, keep=0.6)
    assert np.array_equal(again.votes, want.votes)
    # a damaged raw day is an error naming the file; nothing is written beside the inputs
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"not parquet")
    before = sorted(tmp_path.iterdir())
    with pytest.raises(InputError, match="bad.parquet"):
        linkage.window_of_days([bad], grid=Grid(0.3), lt=5, ll=0.4, keep=0.6)
    assert sorted(tmp_path.iterdir()) == before


def test_windows_of_days_is_window_of_days_on_each_grid(tmp_path: Path) -> None:
    # one scan of a raw day serves every grid; a retired day gives one stored pair per grid
    a, b = "alice", "bob"
    grids = [Grid(0.3), Grid(0.3, 0.15, 0.15)]
    _day(tmp_path, "d1", _walk(a, 0, 0.05, 3.05))
    raw = tmp_path / "d1.parquet"
    rows = _walk(a, 0, 0.05, 3.05) + _walk(b, 0, 0.05, 1.55)
    stored = [_day(tmp_path / f"g{k}", "d2", rows, grid=g) for k, g in enumerate(grids)]
    ticks: list[int] = []
    got = linkage.windows_of_days([raw, stored], grids=grids, lt=5, ll=0.4, keep=0.6,
                                  advance=lambda: ticks.append(1))
    assert len(got) == 2 and ticks == [1, 1]
    for g, grid in enumerate(grids):
        want = linkage.window_of_days([raw, stored[g]], grid=grid, lt=5, ll=0.4, keep=0.6)
        assert got[g].grid == grid
        for name in ("ix", "iy", "dir", "votes", "persons", "linked", "sightings"):
            assert np.array_equal(getattr(got[g], name), getattr(want, name)), (g, name)
    assert not np.array_equal(got[0].ix, got[1].ix) or not np.array_equal(got[0].iy, got[1].iy)
    # stored votes for fewer grids than asked: an error naming where they lie
    with pytest.raises(InputError, match="stored votes for 1 grid"):
        linkage.windows_of_days([raw, stored[:1]], grids=grids, lt=5, ll=0.4, keep=0.6)


def test_linear_count_matches_sql_and_is_sane() -> None:
    assert float(linkage.linear_count(0)[0]) == 0.0
    one_bit = float(linkage.linear_count(1)[0])
    assert 1.0 <= one_bit < 1.05
    full = float(linkage.linear_count(-1)[0])
    assert full == pytest.approx(64 * math.log(64))
    # 10 distinct random persons: the estimate is close
    bits = {linkage.person_bit(f"p{k}") for k in range(10)}
    mask = 0
    for b in bits:
        mask |= 1 << b
    est = float(linkage.linear_count(mask - (1 << 64) if mask >= 1 << 63 else mask)[0])
    assert 8 <= est <= 13


def test_day_votes_empty_unsorted_and_damaged_files(tmp_path: Path) -> None:
    empty = tmp_path / "empty.parquet"
    pq.write_table(table_of([]), empty)
    e, c = linkage.day_votes(empty, grid=Grid(0.3), lt=5, ll=0.4)
    assert e.num_rows == 0 and c.num_rows == 0 and e.schema == linkage.EDGE_SCHEMA
    unsorted = tmp_path / "unsorted.parquet"
    pq.write_table(table_of([("a", 5, 0.0, 0.0), ("a", 1, 1.0, 0.0)]), unsorted)
    with pytest.raises(InputError, match="unsorted.parquet: sightings not sorted"):
        linkage.day_votes(unsorted, grid=Grid(0.3), lt=5, ll=0.4)
    damaged = tmp_path / "damaged.parquet"
    damaged.write_bytes(b"PAR1 this is not parquet")
    with pytest.raises(InputError, match="damaged.parquet: cannot read"):
        linkage.day_votes(damaged, grid=Grid(0.3), lt=5, ll=0.4)
