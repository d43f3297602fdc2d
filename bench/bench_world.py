"""Benchmark of the world model (issue 5): publish a large epoch, then time ``can_reach``.

Goals: publish an epoch of 1,000 spaces / 2,000 doorways / 10,000 waypoints in under 5 s;
``can_reach`` median under 10 ms and p99 under 50 ms on it (warm server). The building is
generated deterministically (a 40 × 25 grid of 4 m rooms, doorways between neighbours plus a
second door on some walls, ten backbone waypoints per room). Runs its own managed Neo4j on a
temporary state directory; "warm" means after three publishes of the same size (the first,
on a cold JVM and an empty database, is reported too). On this shared 2-core machine the
figures depend strongly on what else runs: the load average is printed with them.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from shapely.geometry import LineString, box

from treadmap import server, world
from treadmap.config import load_settings
from treadmap.model import BackbonePath, Doorway, Region, Topology, Waypoint

NX, NY, SIZE = 40, 25, 4.0
N_DOORWAYS, WP_PER_SPACE = 2000, 10


def building(seed: int = 5) -> Topology:
    """1,000 spaces, 2,000 doorways, 10,000 waypoints (+ backbone paths), deterministic."""
    rng = np.random.default_rng(seed)

    def sid(i: int, j: int) -> str:
        return f"s{i:02d}_{j:02d}"

    regions = [Region(sid(i, j), box(i * SIZE, j * SIZE, (i + 1) * SIZE, (j + 1) * SIZE),
                      SIZE * SIZE, "corridor" if j % 5 == 0 else "room",
                      f"Room {i}-{j}" if (i + j) % 7 == 0 else None)
               for j in range(NY) for i in range(NX)]
    walls = [((i, j), (i + 1, j)) for j in range(NY) for i in range(NX - 1)]
    walls += [((i, j), (i, j + 1)) for j in range(NY - 1) for i in range(NX)]
    extra = rng.choice(len(walls), size=N_DOORWAYS - len(walls), replace=False)
    chosen = walls + [walls[k] for k in sorted(extra)]
    doorways = []
    for n, ((i, j), (k, m)) in enumerate(chosen):
        t = float(rng.uniform(0.8, SIZE - 0.8))
        if k == i + 1:
            x = (i + 1) * SIZE
            line = LineString([(x, j * SIZE + t - 0.45), (x, j * SIZE + t + 0.45)])
        else:
            y = (j + 1) * SIZE
            line = LineString([(i * SIZE + t - 0.45, y), (i * SIZE + t + 0.45, y)])
        doorways.append(Doorway(f"d{n:04d}", line, 0.9, 0.45, (sid(i, j), sid(k, m)),
                                float(rng.uniform(0.5, 1.0))))
    waypoints, paths = [], []
    for j in range(NY):
        for i in range(NX):
            ids = []
            for q in range(WP_PER_SPACE):
                wid = f"w{i:02d}_{j:02d}_{q}"
                ids.append(wid)
                a = 2 * np.pi * q / WP_PER_SPACE
                waypoints.append(Waypoint(wid, i * SIZE + 2 + 1.2 * float(np.cos(a)),
                                          j * SIZE + 2 + 1.2 * float(np.sin(a)), 1.0, sid(i, j)))
            for q in range(WP_PER_SPACE - 1):
                paths.append(BackbonePath(ids[q], ids[q + 1], 0.75, 0.9))
    for d in doorways:
        a, b = d.connects
        paths.append(BackbonePath(f"w{a[1:]}_0", f"w{b[1:]}_0", SIZE, 0.45))
    return Topology(regions, doorways, [], waypoints, paths)


def main() -> None:
    topo = building()
    print(f"building: {len(topo.regions)} spaces, {len(topo.doorways)} doorways, "
          f"{len(topo.waypoints)} waypoints, {len(topo.paths)} paths", flush=True)
    print(f"load average before: {os.getloadavg()[0]:.1f} (2 cores)", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench-world-") as tmp:
        settings = load_settings(None, env={}, state=Path(tmp))
        settings.neo4j.heap = "1g"
        settings.neo4j.pagecache = "256m"
        server.start(settings)
        try:
            with world.connect(settings) as client:
                client.apply_schema()
                t0 = time.perf_counter()
                client.publish(topo, epoch="warm-0", valid_from="2025-12-30",
                               valid_to="2026-01-25")
                cold = time.perf_counter() - t0
                for k in (1, 2):  # let the JIT compile the write path
                    client.publish(topo, epoch=f"warm-{k}", valid_from=f"2025-12-3{k - 1}",
                                   valid_to=f"2026-01-2{k + 4}")
                warm = []
                for k in range(3):  # new epochs on a warm server
                    topo.regions[k].label = f"Entrance {k}"
                    t0 = time.perf_counter()
                    res = client.publish(topo, epoch=f"bench-{k}", valid_from=f"2026-01-0{k + 1}",
                                         valid_to=f"2026-01-2{k + 7}")
                    warm.append(time.perf_counter() - t0)
                    assert res.changed
                t0 = time.perf_counter()
                again = client.publish(topo, epoch="bench-2", valid_from="2026-01-03",
                                       valid_to="2026-01-29")
                same = time.perf_counter() - t0
                assert not again.changed
                print(f"publish first epoch (cold JVM, empty database): {cold:.2f} s")
                print(f"publish an epoch, warm server: median {statistics.median(warm):.2f} s "
                      f"(goal < 5 s; runs {', '.join(f'{w:.2f}' for w in warm)}; "
                      f"{sum(res.counts.values())} elements)")
                print(f"re-publish same epoch (no-op):  {same * 1000:.0f} ms")
                rng = np.random.default_rng(11)
                ids = [r.id for r in topo.regions]
                pairs = [(ids[a], ids[b]) for a, b in rng.integers(0, len(ids), size=(600, 2))]
                for a, b in pairs[:100]:  # warm-up
                    client.can_reach(a, b)
                times = []
                for a, b in pairs[100:]:
                    t0 = time.perf_counter()
                    ans = client.can_reach(a, b)
                    times.append((time.perf_counter() - t0) * 1000)
                    assert ans.reachable
                times.sort()
                med = statistics.median(times)
                p99 = times[int(0.99 * (len(times) - 1))]
                print(f"can_reach over {len(times)} random pairs: median {med:.2f} ms "
                      f"(goal < 10), p99 {p99:.2f} ms (goal < 50), max {times[-1]:.2f} ms")
                t0 = time.perf_counter()
                for k in range(200):
                    client.where_am_i(float(k % 160) + 0.5, float(k % 100) + 0.5)
                print(f"where_am_i: {(time.perf_counter() - t0) * 1000 / 200:.2f} ms mean")
                t0 = time.perf_counter()
                client.route(ids[0], ids[-1])
                first_route = time.perf_counter() - t0
                t0 = time.perf_counter()
                for a, b in pairs[:100]:
                    client.route(a, b)
                print(f"route: first {first_route * 1000:.0f} ms (fetches the backbone), then "
                      f"{(time.perf_counter() - t0) * 10:.2f} ms mean")
        finally:
            server.stop(settings)
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
