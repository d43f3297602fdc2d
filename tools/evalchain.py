"""``make eval``: the whole chain on every dev plan, scored like the peers, in one table (issue 3).

For every plan of ``../shared/data/floorplans/ipa`` with both ``NAME_furnitures.png`` and
``NAME_gt_segmentation.png`` (the 14 dev plans):

``ours·sightings``
    simulate a working week (5 days × 20 people × 8 h, seeded) on the furnished plan with
    :func:`treadmap.simulate.simulate`, then run the real CLI chain in a temporary state
    directory — ``treadmap ingest`` → ``treadmap refresh --no-publish`` → ``treadmap export`` —
    and score the export on the GT rooms people entered (≥ 50 sightings) and on all rooms;
``ours·map``
    ``treadmap segment-map NAME.png --resolution 0.05`` (map mode, from the perfect map);
``Voronoi``, ``DuDe``, ``MAORIS``
    the peer outputs of ``../shared/data/floorplans/peer-segmentations`` (IPA Voronoi,
    DuDe incremental, MAORIS t03m01R40D50; MAORIS' office_g/office_i are downscaled copies,
    resampled onto the plan by the scorer).

Everything expensive is cached under ``eval-cache/`` (project root), keyed by a hash of the
inputs and of the code version of the stage that made it: simulated sightings by the plan
images, the parameters and the simulator's declared ``SIMULATOR_VERSION``; our exports by the
sightings (or map) and the sources of the rest of the package; scores by the prediction, the
GT and the scorer's sources. A re-run after a
change to the topology stage re-runs only refresh/export/score. A failing stage prints its
error in that cell and the run continues.

Usage::

    .venv/bin/python tools/evalchain.py [--plans lab_ipa,office_a] [--jobs 2] [--seed 1]
        [--routine model=sfm] [--sensor rate_hz=4,error_r95_m=0.15]
        [--no-simulate] [--sightings-dir DIR] [--no-ours] [--no-map] [--json F] [--markdown F]

``--routine`` and ``--sensor`` simulate the weeks with other fields of
:class:`treadmap.simulate.Routine` (the walking model: ``model=sfm`` is JuPedSim's social force
model instead of the collision-free speed model) and :class:`treadmap.simulate.SensorModel`
(rate, positioning error, outliers ...): the chain measured on movement it was not tuned on.
Such weeks are cached apart from the default ones (their key holds the overrides).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field, fields, replace
from functools import cache
from multiprocessing import Manager
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "plugin" / "treadmap"
DATA = Path(os.environ.get("TREADMAP_SHARED_DATA", ROOT.parent / "shared" / "data"))
IPA = DATA / "floorplans" / "ipa"
PEERS = DATA / "floorplans" / "peer-segmentations"
CACHE = ROOT / "eval-cache"
TREADMAP = [str(ROOT / ".venv" / "bin" / "treadmap")]

METHODS = ["ours·sightings (entered)", "ours·sightings (all)", "ours·map", "Voronoi", "DuDe",
           "MAORIS"]
METRICS = [("precision", "P"), ("recall", "R"), ("mean_iou", "mIoU"),
           ("door_f1", "door F1@0.5"), ("adjacency_f1", "adj F1"), ("coverage", "cov")]
#: Issue 4's quality goals (ours) and the peers' quoted means (recall/precision[/mIoU]).
GOALS: dict[str, dict[str, float]] = {
    "ours·sightings (entered)": {"precision": 0.95, "recall": 0.93, "mean_iou": 0.85,
                                 "door_f1": 0.85, "adjacency_f1": 0.90},
    "ours·map": {"precision": 0.98, "recall": 0.97, "mean_iou": 0.92},
}
QUOTED: dict[str, dict[str, float]] = {
    "Voronoi": {"recall": 0.951, "precision": 0.969, "mean_iou": 0.886},
    "DuDe": {"recall": 0.961, "precision": 0.940},
    "MAORIS": {"recall": 0.985, "precision": 0.965},
}
PEER_FILES: dict[str, list[str]] = {
    "Voronoi": ["Voronoi/{n}.png"],
    "DuDe": ["DuDe_results-Incremental/{n}.png"],
    "MAORIS": ["maoris-t03m01R40D50/{n}.png", "maoris-t03m01R40D50/{n}_small.png"],
}


# --------------------------------------------------------------------------------------------
# Hashing and caching


def _sha(*parts: bytes | str) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(p.encode() if isinstance(p, str) else p)
        h.update(b"\0")
    return h.hexdigest()


def _file_sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@cache
def code_hash(stage: str) -> str:
    """Hash of the source files a stage depends on."""
    files: list[Path]
    if stage == "simulate":
        # The simulator declares its behaviour version (bumped when its output changes);
        # hashing its sources would discard an hour of simulated weeks on every refactor.
        from treadmap.simulate import SIMULATOR_VERSION

        return _sha("simulator", str(SIMULATOR_VERSION))
    if stage == "score":
        files = [PKG / "evaluate.py", PKG / "floorplan.py", PKG / "export.py"]
    elif stage == "chain":
        skip = {PKG / "evaluate.py"}
        files = [p for p in sorted(PKG.rglob("*.py"))
                 if p not in skip and "simulate" not in p.relative_to(PKG).parts]
        for sub in ("jobs", "schemas", "queries"):
            files += sorted(p for p in (ROOT / sub).rglob("*") if p.is_file())
    else:  # pragma: no cover
        raise ValueError(stage)
    return _sha(*(f"{p.relative_to(ROOT)}:{_file_sha(p)}" for p in files if p.is_file()))


def _cached_json(path: Path) -> Any | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _write_json(path: Path, doc: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------------
# Stages


@dataclass
class Config:
    """Options of one ``make eval`` run."""

    seed: int = 1
    people: int = 20
    hours: float = 8.0
    days: int = 5
    resolution: float = 0.05
    cache: Path = CACHE
    run_ours: bool = True
    run_map: bool = True
    simulate: bool = True
    sightings_dir: Path | None = None
    timeout_s: float = 3600.0
    #: Fields of :class:`treadmap.simulate.Routine` / :class:`~treadmap.simulate.SensorModel`
    #: that differ from the defaults (:func:`parse_overrides`).
    routine: dict[str, Any] = field(default_factory=dict)
    sensor: dict[str, Any] = field(default_factory=dict)


@dataclass
class Cell:
    """One plan × method result: metrics, or the error that stopped it."""

    metrics: dict[str, float | None] = field(default_factory=dict)
    error: str | None = None
    note: str | None = None


Report = Callable[[str, str], None]


class StageError(Exception):
    """A stage failed; the message goes into the table cell."""


def dev_plans() -> list[str]:
    """The dev plans: those with ``_furnitures.png`` and ``_gt_segmentation.png`` in ipa/."""
    if not IPA.is_dir():
        return []
    suffix = "_gt_segmentation.png"
    names = sorted(p.name[: -len(suffix)] for p in IPA.glob(f"*{suffix}"))
    return [n for n in names if (IPA / f"{n}_furnitures.png").is_file()
            and (IPA / f"{n}.png").is_file()]


def _run(cmd: list[str], *, timeout: float) -> None:
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                              env={**os.environ, "COLUMNS": "200", "NO_COLOR": "1"})
    except subprocess.TimeoutExpired:
        raise StageError(f"{' '.join(cmd[1:4])}: timed out after {timeout:.0f} s") from None
    except OSError as exc:
        raise StageError(f"cannot run {cmd[0]}: {exc.strerror}") from None
    if proc.returncode != 0:
        msg = (proc.stderr.strip() or proc.stdout.strip()).splitlines()
        tail = msg[-1] if msg else f"exit code {proc.returncode}"
        stage = next((c for c in cmd[1:] if not c.startswith("-") and "/" not in c), cmd[0])
        raise StageError(f"{stage}: {tail}")


def parse_overrides(text: str | None, cls: type) -> dict[str, Any]:
    """``key=value,key=value`` as fields of dataclass *cls*, each value converted to the type
    of the field's default.

    >>> from treadmap.simulate import SensorModel
    >>> parse_overrides("rate_hz=4,error_r95_m=0.15", SensorModel)
    {'error_r95_m': 0.15, 'rate_hz': 4.0}
    >>> parse_overrides("speed=2", SensorModel)
    Traceback (most recent call last):
    ...
    ValueError: speed: not a field of SensorModel (one of rate_hz, jitter, ...)
    """
    if not text:
        return {}
    instance = cls()
    defaults = {f.name: getattr(instance, f.name) for f in fields(cls)}
    out: dict[str, Any] = {}
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep:
            raise ValueError(f"{item}: expected key=value")
        if key not in defaults:
            names = ", ".join(list(defaults)[:2])
            raise ValueError(f"{key}: not a field of {cls.__name__} (one of {names}, ...)")
        kind = type(defaults[key])
        try:
            out[key] = (value.strip().lower() in ("1", "true", "yes")) if kind is bool \
                else kind(value.strip())
        except ValueError:
            raise ValueError(f"{key}={value}: not a {kind.__name__}") from None
    return dict(sorted(out.items()))


def sightings_path(plan: str, cfg: Config) -> Path:
    """Where the simulated week of *plan* for *cfg* is cached (keyed by the plan images, the
    parameters, any routine/sensor overrides and the simulator's code)."""
    furn, gt = IPA / f"{plan}_furnitures.png", IPA / f"{plan}_gt_segmentation.png"
    params: list[Any] = [cfg.seed, cfg.people, cfg.hours, cfg.days, cfg.resolution]
    if cfg.routine or cfg.sensor:  # default weeks keep the keys they always had
        params += [cfg.routine, cfg.sensor]
    key = _sha(_file_sha(furn), _file_sha(gt), code_hash("simulate"), json.dumps(params))
    return cfg.cache / "sightings" / f"{plan}-s{cfg.seed}-{key[:16]}.parquet"


def sightings_file(plan: str, cfg: Config, report: Report) -> Path:
    """Simulated week on the furnished plan (cached by plan images, parameters, code).

    With ``--sightings-dir DIR`` the week is taken from ``DIR/NAME.*`` or ``DIR/NAME-*.*``
    (Parquet/CSV/JSONL in the sightings contract, e.g. from another simulator) instead.
    """
    if cfg.sightings_dir is not None:
        found = sorted(p for pat in (f"{plan}.*", f"{plan}-*")
                       for p in cfg.sightings_dir.glob(pat)
                       if p.suffix.lower() in (".parquet", ".csv", ".jsonl"))
        if not found:
            raise StageError(f"n/a: no sightings for {plan} in {cfg.sightings_dir}")
        return found[0]
    furn, gt = IPA / f"{plan}_furnitures.png", IPA / f"{plan}_gt_segmentation.png"
    out = sightings_path(plan, cfg)
    if out.is_file():
        return out
    if not cfg.simulate:
        raise StageError("n/a: no cached simulated week (run without --no-simulate)")
    report(plan, "simulating")
    from treadmap.floorplan import load_plan, read_grey
    from treadmap.simulate import DEFAULT_ROUTINE, DEFAULT_SENSOR, simulate, write_sightings

    try:
        table = simulate(load_plan(furn, resolution=cfg.resolution), truth=read_grey(gt),
                         people=cfg.people, hours=cfg.hours, days=cfg.days, seed=cfg.seed,
                         routine=replace(DEFAULT_ROUTINE, **cfg.routine),
                         sensor=replace(DEFAULT_SENSOR, **cfg.sensor))
    except Exception as exc:  # noqa: BLE001 - any failure goes into the cell
        raise StageError(f"simulate: {type(exc).__name__}: {exc}") from None
    tmp = out.with_name(out.name + f".{os.getpid()}.tmp.parquet")
    write_sightings(table, tmp)
    os.replace(tmp, out)
    return out


def ours_from_sightings(plan: str, sightings: Path, cfg: Config, report: Report) -> Path:
    """The real CLI chain ingest → refresh → export in a temporary state (cached)."""
    key = _sha(_file_sha(sightings), code_hash("chain"))
    out = cfg.cache / "ours-sightings" / f"{plan}-s{cfg.seed}-{key[:16]}.geojson"
    if out.is_file():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"evalchain-{plan}-") as tmp:
        state = str(Path(tmp) / "state")
        report(plan, "ingest")
        _run([*TREADMAP, "--state", state, "ingest", str(sightings)], timeout=cfg.timeout_s)
        report(plan, "refresh")
        _run([*TREADMAP, "--state", state, "refresh", "--no-publish"], timeout=cfg.timeout_s)
        report(plan, "export")
        part = Path(tmp) / "out.geojson"
        _run([*TREADMAP, "--state", state, "export", "--format", "geojson", "--out", str(part)],
             timeout=cfg.timeout_s)
        shutil.move(str(part), out)
    return out


def ours_from_map(plan: str, cfg: Config, report: Report) -> Path:
    """``treadmap segment-map NAME.png`` (cached by the map and the code)."""
    mp = IPA / f"{plan}.png"
    key = _sha(_file_sha(mp), code_hash("chain"), str(cfg.resolution))
    out = cfg.cache / "ours-map" / f"{plan}-{key[:16]}.geojson"
    if out.is_file():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    report(plan, "segment-map")
    part = out.with_name(out.name + f".{os.getpid()}.tmp.geojson")
    try:
        _run([*TREADMAP, "segment-map", str(mp), "--resolution", str(cfg.resolution),
              "--out", str(part)], timeout=cfg.timeout_s)
    except StageError as exc:
        if "No such command" in str(exc):
            raise StageError("n/a: treadmap segment-map is not available") from None
        raise
    os.replace(part, out)
    return out


def _metrics(doc: dict[str, Any]) -> dict[str, float | None]:
    return {
        "precision": doc["precision"], "recall": doc["recall"], "mean_iou": doc["mean_iou"],
        "door_f1": doc["doorways"]["f1"], "adjacency_f1": doc["adjacency"]["f1"],
        "coverage": doc["coverage"],
    }


def scored(plan: str, pred: Path, cfg: Config, *, sightings: Path | None,
           report: Report) -> dict[str, Any]:
    """Scores of *pred* against the plan's GT (cached by inputs and the scorer's code)."""
    gt = IPA / f"{plan}_gt_segmentation.png"
    key = _sha(_file_sha(pred), _file_sha(gt), _file_sha(IPA / f"{plan}.png"),
               _file_sha(sightings) if sightings else "-", code_hash("score"))
    out = cfg.cache / "scores" / f"{plan}-{key[:20]}.json"
    doc = _cached_json(out)
    if doc is not None:
        return dict(doc)
    report(plan, f"scoring {pred.name}")
    from treadmap.evaluate import load_prediction, read_sightings_xy, score

    truth = _truth(plan, cfg.resolution)
    try:
        prediction = load_prediction(pred, truth=truth)
        table = read_sightings_xy(sightings) if sightings is not None else None
        doc = score(truth, prediction, sightings=table).to_dict()
    except Exception as exc:  # noqa: BLE001 - any failure goes into the cell
        raise StageError(f"score: {type(exc).__name__}: {exc}") from None
    _write_json(out, doc)
    return dict(doc)


@cache
def _truth(plan: str, resolution: float) -> Any:
    from treadmap.floorplan import load_ground_truth

    return load_ground_truth(IPA / f"{plan}_gt_segmentation.png", map_path=IPA / f"{plan}.png",
                             resolution=resolution)


def _attempt(cells: dict[str, Cell], names: list[str], fn: Callable[[], None]) -> None:
    try:
        fn()
    except StageError as exc:
        for n in names:
            cells[n] = Cell(error=str(exc))
    except Exception as exc:  # noqa: BLE001 - robust: one plan's failure never stops the run
        detail = traceback.format_exception_only(type(exc), exc)[-1].strip()
        for n in names:
            cells[n] = Cell(error=f"internal: {detail}")


def run_plan(plan: str, cfg: Config, report: Report) -> dict[str, dict[str, Any]]:
    """All methods on one plan; returns ``{method: {"metrics", "error", "note"}}``."""
    cells: dict[str, Cell] = {}

    def ours() -> None:
        s = sightings_file(plan, cfg, report)
        geo = ours_from_sightings(plan, s, cfg, report)
        doc = scored(plan, geo, cfg, sightings=s, report=report)
        entered = doc.get("entered") or {}
        cells["ours·sightings (entered)"] = Cell(
            _metrics(entered) if entered else {},
            note=f"{entered.get('counts', {}).get('gt_rooms')} of "
                 f"{doc['counts']['gt_rooms']} rooms entered" if entered else None)
        cells["ours·sightings (all)"] = Cell(_metrics(doc))

    def mapmode() -> None:
        geo = ours_from_map(plan, cfg, report)
        cells["ours·map"] = Cell(_metrics(scored(plan, geo, cfg, sightings=None, report=report)))

    if cfg.run_ours:
        _attempt(cells, ["ours·sightings (entered)", "ours·sightings (all)"], ours)
    if cfg.run_map:
        _attempt(cells, ["ours·map"], mapmode)
    for method, patterns in PEER_FILES.items():
        def peer(method: str = method, patterns: list[str] = patterns) -> None:
            path = next((PEERS / p.format(n=plan) for p in patterns
                         if (PEERS / p.format(n=plan)).is_file()), None)
            if path is None:
                raise StageError(f"n/a: no {method} output for {plan}")
            doc = scored(plan, path, cfg, sightings=None, report=report)
            cells[method] = Cell(_metrics(doc), note="; ".join(doc.get("notes") or []) or None)

        _attempt(cells, [method], peer)
    report(plan, "done")
    return {m: {"metrics": c.metrics, "error": c.error, "note": c.note} for m, c in cells.items()}


# --------------------------------------------------------------------------------------------
# Driver


def _queue_report(queue: Any) -> Report:
    def report(plan: str, stage: str) -> None:
        queue.put((plan, stage))

    return report


def _worker(plan: str, cfg: Config, queue: Any) -> dict[str, dict[str, Any]]:
    return run_plan(plan, cfg, _queue_report(queue))


def _mean(vals: list[float | None]) -> float | None:
    v = [x for x in vals if x is not None and math.isfinite(x)]
    return sum(v) / len(v) if v else None


def summarise(results: dict[str, dict[str, dict[str, Any]]]) -> dict[str, Any]:
    """Means per method (over the plans where the method produced numbers)."""
    out: dict[str, Any] = {}
    for m in METHODS:
        rows = [r[m]["metrics"] for r in results.values() if m in r and not r[m]["error"]]
        out[m] = {"plans": len(rows), **{k: _mean([row.get(k) for row in rows])
                                         for k, _ in METRICS}}
    return out


def _fmt(v: float | None) -> str:
    return "–" if v is None else f"{v:.3f}"


def _goal_text(method: str, means: dict[str, Any]) -> str:
    if method in GOALS:
        parts = []
        for k, g in GOALS[method].items():
            v = means.get(k)
            ok = v is not None and v >= g
            parts.append(f"{dict(METRICS)[k]}≥{g:g}{'✓' if ok else '✗'}")
        return "goal " + " ".join(parts)
    if method in QUOTED:
        quoted = QUOTED[method]
        return "quoted " + " ".join(f"{dict(METRICS)[k]} {v:.3f}" for k, v in quoted.items())
    return ""


def render(results: dict[str, dict[str, dict[str, Any]]], cfg: Config) -> tuple[Any, Any, str]:
    """The rich tables (per plan, means) and a Markdown version."""
    from rich.table import Table

    source = (f"sightings from {cfg.sightings_dir}" if cfg.sightings_dir else
              f"seed {cfg.seed}, {cfg.days} d × {cfg.people} people × {cfg.hours:g} h"
              + "".join(f", {k}={v}" for k, v in {**cfg.routine, **cfg.sensor}.items()))
    table = Table(title=f"make eval — {source}", show_lines=False)
    table.add_column("plan")
    table.add_column("method")
    for _, head in METRICS:
        table.add_column(head, justify="right")
    table.add_column("note", overflow="fold", max_width=48)
    md = ["| plan | method | " + " | ".join(h for _, h in METRICS) + " | note |",
          "|---|---|" + "---:|" * len(METRICS) + "---|"]
    for plan, res in results.items():
        for m in METHODS:
            if m not in res:
                continue
            c = res[m]
            if c["error"]:
                table.add_row(plan, m, f"[red]{c['error']}[/]", *[""] * (len(METRICS) - 1), "")
                md.append(f"| {plan} | {m} | {c['error']} |" + " |" * len(METRICS))
            else:
                vals = [_fmt(c["metrics"].get(k)) for k, _ in METRICS]
                table.add_row(plan, m, *vals, c["note"] or "")
                md.append(f"| {plan} | {m} | " + " | ".join(vals) + f" | {c['note'] or ''} |")
        table.add_section()
    means = summarise(results)
    mt = Table(title="means per method (plans with numbers) and issue-4 goals / quoted peers")
    mt.add_column("method")
    mt.add_column("plans", justify="right")
    for _, head in METRICS:
        mt.add_column(head, justify="right")
    mt.add_column("goal / quoted")
    md += ["", "| method | plans | " + " | ".join(h for _, h in METRICS) + " | goal / quoted |",
           "|---|---:|" + "---:|" * len(METRICS) + "---|"]
    for m in METHODS:
        mm = means[m]
        vals = [_fmt(mm.get(k)) for k, _ in METRICS]
        mt.add_row(m, str(mm["plans"]), *vals, _goal_text(m, mm))
        md.append(f"| {m} | {mm['plans']} | " + " | ".join(vals) + f" | {_goal_text(m, mm)} |")
    return table, mt, "\n".join(md) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the evaluation chain; return the exit code (0 unless no plan could be found)."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--plans", help="comma-separated plan names (default: all dev plans)")
    ap.add_argument("--jobs", type=int, default=1, help="plans processed in parallel")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--people", type=int, default=20)
    ap.add_argument("--hours", type=float, default=8.0)
    ap.add_argument("--days", type=int, default=5)
    ap.add_argument("--routine", help="simulate with these Routine fields, e.g. model=sfm")
    ap.add_argument("--sensor",
                    help="simulate with these SensorModel fields, e.g. rate_hz=4,error_r95_m=0.15")
    ap.add_argument("--no-ours", action="store_true", help="skip ours·sightings")
    ap.add_argument("--no-map", action="store_true", help="skip ours·map")
    ap.add_argument("--no-simulate", action="store_true",
                    help="use only already cached simulated weeks (others: n/a)")
    ap.add_argument("--sightings-dir", type=Path,
                    help="take each plan's sightings from DIR/NAME*.parquet instead of simulating")
    ap.add_argument("--cache", type=Path, default=CACHE)
    ap.add_argument("--json", type=Path, help="also write all results as JSON")
    ap.add_argument("--markdown", type=Path, help="also write the tables as Markdown")
    args = ap.parse_args(argv)
    console = Console() if sys.stdout.isatty() else Console(width=200)
    available = dev_plans()
    if not available:
        console.print(f"[red]no dev plans found under {IPA}[/]")
        return 2
    plans = available
    if args.plans:
        plans = [p.strip() for p in args.plans.split(",") if p.strip()]
        unknown = [p for p in plans if p not in available]
        if unknown:
            console.print(f"[red]unknown plan(s) {', '.join(unknown)}; dev plans: "
                          f"{', '.join(available)}[/]")
            return 2
    from treadmap.simulate import Routine, SensorModel

    try:
        routine = parse_overrides(args.routine, Routine)
        sensor = parse_overrides(args.sensor, SensorModel)
    except ValueError as exc:
        console.print(f"[red]{exc}[/]")
        return 2
    cfg = Config(seed=args.seed, people=args.people, hours=args.hours, days=args.days,
                 cache=args.cache, run_ours=not args.no_ours, run_map=not args.no_map,
                 simulate=not args.no_simulate, sightings_dir=args.sightings_dir,
                 routine=routine, sensor=sensor)
    results: dict[str, dict[str, dict[str, Any]]] = {}
    t0 = time.perf_counter()
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[stage]}"),
                  TimeElapsedColumn(), console=console, transient=False) as progress:
        tasks = {p: progress.add_task(p, total=1, stage="queued") for p in plans}

        def report(plan: str, stage: str) -> None:
            progress.update(tasks[plan], stage=stage, completed=1 if stage == "done" else 0)

        if args.jobs <= 1:
            for p in plans:
                results[p] = run_plan(p, cfg, report)
        else:
            with Manager() as mgr:
                queue = mgr.Queue()
                with ProcessPoolExecutor(max_workers=args.jobs) as pool:
                    futs: dict[Future[Any], str] = {pool.submit(_worker, p, cfg, queue): p
                                                    for p in plans}
                    pending = set(futs)
                    while pending:
                        done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                        while not queue.empty():
                            report(*queue.get())
                        for f in done:
                            p = futs[f]
                            try:
                                results[p] = f.result()
                            except Exception as exc:  # noqa: BLE001
                                results[p] = {m: {"metrics": {}, "error": f"worker: {exc}",
                                                  "note": None} for m in METHODS}
                            report(p, "done")
    ordered = {p: results[p] for p in plans}
    table, means, md = render(ordered, cfg)
    console.print(table)
    console.print(means)
    console.print(f"[dim]{len(plans)} plans in {time.perf_counter() - t0:.0f} s; cache "
                  f"{cfg.cache}[/]")
    if args.json:
        _write_json(args.json, {"config": {"seed": cfg.seed, "people": cfg.people,
                                           "hours": cfg.hours, "days": cfg.days},
                                "results": ordered, "means": summarise(ordered)})
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
