"""Benchmark of the vote stage (issue 2, "Speed"): ``make bench`` or ``bench/bench_votes.py``.

Generates office-like sightings deterministically (200 people a day dwelling at desks and in
rooms with fidgeting drift and 3 cm noise, walking between rooms through 1 m doors and a corridor
at 1–1.4 m/s, 1 Hz, with random dropouts and dead spots) to 10 M and 50 M rows, written as
day-partitioned Parquet sorted by (person, t) with the archive's compression, cached under
``/tmp/treadmap-bench/``. Then, each size in its own subprocess (its peak RSS is that run's:
the high-water mark of its own memory, ``VmHWM``, as ``ru_maxrss`` keeps the parent's size
from before the exec), times :func:`treadmap.linkage.days_votes` over every day file (two
days in flight, each a DuckDB record-batch stream into the fused kernel) and prints
sightings/s, CPU seconds and peak RSS. The machine is shared, so the CPU-time figure is
printed too: wall time under load says little.

On 1 M rows it also times the implementations a researcher would write — a pandas groupby loop
with the anchor rule, the consecutive-pair LAG shortcut, and a movingpandas pipeline
(ObservationGapSplitter + MinDistanceGeneralizer) — and prints how many of their links differ
from the exact rule.
"""

# ruff: noqa: NPY002 - inside numba kernels the seeded legacy np.random API is the deterministic
# generator available in nopython mode (seeded per person-day with np.random.seed).
from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numba
import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.parquet as pq

from treadmap.ingest import ARCHIVE_COMPRESSION, ARCHIVE_ROW_GROUP

CACHE = Path(os.environ.get("TREADMAP_BENCH_CACHE", "/tmp/treadmap-bench"))
SIZES = (10_000_000, 50_000_000)
PERSONS_PER_DAY = 200
LT, LL, CELL = 5.0, 0.4, 0.3
GENERATOR_VERSION = 4

# Office floor: a corridor y in [12, 14] along x in [0, 40]; five 8 m rooms above and below.
ROOM_W, CORR_LO, CORR_HI, TOP = 8.0, 12.0, 14.0, 26.0


@numba.njit(cache=True)
def _room_box(room: int) -> tuple[float, float, float, float]:
    col = room % 5
    x0 = col * ROOM_W + 0.6
    x1 = (col + 1) * ROOM_W - 0.6
    if room < 5:
        return x0, 0.6, x1, CORR_LO - 0.6
    return x0, CORR_HI + 0.6, x1, TOP - 0.6


@numba.njit(cache=True)
def _door(room: int) -> tuple[float, float]:
    col = room % 5
    return col * ROOM_W + ROOM_W / 2, (CORR_LO if room < 5 else CORR_HI)


@numba.njit(cache=True)
def _person_day(seed: int, start_s: float, end_s: float, out_t: npt.NDArray[np.float64],
                out_x: npt.NDArray[np.float64], out_y: npt.NDArray[np.float64],
                out_z: npt.NDArray[np.float64]) -> int:
    """Sightings of one person for one day at 1 Hz; returns how many were written."""
    np.random.seed(seed)
    home = np.random.randint(0, 10)
    bx0, by0, bx1, by1 = _room_box(home)
    dx = bx0 + np.random.random() * (bx1 - bx0)
    dy = by0 + np.random.random() * (by1 - by0)
    n = 0
    t = start_s
    cx, cy = dx, dy
    gap_left = 0
    wp = np.empty((6, 2))
    while t < end_s and n < out_t.shape[0]:
        # dwell at the current place (desk: seated, elsewhere: standing)
        dwell = np.random.exponential(900.0 if (cx == dx and cy == dy) else 300.0)
        seated = cx == dx and cy == dy
        k = 0
        # fidgeting: an Ornstein-Uhlenbeck drift around the spot (sd 0.12 m, 30 s time
        # constant: leaning, turning the chair) under 3 cm positioning noise
        ou_x = 0.0
        ou_y = 0.0
        while k < dwell and t < end_s and n < out_t.shape[0]:
            ou_x += -ou_x / 30.0 + np.random.normal() * 0.12 * math.sqrt(2.0 / 30.0)
            ou_y += -ou_y / 30.0 + np.random.normal() * 0.12 * math.sqrt(2.0 / 30.0)
            if gap_left > 0:
                gap_left -= 1
            elif np.random.random() < 0.002:
                gap_left = np.random.randint(3, 90)
            else:
                out_t[n] = t
                out_x[n] = cx + ou_x + np.random.normal() * 0.03
                out_y[n] = cy + ou_y + np.random.normal() * 0.03
                out_z[n] = (1.0 if seated else 1.35) + np.random.normal() * 0.02
                n += 1
            t += 1.0
            k += 1
        # walk to another room (meeting, kitchen, a colleague) or back to the desk
        if seated:
            room = np.random.randint(0, 10)
            rx0, ry0, rx1, ry1 = _room_box(room)
            tx = rx0 + np.random.random() * (rx1 - rx0)
            ty = ry0 + np.random.random() * (ry1 - ry0)
        else:
            room = home
            tx, ty = dx, dy
        here = home if seated else -1
        if here < 0:  # which room are we in?
            col = min(4, int(cx // ROOM_W))
            here = col if cy < CORR_LO else col + 5
        d0x, d0y = _door(here)
        d1x, d1y = _door(room)
        d0x += (np.random.random() - 0.5) * 0.8  # 1 m doors, people spread over them
        d1x += (np.random.random() - 0.5) * 0.8
        lane = CORR_LO + 0.4 + np.random.random() * (CORR_HI - CORR_LO - 0.8)
        wp[0, 0], wp[0, 1] = cx, cy
        wp[1, 0], wp[1, 1] = d0x, d0y
        wp[2, 0], wp[2, 1] = d0x, lane
        wp[3, 0], wp[3, 1] = d1x, lane
        wp[4, 0], wp[4, 1] = d1x, d1y
        wp[5, 0], wp[5, 1] = tx, ty
        speed = 1.0 + 0.4 * np.random.random()
        for j in range(5):
            ax, ay = wp[j, 0], wp[j, 1]
            ex, ey = wp[j + 1, 0], wp[j + 1, 1]
            length = math.hypot(ex - ax, ey - ay)
            steps = int(length / speed) + 2  # two extra seconds: starting up and slowing down
            for s in range(steps):
                if t >= end_s or n >= out_t.shape[0]:
                    break
                # smooth start/stop: distance covered follows a smoothstep over the leg
                u = (s + 1) / steps
                f = u * u * (3.0 - 2.0 * u)
                if gap_left > 0:
                    gap_left -= 1
                elif np.random.random() < 0.01:
                    gap_left = np.random.randint(2, 12)  # a dead spot on the way
                else:
                    out_t[n] = t
                    out_x[n] = ax + f * (ex - ax) + np.random.normal() * 0.03
                    out_y[n] = ay + f * (ey - ay) + np.random.normal() * 0.03
                    out_z[n] = 1.35 + np.random.normal() * 0.02
                    n += 1
                t += 1.0
        cx, cy = tx, ty
    return n


def generate(rows: int, root: Path) -> list[Path]:
    """Write *rows* office-like sightings as ``root/day=YYYY-MM-DD/sightings.parquet``."""
    marker = root / "complete.json"
    done = json.loads(marker.read_text()) if marker.exists() else {}
    if (done.get("version"), done.get("compression")) == (GENERATOR_VERSION, ARCHIVE_COMPRESSION):
        return sorted(root.glob("day=*/sightings.parquet"))
    root.mkdir(parents=True, exist_ok=True)
    day0 = np.datetime64("2026-01-05T00:00:00", "us")
    total = 0
    day = 0
    files = []
    rng = np.random.default_rng(12345)
    ids = sorted({f"{v:016x}" for v in rng.integers(0, 2**63, size=4 * PERSONS_PER_DAY)})
    while total < rows:
        present = sorted(rng.choice(len(ids), size=PERSONS_PER_DAY, replace=False))
        cols: dict[str, list[Any]] = {"person": [], "t": [], "x": [], "y": [], "z": []}
        base = (day0 + np.timedelta64(day, "D")).astype("datetime64[us]").astype(np.int64)
        for p in present:
            cap = 12 * 3600
            t = np.empty(cap)
            x = np.empty(cap)
            y = np.empty(cap)
            z = np.empty(cap)
            start = 7.5 * 3600 + rng.random() * 2 * 3600
            n = _person_day(int(day * 100_003 + p), start, start + 8.5 * 3600, t, x, y, z)
            n = min(n, rows - total)
            cols["person"].append(np.full(n, ids[p], dtype=object))
            cols["t"].append(base + (t[:n] * 1e6).astype(np.int64))
            cols["x"].append(x[:n])
            cols["y"].append(y[:n])
            cols["z"].append(z[:n])
            total += n
            if total >= rows:
                break
        date = str((day0 + np.timedelta64(day, "D")).astype("datetime64[D]"))
        table = pa.table({
            "person": pa.array(np.concatenate(cols["person"]), pa.string()),
            "t": pa.array(np.concatenate(cols["t"]), pa.int64()).cast(pa.timestamp("us", tz="UTC")),
            "x": np.concatenate(cols["x"]),
            "y": np.concatenate(cols["y"]),
            "z": np.concatenate(cols["z"]),
            "floor": pa.nulls(sum(len(c) for c in cols["x"]), pa.string()),
        })
        out = root / f"day={date}" / "sightings.parquet"
        out.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, out, row_group_size=ARCHIVE_ROW_GROUP,
                       compression=ARCHIVE_COMPRESSION)
        files.append(out)
        day += 1
    marker.write_text(json.dumps({"version": GENERATOR_VERSION, "rows": total,
                                  "compression": ARCHIVE_COMPRESSION}))
    return files


# --------------------------------------------------------------------------------------------
def _peak_rss_kb() -> int:
    """This process's peak resident set (kB): ``VmHWM`` where Linux gives it, which a fork and
    exec start afresh, else ``ru_maxrss`` (which keeps the forking parent's size)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


# The measured run (in a subprocess per size)
# --------------------------------------------------------------------------------------------


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def run_votes(root: Path) -> dict[str, float]:
    """Time days_votes over every day file under *root*; returns figures as a dict."""
    from treadmap import linkage
    from treadmap.model import Grid

    grid = Grid(CELL)
    files = sorted(root.glob("day=*/sightings.parquet"))
    warm_file = root / "warmup.parquet"
    if not warm_file.exists():
        pq.write_table(pq.read_table(files[0]).slice(0, 10_000), warm_file)
    t0 = time.perf_counter()
    linkage.day_votes(warm_file, grid=grid, lt=LT, ll=LL)  # numba cache load, not timed
    warm = time.perf_counter() - t0
    rss_before = _peak_rss_kb()
    c0 = _cpu()
    t0 = time.perf_counter()
    rows = 0
    edges = 0
    for e, c in linkage.days_votes(files, grid=grid, lt=LT, ll=LL, workers=2):
        rows += int(np.sum(c.column("sightings").to_numpy()))
        edges += e.num_rows
    dt = time.perf_counter() - t0
    cpu = _cpu() - c0
    rss = _peak_rss_kb()
    # the refresh votes every day at [linkage] phases grids, from one scan per day
    # (pipeline.compute_daily_votes: two days side by side)
    from concurrent.futures import ThreadPoolExecutor

    from treadmap.config import LinkageSettings

    lk = LinkageSettings()
    grids = [lk.phase_grid(k) for k in range(lk.phases)]
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=2) as pool:
        list(pool.map(lambda f: linkage.day_votes_on_grids(f, grids=grids, lt=LT, ll=LL,
                                                           single_thread=True), files))
    dt_phases = time.perf_counter() - t0
    return {"rows": rows, "seconds": dt, "rate": rows / dt, "rss_mb": rss / 1024,
            "rss_before_mb": rss_before / 1024, "warm_s": warm, "days": len(files),
            "edges": edges, "cpu_s": cpu, "load": os.getloadavg()[0],
            "phases": len(grids), "phases_seconds": dt_phases, "phases_rate": rows / dt_phases}


# --------------------------------------------------------------------------------------------
# Baselines on 1 M rows
# --------------------------------------------------------------------------------------------


def _exact_links(df: Any) -> set[tuple[str, int, int]]:
    from treadmap import linkage
    from treadmap.model import Grid

    tab = pa.Table.from_pandas(df[["person", "t", "x", "y"]], preserve_index=False)
    links, prepared = linkage.links_of_table(tab, grid=Grid(CELL), lt=LT, ll=LL)
    persons = sorted(set(prepared.column("person").to_pylist()), key=str.encode)
    return {(persons[p], a, b) for p, a, b in links.tolist()}


def pandas_researcher(df: Any) -> tuple[Counter[tuple[int, int, int]], set[tuple[str, int, int]]]:
    """What a researcher would write: groupby person, loop with the anchor rule, a simple DDA."""
    votes: Counter[tuple[int, int, int]] = Counter()
    links = set()
    lt_us = int(LT * 1e6)
    for person, g in df.sort_values(["person", "t"]).groupby("person", sort=False):
        ts = g["t"].to_numpy().astype("datetime64[us]").astype(np.int64)  # naive UTC
        xs = g["x"].to_numpy()
        ys = g["y"].to_numpy()
        a = p = 0
        for i in range(1, len(ts)):
            if ts[i] - ts[a] >= lt_us:
                a = p
                if ts[i] - ts[a] >= lt_us:
                    a = p = i
                    continue
            if math.hypot(xs[i] - xs[a], ys[i] - ys[a]) > LL:
                links.add((person, int(ts[a]), int(ts[i])))
                # walk the cells along the segment in small steps
                ax, ay, bx, by = xs[a], ys[a], xs[i], ys[i]
                n = int(math.hypot(bx - ax, by - ay) / (CELL / 10)) + 1
                cx, cy = math.floor(ax / CELL), math.floor(ay / CELL)
                for k in range(1, n + 1):
                    f = k / n
                    nx = math.floor((ax + f * (bx - ax)) / CELL)
                    ny = math.floor((ay + f * (by - ay)) / CELL)
                    if nx != cx:
                        votes[(min(cx, nx), cy, 0)] += 1
                        cx = nx
                    if ny != cy:
                        votes[(cx, min(cy, ny), 1)] += 1
                        cy = ny
                a = i
            p = i
    return votes, links


def lag_shortcut(df: Any) -> set[tuple[str, int, int]]:
    """The consecutive-pair LAG shortcut: link s to the previous sighting when dt < LT, d > LL."""
    d = df.sort_values(["person", "t"]).copy()
    d["t_us"] = d["t"].to_numpy().astype("datetime64[us]").astype(np.int64)
    g = d.groupby("person", sort=False)
    pt, px, py = g["t_us"].shift(), g["x"].shift(), g["y"].shift()
    ok = (d["t_us"] - pt < LT * 1e6) & (np.hypot(d["x"] - px, d["y"] - py) > LL)
    sel = d[ok.to_numpy()]
    return set(zip(sel["person"], pt[ok].astype(np.int64), sel["t_us"], strict=True))


def movingpandas_pipeline(df: Any) -> set[tuple[str, int, int]]:
    """ObservationGapSplitter(LT) + MinDistanceGeneralizer(LL): consecutive kept points link.

    Coordinates are metres, declared as a projected CRS (EPSG:3857) so distances are planar.
    """
    import warnings
    from datetime import timedelta

    import geopandas as gpd
    import movingpandas as mpd

    warnings.filterwarnings("ignore")
    gdf = gpd.GeoDataFrame(df[["person", "t"]].copy(),
                           geometry=gpd.points_from_xy(df["x"], df["y"]), crs="EPSG:3857")
    gdf["who"] = gdf["person"]  # the splitter rewrites the id column with segment ids
    tc = mpd.TrajectoryCollection(gdf, "person", t="t")
    tc = mpd.ObservationGapSplitter(tc).split(gap=timedelta(seconds=LT))
    tc = mpd.MinDistanceGeneralizer(tc).generalize(tolerance=LL)
    links = set()
    for traj in tc.trajectories:
        person = traj.df["who"].iloc[0]
        ts = traj.df.index.to_numpy().astype("datetime64[us]").astype(np.int64)
        links.update((person, int(ts[i]), int(ts[i + 1])) for i in range(len(ts) - 1))
    return links


def _diff(theirs: set[Any], exact: set[Any]) -> str:
    sym = len(theirs ^ exact)
    return (f"{sym / max(len(exact), 1):6.1%} of the exact rule's {len(exact):,} links differ "
            f"({len(exact - theirs):,} missing, {len(theirs - exact):,} extra)")


def baselines(files: list[Path], rows: int = 1_000_000) -> None:
    """Time the pandas / LAG / movingpandas versions on the first *rows* sightings of a day."""
    import pandas as pd

    from treadmap import linkage
    from treadmap.model import Grid

    sub = files[0].parent.parent / f"first-{rows}.parquet"
    if not sub.exists():
        pq.write_table(pq.read_table(files[0]).slice(0, rows), sub)
    warm = files[0].parent.parent / "warmup.parquet"
    linkage.day_votes(warm if warm.exists() else sub, grid=Grid(CELL), lt=LT, ll=LL)
    t0 = time.perf_counter()
    linkage.day_votes(sub, grid=Grid(CELL), lt=LT, ll=LL)
    ours = time.perf_counter() - t0
    df = pq.read_table(sub).to_pandas()
    df["t"] = pd.to_datetime(df["t"], utc=True).dt.tz_localize(None)
    t0 = time.perf_counter()
    exact = _exact_links(df)
    ours_mem = time.perf_counter() - t0
    print(f"  {rows:,} rows: ours from Parquet (day_votes) {ours:.3f} s = "
          f"{rows / ours / 1e6:.1f} M rows/s; in memory (SQL sort, then kernel) "
          f"{ours_mem:.3f} s", flush=True)
    t0 = time.perf_counter()
    _, links = pandas_researcher(df)
    tp = time.perf_counter() - t0
    print(f"  pandas groupby loop:   {tp:8.2f} s = {rows / tp / 1e6:5.2f} M rows/s, "
          f"{tp / ours:6.0f}x slower; {_diff(links, exact)}", flush=True)
    t0 = time.perf_counter()
    lag = lag_shortcut(df)
    tl = time.perf_counter() - t0
    print(f"  LAG shortcut (pandas): {tl:8.2f} s = {rows / tl / 1e6:5.2f} M rows/s, "
          f"{tl / ours:6.0f}x slower; {_diff(lag, exact)}", flush=True)
    try:
        t0 = time.perf_counter()
        mp = movingpandas_pipeline(df)
        tm = time.perf_counter() - t0
        print(f"  movingpandas:          {tm:8.2f} s = {rows / tm / 1e6:5.2f} M rows/s, "
              f"{tm / ours:6.0f}x slower; {_diff(mp, exact)}", flush=True)
    except ImportError as exc:
        print(f"  movingpandas: not installed ({exc})")


def main() -> None:
    """Generate (cached), measure each size in a subprocess, then the 1 M-row baselines."""
    for rows in SIZES:
        root = CACHE / f"rows={rows}"
        t0 = time.perf_counter()
        files = generate(rows, root)
        print(f"data: {rows:,} rows in {len(files)} day files under {root} "
              f"({time.perf_counter() - t0:.1f} s to generate or find)", flush=True)
        out = subprocess.run([sys.executable, __file__, "--run", str(root)], check=True,
                             capture_output=True, text=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        goal = "OK" if r["rate"] >= 15e6 else "below goal"
        print(f"  vote stage end to end from Parquet: {r['rows']:,} sightings in "
              f"{r['seconds']:.2f} s = {r['rate'] / 1e6:.1f} M sightings/s (goal >= 15: {goal}); "
              f"peak RSS {r['rss_mb']:.0f} MB (goal < 3072 MB at 50 M); {r['days']} days",
              flush=True)
        print(f"  CPU time {r['cpu_s']:.2f} s = {r['rows'] / r['cpu_s'] / 1e6:.1f} M sightings per "
              f"CPU-second (x2 cores = {2 * r['rows'] / r['cpu_s'] / 1e6:.1f} M/s with the machine "
              f"to itself); load average during the run {r['load']:.1f}; numba cache load "
              f"{r['warm_s']:.1f} s not timed", flush=True)
        print(f"  the refresh's votes at its {r['phases']} cell phases (one scan per day, a "
              f"kernel pass per grid): {r['phases_seconds']:.2f} s = "
              f"{r['phases_rate'] / 1e6:.1f} M sightings/s", flush=True)
    baselines(generate(SIZES[0], CACHE / f"rows={SIZES[0]}"))


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--run":
        print(json.dumps(run_votes(Path(sys.argv[2]))))
    else:
        main()
