"""CLI commands of the linkage area: ``votes``, ``tune``, ``render`` (paper §4, Fig. 4, 6, 8)."""

from __future__ import annotations

import csv
import functools
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from treadmap.errors import ConfigError, InputError

if TYPE_CHECKING:
    import pyarrow as pa

    from treadmap.config import Settings
    from treadmap.model import Grid, LinkageDiagram

console = Console()
err = Console(stderr=True)

#: Default LL sweep of ``treadmap tune`` / ``render``: 0 to 1 m in 5 cm steps (paper Fig. 6).
DEFAULT_LLS = ",".join(f"{0.05 * k:.2f}" for k in range(21))


@contextmanager
def _progress() -> Iterator[Progress]:
    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), console=err, transient=True)
    with bar:
        yield bar


def _origin(text: str | None, settings: Settings) -> tuple[float, float]:
    if text is None:
        return settings.linkage.origin_x, settings.linkage.origin_y
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        return float(parts[0]), float(parts[1])
    except ValueError:
        raise ConfigError(f"--origin must be OX,OY in metres (e.g. --origin=0,0), got {text!r}"
                          ) from None


def _grid(settings: Settings, cell: float | None, origin: str | None) -> Grid:
    from treadmap.model import Grid

    ox, oy = _origin(origin, settings)
    return Grid(cell if cell is not None else settings.linkage.cell, ox, oy,
                settings.linkage.angle_deg)


def _lls(text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"--lls must be comma-separated metres, got {text!r}") from None
    if not vals or any(v < 0 for v in vals):
        raise ConfigError(f"--lls needs one or more non-negative lengths, got {text!r}")
    return sorted(set(vals))


def read_input(path: Path, settings: Settings) -> pa.Table:
    """Read and validate a sightings file (ingest contract); report refused rows on stderr."""
    from treadmap.ingest import read_sightings

    result = read_sightings(path, columns=settings.ingest)
    if result.quarantine:
        reasons = Counter(str(q["reason"]) for q in result.quarantine)
        first = result.quarantine[0]
        err.print(f"{path}: {len(result.quarantine)} row(s) refused: "
                  + ", ".join(f"{r} {n}" for r, n in sorted(reasons.items()))
                  + f" (first: row {first['row']}, {first['reason']}: {first.get('detail', '')})",
                  highlight=False)
    if result.table.num_rows == 0:
        raise InputError(f"{path}: no valid sightings")
    return result.table


def write_votes_csv(ld: LinkageDiagram, out: Path) -> int:
    """Write ``ix,iy,dir,votes,persons,linked`` (dir E/N, linked true/false), sorted."""
    from treadmap.model import DIR_NAMES

    out.parent.mkdir(parents=True, exist_ok=True)
    order = sorted(range(ld.ix.shape[0]),
                   key=lambda k: (int(ld.ix[k]), int(ld.iy[k]), int(ld.dir[k])))
    with out.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["ix", "iy", "dir", "votes", "persons", "linked"])
        for k in order:
            w.writerow([int(ld.ix[k]), int(ld.iy[k]), DIR_NAMES[int(ld.dir[k])], int(ld.votes[k]),
                        int(ld.persons[k]), "true" if ld.linked[k] else "false"])
    return len(order)


def votes(
    ctx: typer.Context,
    input_file: Annotated[Path, typer.Argument(metavar="INPUT",
                                               help="Sightings file: CSV, Parquet or JSON Lines.")],
    out: Annotated[Path, typer.Option("--out", help="Output CSV path.")],
    cell: Annotated[float | None, typer.Option("--cell", help="Cell size c (m).")] = None,
    lt: Annotated[float | None, typer.Option("--lt", help="Linkage Time LT (s).")] = None,
    ll: Annotated[float | None, typer.Option("--ll", help="Linkage Length LL (m).")] = None,
    origin: Annotated[str | None, typer.Option("--origin", help="Grid origin OX,OY (m).")] = None,
    keep: Annotated[float | None, typer.Option("--keep", help="Fraction p of voted edges "
                                                              "kept by the threshold.")] = None,
    max_speed: Annotated[float | None, typer.Option(
        "--max-speed", help="Drop speed outliers above V m/s first (ingest rule); off by "
                            "default.")] = None,
) -> None:
    """Vote table of a sightings file by the paper's rule (no archive needed).

    CSV columns ix,iy,dir,votes,persons,linked: dir is E (edge to (ix+1,iy))
    or N (edge to (ix,iy+1)); linked is true/false (in the strongest
    fraction --keep of voted edges); rows sorted by (ix, iy, dir). Each
    person's rows are taken in time order, duplicates of (person, t) keep
    the first, no speed filter unless --max-speed. Unset options come from
    the linkage section of the settings.

    Example: treadmap votes s.csv --cell 0.3 --lt 5 --ll 0.4 --origin=0,0
    --keep 0.6 --out votes.csv
    """
    from treadmap.cli import settings_of
    from treadmap.linkage import votes_of_table

    settings = settings_of(ctx)
    lk = settings.linkage
    table = read_input(input_file, settings)
    ld = votes_of_table(table, grid=_grid(settings, cell, origin), lt=lk.lt if lt is None else lt,
                        ll=lk.ll if ll is None else ll, keep=lk.keep if keep is None else keep,
                        max_speed=max_speed)
    n = write_votes_csv(ld, out)
    console.print(f"{table.num_rows:,} sightings → {n:,} voted edges, {int(ld.linked.sum()):,} "
                  f"linked → {out}", highlight=False)


def _sweep(table: pa.Table, lls: list[float], *, grid: Grid, lt: float,
           max_speed: float | None) -> list[tuple[float, int]]:
    from treadmap.linkage import sweep_max_vote

    with _progress() as bar:
        task = bar.add_task("LL sweep", total=len(lls))
        return sweep_max_vote(table, lls, grid=grid, lt=lt, max_speed=max_speed,
                              on_step=lambda _ll, _m: bar.advance(task))


def tune(
    ctx: typer.Context,
    input_file: Annotated[Path, typer.Argument(metavar="INPUT", help="Sightings file.")],
    lls: Annotated[str, typer.Option("--lls", help="Comma-separated LL values (m).")]
    = DEFAULT_LLS,
    cell: Annotated[float | None, typer.Option("--cell", help="Cell size c (m).")] = None,
    lt: Annotated[float | None, typer.Option("--lt", help="Linkage Time LT (s).")] = None,
    origin: Annotated[str | None, typer.Option("--origin", help="Grid origin OX,OY (m).")] = None,
    tol: Annotated[float, typer.Option("--tol", help="Settle band as a fraction of the total "
                                                     "drop of the curve.")] = 0.1,
    max_speed: Annotated[float | None, typer.Option("--max-speed", help="Speed filter (m/s).")]
    = None,
    out: Annotated[Path | None, typer.Option("--out", help="Also write the sweep as CSV.")]
    = None,
) -> None:
    """Figure 6 sweep: max link vote against LL, and where the curve settles.

    The settle point is the smallest LL from which the curve stays inside a
    band of --tol times its total drop (max vote at the smallest LL minus
    the lowest max vote): past it a larger LL no longer removes desk
    build-up, which is what LL is for (the paper chose 0.4 m by eye).

    Example: treadmap tune sightings.csv --lls 0,0.1,0.2,0.3,0.4,0.6,0.8,1
    """
    from treadmap.cli import settings_of
    from treadmap.linkage import HEADING_SPREAD_DEG, segments_of_table, settle_ll, walking_angle

    settings = settings_of(ctx)
    if not 0 < tol < 1:
        raise ConfigError(f"--tol must be in (0, 1), got {tol}")
    values = _lls(lls)
    table = read_input(input_file, settings)
    grid = _grid(settings, cell, origin)
    lt_v = settings.linkage.lt if lt is None else lt
    segs = segments_of_table(table, lt=lt_v)
    n_seg = segs.num_rows
    console.print(f"{table.num_rows:,} sightings of {len(set(segs['person'].to_pylist())):,} "
                  f"person(s) in {n_seg:,} LT segments (split at gaps >= LT); mean step "
                  f"{sum(segs['path_m'].to_pylist()) / max(table.num_rows - n_seg, 1):.3f} m",
                  highlight=False)
    curve = _sweep(table, values, grid=grid, lt=lt_v, max_speed=max_speed)
    settle = settle_ll(curve, tol=tol)
    t = Table("LL (m)", "max link vote", title="Figure 6 sweep",
              caption=f"cell {grid.cell:g} m, LT {lt_v:g} s")
    for v, m in curve:
        t.add_row(f"{v:g}", str(m), style="bold red" if v == settle else None)
    console.print(t)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        with out.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(["ll", "max_vote"])
            w.writerows([f"{v:g}", m] for v, m in curve)
    console.print(f"the curve settles at LL = {settle:g} m (band {tol:g} of the total drop)",
                  highlight=False)
    heading, share = walking_angle(table, lt=lt_v)
    console.print(f"people walk mostly at {heading:g}° (mod 90°) to the positioning frame "
                  f"({share:.0%} of the metres walked within "
                  f"±{HEADING_SPREAD_DEG}°); linkage.angle_deg is "
                  f"{settings.linkage.angle_deg:g}. Where corridors carry the walking, that "
                  "is the angle of the main walls: set linkage.angle_deg to it to lay the "
                  "cells along them.", highlight=False)
    walls = _walls_angle(table, settings, grid, lt_v, heading)
    if walls is not None:
        angle, there, along, at_heading = walls
        console.print(f"the walls (straight edges of the walked floor) run at about {angle:g}° "
                      f"(± 5°) to the positioning frame: {there:.0f} m of straight wall seen "
                      f"there, {along:.0f} m along the cells' axes", highlight=False)
        if grid.angle_deg == 0.0:
            from treadmap.alignment import choose_angle

            auto = choose_angle(heading, share, at_heading, along)
            console.print("linkage.auto_angle would " + (
                f"lay the cells at {auto:g}°" if auto else "keep the frame's axes")
                + f" ({at_heading:.0f} m of straight wall at the walking heading, "
                f"{along:.0f} m along the axes)", highlight=False)


def _walls_angle(table: Any, settings: Settings, grid: Grid, lt: float,
                 heading: float) -> tuple[float, float, float, float] | None:
    """The walls' angle to the positioning frame (:func:`treadmap.topology.walked.wall_angle`
    on the sightings' Linkage Diagram at the configured LL), the straight wall seen there and
    along the cells' axes, and the straight wall at the walking *heading* (positioning frame;
    :func:`treadmap.topology.walked.walls_along`), or None without linked space."""
    from treadmap.errors import TopologyError
    from treadmap.linkage import votes_of_table

    try:
        from treadmap.topology.movement import movement_space
        from treadmap.topology.walked import walked_floor, wall_angle, walls_along

        ld = votes_of_table(table, grid=grid, lt=lt, ll=settings.linkage.ll,
                            keep=settings.linkage.keep)
        if not ld.linked.any():
            return None
        space = movement_space(ld)
        floor = walked_floor(space)
        angle, there, along = wall_angle(space, floor=floor)
        at_heading = walls_along(space, heading - grid.angle_deg, floor=floor)
    except (ImportError, TopologyError):
        return None
    if there <= 0.0:  # no straight edge anywhere: nothing to say
        return None
    turned = (angle + grid.angle_deg + 45.0) % 90.0 - 45.0
    return round(turned, 1) + 0.0, there, along, at_heading


def _archive_diagram(settings: Settings, *, phases: int = 1
                     ) -> tuple[list[LinkageDiagram], list[Path], str]:
    """The current epoch of the archive: daily votes of each day in the window, summed, with
    the days' positioning noise (as ``refresh`` gives its topology), at cell phases 0 …
    *phases* − 1 (``[linkage] phases``; the first is the configured grid's)."""
    from treadmap import ingest, pipeline
    from treadmap.linkage import NoiseEstimate, day_noise, epoch_noise, windows_of_days

    lk = settings.linkage
    days = sorted(set(ingest.archived_days(settings.state)) | set(pipeline.vote_days(settings)))
    window = pipeline.epoch_window(days, until=None, epoch_days=lk.epoch_days)
    if not window:
        raise InputError(f"no archived sightings under {settings.state}; run `treadmap ingest` "
                         "first, or pass --input FILE")
    raw = {day: ingest.day_file(settings.state, day) for day in window}

    def stored(day: str, k: int) -> tuple[Path, Path]:
        vdir = pipeline.votes_dir(settings.state, day, k)
        return vdir / "edges.parquet", vdir / "cells.parquet"

    # the phases every day has, as refresh: raw sightings (voted again with the current
    # settings: fast, always consistent) or, for a day retention retired, its stored votes
    n = 1
    while n < phases and all(raw[d].is_file() or stored(d, n)[0].is_file() for d in window):
        n += 1
    sources: list[Path | list[tuple[Path, Path]]] = []
    noises: list[NoiseEstimate | None] = []
    day_files: list[Path] = []
    for day in window:
        if raw[day].is_file():
            sources.append(raw[day])
            day_files.append(raw[day])
            noises.append(day_noise(raw[day]))
        elif stored(day, 0)[0].is_file():  # raw day retired: its votes are the record
            sources.append([stored(day, k) for k in range(n)])
            noises.append(pipeline.day_meta_noise(settings, day))
    with _progress() as bar:
        task = bar.add_task("daily votes" if n == 1 else f"daily votes, {n} cell phases",
                            total=len(sources))
        # one scan of each raw day for all phases (linkage.day_votes_on_grids)
        lds = windows_of_days(sources, grids=[lk.phase_grid(k) for k in range(n)], lt=lk.lt,
                              ll=lk.ll, keep=lk.keep, min_persons=settings.privacy.min_persons,
                              advance=functools.partial(bar.advance, task))
    noise = epoch_noise([e for e in noises if e is not None])
    for ld in lds:
        ld.noise_m = noise
    return lds, day_files, f"{window[0]}..{window[-1]}"


def _file_diagram(input_file: Path, settings: Settings, lls: list[float], *, phases: int = 1
                  ) -> tuple[list[LinkageDiagram], list[tuple[float, int]], str]:
    """The nightly job's diagram of one sightings file, and its Figure 6 sweep.

    The file is archived into a scratch state directory with *settings*' ingest rules
    (validation, speed outliers, reflection spikes, scale), then its current epoch is built as
    ``refresh`` builds it: per-day votes summed over the epoch window and thresholded. Raw votes
    of the whole file (``treadmap votes``) keep reflection outliers, which link through walls.
    """
    import dataclasses
    import tempfile

    from treadmap.ingest import ingest_paths

    with tempfile.TemporaryDirectory(prefix="treadmap-render-input-") as tmpname:
        scratch = dataclasses.replace(settings, state=Path(tmpname))
        report = ingest_paths(scratch, [input_file])
        if report.failed_files:
            raise InputError(next(iter(report.failed_files.values())))
        if report.reasons:
            err.print(f"{input_file}: {sum(report.reasons.values())} row(s) left out by the "
                      "ingest rules: " + ", ".join(f"{r} {n}" for r, n in
                                                   sorted(report.reasons.items())),
                      highlight=False)
        if report.accepted == 0:
            raise InputError(f"{input_file}: no valid sightings")
        lds, day_files, window = _archive_diagram(scratch, phases=phases)
        curve = _archive_sweep(day_files, lls, scratch) if lls and day_files else []
    return lds, curve, f"{input_file} (days {window})"


def _archive_sweep(day_files: list[Path], lls: list[float], settings: Settings
                   ) -> list[tuple[float, int]]:
    import numpy as np

    from treadmap.linkage import day_votes

    lk = settings.linkage
    curve = []
    with _progress() as bar:
        task = bar.add_task("LL sweep", total=len(lls) * len(day_files))
        for value in lls:
            parts = []
            for f in day_files:
                e, _ = day_votes(f, grid=lk.grid, lt=lk.lt, ll=value)
                parts.append(np.stack([e["ix"].to_numpy().astype(np.int64),
                                       e["iy"].to_numpy().astype(np.int64),
                                       e["dir"].to_numpy().astype(np.int64),
                                       e["votes"].to_numpy()], axis=1))
                bar.advance(task)
            allv = np.concatenate(parts) if parts else np.zeros((0, 4), np.int64)
            if allv.shape[0] == 0:
                curve.append((value, 0))
                continue
            _, inv = np.unique(allv[:, :3], axis=0, return_inverse=True)
            curve.append((value, int(np.bincount(inv.ravel(), weights=allv[:, 3]).max())))
    return curve


def render(
    ctx: typer.Context,
    out: Annotated[Path, typer.Option("--out", help="Folder for the PNGs.")] = Path("figures"),
    input_file: Annotated[Path | None, typer.Option(
        "--input", help="A sightings file; default: the archive's current epoch.")] = None,
    lls: Annotated[str, typer.Option("--lls", help="LL values of the Figure 6 sweep (m); "
                                                   "empty to skip it.")] = DEFAULT_LLS,
    with_topology: Annotated[bool, typer.Option(
        "--topology/--no-topology", help="Also draw Figures 9-12 of the topology stage.")]
    = True,
) -> None:
    """PNG figures of the Linkage Diagram stage.

    Occupancy grid linear and log (Fig. 4), max link vote vs LL (Fig. 6),
    the thresholded Linkage Diagram over the occupancy (Fig. 8), and the
    topology stage's Figures 9-12 (skip them with --no-topology).
    Source: the current epoch of the archive in the state directory, or
    --input FILE: the file is archived into a scratch state first (the
    ingest rules drop speed outliers and reflection spikes) and its latest
    epoch window is voted day by day and thresholded, as `refresh` does;
    `treadmap votes FILE` gives the raw votes instead.

    Example: treadmap render --input sightings.csv --out figures/
    """
    from treadmap import render as rendering
    from treadmap.cli import settings_of
    from treadmap.linkage import settle_ll

    settings = settings_of(ctx)
    lk = settings.linkage
    values = _lls(lls) if lls.strip() else []
    curve: list[tuple[float, int]] = []
    phases = max(1, lk.phases) if with_topology else 1
    if input_file is not None:
        lds, curve, source = _file_diagram(input_file, settings, values, phases=phases)
    else:
        lds, day_files, source = _archive_diagram(settings, phases=phases)
        if values and day_files:
            curve = _archive_sweep(day_files, values, settings)
    ld = lds[0]
    settle = settle_ll(curve) if curve else None
    topo: Any = None
    consensus: Any = None
    if with_topology:
        from treadmap.errors import TopologyError

        try:
            from treadmap.topology import analyse_diagram, build_consensus_topology

            topo = analyse_diagram(ld, settings=settings.topology)
            if len(lds) > 1:  # what refresh stores: the rooms the cell phases agree on
                consensus = build_consensus_topology(lds, settings=settings.topology)
        except (ImportError, TopologyError) as exc:
            err.print(f"topology figures skipped: {exc}", highlight=False)
    paths = rendering.render(ld, out, curve=curve or None, settle=settle, lt=lk.lt, topology=topo,
                             consensus=consensus)
    console.print(f"figures of {source}:", highlight=False)
    for p in paths:
        console.print(f"  {p}", highlight=False)


def register(app: typer.Typer) -> None:
    """Register this area's commands on *app*."""
    app.command("votes")(votes)
    app.command("tune")(tune)
    app.command("render")(render)
