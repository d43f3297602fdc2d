"""Quick loop for topology work: re-run only topology and scoring on the 14 dev plans.

``make eval`` runs the whole chain (simulate → ingest → votes → topology → export → score) and
takes ten minutes and more; a change to the topology stage needs only the last three. This tool
caches each plan's thresholded Linkage Diagram (built once from the week ``make eval`` simulated,
through the real CLI ``ingest`` and ``refresh``), then runs :func:`treadmap.topology.build_topology`
and the scorer in-process on every plan (about 20 s for 14 plans on 2 cores), printing the
rooms-entered metrics of ``make eval`` and where the mean IoU is lost:

* *split* — the room's best segment covers less than 75 % of it;
* *merged* — more than 25 % of its best segment lies outside it;

and predicted doorways by distance to the nearest GT doorway, in all and by the evidence that
proposed them (``found_by``), with how many of those farthest off lie inside one GT room (both
their regions mostly in it: a room cut in two, not a door misplaced); ``--worst N`` lists the
N graded rooms with the lowest best IoU. Its figures equal ``make eval``'s
for the same code and week (same sightings, settings and scorer); ``make eval`` stays the figure
of record.

Usage::

    .venv/bin/python tools/topoloop.py [--seed 1] [--plans office_a,lab_b_scan] [--jobs 2]
        [--worst N] [--routine model=sfm] [--sensor error_r95_m=0.15] [--turn 30 [--axes]]
        [--shift S] [--phases N [--separately]] [--json rows.json]

``--turn DEG`` asks whether the method depends on how the building lies in the positioning
system's frame: the week's sightings are turned by *DEG* degrees (anticlockwise, and shifted
by ``TURN_SHIFT_M`` to keep them positive) before the votes, and the topology's geometry is
turned back before it is scored against the plan's ground truth. The refresh lays the cells
along the walls where it can tell their angle (``linkage.auto_angle``); ``--axes`` keeps them
on the frame's axes, so that the walls run at *DEG* to the cells.

Where the cell boundaries fall moves single plans' figures by up to 0.1 and the means by
about 0.02 (README), so the refresh combines the week's diagrams at ``[linkage] phases`` cell
phases (the origin moved by 0, 0.075, 0.15 and 0.225 m along both axes) into the topology
most of them agree on (:mod:`treadmap.topology.consensus`), and so does this tool (the
diagrams of all phases cached together); ``--phases N --separately`` scores each phase alone
instead and prints their means and the mean of those.

Run ``make eval`` (or ``tools/evalchain.py --seed N --no-map``) once first: it simulates the
weeks. To try a variant of the package without touching this checkout, put its ``plugin``
directory first on ``PYTHONPATH``; the diagrams are cached by the sightings and the vote
stage's code (``jobs/``, ``linkage.py``, ``ingest.py``), so they are reused.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

sys.path.insert(0, str(Path(__file__).resolve().parent))
import evalchain as ec  # noqa: E402

KEYS = [("precision", "P"), ("recall", "R"), ("mean_iou", "mIoU"), ("door_f1", "door F1"),
        ("adjacency_f1", "adj F1")]
DISTANCE_BINS_M = (0.5, 1.0, 1.5)
BIN_LABELS = ("<= 0.5 m", "0.5-1 m", "1-1.5 m", "> 1.5 m")


#: Routine / SensorModel overrides of the weeks scored (``--routine`` / ``--sensor``, as
#: ``make eval`` takes them); set by :func:`main` before the workers fork.
OVERRIDES: dict[str, Any] = {"routine": {}, "sensor": {}, "auto_angle": True}


def sightings_of(plan: str, seed: int) -> Path:
    """The simulated week of *plan* for *seed* (and :data:`OVERRIDES`) in the eval cache: the
    one ``make eval`` simulated, else (copies by ``tools/coarsen.py``) the newest for *seed*."""
    cfg = ec.Config(seed=seed, routine=OVERRIDES["routine"], sensor=OVERRIDES["sensor"])
    exact = ec.sightings_path(plan, cfg)
    if exact.is_file():
        return exact
    if OVERRIDES["routine"] or OVERRIDES["sensor"]:
        raise SystemExit(f"no simulated week of {plan} (seed {seed}, {OVERRIDES}) in "
                         f"{exact.parent}: run tools/evalchain.py with the same options first")
    found = sorted((ec.CACHE / "sightings").glob(f"{plan}-s{seed}-*.parquet"),
                   key=lambda p: p.stat().st_mtime)
    if not found:
        raise SystemExit(f"no simulated week of {plan} (seed {seed}) in {ec.CACHE / 'sightings'}:"
                         f" run `make eval` (or tools/evalchain.py --seed {seed}) first")
    return found[-1]


#: The shift after turning (metres, both axes): every dev plan lies within 70 m of the origin,
#: and 300 cells of 0.3 m keep the cell grid where it was (a quarter turn is then exact).
TURN_SHIFT_M = 90.0


def _turn(x: npt.NDArray[np.float64], y: npt.NDArray[np.float64], deg: float,
          *, back: bool = False) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Points turned by *deg* degrees about the origin, then shifted by ``TURN_SHIFT_M``
    (*back*: the inverse)."""
    t = np.radians(deg)
    c, s = np.cos(t), np.sin(t)
    if back:
        x, y = x - TURN_SHIFT_M, y - TURN_SHIFT_M
        return c * x + s * y, -s * x + c * y
    return c * x - s * y + TURN_SHIFT_M, s * x + c * y + TURN_SHIFT_M


def turned_sightings(sight: Path, deg: float) -> Path:
    """A copy of the sightings file *sight* turned by *deg* (:func:`_turn`), cached beside the
    other eval-cache files."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = ec.CACHE / "sightings-turned" / f"{sight.stem}-t{deg:g}-s{TURN_SHIFT_M:g}.parquet"
    if out.is_file():
        return out
    table = pq.read_table(sight)
    x, y = _turn(table.column("x").to_numpy(), table.column("y").to_numpy(), deg)
    for name, col in (("x", x), ("y", y)):
        table = table.set_column(table.schema.get_field_index(name), table.schema.field(name),
                                 pa.array(col, type=pa.float64()))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    pq.write_table(table, tmp)
    tmp.replace(out)
    return out


def turned_back(doc: dict[str, Any], deg: float) -> dict[str, Any]:
    """The GeoJSON document *doc* with every geometry turned back by *deg* (:func:`_turn`)."""
    from shapely import transform
    from shapely.geometry import mapping, shape

    def back(xy: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        return np.column_stack(_turn(xy[:, 0], xy[:, 1], deg, back=True))

    for f in doc["features"]:
        if f.get("geometry"):
            f["geometry"] = json.loads(json.dumps(mapping(transform(shape(f["geometry"]),
                                                                   back))))
    return doc


def _vote_code() -> str:
    # the vote stage's code; the cells' angle (alignment.py) also reads the walked floor's
    # walls (topology/walked.py: walls_along), left out so that topology work keeps its
    # cache: after changing walls_along on an askew week, delete eval-cache/ld
    files = [ec.PKG / "linkage.py", ec.PKG / "ingest.py", ec.PKG / "pipeline.py",
             ec.PKG / "config.py", ec.PKG / "model.py", ec.PKG / "alignment.py"]
    files += sorted(p for p in (ec.ROOT / "jobs").rglob("*") if p.is_file())
    return ec._sha(*(f"{p.relative_to(ec.ROOT)}:{ec._file_sha(p)}" for p in files))


def diagrams_of(plan: str, seed: int, turn: float = 0.0, grid_angle: float = 0.0,
                shift: float = 0.0, phases: int = 1) -> tuple[list[Any], Any]:
    """(LinkageDiagrams at cell phases 0 … *phases* − 1, TopologySettings) of the plan's week
    (turned by *turn* degrees, :func:`turned_sightings`; cells at *grid_angle*,
    ``linkage.angle_deg``; their origin moved by *shift* metres along x and y), as the
    refresh builds them with ``[linkage] phases = phases``, cached under eval-cache/ld."""
    sight = sightings_of(plan, seed)
    if turn:
        sight = turned_sightings(sight, turn)
    parts = [ec._file_sha(sight), _vote_code()] + (
        [f"angle={grid_angle:g}", f"origin={TURN_SHIFT_M:g}"] if grid_angle else []) + (
        [] if OVERRIDES["auto_angle"] else ["axes"]) + (
        [f"shift={shift!r}"] if shift else []) + [f"phases={phases}"]
    key = ec._sha(*parts)[:16]
    out = ec.CACHE / "ld" / f"{plan}-s{seed}-{key}.pkl"
    if out.exists():
        return pickle.loads(out.read_bytes())
    from treadmap.config import load_settings
    from treadmap.pipeline import select_window, window_diagram

    with tempfile.TemporaryDirectory(prefix="topoloop-") as tmp:
        state = str(Path(tmp) / "state")
        # turned about where the turned week's origin went (TURN_SHIFT_M): --turn θ
        # --grid-angle θ then gives the unturned week's very cells, 300 further along
        env = {**os.environ, "TREADMAP_LINKAGE_ANGLE_DEG": f"{grid_angle!r}",
               "TREADMAP_LINKAGE_AUTO_ANGLE": str(bool(OVERRIDES["auto_angle"])).lower(),
               "TREADMAP_LINKAGE_PHASES": str(phases)}
        if grid_angle:
            env["TREADMAP_LINKAGE_ORIGIN_X"] = env["TREADMAP_LINKAGE_ORIGIN_Y"] = \
                f"{TURN_SHIFT_M!r}"
        if shift:  # the cells moved by a fraction of a cell along both axes
            for axis in ("X", "Y"):
                base = float(env.get(f"TREADMAP_LINKAGE_ORIGIN_{axis}", "0"))
                env[f"TREADMAP_LINKAGE_ORIGIN_{axis}"] = f"{base + shift!r}"
        for args in (["ingest", str(sight)], ["refresh", "--no-publish"]):
            subprocess.run([*ec.TREADMAP, "--state", state, *args], check=True,
                           capture_output=True, env=env)
        s = load_settings(None, state=state, env=env)
        window = select_window(s, until=None, epoch_days=None)
        # as pipeline.build_epoch builds them
        lds = [window_diagram(s, window, k) for k in range(phases)]
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = out.with_suffix(".tmp")
    tmp_out.write_bytes(pickle.dumps((lds, s.topology)))
    tmp_out.replace(out)
    return lds, s.topology


def graded_rooms(truth: Any, sightings: Any) -> Any:
    """GT rooms people entered (index = room label), as ``make eval`` grades them, from the
    *sightings* table (:func:`treadmap.evaluate.read_sightings_xy`)."""
    from treadmap.evaluate import MIN_SIGHTINGS, _sightings_xy, sightings_per_room

    x, y = _sightings_xy(sightings)
    return sightings_per_room(truth, x, y) >= MIN_SIGHTINGS


def contingency(truth: Any, prediction: Any) -> npt.NDArray[np.int64]:
    """Pixels of each GT room (row, label; row 0: outside every room) in each predicted
    region (column k + 1 for ``prediction.regions[k]``; column 0: none), the regions filled
    over the GT's free space as the scorer fills them."""
    from treadmap.evaluate import geodesic_fill, rasterise_regions

    raw = rasterise_regions(prediction.regions, shape=truth.shape, resolution=truth.resolution)
    filled = geodesic_fill(raw, truth.plan.free | (truth.labels > 0))
    n_seg, n_rooms = len(prediction.regions), len(truth.rooms)
    m = truth.labels > 0
    return np.bincount(truth.labels[m].astype(np.int64) * (n_seg + 1) + filled[m],
                       minlength=(n_rooms + 1) * (n_seg + 1)).reshape(n_rooms + 1, n_seg + 1)


def graded_room_rows(truth: Any, cont: npt.NDArray[np.int64],
                     graded: Any) -> list[dict[str, Any]]:
    """Each GT room flagged in *graded* (and at least 1 m²): its label, centre and area, its
    best IoU, how many regions hold over 10 % of it, and how its IoU is lost (module
    docstring: split, merged, both or rest)."""
    room_px, seg_px = cont.sum(1), cont[1:, 1:].sum(0)
    min_px = 1.0 / truth.resolution ** 2
    rows: list[dict[str, Any]] = []
    if cont.shape[1] < 2:
        return rows
    for r in range(1, len(truth.rooms) + 1):
        if not graded[r] or room_px[r] < min_px:
            continue
        inter = cont[r, 1:]
        iou = inter / (room_px[r] + seg_px - inter)
        s = int(np.argmax(iou))
        split = inter[s] < 0.75 * room_px[r]
        merged = inter[s] < 0.75 * seg_px[s]
        jj, ii = np.nonzero(truth.labels == r)
        rows.append({"room": r, "x": round(float(ii.mean() * truth.resolution), 1),
                     "y": round(float((truth.shape[0] - jj.mean()) * truth.resolution), 1),
                     "area_m2": round(float(room_px[r]) * truth.resolution ** 2, 1),
                     "iou": float(iou[s]),
                     "regions": int((inter > 0.1 * room_px[r]).sum()),
                     "kind": "both" if split and merged else "split" if split
                     else "merged" if merged else "rest"})
    return rows


def losses(rooms: list[dict[str, Any]]) -> dict[str, float]:
    """IoU lost over the graded GT *rooms* (:func:`graded_room_rows`), by cause (module
    docstring), and how many rooms each cause takes."""
    out = dict.fromkeys(("split", "merged", "both", "rest", "n_split", "n_merged", "n_both"),
                        0.0)
    for room in rooms:
        out[room["kind"]] += 1.0 - room["iou"]
        if room["kind"] != "rest":
            out["n_" + room["kind"]] += 1
    return out


def run_plan(args: tuple[str, int, float, float, float, int, int | None]) -> dict[str, Any]:
    """Topology, export round trip and scores of one plan (a worker process): the consensus
    of its week at *phases* cell phases, as ``pipeline.build_epoch`` makes it, or (*only*)
    that of phase *only* alone."""
    plan, seed, turn, grid_angle, shift, phases, only = args
    from treadmap.evaluate import read_sightings_xy, score
    from treadmap.export import prediction_from_geojson, to_geojson
    from treadmap.topology import build_consensus_topology

    lds, settings = diagrams_of(plan, seed, turn, grid_angle, shift, phases)
    topo = build_consensus_topology(lds if only is None else [lds[only]], settings=settings)
    doc = json.loads(json.dumps(to_geojson(topo)))  # as the export file would hold it
    if turn:
        doc = turned_back(doc, turn)
    truth = ec._truth(plan, 0.05)
    prediction = prediction_from_geojson(doc, source=plan)
    sightings = read_sightings_xy(sightings_of(plan, seed))  # read once: scores and losses
    entered = score(truth, prediction, sightings=sightings).to_dict()["entered"]
    row: dict[str, Any] = {"plan": plan, "regions": len(topo.regions),
                           "doorways": len(topo.doorways), "objects": len(topo.objects),
                           **ec._metrics(entered)}
    gt = np.array([(d.x, d.y) for d in truth.doorways], dtype=float).reshape(-1, 2)
    hist = [0] * (len(DISTANCE_BINS_M) + 1)
    by_source: dict[str, list[int]] = {}
    found_by = {d.id: d.found_by for d in topo.doorways}
    far = []  # the doorways in the last distance bin
    for d in prediction.doorways or []:
        dist = float(np.hypot(gt[:, 0] - d.x, gt[:, 1] - d.y).min()) if len(gt) else np.inf
        b = int(np.searchsorted(DISTANCE_BINS_M, dist))
        hist[b] += 1
        src = found_by.get(d.id) or "?"
        by_source.setdefault(src, [0] * (len(DISTANCE_BINS_M) + 1))[b] += 1
        if b == len(DISTANCE_BINS_M):
            far.append(d)
    row["door_distance_hist"] = hist
    row["door_distance_by_source"] = by_source
    row["door_counts"] = {k: [entered[k][n] for n in ("n_truth", "n_predicted", "matched")]
                          for k in ("doorways", "doorways_1m", "adjacency")}
    cont = contingency(truth, prediction)
    row["rooms"] = graded_room_rows(truth, cont, graded_rooms(truth, sightings))
    row["losses"] = losses(row["rooms"])
    row["far_in_room"] = far_in_room(prediction, far, cont, found_by)
    return row


def far_in_room(prediction: Any, far: list[Any], cont: npt.NDArray[np.int64],
                found_by: dict[str, str]) -> dict[str, int]:
    """Of the doorways *far* of *prediction* (those over the last distance bin from every GT
    doorway), those whose two regions lie mostly in one GT room (a room cut in two, not a
    door misplaced; *cont*: :func:`contingency`), counted by *found_by* (the evidence of each
    doorway, by id)."""
    if cont.shape[1] < 2:
        return {}
    major = cont[:, 1:].argmax(axis=0)  # per region: the GT room (0: none) holding most of it
    column = {rid: k for k, (rid, _) in enumerate(prediction.regions)}
    out: dict[str, int] = {}
    for d in far:
        if d.connects is None:
            continue
        a, b = (column.get(r) for r in d.connects)
        if a is not None and b is not None and major[a] == major[b] and major[a] > 0:
            src = found_by.get(d.id) or "?"
            out[src] = out.get(src, 0) + 1
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--plans", default="")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--routine", help="weeks simulated with these Routine fields (make eval's)")
    ap.add_argument("--sensor", help="weeks simulated with these SensorModel fields")
    ap.add_argument("--turn", type=float, default=0.0,
                    help="turn the sightings by this many degrees (module docstring)")
    ap.add_argument("--grid-angle", type=float, default=0.0,
                    help="the cells at this angle to the frame (linkage.angle_deg)")
    ap.add_argument("--axes", action="store_true",
                    help="keep the cells on the frame's axes (linkage.auto_angle = false)")
    ap.add_argument("--shift", type=float, default=0.0,
                    help="move the cells' origin by this many metres along x and y (how much "
                         "the figures depend on where the cell boundaries fall)")
    ap.add_argument("--worst", type=int, default=0,
                    help="list this many graded rooms with the lowest best IoU (one phase)")
    ap.add_argument("--phases", type=int, default=0,
                    help="cell phases (shifts k * cell / N, k = 0 .. N-1, added to --shift) "
                         "combined as the refresh combines them (default: [linkage] phases)")
    ap.add_argument("--separately", action="store_true",
                    help="score each phase alone and print each one's means and their mean")
    a = ap.parse_args(argv)
    from treadmap.config import LinkageSettings
    from treadmap.simulate import Routine, SensorModel

    OVERRIDES["routine"] = ec.parse_overrides(a.routine, Routine)
    OVERRIDES["sensor"] = ec.parse_overrides(a.sensor, SensorModel)
    OVERRIDES["auto_angle"] = not a.axes
    plans = [p for p in a.plans.split(",") if p] or ec.dev_plans()
    n_phases = a.phases or LinkageSettings().phases
    if n_phases < 1:
        raise SystemExit("--phases must be at least 1")
    cell = LinkageSettings().cell  # the weeks' diagrams use the default cells
    shifts = [round(a.shift + k * cell / n_phases, 6) for k in range(n_phases)]
    common = (a.seed, a.turn, a.grid_angle, a.shift, n_phases)
    jobs = ([(p, *common, k) for k in range(n_phases) for p in plans] if a.separately
            else [(p, *common, None) for p in plans])
    with ProcessPoolExecutor(max(1, a.jobs)) as ex:
        by_phase = list(ex.map(run_plan, jobs))
    if a.separately and n_phases > 1:
        means = []
        for k, sh in enumerate(shifts):
            part = by_phase[k * len(plans):(k + 1) * len(plans)]
            means.append([float(np.mean([r[key] for r in part])) for key, _ in KEYS])
            print(f"{'mean, shift ' + f'{sh:g} m':20s} "
                  + " ".join(f"{v:7.3f}" for v in means[-1]))
        print(f"{'mean of phases':20s} "
              + " ".join(f"{v:7.3f}" for v in np.mean(means, axis=0)))
        if a.json:
            a.json.write_text(json.dumps({f"{sh:g}": by_phase[k * len(plans):(k + 1) * len(plans)]
                                          for k, sh in enumerate(shifts)}, indent=1))
        return 0
    rows = by_phase
    print(f"{'plan':18s} " + " ".join(f"{h:>7s}" for _, h in KEYS)
          + "   regions doorways objects   IoU lost: split / merged / both")
    for r in rows:
        lo = r["losses"]
        print(f"{r['plan']:18s} " + " ".join(f"{r[k]:7.3f}" for k, _ in KEYS)
              + f"   {r['regions']:7d} {r['doorways']:8d} {r['objects']:7d}   "
              f"{lo['split']:5.2f} ({int(lo['n_split'])}) / {lo['merged']:5.2f} "
              f"({int(lo['n_merged'])}) / {lo['both']:5.2f} ({int(lo['n_both'])})")
    print(f"{'mean':18s} " + " ".join(f"{np.mean([r[k] for r in rows]):7.3f}" for k, _ in KEYS))
    total = {k: sum(r["losses"][k] for r in rows) for k in ("split", "merged", "both", "rest")}
    hist = np.sum([r["door_distance_hist"] for r in rows], axis=0)
    print("IoU lost over all graded rooms: " + ", ".join(f"{k} {v:.1f}" for k, v in total.items()))
    print("doorways by distance to the nearest GT doorway: "
          + ", ".join(f"{lab} {int(n)}" for lab, n in zip(
              BIN_LABELS, hist, strict=True)))
    sources: dict[str, npt.NDArray[np.int64]] = {}
    for r in rows:
        for src, h in r["door_distance_by_source"].items():
            sources[src] = sources.get(src, np.zeros(len(h), dtype=np.int64)) + np.asarray(h)
    for src in sorted(sources, key=lambda s: (-int(sources[s].sum()), s)):
        print(f"  found by {src:9s} " + ", ".join(f"{lab} {int(n)}" for lab, n in zip(
            BIN_LABELS, sources[src], strict=True)))
    inside: dict[str, int] = {}
    for r in rows:
        for src, n in r["far_in_room"].items():
            inside[src] = inside.get(src, 0) + n
    print(f"  {BIN_LABELS[-1]} off and inside one GT room (a room cut in two): "
          f"{sum(inside.values())}" + "".join(
              f", {src} {n}" for src, n in sorted(inside.items(), key=lambda t: (-t[1], t[0]))))
    counts = np.sum([r["door_counts"]["doorways"] for r in rows], axis=0)
    within1 = np.sum([r["door_counts"]["doorways_1m"] for r in rows], axis=0)
    print(f"graded GT doorways {int(counts[0])}, predicted {int(counts[1])}, matched "
          f"{int(counts[2])} within 0.5 m, {int(within1[2])} within 1 m")
    adj = np.sum([r["door_counts"]["adjacency"] for r in rows], axis=0)
    print(f"room-graph edges: GT {int(adj[0])}, predicted {int(adj[1])}, both {int(adj[2])}")
    if a.worst:
        worst = sorted(((room["iou"], r["plan"], room) for r in rows for room in r["rooms"]),
                       key=lambda t: (t[0], t[1], t[2]["room"]))[:a.worst]
        print(f"the {len(worst)} worst graded rooms (plan, GT label, centre, area, best IoU, "
              "regions holding over 10 % of it, loss):")
        for iou, plan, room in worst:
            print(f"  {plan:18s} {room['room']:3d}  ({room['x']:5.1f}, {room['y']:5.1f})  "
                  f"{room['area_m2']:6.1f} m²  IoU {iou:.2f}  {room['regions']} regions  "
                  f"{room['kind']}")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
