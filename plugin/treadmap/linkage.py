"""The Linkage Diagram: exact gated links, edge votes, occupancy and the threshold (paper §4).

The rule (Harle & Hopper 2003, §4 and Figure 7) is applied per person, to the sightings in time
order. With the Linkage Time ``LT`` and the Linkage Length ``LL``::

    anchor = prev = first sighting
    for each next sighting s:
        if s.t - anchor.t >= LT:            # too long since the anchor: re-anchor on the latest
            anchor = prev
            if s.t - anchor.t >= LT:        # a real gap: start afresh at s
                anchor = prev = s; continue
        if |s - anchor| > LL:  link(anchor, s); anchor = s
        prev = s

Each link votes once for every 4-neighbour cell edge its straight segment crosses
(Amanatides & Woo traversal; where the segment passes exactly through a cell corner the x step is
taken first). Cell ``(ix, iy)`` covers ``[ox + ix·c, ox + (ix+1)·c) × [oy + iy·c, oy + (iy+1)·c)``.

Numerical definitions (what "exactly" means here)
-------------------------------------------------
* Times are integer microseconds (``timestamp[us]``; float seconds are rounded to the nearest
  microsecond) and ``LT`` is ``round(LT·1e6)`` µs, so the ``>=`` tests are exact.
* ``|s - anchor|`` is ``sqrt(dx*dx + dy*dy)`` in IEEE double with ``dx = s.x - anchor.x``.
* A point's cell-space coordinates are ``u = (x - ox) / c`` and ``v = (y - oy) / c`` in IEEE double
  (exactly :meth:`treadmap.model.Grid.cell_of`), and its cell is ``(floor(u), floor(v))``.
  The traversal is *exact* in that space: the order of an x-line and a y-line crossing is decided
  by the sign of an orientation determinant evaluated with Shewchuk's filtered predicate and an
  error-free expansion fallback, so it equals a rational-arithmetic reference bit for bit.

Votes per edge and the person sketch
------------------------------------
Each undirected edge is keyed by its lower/left cell and ``dir`` (0 = E, to ``(ix+1, iy)``;
1 = N, to ``(ix, iy+1)``). Besides ``votes`` the kernel counts ``persons``, the exact number of
distinct persons whose links cross the edge in this input, and ``pmask``: the bitwise OR over
those persons of ``1 << b(person)``, where ``b`` is a stable 6-bit hash of the person identifier
(FNV-1a-64 of its UTF-8 bytes, then the SplitMix64 finaliser, low 6 bits). ``pmask`` is a 64-bit
*linear-counting* sketch (Whang et al. 1990): OR-ing the daily masks of an epoch gives the mask of
the union of the persons, and with ``Z`` zero bits the number of distinct persons is estimated as
``64·ln(64/Z)`` (see :func:`linear_count`). No person identifier is stored. With 64 bits the
estimate is good for a handful of persons (the privacy threshold use) and saturates at about 266.

Speed
-----
The whole per-sighting pass (person change, speed filter, anchor rule, traversal, hashed vote
counting, occupancy) is one numba kernel fed by DuckDB record batches, so a day file is streamed
and never held whole in memory.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import duckdb
import numba
import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.compute as pc

from treadmap.errors import ConfigError, InputError
from treadmap.model import Grid, LinkageDiagram
from treadmap.resources import sql

__all__ = [
    "LinkStats",
    "VoteAccumulator",
    "day_votes",
    "drop_speed_outliers",
    "diagram_of_tables",
    "epoch_diagram",
    "linear_count",
    "links_of_table",
    "occupancy_of_table",
    "person_bit",
    "prepare_sightings",
    "segments_of_table",
    "settle_ll",
    "sweep_max_vote",
    "threshold_cut",
    "votes_of_table",
]

#: Rows per DuckDB record batch fed to the kernel.
BATCH_ROWS = 1 << 20

_EPS = 2.0**-53
_CCW_ERRBOUND_A = (3.0 + 16.0 * _EPS) * _EPS
_SPLITTER = 134217729.0  # 2**27 + 1
_OFFSET32 = 1 << 31

EDGE_SCHEMA = pa.schema(
    [
        ("ix", pa.int32()),
        ("iy", pa.int32()),
        ("dir", pa.int8()),
        ("votes", pa.int64()),
        ("persons", pa.int64()),
        ("pmask", pa.int64()),
    ]
)
CELL_SCHEMA = pa.schema(
    [
        ("ix", pa.int32()),
        ("iy", pa.int32()),
        ("sightings", pa.int64()),
        ("z_sum", pa.float64()),
        ("z_count", pa.int64()),
    ]
)


# --------------------------------------------------------------------------------------------
# Exact orientation sign (Shewchuk 1997): filtered float evaluation, expansion fallback.
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True, inline="always")
def _two_sum(a: float, b: float) -> tuple[float, float]:
    x = a + b
    bv = x - a
    av = x - bv
    return x, (a - av) + (b - bv)


@numba.njit(cache=True, inline="always")
def _two_diff(a: float, b: float) -> tuple[float, float]:
    x = a - b
    bv = a - x
    av = x + bv
    return x, (a - av) + (bv - b)


@numba.njit(cache=True, inline="always")
def _split(a: float) -> tuple[float, float]:
    c = _SPLITTER * a
    abig = c - a
    hi = c - abig
    return hi, a - hi


@numba.njit(cache=True, inline="always")
def _two_prod(a: float, b: float) -> tuple[float, float]:
    x = a * b
    ahi, alo = _split(a)
    bhi, blo = _split(b)
    err1 = x - ahi * bhi
    err2 = err1 - alo * bhi
    err3 = err2 - ahi * blo
    return x, alo * blo - err3


@numba.njit(cache=True)
def _exact_orient_sign(a1: float, b1: float, a2: float, b2: float, c1: float, c2: float,
                       d1: float, d2: float) -> int:
    """Exact sign of ``(a1 - b1)(a2 - b2) - (c1 - d1)(c2 - d2)`` via expansion arithmetic."""
    terms = np.empty(16, np.float64)
    ph, pl = _two_diff(a1, b1)
    qh, ql = _two_diff(a2, b2)
    rh, rl = _two_diff(c1, d1)
    sh, sl = _two_diff(c2, d2)
    k = 0
    for u in (ph, pl):
        for w in (qh, ql):
            hi, lo = _two_prod(u, w)
            terms[k] = hi
            terms[k + 1] = lo
            k += 2
    for u in (rh, rl):
        for w in (sh, sl):
            hi, lo = _two_prod(u, w)
            terms[k] = -hi
            terms[k + 1] = -lo
            k += 2
    # Grow a non-overlapping expansion term by term (Shewchuk's GROW-EXPANSION).
    e = np.zeros(17, np.float64)
    m = 0
    for j in range(16):
        q = terms[j]
        for i in range(m):
            q, h = _two_sum(q, e[i])
            e[i] = h
        e[m] = q
        m += 1
    for i in range(m - 1, -1, -1):
        if e[i] > 0.0:
            return 1
        if e[i] < 0.0:
            return -1
    return 0


@numba.njit(cache=True, inline="always")
def _orient_sign(kx: float, ky: float, ua: float, va: float, ub: float, vb: float) -> int:
    """Exact sign of ``(kx - ua)(vb - va) - (ky - va)(ub - ua)`` (orient2d of corner vs segment)."""
    detl = (kx - ua) * (vb - va)
    detr = (ky - va) * (ub - ua)
    det = detl - detr
    if detl > 0.0:
        if detr <= 0.0:
            return 1 if det > 0.0 else (-1 if det < 0.0 else 0)
        detsum = detl + detr
    elif detl < 0.0:
        if detr >= 0.0:
            return 1 if det > 0.0 else (-1 if det < 0.0 else 0)
        detsum = -detl - detr
    else:
        return 1 if det > 0.0 else (-1 if det < 0.0 else 0)
    bound = _CCW_ERRBOUND_A * detsum
    if det > bound:
        return 1
    if -det > bound:
        return -1
    return _exact_orient_sign(kx, ua, vb, va, ky, va, ub, ua)


# --------------------------------------------------------------------------------------------
# Hashed per-cell table (edges E/N of the cell + occupancy), growable open addressing.
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _alloc(cap: int) -> Any:
    return (
        np.zeros(cap, np.int64),  # 0 key
        np.zeros(cap, np.bool_),  # 1 used
        np.zeros(cap, np.int32),  # 2 ix
        np.zeros(cap, np.int32),  # 3 iy
        np.zeros((cap, 2), np.int64),  # 4 votes
        np.zeros((cap, 2), np.int64),  # 5 persons
        np.full((cap, 2), -1, np.int64),  # 6 last person id
        np.zeros((cap, 2), np.int64),  # 7 pmask
        np.zeros(cap, np.int64),  # 8 sightings
        np.zeros(cap, np.float64),  # 9 z_sum
        np.zeros(cap, np.int64),  # 10 z_count
    )


@numba.njit(cache=True, inline="always")
def _key(ix: int, iy: int) -> int:
    return ((ix + _OFFSET32) << 32) | (iy + _OFFSET32)


@numba.njit(cache=True, inline="always")
def _home(key: int, mask: int) -> int:
    h = np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)
    return int(h >> np.uint64(32)) & mask


@numba.njit(cache=True)
def _grow(tbl: Any) -> Any:
    old_cap = tbl[0].shape[0]
    new = _alloc(old_cap * 2)
    mask = old_cap * 2 - 1
    for s in range(old_cap):
        if tbl[1][s]:
            i = _home(tbl[0][s], mask)
            while new[1][i]:
                i = (i + 1) & mask
            new[0][i] = tbl[0][s]
            new[1][i] = True
            new[2][i] = tbl[2][s]
            new[3][i] = tbl[3][s]
            for d in range(2):
                new[4][i, d] = tbl[4][s, d]
                new[5][i, d] = tbl[5][s, d]
                new[6][i, d] = tbl[6][s, d]
                new[7][i, d] = tbl[7][s, d]
            new[8][i] = tbl[8][s]
            new[9][i] = tbl[9][s]
            new[10][i] = tbl[10][s]
    return new


@numba.njit(cache=True, inline="always")
def _slot(tbl: Any, meta: npt.NDArray[np.int64], ix: int, iy: int) -> int:
    """Slot of cell (ix, iy), inserting it; ``-1`` when the table must grow first."""
    keys = tbl[0]
    used = tbl[1]
    mask = keys.shape[0] - 1
    key = _key(ix, iy)
    i = _home(key, mask)
    while used[i]:
        if keys[i] == key:
            return i
        i = (i + 1) & mask
    if (meta[0] + 1) * 2 > keys.shape[0]:
        return -1
    used[i] = True
    keys[i] = key
    tbl[2][i] = ix
    tbl[3][i] = iy
    meta[0] += 1
    return i


# --------------------------------------------------------------------------------------------
# Person identity: change detection on Arrow string buffers and the stable 6-bit hash.
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True, inline="always")
def _person_bit_bytes(data: npt.NDArray[np.uint8], lo: int, hi: int) -> int:
    h = np.uint64(0xCBF29CE484222325)
    for k in range(lo, hi):
        h = (h ^ np.uint64(data[k])) * np.uint64(0x100000001B3)
    h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    h = h ^ (h >> np.uint64(31))
    return int(h & np.uint64(63))


@numba.njit(cache=True, inline="always")
def _cmp_bytes(data: npt.NDArray[np.uint8], a0: int, a1: int, b0: int, b1: int) -> int:
    """Byte-wise comparison of two strings of *data*: -1, 0 or 1 (DuckDB's VARCHAR order)."""
    la = a1 - a0
    lb = b1 - b0
    for k in range(min(la, lb)):
        ca = data[a0 + k]
        cb = data[b0 + k]
        if ca != cb:
            return -1 if ca < cb else 1
    if la == lb:
        return 0
    return -1 if la < lb else 1


def person_bit(person: str) -> int:
    """Return the sketch bit index (0..63) of a person identifier (same hash as the kernel).

    Examples
    --------
    >>> 0 <= person_bit("a1b2c3d4e5f60718") < 64
    True
    """
    raw = np.frombuffer(person.encode("utf-8"), dtype=np.uint8)
    return int(_person_bit_bytes(raw, 0, raw.shape[0]))


# --------------------------------------------------------------------------------------------
# The fused kernel.
# --------------------------------------------------------------------------------------------

# carry_i: 0 active, 1 person id (run counter), 2 anchor t, 3 prev t, 4 person bit, 5 last raw t
# carry_f: 0 anchor x, 1 anchor y, 2 prev x, 3 prev y, 4 anchor u, 5 anchor v
# stats:   0 sightings, 1 links, 2 segments, 3 (unused), 4 edge votes, 5 persons,
#          6 (1 + row of the first order violation in the last batch, 0 if sorted)


@numba.njit(cache=True, nogil=True)
def _kernel(
    offs: npt.NDArray[np.int64],
    data: npt.NDArray[np.uint8],
    first_new: bool,
    t: npt.NDArray[np.int64],
    x: npt.NDArray[np.float64],
    y: npt.NDArray[np.float64],
    z: npt.NDArray[np.float64],
    lt_us: int,
    ll: float,
    ox: float,
    oy: float,
    cell: float,
    tbl: Any,
    meta: npt.NDArray[np.int64],
    carry_i: npt.NDArray[np.int64],
    carry_f: npt.NDArray[np.float64],
    stats: npt.NDArray[np.int64],
    links_out: npt.NDArray[np.int64],
) -> Any:
    n = t.shape[0]
    active = carry_i[0]
    pid = carry_i[1]
    at = carry_i[2]
    pt = carry_i[3]
    pbit = carry_i[4]
    rawt = carry_i[5]
    ax = carry_f[0]
    ay = carry_f[1]
    px = carry_f[2]
    py = carry_f[3]
    au = carry_f[4]
    av = carry_f[5]
    nlinks_out = 0
    cap_links = links_out.shape[0]
    for i in range(n):
        ti = t[i]
        if i == 0:
            new_person = first_new or active == 0
        else:
            c = _cmp_bytes(data, offs[i - 1], offs[i], offs[i], offs[i + 1])
            if c > 0:
                stats[6] = i + 1
                break
            new_person = c != 0
        if not new_person and ti < rawt:
            stats[6] = i + 1
            break
        rawt = ti
        xi = x[i]
        yi = y[i]
        if new_person:
            pid += 1
            pbit = _person_bit_bytes(data, offs[i], offs[i + 1])
            active = 1
            stats[5] += 1
        ui = (xi - ox) / cell
        vi = (yi - oy) / cell
        cix = int(math.floor(ui))
        ciy = int(math.floor(vi))
        # occupancy
        s = _slot(tbl, meta, cix, ciy)
        if s < 0:
            tbl = _grow(tbl)
            s = _slot(tbl, meta, cix, ciy)
        tbl[8][s] += 1
        zi = z[i]
        if not math.isnan(zi):
            tbl[9][s] += zi
            tbl[10][s] += 1
        stats[0] += 1
        if new_person:
            at = ti
            ax = xi
            ay = yi
            au = ui
            av = vi
            pt = ti
            px = xi
            py = yi
            stats[2] += 1
            continue
        # --- the anchor rule ---
        if ti - at >= lt_us:
            at = pt
            ax = px
            ay = py
            au = (ax - ox) / cell
            av = (ay - oy) / cell
            if ti - at >= lt_us:
                at = ti
                ax = xi
                ay = yi
                au = ui
                av = vi
                pt = ti
                px = xi
                py = yi
                stats[2] += 1
                continue
        dx = xi - ax
        dy = yi - ay
        if math.sqrt(dx * dx + dy * dy) > ll:
            # --- link(anchor, s): Amanatides–Woo over the cell edges crossed ---
            stats[1] += 1
            if nlinks_out < cap_links:
                links_out[nlinks_out, 0] = pid
                links_out[nlinks_out, 1] = at
                links_out[nlinks_out, 2] = ti
                nlinks_out += 1
            kx = int(math.floor(au))
            ky = int(math.floor(av))
            nx = abs(cix - kx)
            ny = abs(ciy - ky)
            sx = 1 if cix > kx else -1
            sy = 1 if ciy > ky else -1
            sxy = sx * sy
            while nx > 0 or ny > 0:
                if nx > 0 and ny > 0:
                    lx = kx + 1 if sx > 0 else kx
                    ly = ky + 1 if sy > 0 else ky
                    sg = _orient_sign(float(lx), float(ly), au, av, ui, vi)
                    takex = sg * sxy <= 0
                else:
                    takex = nx > 0
                if takex:
                    ex = kx if sx > 0 else kx - 1
                    ey = ky
                    d = 0
                    kx += sx
                    nx -= 1
                else:
                    ex = kx
                    ey = ky if sy > 0 else ky - 1
                    d = 1
                    ky += sy
                    ny -= 1
                es = _slot(tbl, meta, ex, ey)
                if es < 0:
                    tbl = _grow(tbl)
                    es = _slot(tbl, meta, ex, ey)
                tbl[4][es, d] += 1
                stats[4] += 1
                if tbl[6][es, d] != pid:
                    tbl[6][es, d] = pid
                    tbl[5][es, d] += 1
                    tbl[7][es, d] |= np.int64(1) << np.int64(pbit)
            at = ti
            ax = xi
            ay = yi
            au = ui
            av = vi
        pt = ti
        px = xi
        py = yi
    carry_i[0] = active
    carry_i[1] = pid
    carry_i[2] = at
    carry_i[3] = pt
    carry_i[4] = pbit
    carry_i[5] = rawt
    carry_f[0] = ax
    carry_f[1] = ay
    carry_f[2] = px
    carry_f[3] = py
    carry_f[4] = au
    carry_f[5] = av
    return tbl, nlinks_out


# --------------------------------------------------------------------------------------------
# Python side: a streaming accumulator over Arrow record batches.
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Counters of one kernel run."""

    sightings: int
    links: int
    segments: int
    edge_votes: int
    persons: int


def _lt_us(lt: float) -> int:
    if not math.isfinite(lt) or lt <= 0:
        raise ConfigError(f"linkage time LT must be a positive number of seconds, got {lt!r}")
    return round(lt * 1e6)


def _check_params(grid: Grid, ll: float, max_speed: float | None) -> None:
    if not (math.isfinite(grid.cell) and grid.cell > 0):
        raise ConfigError(f"cell size must be positive, got {grid.cell!r}")
    if not (math.isfinite(grid.ox) and math.isfinite(grid.oy)):
        raise ConfigError(f"grid origin must be finite, got ({grid.ox!r}, {grid.oy!r})")
    if not (math.isfinite(ll) and ll >= 0):
        raise ConfigError(f"linkage length LL must be a non-negative number of metres, got {ll!r}")
    if max_speed is not None and not (math.isfinite(max_speed) and max_speed > 0):
        raise ConfigError(f"--max-speed must be a positive speed in m/s, got {max_speed!r}")


class VoteAccumulator:
    """Feed sorted (person, t) record batches through the fused kernel; collect votes and cells.

    Batches must hold the columns ``person`` (string), ``t_us`` (int64 microseconds), ``x``, ``y``
    (float64, no nulls) and ``z`` (float64, nullable), sorted by (person, t) across the whole
    stream (a person may continue from one batch into the next).

    Parameters
    ----------
    grid : Grid
    lt, ll : float
        Linkage Time (s) and Linkage Length (m), paper §4.
    record_links : int
        Capacity for recording links as (person run id, anchor t, sighting t); 0 records none.
    """

    def __init__(self, *, grid: Grid, lt: float, ll: float, record_links: int = 0) -> None:
        _check_params(grid, ll, None)
        self.grid = grid
        self.lt_us = _lt_us(lt)
        self.ll = float(ll)
        self._tbl = _alloc(1 << 12)
        self._meta = np.zeros(1, np.int64)
        self._ci = np.zeros(6, np.int64)
        self._ci[1] = -1
        self._cf = np.zeros(6, np.float64)
        self._stats = np.zeros(7, np.int64)
        self._links = np.zeros((record_links, 3), np.int64)
        self._nlinks = 0
        self._last_person: bytes | None = None

    def feed(self, batch: pa.RecordBatch | pa.Table) -> None:
        """Run the kernel over one batch (sorted, continuing the previous batch's order)."""
        if batch.num_rows == 0:
            return
        person = batch.column("person")
        if isinstance(person, pa.ChunkedArray):
            person = person.combine_chunks()
        if person.type != pa.large_string():
            person = person.cast(pa.large_string())
        if person.null_count:
            raise InputError("person identifier missing (null) in sightings passed to the kernel")
        n = len(person)
        bufs = person.buffers()
        offs = np.frombuffer(bufs[1], dtype=np.int64)[person.offset : person.offset + n + 1]
        data = (np.frombuffer(bufs[2], dtype=np.uint8) if bufs[2] is not None
                else np.zeros(0, np.uint8))
        first = person[0].as_py().encode("utf-8")
        if self._last_person is not None and first < self._last_person:
            raise InputError(f"sightings not sorted by (person, t): person {first!r} follows "
                             f"{self._last_person!r} across batches")
        first_new = self._last_person is None or first != self._last_person
        t = _np(batch.column("t_us"), np.int64)
        x = _np(batch.column("x"), np.float64)
        y = _np(batch.column("y"), np.float64)
        z = _np(batch.column("z"), np.float64, fill=np.nan)
        links = self._links[self._nlinks :]
        self._tbl, nl = _kernel(
            offs, data, first_new, t, x, y, z, self.lt_us, self.ll,
            float(self.grid.ox), float(self.grid.oy), float(self.grid.cell),
            self._tbl, self._meta, self._ci, self._cf, self._stats, links,
        )
        self._nlinks += int(nl)
        if self._stats[6]:
            row = int(self._stats[6]) - 1
            raise InputError(f"sightings not sorted by (person, t) at row {row} of batch "
                             f"(person {person[row].as_py()!r})")
        self._last_person = person[n - 1].as_py().encode("utf-8")

    @property
    def stats(self) -> LinkStats:
        """Counters so far."""
        s = self._stats
        return LinkStats(int(s[0]), int(s[1]), int(s[2]), int(s[4]), int(s[5]))

    @property
    def links(self) -> npt.NDArray[np.int64]:
        """Recorded links ``(person run id, anchor t_us, sighting t_us)``."""
        return self._links[: self._nlinks].copy()

    def tables(self) -> tuple[pa.Table, pa.Table]:
        """Return ``(edges, cells)`` sorted by (ix, iy, dir) and (ix, iy)."""
        used = self._tbl[1]
        ix = self._tbl[2][used]
        iy = self._tbl[3][used]
        order = np.lexsort((iy, ix))
        ix, iy = ix[order], iy[order]
        votes = self._tbl[4][used][order]
        persons = self._tbl[5][used][order]
        pmask = self._tbl[7][used][order]
        # interleave E (dir 0) and N (dir 1) per cell: (ix, iy, 0) < (ix, iy, 1)
        eix = np.repeat(ix, 2)
        eiy = np.repeat(iy, 2)
        edir = np.tile(np.array([0, 1], np.int8), ix.shape[0])
        ev = votes.reshape(-1)
        keep = ev > 0
        edges = pa.table(
            [pa.array(eix[keep]), pa.array(eiy[keep]), pa.array(edir[keep]), pa.array(ev[keep]),
             pa.array(persons.reshape(-1)[keep]), pa.array(pmask.reshape(-1)[keep])],
            schema=EDGE_SCHEMA,
        )
        sight = self._tbl[8][used][order]
        occ = sight > 0
        cells = pa.table(
            [pa.array(ix[occ]), pa.array(iy[occ]), pa.array(sight[occ]),
             pa.array(self._tbl[9][used][order][occ]), pa.array(self._tbl[10][used][order][occ])],
            schema=CELL_SCHEMA,
        )
        return edges, cells


def _np(col: Any, dtype: type, fill: float | None = None) -> npt.NDArray[Any]:
    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks()
    if col.null_count:
        if fill is None:
            raise InputError("missing value in a sightings column passed to the kernel")
        col = pc.fill_null(col, fill)
    arr = col.to_numpy(zero_copy_only=False)
    return np.ascontiguousarray(arr, dtype=dtype)


# --------------------------------------------------------------------------------------------
# Inputs: archive day files and in-memory tables, via the SQL jobs.
# --------------------------------------------------------------------------------------------


def _connect() -> duckdb.DuckDBPyConnection:
    return duckdb.connect()


def _stream(con: duckdb.DuckDBPyConnection, query: str, params: dict[str, Any],
            batch_rows: int = BATCH_ROWS) -> Iterator[pa.RecordBatch]:
    """Stream a query's result as Arrow record batches (DuckDB's record batch reader)."""
    reader = con.sql(query, params=params).to_arrow_reader(batch_rows)
    yield from reader


def _arrow(con: duckdb.DuckDBPyConnection, query: str,
           params: dict[str, Any] | None = None) -> pa.Table:
    return con.sql(query, params=params or None).to_arrow_table()


def day_votes(path: Path, *, grid: Grid, lt: float, ll: float,
              max_speed: float | None = None) -> tuple[pa.Table, pa.Table]:
    """Votes and occupancy of one archive day file.

    The file must be sorted by (person, t) as the archive stores it (see ``jobs/linkage_day_scan
    .sql``); it is streamed in DuckDB record batches through the fused kernel.

    Parameters
    ----------
    path : Path
        ``<state>/archive/day=YYYY-MM-DD/sightings.parquet``.
    grid : Grid
    lt, ll : float
        Linkage Time (s) and Linkage Length (m), paper §4.
    max_speed : float, optional
        Optional speed-outlier filter (m/s) with the ingest rule
        (:func:`treadmap.ingest.speed_outliers`); the archive is already filtered at ingest, so
        the nightly job passes ``None``. When given, the day is read whole (one day, not the
        archive) because the rule looks ahead.

    Returns
    -------
    edges, cells : pyarrow.Table
        ``edges``: ix int32, iy int32, dir int8 (0 = E, 1 = N), votes, persons, pmask (int64);
        ``cells``: ix, iy, sightings, z_sum, z_count.
    """
    _check_params(grid, ll, max_speed)
    acc = VoteAccumulator(grid=grid, lt=lt, ll=ll)
    if not Path(path).is_file():
        raise InputError(f"{path}: archive day file not found")
    con = _connect()
    try:
        if max_speed is None:
            for batch in _stream(con, sql("linkage_day_scan"), {"path": str(path)}):
                acc.feed(batch)
        else:
            day = _arrow(con, sql("linkage_day_scan"), {"path": str(path)})
            for batch in drop_speed_outliers(day, max_speed=max_speed).to_batches(BATCH_ROWS):
                acc.feed(batch)
    except duckdb.Error as exc:
        raise InputError(f"{path}: cannot read archive day file: {exc}") from None
    finally:
        con.close()
    return acc.tables()


def _t_us_column(table: pa.Table) -> pa.Array:
    t = table.column("t")
    typ = t.type
    if pa.types.is_timestamp(typ):
        if typ.tz is None:
            t = pc.assume_timezone(t, "UTC")
        return pc.cast(pc.cast(t, pa.timestamp("us", tz="UTC")), pa.int64())
    if pa.types.is_integer(typ) or pa.types.is_floating(typ):
        f = pc.cast(t, pa.float64())
        if not bool(pc.all(pc.is_finite(f)).as_py() or len(f) == 0):
            raise InputError("column t: non-finite epoch seconds")
        return pc.cast(pc.round(pc.multiply(f, 1e6)), pa.int64())
    raise InputError(f"column t: expected a timestamp or epoch seconds, got {typ}")


def prepare_sightings(table: pa.Table) -> pa.Table:
    """Order an in-memory sightings table for the kernel (``jobs/linkage_input.sql``).

    Rows are sorted by (person, t); of several rows with the same (person, t) the first in the
    table's order is kept. ``t`` may be a timestamp or epoch seconds (rounded to microseconds).
    """
    missing = [c for c in ("person", "t", "x", "y") if c not in table.column_names]
    if missing:
        raise InputError(f"sightings table lacks column(s) {', '.join(missing)}")
    n = table.num_rows
    z = (pc.cast(table.column("z"), pa.float64()) if "z" in table.column_names
         else pa.nulls(n, pa.float64()))
    src = pa.table({
        "person": pc.cast(table.column("person"), pa.string()),
        "t_us": _t_us_column(table),
        "x": pc.cast(table.column("x"), pa.float64()),
        "y": pc.cast(table.column("y"), pa.float64()),
        "z": z,
        "rownum": pa.array(np.arange(n, dtype=np.int64)),
    })
    for name in ("person", "t_us", "x", "y"):
        if src.column(name).null_count:
            row = int(np.flatnonzero(src.column(name).is_null().to_numpy(zero_copy_only=False))[0])
            raise InputError(f"row {row}: missing value in column {name!r}")
    for name in ("x", "y"):
        fin = pc.is_finite(src.column(name)).to_numpy(zero_copy_only=False)
        if not fin.all():
            row = int(np.flatnonzero(~fin)[0])
            raise InputError(f"row {row}: non-finite value in column {name!r}")
    con = _connect()
    try:
        con.register("sightings_in", src)
        out = _arrow(con, sql("linkage_input"))
    finally:
        con.close()
    return out


def drop_speed_outliers(prepared: pa.Table, *, max_speed: float) -> pa.Table:
    """Remove speed outliers from a prepared (sorted) table with the ingest rule.

    The rule is :func:`treadmap.ingest.speed_outliers` (a jump faster than *max_speed* from the
    last good sighting that the track comes back from), so ``treadmap votes --max-speed`` and
    the archive's quarantine agree.
    """
    from treadmap.ingest import speed_outliers

    view = pa.table({"person": prepared.column("person"), "t": prepared.column("t_us"),
                     "x": prepared.column("x"), "y": prepared.column("y")})
    bad = speed_outliers(view, max_speed=max_speed)
    return prepared.filter(pa.array(~bad)) if bad.any() else prepared


def occupancy_of_table(table: pa.Table, *, grid: Grid) -> pa.Table:
    """The plain occupancy grid of a sightings table (paper Fig. 4; ``jobs/linkage_occupancy.sql``).

    Returns ix, iy, sightings, z_sum, z_count per occupied cell, sorted by (ix, iy).
    """
    _check_params(grid, 0.0, None)
    prepared = prepare_sightings(table)
    con = _connect()
    try:
        con.register("prepared", prepared)
        return _arrow(con, sql("linkage_occupancy"),
                      {"ox": float(grid.ox), "oy": float(grid.oy), "cell": float(grid.cell)})
    finally:
        con.close()


def segments_of_table(table: pa.Table, *, lt: float) -> pa.Table:
    """LT segments of each person's track and their pair features (``jobs/linkage_segments.sql``).

    A real gap of the anchor rule is a consecutive pair at least LT apart, so these are the
    independent runs of the rule. Columns: person, seg, sightings, span_s, path_m, max_step_m.
    """
    prepared = prepare_sightings(table)
    con = _connect()
    try:
        con.register("prepared", prepared)
        return _arrow(con, sql("linkage_segments"), {"lt_us": _lt_us(lt)})
    finally:
        con.close()


def _run_table(prepared: pa.Table, *, grid: Grid, lt: float, ll: float,
               max_speed: float | None, record_links: int = 0) -> VoteAccumulator:
    _check_params(grid, ll, max_speed)
    if max_speed is not None:
        prepared = drop_speed_outliers(prepared, max_speed=max_speed)
    acc = VoteAccumulator(grid=grid, lt=lt, ll=ll, record_links=record_links)
    for batch in prepared.to_batches(max_chunksize=BATCH_ROWS):
        acc.feed(batch)
    return acc


def links_of_table(table: pa.Table, *, grid: Grid, lt: float, ll: float,
                   max_speed: float | None = None) -> tuple[npt.NDArray[np.int64], pa.Table]:
    """Return the links the exact rule makes on *table* and the prepared (sorted) input.

    Returns
    -------
    links : int64 array (L, 3)
        ``(person run id, anchor t_us, sighting t_us)``; the person run id counts persons in
        (person, t) order from 0.
    prepared : pyarrow.Table
        The sorted, de-duplicated input the kernel saw.
    """
    prepared = prepare_sightings(table)
    acc = _run_table(prepared, grid=grid, lt=lt, ll=ll, max_speed=max_speed,
                     record_links=max(prepared.num_rows, 1))
    return acc.links, prepared


def votes_of_table(table: pa.Table, *, grid: Grid, lt: float, ll: float, keep: float,
                   max_speed: float | None = None) -> LinkageDiagram:
    """Thresholded Linkage Diagram of an in-memory sightings table (paper §4, Fig. 7–8).

    Parameters
    ----------
    table : pyarrow.Table
        Columns ``person``, ``t`` (timestamp or epoch seconds), ``x``, ``y``, optional ``z``.
    grid : Grid
    lt, ll : float
        Linkage Time (s) and Linkage Length (m).
    keep : float
        Fraction of voted edges to keep (paper: 0.6).
    max_speed : float, optional
        Optional speed-outlier filter (m/s), see :func:`drop_speed_outliers`.
    """
    threshold_cut(np.zeros(0, np.int64), keep)  # validate keep early
    acc = _run_table(prepare_sightings(table), grid=grid, lt=lt, ll=ll, max_speed=max_speed)
    edges, cells = acc.tables()
    return diagram_of_tables(edges, cells, grid=grid, keep=keep)


# --------------------------------------------------------------------------------------------
# Threshold, epochs, sketch.
# --------------------------------------------------------------------------------------------


def _keep_fraction(keep: float) -> Fraction:
    if not (isinstance(keep, int | float) and math.isfinite(keep) and 0 < keep <= 1):
        raise ConfigError(f"keep fraction must be in (0, 1], got {keep!r}")
    return Fraction(repr(float(keep)))


def threshold_cut(votes: npt.NDArray[np.integer[Any]], keep: float) -> int:
    """The vote cut of the paper's threshold (§4: keep the strongest fraction of links).

    With ``E`` voted edges (votes > 0) sorted by votes descending, the cut is the votes of edge
    number ``ceil(keep·E)`` (1-based; ``keep`` taken as the decimal it is written as); every edge
    with at least that many votes is linked. Returns 0 when nothing is voted.

    Examples
    --------
    >>> threshold_cut(np.array([5, 1, 3, 3, 0]), 0.6)
    3
    """
    frac = _keep_fraction(keep)
    v = np.asarray(votes)
    v = v[v > 0]
    if v.shape[0] == 0:
        return 0
    k = math.ceil(frac * v.shape[0])
    return int(np.sort(v)[::-1][k - 1])


def linear_count(pmask: npt.NDArray[np.int64] | int) -> npt.NDArray[np.float64]:
    """Linear-counting estimate of distinct persons from 64-bit ``pmask`` sketches.

    ``64·ln(64/Z)`` with ``Z`` the number of zero bits; a full mask (Z = 0) saturates at
    ``64·ln(64)`` ≈ 266. The same formula is used in ``jobs/linkage_epoch_edges.sql``.

    Examples
    --------
    >>> float(linear_count(0b1011)) > 3.0
    True
    """
    m = np.atleast_1d(np.asarray(pmask, dtype=np.int64)).view(np.uint64)
    ones = np.zeros(m.shape, np.int64)
    for b in range(64):
        ones += ((m >> np.uint64(b)) & np.uint64(1)).astype(np.int64)
    zeros = 64 - ones
    with np.errstate(divide="ignore"):
        est = np.where(zeros == 0, 64.0 * math.log(64.0),
                       64.0 * np.log(64.0 / np.maximum(zeros, 1)))
    return est


def diagram_of_tables(edges: pa.Table, cells: pa.Table, *, grid: Grid, keep: float,
                      min_persons: int = 1) -> LinkageDiagram:
    """Threshold an (edges, cells) pair in SQL and return the :class:`LinkageDiagram`."""
    _keep_fraction(keep)
    con = _connect()
    try:
        con.register("edges_in", edges)
        con.register("cells_in", cells)
        e = _arrow(con, sql("linkage_threshold"),
                   {"keep": _keep_param(keep), "min_persons": int(min_persons)})
        c = _arrow(con, sql("linkage_cells_mean"))
    finally:
        con.close()
    return _diagram(e, c, grid)


def _keep_param(keep: float) -> str:
    return repr(float(_keep_fraction(keep)))


def _diagram(e: pa.Table, c: pa.Table, grid: Grid) -> LinkageDiagram:
    def col(t: pa.Table, name: str, dtype: type) -> npt.NDArray[Any]:
        return np.ascontiguousarray(t.column(name).to_numpy(zero_copy_only=False), dtype=dtype)

    return LinkageDiagram(
        grid=grid,
        ix=col(e, "ix", np.int32),
        iy=col(e, "iy", np.int32),
        dir=col(e, "dir", np.uint8),
        votes=col(e, "votes", np.int64),
        persons=col(e, "persons", np.int64),
        linked=col(e, "linked", np.bool_),
        cell_ix=col(c, "ix", np.int32),
        cell_iy=col(c, "iy", np.int32),
        sightings=col(c, "sightings", np.int64),
        z_mean=col(c, "z_mean", np.float64),
    )


def epoch_diagram(edge_files: list[Path], cell_files: list[Path], *, grid: Grid, keep: float,
                  min_persons: int = 1) -> LinkageDiagram:
    """Sum daily vote tables over an epoch window and threshold them (paper §4, Fig. 8).

    Parameters
    ----------
    edge_files, cell_files : list of Path
        Daily Parquet tables written from :func:`day_votes` output.
    grid : Grid
    keep : float
        Fraction of voted edges kept (paper: 0.6 over 27 days).
    min_persons : int
        Privacy option: edges crossed by fewer estimated distinct persons are dropped before
        the threshold. Persons over the window are estimated from the OR of the daily
        ``pmask`` sketches (:func:`linear_count`), clamped to ``[max daily persons, sum of
        daily persons]``.
    """
    _keep_fraction(keep)
    if min_persons < 1:
        raise ConfigError(f"min_persons must be at least 1, got {min_persons}")
    for f in [*edge_files, *cell_files]:
        if not Path(f).is_file():
            raise InputError(f"{f}: daily vote table not found")
    con = _connect()
    try:
        if edge_files:
            e = _arrow(con, sql("linkage_epoch_edges"), {"files": [str(f) for f in edge_files]})
        else:
            e = EDGE_SCHEMA.empty_table().drop_columns(["pmask"])
        if cell_files:
            c = _arrow(con, sql("linkage_epoch_cells"), {"files": [str(f) for f in cell_files]})
        else:
            c = CELL_SCHEMA.empty_table()
    except duckdb.Error as exc:
        raise InputError(f"cannot read daily vote tables: {exc}") from None
    finally:
        con.close()
    return diagram_of_tables(e, c, grid=grid, keep=keep, min_persons=min_persons)


def sweep_max_vote(table: pa.Table, lls: Iterable[float], *, grid: Grid, lt: float,
                   max_speed: float | None = None) -> list[tuple[float, int]]:
    """Maximum link vote for each Linkage Length (paper Figure 6)."""
    prepared = prepare_sightings(table)
    out = []
    for ll in lls:
        acc = _run_table(prepared, grid=grid, lt=lt, ll=ll, max_speed=max_speed)
        edges, _ = acc.tables()
        v = edges.column("votes").to_numpy()
        out.append((float(ll), int(v.max()) if v.shape[0] else 0))
    return out


def settle_ll(curve: list[tuple[float, int]], *, tol: float = 0.1) -> float:
    """The LL where the max-vote curve settles (a principled stand-in for the paper's "by eye").

    The curve falls from its value at the smallest LL towards a floor. Let ``m_i`` be the max vote
    at ``LL_i`` (sorted by LL), ``m_0`` the first and ``m_end`` the smallest value at or beyond
    each point. The settle point is the smallest ``LL_i`` from which the remaining fall
    ``m_i - min_{j>=i} m_j`` is at most ``tol`` of the total fall ``m_0 - min_j m_j``, and no later
    point rises above ``m_i`` by more than that either: i.e. the curve stays within a band of
    ``tol`` times its total drop from there on.

    Examples
    --------
    >>> settle_ll([(0.0, 100), (0.2, 40), (0.4, 12), (0.6, 11), (0.8, 10)])
    0.4
    """
    if not curve:
        raise ConfigError("empty LL sweep")
    pts = sorted(curve)
    m = np.array([v for _, v in pts], dtype=np.float64)
    total = m[0] - m.min()
    if total <= 0:
        return pts[0][0]
    band = tol * total
    for i in range(len(pts)):
        rest = m[i:]
        if m[i] - rest.min() <= band and rest.max() - m[i] <= band:
            return pts[i][0]
    return pts[-1][0]
