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
1 = N, to ``(ix, iy+1)``). Besides ``votes`` the kernel counts ``persons``, the number of
distinct persons whose links cross the edge in this input, and ``pmask``: the bitwise OR over
those persons of ``1 << b(person)``, where ``b`` is the low 6 bits of DuckDB's 64-bit
``hash(person)`` (:func:`person_bit`). Persons reach the kernel as that 64-bit hash, not as
strings (exporting strings costs a third of the scan), so "distinct" is exact up to a 64-bit
hash collision (about 1e-15 for a day of thousands of persons). ``pmask`` is a 64-bit
*linear-counting* sketch (Whang et al. 1990): OR-ing the daily masks of an epoch gives the mask of
the union of the persons, and with ``Z`` zero bits the number of distinct persons is estimated as
``64·ln(64/Z)`` (see :func:`linear_count`). No person identifier is stored. With 64 bits the
estimate is good for a handful of persons (the privacy threshold use) and saturates at about 266;
the epoch count is clamped to the exact bounds [largest daily count, sum of daily counts].

``hash`` is DuckDB's; should a DuckDB upgrade ever change it, days computed before and after
would give a person two bits, which can only raise the estimate, never above the exact upper
bound.

Speed
-----
The whole per-sighting pass (order check, person change, anchor rule, traversal, hashed vote
counting, occupancy) is one numba kernel fed by DuckDB record batches (64 Ki rows), so a day file
is streamed and never held whole in memory. Measured on this 2-core machine (``make bench``):
about 10 M sightings per CPU-second end to end from zstd Parquet, DuckDB's decoding being most of
it; :func:`days_votes` runs two days side by side to use both cores.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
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
    "day_votes_on_grids",
    "days_votes",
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
    "window_of_days",
    "windows_of_days",
]

#: Rows per batch when an in-memory table is fed to the kernel.
BATCH_ROWS = 1 << 20
#: Rows per DuckDB record batch when a day file is streamed to the kernel.
SCAN_BATCH_ROWS = 1 << 16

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
def _exact_orient_sign(a1: float, a2: float, b1: float, b2: float, c1: float, c2: float,
                       d1: float, d2: float) -> int:
    """Exact sign of ``(a1 - a2)(b1 - b2) - (c1 - c2)(d1 - d2)`` via expansion arithmetic."""
    terms = np.empty(16, np.float64)
    ph, pl = _two_diff(a1, a2)
    qh, ql = _two_diff(b1, b2)
    rh, rl = _two_diff(c1, c2)
    sh, sl = _two_diff(d1, d2)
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

#: Empty-slot key; it would be cell (2**31 - 1, 2**31 - 1), which the kernel refuses.
_EMPTY = -1
#: Columns of the int64 value table (one row per cell, one cache line).
_V_E, _V_N, _P_E, _P_N, _L_E, _L_N, _M_E, _M_N, _SIGHT, _ZCNT = range(10)
_NCOL = 10
_CELL_LIMIT = (1 << 31) - 2


@numba.njit(cache=True)
def _alloc(cap: int) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64],
                              npt.NDArray[np.float64]]:
    keys = np.full(cap, _EMPTY, np.int64)
    iv = np.zeros((cap, _NCOL), np.int64)
    iv[:, _L_E] = -1
    iv[:, _L_N] = -1
    zs = np.zeros(cap, np.float64)
    return keys, iv, zs


@numba.njit(cache=True, inline="always")
def _key(ix: int, iy: int) -> int:
    return ((ix + _OFFSET32) << 32) | (iy + _OFFSET32)


@numba.njit(cache=True, inline="always")
def _home(key: int, mask: int) -> int:
    h = np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)
    return int(h >> np.uint64(32)) & mask


@numba.njit(cache=True)
def _grow(keys: npt.NDArray[np.int64], iv: npt.NDArray[np.int64],
          zs: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64],
                                                npt.NDArray[np.float64]]:
    cap = keys.shape[0] * 2
    nk, niv, nzs = _alloc(cap)
    mask = cap - 1
    for s in range(keys.shape[0]):
        if keys[s] != _EMPTY:
            i = _home(keys[s], mask)
            while nk[i] != _EMPTY:
                i = (i + 1) & mask
            nk[i] = keys[s]
            niv[i, :] = iv[s, :]
            nzs[i] = zs[s]
    return nk, niv, nzs


@numba.njit(cache=True, inline="always")
def _slot(keys: npt.NDArray[np.int64], meta: npt.NDArray[np.int64], ix: int, iy: int) -> int:
    """Slot of cell (ix, iy), inserted when new (the caller guarantees room)."""
    mask = keys.shape[0] - 1
    key = _key(ix, iy)
    i = _home(key, mask)
    while True:
        k = keys[i]
        if k == key:
            return i
        if k == _EMPTY:
            keys[i] = key
            meta[0] += 1
            return i
        i = (i + 1) & mask


# --------------------------------------------------------------------------------------------
# Person identity: the 64-bit person hash from SQL, a set of persons seen, the sketch bit.
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True, inline="always")
def _seen_before(seen: npt.NDArray[np.int64], meta: npt.NDArray[np.int64], pid: int) -> bool:
    """Insert person hash *pid* into the open-addressing set *seen*; True if it was there.

    Slot value 0 marks empty; the hash 0 itself is tracked in ``meta[2]``.
    """
    if pid == 0:
        was = meta[2] == 1
        meta[2] = 1
        return was
    mask = seen.shape[0] - 1
    i = _home(pid, mask)
    while True:
        k = seen[i]
        if k == pid:
            return True
        if k == 0:
            seen[i] = pid
            meta[1] += 1
            return False
        i = (i + 1) & mask


@numba.njit(cache=True)
def _grow_seen(seen: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    new = np.zeros(seen.shape[0] * 2, np.int64)
    mask = new.shape[0] - 1
    for k in seen:
        if k != 0:
            i = _home(k, mask)
            while new[i] != 0:
                i = (i + 1) & mask
            new[i] = k
    return new


@functools.lru_cache(maxsize=4096)
def person_bit(person: str) -> int:
    """Return the sketch bit index (0..63) of a person identifier (as the kernel computes it).

    It is the low 6 bits of DuckDB's 64-bit ``hash(person)``, the person key the SQL jobs hand
    to the kernel (``jobs/linkage_person_hash.sql``).

    Examples
    --------
    >>> 0 <= person_bit("a1b2c3d4e5f60718") < 64
    True
    """
    con = _connect()
    try:
        row = con.execute(sql("linkage_person_hash"), [person]).fetchone()
    finally:
        con.close()
    assert row is not None
    return int(row[0]) & 63


# --------------------------------------------------------------------------------------------
# The fused kernel.
# --------------------------------------------------------------------------------------------

# carry_i: 0 active, 1 person id (run counter), 2 anchor t, 3 prev t, 4 person bit, 5 last raw t,
#          6/7 anchor cell, 8/9 prev cell
# carry_f: 0 anchor x, 1 anchor y, 2 prev x, 3 prev y, 4 anchor u, 5 anchor v, 6 prev u, 7 prev v
# stats:   0 sightings, 1 links, 2 segments, 3 (1 + row of a cell out of range), 4 edge votes,
#          5 persons, 6 (1 + row of the first order violation in the last batch, 0 if sorted),
#          7 duplicates of (person, t) skipped


@numba.njit(cache=True, nogil=True)
def _kernel(
    start: int,
    person: npt.NDArray[np.int64],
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
    keys: npt.NDArray[np.int64],
    iv: npt.NDArray[np.int64],
    zs: npt.NDArray[np.float64],
    meta: npt.NDArray[np.int64],
    seen: npt.NDArray[np.int64],
    carry_i: npt.NDArray[np.int64],
    carry_f: npt.NDArray[np.float64],
    stats: npt.NDArray[np.int64],
    links_out: npt.NDArray[np.int64],
    nlinks: int,
) -> tuple[int, int]:
    """Run rows ``start..`` of a batch; returns (row to resume at, links recorded so far).

    Stops early, before touching row ``i``, when the table might not have room for the cells that
    row can add; the caller grows the table and resumes at ``i``.
    """
    n = t.shape[0]
    cap = keys.shape[0]
    active = carry_i[0]
    pid = carry_i[1]
    at = carry_i[2]
    pt = carry_i[3]
    pbit = carry_i[4]
    rawt = carry_i[5]
    akx = carry_i[6]
    aky = carry_i[7]
    pkx = carry_i[8]
    pky = carry_i[9]
    ax = carry_f[0]
    ay = carry_f[1]
    px = carry_f[2]
    py = carry_f[3]
    au = carry_f[4]
    av = carry_f[5]
    pu = carry_f[6]
    pv = carry_f[7]
    cap_links = links_out.shape[0]
    stop = n
    last_cx = _CELL_LIMIT + 1  # no cell: forces the first lookup
    last_cy = _CELL_LIMIT + 1
    last_s = 0
    for i in range(start, n):
        ti = t[i]
        hp = person[i]
        new_person = (first_new or active == 0) if i == 0 else hp != person[i - 1]
        if new_person and (meta[1] + 2) * 2 > seen.shape[0]:
            stop = i
            break
        if not new_person and ti <= rawt:
            if ti == rawt:  # a duplicate of (person, t): the first (in file order) is kept
                stats[7] += 1
                continue
            stats[6] = i + 1
            stop = i
            break
        xi = x[i]
        yi = y[i]
        ui = (xi - ox) / cell
        vi = (yi - oy) / cell
        fu = math.floor(ui)
        fv = math.floor(vi)
        if not (-_CELL_LIMIT <= fu <= _CELL_LIMIT and -_CELL_LIMIT <= fv <= _CELL_LIMIT):
            stats[3] = i + 1
            stop = i
            break
        cix = int(fu)
        ciy = int(fv)
        need = 1
        if not new_person:
            need += max(abs(cix - akx) + abs(ciy - aky), abs(cix - pkx) + abs(ciy - pky))
        if (meta[0] + need) * 2 > cap:
            stop = i
            break
        # ---- from here on row i is committed ----
        if new_person:
            if _seen_before(seen, meta, hp):  # the person's rows are not contiguous
                stats[6] = i + 1
                stop = i
                break
            pid += 1
            pbit = hp & 63
            active = 1
            stats[5] += 1
        rawt = ti
        if cix != last_cx or ciy != last_cy:  # sightings cluster: skip the lookup when unchanged
            last_s = _slot(keys, meta, cix, ciy)
            last_cx = cix
            last_cy = ciy
        s = last_s
        iv[s, _SIGHT] += 1
        zi = z[i]
        if not math.isnan(zi):
            zs[s] += zi
            iv[s, _ZCNT] += 1
        stats[0] += 1
        # ---- the anchor rule (paper §4) ----
        afresh = new_person
        if not afresh and ti - at >= lt_us:
            # the anchor is too old: the previous sighting becomes the anchor
            at, ax, ay, au, av, akx, aky = pt, px, py, pu, pv, pkx, pky
            afresh = ti - at >= lt_us  # still too old: a real gap
        if afresh:  # a new person or a gap: a new segment starts at s, anchor and previous
            at, ax, ay, au, av, akx, aky = ti, xi, yi, ui, vi, cix, ciy
            pt, px, py, pu, pv, pkx, pky = ti, xi, yi, ui, vi, cix, ciy
            stats[2] += 1
            continue
        dx = xi - ax
        dy = yi - ay
        if math.sqrt(dx * dx + dy * dy) > ll:
            # ---- link(anchor, s): Amanatides–Woo over the cell edges crossed ----
            stats[1] += 1
            if nlinks < cap_links:
                links_out[nlinks, 0] = pid
                links_out[nlinks, 1] = at
                links_out[nlinks, 2] = ti
                nlinks += 1
            kx = akx
            ky = aky
            nx = abs(cix - kx)
            ny = abs(ciy - ky)
            sx = 1 if cix > kx else -1
            sy = 1 if ciy > ky else -1
            sxy = sx * sy
            while nx > 0 or ny > 0:
                if nx > 0 and ny > 0:
                    lx = kx + 1 if sx > 0 else kx
                    ly = ky + 1 if sy > 0 else ky
                    takex = _orient_sign(float(lx), float(ly), au, av, ui, vi) * sxy <= 0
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
                es = _slot(keys, meta, ex, ey)
                iv[es, _V_E + d] += 1
                stats[4] += 1
                if iv[es, _L_E + d] != pid:
                    iv[es, _L_E + d] = pid
                    iv[es, _P_E + d] += 1
                    iv[es, _M_E + d] |= np.int64(1) << np.int64(pbit)
            at, ax, ay, au, av, akx, aky = ti, xi, yi, ui, vi, cix, ciy
        pt, px, py, pu, pv, pkx, pky = ti, xi, yi, ui, vi, cix, ciy
    carry_i[0] = active
    carry_i[1] = pid
    carry_i[2] = at
    carry_i[3] = pt
    carry_i[4] = pbit
    carry_i[5] = rawt
    carry_i[6] = akx
    carry_i[7] = aky
    carry_i[8] = pkx
    carry_i[9] = pky
    carry_f[0] = ax
    carry_f[1] = ay
    carry_f[2] = px
    carry_f[3] = py
    carry_f[4] = au
    carry_f[5] = av
    carry_f[6] = pu
    carry_f[7] = pv
    return stop, nlinks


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
    duplicates: int


def _lt_us(lt: float) -> int:
    if not math.isfinite(lt) or lt <= 0:
        raise ConfigError(f"linkage time LT must be a positive number of seconds, got {lt!r}")
    return round(lt * 1e6)


def _check_params(grid: Grid, ll: float, max_speed: float | None) -> None:
    if not (math.isfinite(grid.cell) and grid.cell > 0):
        raise ConfigError(f"cell size must be positive, got {grid.cell!r}")
    if not (math.isfinite(grid.ox) and math.isfinite(grid.oy)):
        raise ConfigError(f"grid origin must be finite, got ({grid.ox!r}, {grid.oy!r})")
    if not math.isfinite(grid.angle_deg):
        raise ConfigError(f"linkage.angle_deg must be finite, got {grid.angle_deg!r}")
    if not (math.isfinite(ll) and ll >= 0):
        raise ConfigError(f"linkage length LL must be a non-negative number of metres, got {ll!r}")
    if max_speed is not None and not (math.isfinite(max_speed) and max_speed > 0):
        raise ConfigError(f"--max-speed must be a positive speed in m/s, got {max_speed!r}")


class VoteAccumulator:
    """Feed sorted (person, t) record batches through the fused kernel; collect votes and cells.

    Batches must hold the columns ``pkey`` (uint64/int64 ``hash(person)`` from SQL), ``t_us``
    (int64 microseconds or timestamp[us]), ``x``, ``y`` (float64, no nulls) and ``z`` (float64,
    nullable), with each person's rows contiguous and in time order across the whole stream (a
    person may continue from one batch into the next). The kernel checks both and raises
    :class:`~treadmap.errors.InputError` otherwise.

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
        self._keys, self._iv, self._zs = _alloc(1 << 12)
        self._meta = np.zeros(3, np.int64)  # cells used, persons seen, hash-0 person seen
        self._seen = np.zeros(1 << 8, np.int64)
        self._rows = 0
        self._last_key: int | None = None
        self._ci = np.zeros(10, np.int64)
        self._ci[1] = -1
        self._cf = np.zeros(8, np.float64)
        self._stats = np.zeros(8, np.int64)
        self._links = np.zeros((record_links, 3), np.int64)
        self._nlinks = 0

    def feed(self, batch: pa.RecordBatch | pa.Table) -> None:
        """Run the kernel over one batch (sorted, continuing the previous batch's order)."""
        if batch.num_rows == 0:
            return
        pkey = _np(batch.column("pkey"), np.int64)
        n = pkey.shape[0]
        first_new = self._last_key is None or int(pkey[0]) != self._last_key
        t = _np(batch.column("t_us"), np.int64)
        grid = self.grid
        # the kernel works in the grid's frame (cells along its axes); distances are the same
        x, y = grid.to_grid(_np(batch.column("x"), np.float64), _np(batch.column("y"), np.float64))
        x, y = np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(y, dtype=np.float64)
        z = _np(batch.column("z"), np.float64, fill=np.nan)
        start = 0
        while True:
            start, self._nlinks = _kernel(
                start, pkey, first_new, t, x, y, z, self.lt_us, self.ll,
                float(grid.ox), float(grid.oy), float(grid.cell),
                self._keys, self._iv, self._zs, self._meta, self._seen, self._ci, self._cf,
                self._stats, self._links, self._nlinks,
            )
            if self._stats[6]:
                row = self._rows + int(self._stats[6]) - 1
                raise InputError(f"sightings not sorted by (person, t) at row {row}: a person's "
                                 "rows must be contiguous and in time order")
            if self._stats[3]:
                k = int(self._stats[3]) - 1
                raise InputError(f"row {self._rows + k}: position ({x[k]!r}, {y[k]!r}) is "
                                 "outside the representable cell range of the grid")
            if start >= n:
                break
            if (self._meta[1] + 2) * 2 > self._seen.shape[0]:
                self._seen = _grow_seen(self._seen)
            else:
                self._keys, self._iv, self._zs = _grow(self._keys, self._iv, self._zs)
        self._last_key = int(pkey[n - 1])
        self._rows += n

    @property
    def stats(self) -> LinkStats:
        """Counters so far."""
        s = self._stats
        return LinkStats(int(s[0]), int(s[1]), int(s[2]), int(s[4]), int(s[5]), int(s[7]))

    @property
    def links(self) -> npt.NDArray[np.int64]:
        """Recorded links ``(person run id, anchor t_us, sighting t_us)``."""
        return self._links[: self._nlinks].copy()

    def tables(self) -> tuple[pa.Table, pa.Table]:
        """Return ``(edges, cells)`` sorted by (ix, iy, dir) and (ix, iy)."""
        used = self._keys != _EMPTY
        keys = self._keys[used]
        ix = ((keys >> 32) - _OFFSET32).astype(np.int32)
        iy = ((keys & 0xFFFFFFFF) - _OFFSET32).astype(np.int32)
        order = np.lexsort((iy, ix))
        ix, iy = ix[order], iy[order]
        iv = self._iv[used][order]
        # interleave E (dir 0) and N (dir 1) per cell: (ix, iy, 0) < (ix, iy, 1)
        eix = np.repeat(ix, 2)
        eiy = np.repeat(iy, 2)
        edir = np.tile(np.array([0, 1], np.int8), ix.shape[0])
        ev = iv[:, _V_E : _V_N + 1].reshape(-1)
        keep = ev > 0
        edges = pa.table(
            [pa.array(eix[keep]), pa.array(eiy[keep]), pa.array(edir[keep]), pa.array(ev[keep]),
             pa.array(iv[:, _P_E : _P_N + 1].reshape(-1)[keep]),
             pa.array(iv[:, _M_E : _M_N + 1].reshape(-1)[keep])],
            schema=EDGE_SCHEMA,
        )
        occ = iv[:, _SIGHT] > 0
        cells = pa.table(
            [pa.array(ix[occ]), pa.array(iy[occ]), pa.array(iv[occ, _SIGHT]),
             pa.array(self._zs[used][order][occ]), pa.array(iv[occ, _ZCNT])],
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
    if pa.types.is_uint64(col.type):
        return np.ascontiguousarray(col.to_numpy(zero_copy_only=False)).view(np.int64)
    if pa.types.is_timestamp(col.type):
        if col.type.unit != "us":
            col = pc.cast(col, pa.timestamp("us", tz=col.type.tz))
        col = col.view(pa.int64())
    arr = col.to_numpy(zero_copy_only=False)
    return np.ascontiguousarray(arr, dtype=dtype)


# --------------------------------------------------------------------------------------------
# Inputs: archive day files and in-memory tables, via the SQL jobs.
# --------------------------------------------------------------------------------------------


def _connect() -> duckdb.DuckDBPyConnection:
    con = duckdb.connect()
    con.execute("SET TimeZone = 'UTC'")  # naive timestamps are UTC, as in the archive
    con.execute("SET enable_progress_bar = false")  # the CLI draws its own (rich)
    return con


def _stream(con: duckdb.DuckDBPyConnection, query: str, params: dict[str, Any],
            batch_rows: int = SCAN_BATCH_ROWS) -> Iterator[pa.RecordBatch]:
    """Stream a query's result as Arrow record batches (DuckDB's record batch reader).

    DuckDB runs the scan on its own threads ahead of the consumer; small batches (64 Ki rows,
    a few MB) stay in cache and keep memory flat. Measured here, a helper thread that prefetches
    batches for the GIL-free kernel only added overhead.
    """
    yield from con.sql(query, params=params).to_arrow_reader(batch_rows)


def _arrow(con: duckdb.DuckDBPyConnection, query: str,
           params: dict[str, Any] | None = None) -> pa.Table:
    return con.sql(query, params=params or None).to_arrow_table()


def day_votes(path: Path, *, grid: Grid, lt: float, ll: float,
              max_speed: float | None = None,
              single_thread: bool = False) -> tuple[pa.Table, pa.Table]:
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
    single_thread : bool
        Scan with one DuckDB thread (used by :func:`days_votes`, which runs days side by side).

    Returns
    -------
    edges, cells : pyarrow.Table
        ``edges``: ix int32, iy int32, dir int8 (0 = E, 1 = N), votes, persons, pmask (int64);
        ``cells``: ix, iy, sightings, z_sum, z_count.
    """
    return day_votes_on_grids(path, grids=[grid], lt=lt, ll=ll, max_speed=max_speed,
                              single_thread=single_thread)[0]


def day_votes_on_grids(path: Path, *, grids: Sequence[Grid], lt: float, ll: float,
                       max_speed: float | None = None,
                       single_thread: bool = False) -> list[tuple[pa.Table, pa.Table]]:
    """:func:`day_votes` of one day file on each of *grids* (the refresh's cell phases), from
    one scan of the file: each record batch is fed to one accumulator per grid."""
    for grid in grids:
        _check_params(grid, ll, max_speed)
    accs = [VoteAccumulator(grid=grid, lt=lt, ll=ll) for grid in grids]
    if not Path(path).is_file():
        raise InputError(f"{path}: archive day file not found")
    con = _connect()
    if single_thread:
        con.execute("SET threads = 1")
    try:
        if max_speed is None:
            batches: Iterable[pa.RecordBatch] = _stream(con, sql("linkage_day_scan"),
                                                        {"path": str(path)})
        else:
            day = _arrow(con, sql("linkage_day_scan"), {"path": str(path)})
            batches = drop_speed_outliers(day, max_speed=max_speed).to_batches(BATCH_ROWS)
        for batch in batches:
            for acc in accs:
                acc.feed(batch)
    except duckdb.Error as exc:
        raise InputError(f"{path}: cannot read archive day file: {exc}") from None
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    finally:
        con.close()
    return [acc.tables() for acc in accs]


def days_votes(paths: Sequence[Path], *, grid: Grid, lt: float, ll: float,
               workers: int = 2) -> list[tuple[pa.Table, pa.Table]]:
    """:func:`day_votes` of several day files, *workers* of them at a time (threads).

    The kernel releases the GIL, so with one single-threaded DuckDB scan per day, *workers* days
    in flight keep that many cores busy (scan and kernel of one day alternate in its thread);
    this took ~12 % less CPU than two-thread scans of one day at a time. Results are in *paths*
    order and identical to calling :func:`day_votes` on each file.
    """
    if workers <= 1 or len(paths) <= 1:
        return [day_votes(p, grid=grid, lt=lt, ll=ll) for p in paths]
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="treadmap-votes") as pool:
        return list(pool.map(
            lambda p: day_votes(p, grid=grid, lt=lt, ll=ll, single_thread=True), paths))


#: Median absolute value of a second difference of independent N(0, s²) errors, in units of s:
#: ``0.6745 * sqrt(6)`` (the normal's quartile times the difference's standard deviation).
SECOND_DIFF_MAD = 0.674490 * math.sqrt(6.0)
#: Triples of sightings spanning longer than this (s) say little about the sensor.
NOISE_MAX_SPAN_S = 10.0
#: The two intervals of a triple may differ by this fraction of its span: sightings taken at
#: an even rate, so that a steady walk has no second difference.
NOISE_EVEN = 0.1
#: Rows of a day file the noise is read from: a median of this many triples is exact to a few
#: tenths of a per cent, and the window's sort stays small.
NOISE_ROWS = 500_000


@dataclass(frozen=True, slots=True)
class NoiseEstimate:
    """Per-axis positioning noise of some sightings (:func:`day_noise`).

    ``sigma_m`` is the standard deviation of one coordinate's error (metres), NaN when no
    triple was usable; ``triples`` counts the sighting triples it was read from.
    """

    sigma_m: float
    triples: int


def day_noise(path: Path) -> NoiseEstimate:
    """The positioning noise of one archive day file, from its sightings' second differences.

    For each person, every three consecutive sightings at an even rate (``jobs/linkage_noise
    .sql``, over the file's first :data:`NOISE_ROWS` rows) give ``x[k-1] - 2 x[k] + x[k+1]``
    (and the same in y). Sitting, standing or walking at a steady pace the person's own motion
    barely changes it, so its median absolute value is the sensor's: :data:`SECOND_DIFF_MAD`
    times the standard deviation of the error. The median ignores the minority of triples
    where people turn or start. Topology needs this: noise widens every lane
    (:func:`treadmap.topology.walked.walked_floor`).

    Raises :class:`~treadmap.errors.InputError` naming the file when it cannot be read.
    """
    if not Path(path).is_file():
        raise InputError(f"{path}: archive day file not found")
    con = _connect()
    try:
        row = con.execute(sql("linkage_noise"), {
            "path": str(path), "max_rows": NOISE_ROWS, "max_span": NOISE_MAX_SPAN_S,
            "even": NOISE_EVEN}).fetchall()[0]
    except duckdb.Error as exc:
        raise InputError(f"{path}: cannot read archive day file: {exc}") from None
    finally:
        con.close()
    mad_x, mad_y, n = row
    if not n or mad_x is None or mad_y is None:
        return NoiseEstimate(float("nan"), 0)
    return NoiseEstimate(float(mad_x + mad_y) / 2.0 / SECOND_DIFF_MAD, int(n))


def epoch_noise(days: Sequence[NoiseEstimate]) -> float:
    """The noise of an epoch from its days' estimates: the root mean square of their
    ``sigma_m`` weighted by triples (NaN when no day has one).

    >>> round(epoch_noise([NoiseEstimate(0.1, 300), NoiseEstimate(0.2, 100),
    ...                    NoiseEstimate(float("nan"), 0)]), 4)
    0.1323
    """
    known = [(d.sigma_m, d.triples) for d in days if d.triples > 0 and math.isfinite(d.sigma_m)]
    if not known:
        return float("nan")
    w = sum(n for _, n in known)
    return math.sqrt(sum(s * s * n for s, n in known) / w)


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

    Rows are sorted by (person, t), ties in the table's order, so that of several rows with the
    same (person, t) the kernel keeps the first and skips the others (counted in
    :attr:`LinkStats.duplicates`). ``t`` may be a timestamp or epoch seconds (rounded to
    microseconds).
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

    view = pa.table({"person": prepared.column("pkey"), "t": prepared.column("t_us"),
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
        t = math.radians(grid.angle_deg)
        return _arrow(con, sql("linkage_occupancy"),
                      {"ox": float(grid.ox), "oy": float(grid.oy), "cell": float(grid.cell),
                       "cos": math.cos(t), "sin": math.sin(t)})
    finally:
        con.close()


#: Headings within this many degrees either side count towards a bin's share
#: (:func:`walking_angle`): lanes wander by a few degrees along a corridor.
HEADING_SPREAD_DEG = 3


def walking_angle(table: pa.Table, *, lt: float) -> tuple[float, float]:
    """The heading people walk along most, modulo 90° and in [-45°, 45°)
    (``jobs/linkage_headings.sql``), and the share of the walked metres within
    ``HEADING_SPREAD_DEG`` of it.

    People walk along corridors, so in most buildings this is the angle of the main walls to
    the positioning frame: the angle for ``linkage.angle_deg``, which lays the cells along
    them. A share near ``(2·HEADING_SPREAD_DEG + 1) / 90`` (0.08) means no heading stands out.

    Examples
    --------
    >>> import datetime as dt
    >>> t0 = dt.datetime(2026, 1, 5, 9, tzinfo=dt.timezone.utc)
    >>> rows = [{"person": "a", "t": t0 + dt.timedelta(seconds=k), "x": 0.8 * k * 0.866,
    ...          "y": 0.8 * k * 0.5, "z": 1.2} for k in range(20)]
    >>> angle, share = walking_angle(pa.Table.from_pylist(rows), lt=5.0)
    >>> angle, share > 0.9
    (30.0, True)
    """
    return heading_of(heading_histogram(table, lt=lt))[:2]


def heading_histogram(table: pa.Table, *, lt: float) -> npt.NDArray[np.float64]:
    """Metres walked by heading modulo 90° (``jobs/linkage_headings.sql``): rows metres,
    metres · cos 4θ and metres · sin 4θ, columns the whole degrees 0–89. Histograms of
    several days add up (:func:`heading_of` reads them)."""
    prepared = prepare_sightings(table)
    con = _connect()
    try:
        con.register("prepared", prepared)
        hist = _arrow(con, sql("linkage_headings"), {"lt_us": _lt_us(lt)})
    finally:
        con.close()
    bins = np.asarray(hist.column("bin").to_pylist(), dtype=np.int64) % 90
    out = np.zeros((3, 90))
    for row, name in enumerate(("metres", "c4", "s4")):
        np.add.at(out[row], bins, np.asarray(hist.column(name).to_pylist(), dtype=np.float64))
    return out


def heading_of(hist: npt.NDArray[np.float64]) -> tuple[float, float, float]:
    """The heading walked most in a :func:`heading_histogram` (degrees in [-45°, 45°)), the
    share of the metres walked within ``HEADING_SPREAD_DEG`` of it, and the metres walked
    (0.0, 0.0, 0.0 for an empty histogram).

    Examples
    --------
    >>> hist = np.zeros((3, 90))
    >>> hist[:, 30] = 10.0, 10.0 * np.cos(np.radians(120.0)), 10.0 * np.sin(np.radians(120.0))
    >>> hist[0, 75] = 2.0
    >>> heading_of(hist)
    (30.0, 0.8333333333333334, 12.0)
    """
    metres, c4, s4 = hist
    total = float(metres.sum())
    if total <= 0.0:
        return 0.0, 0.0, 0.0
    ks = np.arange(-HEADING_SPREAD_DEG, HEADING_SPREAD_DEG + 1)
    near = np.array([metres[(b + ks) % 90].sum() for b in range(90)])
    best = int(np.argmax(near))  # ties: the smallest angle
    # the mean heading of the steps within the spread, on the circle of 90° (angles × 4)
    mean = np.degrees(np.arctan2(s4[(best + ks) % 90].sum(), c4[(best + ks) % 90].sum())) / 4.0
    # in [-45, 45): a frame a little off the walls reads as a small angle either way
    angle = round((float(mean) + 45.0) % 90.0 - 45.0, 1)
    return (-45.0 if angle >= 45.0 else angle) + 0.0, float(near[best]) / total, total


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
    >>> float(linear_count(0b1011)[0]) > 3.0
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


def window_of_days(sources: Sequence[Path | tuple[Path, Path]], *, grid: Grid, lt: float,
                   ll: float, keep: float, min_persons: int = 1,
                   advance: Callable[[], None] | None = None) -> LinkageDiagram:
    """The thresholded diagram of a window of days, votes cast now where raw sightings remain.

    Parameters
    ----------
    sources : sequence of Path or (Path, Path)
        Per day, an archive day file, voted here with *grid*, *lt* and *ll* (:func:`day_votes`;
        its tables go to a scratch directory removed on return), or the ``(edges, cells)``
        vote tables a day left when retention removed its raw sightings.
    grid : Grid
    lt, ll : float
        Linkage Time (s) and Linkage Length (m), paper §4.
    keep, min_persons
        As for :func:`epoch_diagram`, which sums and thresholds the days (paper Fig. 8).
    advance : callable, optional
        Called once per source, after it is voted or taken (a progress bar).

    Returns
    -------
    LinkageDiagram

    Raises
    ------
    InputError
        A day file or vote table is missing or damaged (named).
    """
    return windows_of_days([[s] if isinstance(s, tuple) else s for s in sources], grids=[grid],
                           lt=lt, ll=ll, keep=keep, min_persons=min_persons,
                           advance=advance)[0]


def windows_of_days(sources: Sequence[Path | Sequence[tuple[Path, Path]]], *,
                    grids: Sequence[Grid], lt: float, ll: float, keep: float,
                    min_persons: int = 1,
                    advance: Callable[[], None] | None = None) -> list[LinkageDiagram]:
    """:func:`window_of_days` on each of *grids* (the refresh's cell phases): a raw day is
    scanned once for all of them (:func:`day_votes_on_grids`).

    Parameters
    ----------
    sources : sequence of Path or sequence of (Path, Path)
        Per day, an archive day file, or the ``(edges, cells)`` vote tables it left, one pair
        per grid of *grids*.
    grids : sequence of Grid
    lt, ll, keep, min_persons, advance
        As for :func:`window_of_days`.

    Returns
    -------
    list of LinkageDiagram
        One per grid, in *grids* order.

    Raises
    ------
    InputError
        A day file or vote table is missing or damaged (named), or a day's stored votes do
        not cover every grid.
    """
    import tempfile

    import pyarrow.parquet as pq

    edge_files: list[list[Path]] = [[] for _ in grids]
    cell_files: list[list[Path]] = [[] for _ in grids]
    with tempfile.TemporaryDirectory(prefix="treadmap-window-") as tmpname:
        for k, src in enumerate(sources):
            if isinstance(src, str | os.PathLike):  # a raw day: voted here, once for all grids
                tables = day_votes_on_grids(Path(src), grids=grids, lt=lt, ll=ll)
                for g, (edges, cells) in enumerate(tables):
                    edge_files[g].append(Path(tmpname) / f"{k}-{g}-edges.parquet")
                    cell_files[g].append(Path(tmpname) / f"{k}-{g}-cells.parquet")
                    pq.write_table(edges, edge_files[g][-1])
                    pq.write_table(cells, cell_files[g][-1])
            else:
                if len(src) != len(grids):
                    where = Path(src[0][0]).parent if src else f"day {k + 1} of the window"
                    raise InputError(f"{where}: stored votes for {len(src)} grid(s), "
                                     f"{len(grids)} asked")
                for g, (edges_file, cells_file) in enumerate(src):
                    edge_files[g].append(Path(edges_file))
                    cell_files[g].append(Path(cells_file))
            if advance is not None:
                advance()
        return [epoch_diagram(edge_files[g], cell_files[g], grid=grid, keep=keep,
                              min_persons=min_persons) for g, grid in enumerate(grids)]


def sweep_max_vote(table: pa.Table, lls: Iterable[float], *, grid: Grid, lt: float,
                   max_speed: float | None = None,
                   on_step: Callable[[float, int], None] | None = None) -> list[tuple[float, int]]:
    """Maximum link vote for each Linkage Length (paper Figure 6).

    The table is sorted (and speed-filtered) once; *on_step* is called after each LL, e.g. to
    advance a progress bar.
    """
    prepared = prepare_sightings(table)
    if max_speed is not None:
        _check_params(grid, 0.0, max_speed)
        prepared = drop_speed_outliers(prepared, max_speed=max_speed)
    out = []
    for ll in lls:
        acc = _run_table(prepared, grid=grid, lt=lt, ll=ll, max_speed=None)
        edges, _ = acc.tables()
        v = edges.column("votes").to_numpy()
        out.append((float(ll), int(v.max()) if v.shape[0] else 0))
        if on_step is not None:
            on_step(*out[-1])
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
