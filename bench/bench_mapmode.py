"""Map mode speed (issue 4 §8: ``treadmap segment-map`` takes a plan in seconds).

Times :func:`treadmap.topology.segment_plan` on every dev plan of
``../shared/data/floorplans/ipa`` (0.05 m pixels) and prints the time per plan and the
slowest; the quality of the same runs is ``make eval``'s ``ours·map`` row.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from treadmap.floorplan import load_plan
from treadmap.topology import segment_plan

ROOT = Path(__file__).resolve().parents[1]
IPA = Path(os.environ.get("TREADMAP_SHARED_DATA", ROOT.parent / "shared" / "data")) / \
    "floorplans" / "ipa"


def main() -> None:
    plans = sorted(p.name.removesuffix("_gt_segmentation.png")
                   for p in IPA.glob("*_gt_segmentation.png")) if IPA.is_dir() else []
    if not plans:
        print(f"no dev plans under {IPA}: map-mode bench skipped")
        return
    times: list[tuple[float, str, int]] = []
    for name in plans:
        plan = load_plan(IPA / f"{name}.png", resolution=0.05)
        t0 = time.perf_counter()
        topo = segment_plan(plan)
        dt = time.perf_counter() - t0
        times.append((dt, name, plan.free.size))
        print(f"  {name:18s} {plan.free.shape[1]:5d} × {plan.free.shape[0]:5d} px  {dt:5.2f} s  "
              f"{len(topo.regions):3d} regions {len(topo.doorways):3d} doorways", flush=True)
    total = sum(t for t, _, _ in times)
    worst = max(times)
    print(f"map mode segment_plan: {len(times)} plans in {total:.1f} s, mean "
          f"{total / len(times):.2f} s, slowest {worst[1]} {worst[0]:.2f} s "
          f"({worst[2] / 1e6:.1f} Mpx)")


if __name__ == "__main__":
    main()
