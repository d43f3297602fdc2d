"""Scorer speed (issue 3): whole 1600 × 2000 px plans scored in < 2 s.

Prints, for the two largest dev plans, the time to derive the ground truth, to score a peer
label image (load, geodesic fill, all metrics) and to score a GeoJSON export (read,
rasterise, fill, metrics).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("TREADMAP_SHARED_DATA", ROOT.parent / "shared" / "data"))
GOAL_S = 2.0


def main() -> None:
    """Print the scorer's timings on office_i (1650 × 2057 px) and office_g (2050 × 2314 px)."""
    import numpy as np

    from treadmap.evaluate import geodesic_fill, load_label_image, score, truth_as_topology
    from treadmap.export import read_geojson, write_geojson
    from treadmap.floorplan import load_ground_truth

    ipa = DATA / "floorplans" / "ipa"
    peers = DATA / "floorplans" / "peer-segmentations"
    if not ipa.is_dir():
        print(f"skipped: {ipa} not present")
        return
    geodesic_fill(np.ones((2, 2), np.int32), np.ones((2, 2), bool))  # JIT warm-up
    for plan in ("office_i", "office_g"):
        t0 = time.perf_counter()
        gt = load_ground_truth(ipa / f"{plan}_gt_segmentation.png")
        t_gt = time.perf_counter() - t0
        t0 = time.perf_counter()
        pred = load_label_image(peers / "Voronoi" / f"{plan}.png", frame=gt.plan.free)
        s = score(gt, pred)
        t_img = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            path = write_geojson(truth_as_topology(gt), Path(tmp) / "gt.geojson")
            t0 = time.perf_counter()
            s2 = score(gt, read_geojson(path))
            t_geo = time.perf_counter() - t0
        h, w = gt.shape
        ok = "OK" if max(t_img, t_geo) < GOAL_S else "SLOW"
        print(f"{plan} {w}x{h} px: ground truth {t_gt:.2f} s; score Voronoi label image "
              f"{t_img:.2f} s (recall {s.all.recall:.3f}); score GT GeoJSON {t_geo:.2f} s "
              f"(recall {s2.all.recall:.3f}) — goal < {GOAL_S:.0f} s: {ok}")


if __name__ == "__main__":
    main()
