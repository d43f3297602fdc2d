"""CLI commands of the topology area: ``treadmap segment-map`` (map mode)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from treadmap.errors import ConfigError

console = Console()


def register(app: typer.Typer) -> None:
    """Register this area's commands on *app*."""

    @app.command("segment-map")
    def segment_map(
        ctx: typer.Context,
        map_png: Annotated[Path, typer.Argument(help="Occupancy-map image (white >= 250 free).")],
        out: Annotated[Path, typer.Option("--out", help="GeoJSON export to write.")],
        resolution: Annotated[
            float, typer.Option("--resolution", help="Metres per pixel of the map.")
        ] = 0.05,
        figures: Annotated[
            Path | None,
            typer.Option("--figures", help="Also write Figures 9–12 as PNGs into this folder."),
        ] = None,
    ) -> None:
        """Segment an occupancy map into rooms, doorways and objects (map mode, paper §5).

        Example: treadmap segment-map lab_ipa.png --resolution 0.05 --out lab_ipa.geojson
        """
        from treadmap.cli import settings_of
        from treadmap.export import write_geojson
        from treadmap.floorplan import load_plan
        from treadmap.topology import analyse_plan

        if not resolution > 0:
            raise ConfigError(f"--resolution must be positive, got {resolution}")
        settings = settings_of(ctx)
        plan = load_plan(map_png, resolution=resolution)
        result = analyse_plan(plan, settings=settings.topology)
        write_geojson(result.topology, out)
        topo = result.topology
        console.print(
            f"{map_png.name}: {len(topo.regions)} regions, {len(topo.doorways)} doorways, "
            f"{len(topo.objects)} objects → {out}", highlight=False)
        if figures is not None:
            from treadmap.topology.figures import render_topology

            for p in render_topology(result, figures, prefix=f"{plan.name}_"):
                console.print(f"  figure {p}", highlight=False)
