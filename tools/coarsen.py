"""Coarser copies of the simulated weeks, to measure movement mode beyond a Bat-class sensor.

``make eval`` simulates each dev plan's week with the Bat-like defaults of the simulator (3 cm
r95, 1 Hz). This tool writes, for every dev plan, a copy of that week's sightings with isotropic
Gaussian position error added (``--error-r95``, metres holding 95 % of it) and/or only every
``--keep-every``-th sighting of each person kept, under a new seed number in the eval cache, so
that ``tools/topoloop.py --seed N`` scores it (building and caching its Linkage Diagram through
the real CLI the first time). The README's "Known limits" table was measured so::

    .venv/bin/python tools/coarsen.py --seed 1 --as-seed 93 --error-r95 0.15
    .venv/bin/python tools/coarsen.py --seed 1 --as-seed 91 --error-r95 0.3
    .venv/bin/python tools/coarsen.py --seed 1 --as-seed 92 --keep-every 2
    .venv/bin/python tools/topoloop.py --seed 91

The added error is drawn from a generator seeded with ``--as-seed``: the same call writes the
same bytes. Each copy takes as much disk as its week (about 70 MB per plan).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).resolve().parent))
import evalchain as ec  # noqa: E402
import topoloop as tl  # noqa: E402

#: 95 % of an isotropic Gaussian error in the plane lies within this many per-axis standard
#: deviations (the Rayleigh quantile sqrt(-2 ln 0.05)).
R95_PER_SIGMA = 2.4477


def coarsen(table: pa.Table, *, error_r95: float, keep_every: int, seed: int) -> pa.Table:
    """*table* (sightings) sorted by person and time, every *keep_every*-th sighting of each
    person kept, with Gaussian error of radius *error_r95* (r95, metres) added to x and y."""
    if error_r95 < 0 or keep_every < 1:
        raise SystemExit("--error-r95 must be >= 0 and --keep-every >= 1")
    table = table.take(pc.sort_indices(table, sort_keys=[("person", "ascending"),
                                                        ("t", "ascending")]))
    if keep_every > 1:
        person = table["person"].to_numpy(zero_copy_only=False)
        start = np.flatnonzero(np.r_[True, person[1:] != person[:-1]])
        rank = np.arange(len(person)) - np.repeat(start, np.diff(np.r_[start, len(person)]))
        table = table.filter(pa.array(rank % keep_every == 0))
    if error_r95 > 0:
        rng = np.random.default_rng(seed)
        sd = error_r95 / R95_PER_SIGMA
        for col in ("x", "y"):
            k = table.schema.get_field_index(col)
            noisy = table[col].to_numpy() + rng.normal(0.0, sd, table.num_rows)
            table = table.set_column(k, table.schema.field(col), pa.array(noisy))
    return table


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1, help="the simulated weeks to copy")
    ap.add_argument("--as-seed", type=int, required=True, help="seed number of the copies")
    ap.add_argument("--error-r95", type=float, default=0.0)
    ap.add_argument("--keep-every", type=int, default=1)
    ap.add_argument("--plans", default="")
    a = ap.parse_args(argv)
    if a.as_seed == a.seed:
        raise SystemExit("--as-seed must differ from --seed: the copies would shadow the weeks")
    plans = [p for p in a.plans.split(",") if p] or ec.dev_plans()
    tag = f"r{round(a.error_r95 * 1000)}mm-k{a.keep_every}"
    for plan in plans:
        table = coarsen(pq.read_table(tl.sightings_of(plan, a.seed)), error_r95=a.error_r95,
                        keep_every=a.keep_every, seed=a.as_seed)
        out = ec.CACHE / "sightings" / f"{plan}-s{a.as_seed}-{tag}.parquet"
        tmp = out.with_suffix(".tmp")
        pq.write_table(table, tmp)
        tmp.replace(out)
        print(f"{plan}: {table.num_rows} sightings -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
