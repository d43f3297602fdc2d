"""Speed of the office simulator (issue 3): wall time of whole simulated days on IPA plans.

Prints, per case, the wall time, sightings, walks and the simulated person-hours per wall
second. Set ``TREADMAP_BENCH_SIM_FULL=1`` to add the 20-person × 8 h day on every plan.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = (
    Path(os.environ.get("TREADMAP_SHARED_DATA", ROOT.parent / "shared" / "data"))
    / "floorplans"
    / "ipa"
)


def _case(name: str, people: int, hours: float, days: int = 1) -> None:
    from treadmap.floorplan import load_plan, read_grey
    from treadmap.simulate import run

    plan = load_plan(DATA / f"{name}_furnitures.png")
    truth = read_grey(DATA / f"{name}_gt_segmentation.png")
    t0 = time.perf_counter()
    res = run(plan, truth=truth, people=people, hours=hours, days=days, seed=1)
    wall = time.perf_counter() - t0
    s = res.stats
    print(
        f"{name:18s} {people:3d} people × {hours:g} h × {days} d: {wall:7.1f} s wall, "
        f"{s['sightings']:>9,} sightings, {s['trips']:5d} walks, {s['stuck']} stuck, "
        f"{people * hours * days / wall * 3600:8.0f} person-h per wall-h",
        flush=True,
    )


def main() -> None:
    if not DATA.exists():
        print(f"skipped: {DATA} not present")
        return
    _case("lab_ipa", 10, 8.0)
    _case("lab_ipa", 20, 8.0)
    _case("office_a", 20, 8.0)
    _case("lab_ipa", 20, 8.0, days=5)  # the per-plan workload of make eval
    if os.environ.get("TREADMAP_BENCH_SIM_FULL"):
        for gt in sorted(DATA.glob("*_gt_segmentation.png")):
            _case(gt.name.removesuffix("_gt_segmentation.png"), 20, 8.0)


if __name__ == "__main__":
    main()
