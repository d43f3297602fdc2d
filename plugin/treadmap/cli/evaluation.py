"""CLI commands of the evaluation area: ``treadmap evaluate`` and ``treadmap export``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from treadmap.errors import ConfigError, TreadmapError

console = Console()

_ROWS: list[tuple[str, tuple[str, ...]]] = [
    ("coverage", ("coverage",)),
    ("precision", ("precision",)),
    ("recall", ("recall",)),
    ("precision (pooled)", ("precision_pooled",)),
    ("recall (pooled)", ("recall_pooled",)),
    ("mean best IoU", ("mean_iou",)),
    ("GT rooms graded", ("counts", "gt_rooms")),
    ("segments", ("counts", "segments")),
    ("doorway precision @0.5 m", ("doorways", "precision")),
    ("doorway recall @0.5 m", ("doorways", "recall")),
    ("doorway F1 @0.5 m", ("doorways", "f1")),
    ("doorway median width error (m)", ("doorways", "median_width_error_m")),
    ("doorway F1 @1 m", ("doorways_1m", "f1")),
    ("GT / predicted doorways", ("doorways", "n_truth")),
    ("adjacency precision", ("adjacency", "precision")),
    ("adjacency recall", ("adjacency", "recall")),
    ("adjacency F1", ("adjacency", "f1")),
]


def _get(d: dict[str, Any] | None, path: tuple[str, ...]) -> Any:
    cur: Any = d
    for key in path:
        if not isinstance(cur, dict):
            return None
        cur = cur.get(key)
    return cur


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def scores_table(doc: dict[str, Any]) -> Table:
    """A rich table of a ``--json`` document: metric × (all rooms, entered rooms)."""
    entered = doc.get("entered")
    table = Table(title=f"{doc.get('plan', '')}: {Path(str(doc.get('predicted', ''))).name}",
                  title_justify="left")
    table.add_column("metric")
    table.add_column("all rooms", justify="right")
    title = "entered rooms"
    if entered:
        title += f" (≥{entered.get('min_sightings')} sightings)"
    table.add_column(title, justify="right")
    for name, path in _ROWS:
        if path == ("doorways", "n_truth"):
            a = f"{_get(doc, path)} / {_get(doc, ('doorways', 'n_predicted'))}"
            b = (f"{_get(entered, path)} / {_get(entered, ('doorways', 'n_predicted'))}"
                 if entered else "–")
        else:
            a, b = _fmt(_get(doc, path)), _fmt(_get(entered, path)) if entered else "–"
        table.add_row(name, a, b)
    return table


def register(app: typer.Typer) -> None:
    """Register this area's commands on *app*."""

    @app.command("evaluate")
    def evaluate_cmd(
        truth: Annotated[
            Path, typer.Option("--truth", help="Ground truth NAME_gt_segmentation.png.")
        ],
        map_: Annotated[
            Path, typer.Option("--map", help="The plain map NAME.png the truth is drawn on.")
        ],
        predicted: Annotated[
            Path,
            typer.Option(
                "--predicted",
                help="Our GeoJSON export (.geojson/.json) or a label image (one colour per "
                "segment, black = none).",
            ),
        ],
        sightings: Annotated[
            Path | None,
            typer.Option(
                "--sightings",
                help="Sightings file (CSV/Parquet/JSONL contract): also grade only the GT rooms "
                "holding >= 50 sightings.",
            ),
        ] = None,
        json_out: Annotated[
            Path | None, typer.Option("--json", help="Write all scores as JSON to this file.")
        ] = None,
        resolution: Annotated[
            float, typer.Option("--resolution", help="Metres per pixel of the map.")
        ] = 0.05,
    ) -> None:
        """Score a segmentation against IPA ground truth (Bormann et al. ICRA 2016 metrics,
        doorways, adjacency).

        Example: treadmap evaluate --truth lab_ipa_gt_segmentation.png --map lab_ipa.png
        --predicted out.geojson --sightings week.parquet --json scores.json
        """
        from treadmap.evaluate import load_prediction, read_sightings_xy, score
        from treadmap.floorplan import load_ground_truth

        gt = load_ground_truth(truth, map_path=map_, resolution=resolution)
        pred = load_prediction(predicted, truth=gt)
        table = read_sightings_xy(sightings) if sightings is not None else None
        result = score(gt, pred, sightings=table)
        doc = result.to_dict()
        console.print(scores_table(doc))
        for note in doc["notes"]:
            console.print(f"[dim]note: {note}[/]")
        if json_out is not None:
            json_out.parent.mkdir(parents=True, exist_ok=True)
            json_out.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n", encoding="utf-8")
            console.print(f"scores written to {json_out}")

    @app.command("export")
    def export_cmd(
        ctx: typer.Context,
        out: Annotated[Path, typer.Option("--out", help="Output file.")],
        fmt: Annotated[
            str, typer.Option("--format", help="Export format (only 'geojson').")
        ] = "geojson",
        epoch: Annotated[
            str | None, typer.Option("--epoch", help="Epoch id (default: the newest).")
        ] = None,
    ) -> None:
        """Write the current epoch's rooms, doorways and objects as GeoJSON (metric floor frame).

        Example: treadmap --state .treadmap export --format geojson --out building.geojson
        """
        from treadmap.cli import settings_of
        from treadmap.export import write_geojson

        if fmt.lower() != "geojson":
            raise ConfigError(f"--format {fmt!r}: only 'geojson' is supported")
        settings = settings_of(ctx)
        try:
            from treadmap.pipeline import load_topology
        except ImportError as exc:  # pragma: no cover - the pipeline ships with the package
            raise TreadmapError(f"export needs treadmap.pipeline.load_topology: {exc}") from None
        topo = load_topology(settings, epoch) if epoch else load_topology(settings)
        if not topo.regions and not topo.doorways:
            console.print(f"[yellow]warning:[/] {settings.state}: the epoch holds no regions")
        path = write_geojson(topo, out)
        console.print(
            f"{len(topo.regions)} regions, {len(topo.doorways)} doorways, {len(topo.objects)} "
            f"objects written to {path}"
        )
