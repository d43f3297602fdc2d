"""Which way the building lies in the positioning frame: the cells' angle, found once.

The paper lays its cells along the positioning frame's axes (§4). A building lying askew in
that frame — a motion-capture lab set up at 45° to its walls, a tracker calibrated on a
landmark — then has its walls as staircases of cells, and the topology stage loses doorways
and rooms along them (README, "How the building lies in the positioning frame").
``linkage.angle_deg`` lays the cells along the walls; this module finds it from the archive.

With ``linkage.auto_angle`` on (the default) and ``linkage.angle_deg`` left at 0, the first
refresh with enough walking estimates the angle (:func:`estimate`) and pins it in
``<state>/grid.json`` (:func:`pin`). Every later command reads it from there
(:func:`apply_pinned`, called by :func:`treadmap.config.load_settings`), so all epochs share
one grid and the daily votes are not recomputed for a wandering estimate. Delete the file to
estimate again; set ``auto_angle = false`` to keep the cells on the frame's axes.

The rule (:func:`choose_angle`) asks for two independent signs: people walk mostly at one
heading (along corridors), and the walked floor shows long straight walls at that heading
and few along the frame's axes. A building whose busiest path runs diagonally across a hall
has the one without the other and keeps the frame's axes.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from treadmap.errors import ConfigError, InputError, TopologyError

if TYPE_CHECKING:
    from treadmap.config import Settings

#: The file under the state directory holding the pinned angle.
GRID_FILE = "grid.json"
#: Walking headings nearer the frame's axes than this (degrees) keep the axes: the cells'
#: staircase along such a wall is a step every 11 cells or more.
MIN_ANGLE_DEG = 5.0
#: The heading walked most must carry this share of the metres walked within
#: ``HEADING_SPREAD_DEG`` of it; headings spread evenly give 7 / 90 ≈ 0.08.
MIN_SHARE = 0.12
#: Straight wall (metres, :func:`treadmap.topology.walked.walls_along`) the walked floor must
#: show at the walking heading, and how many times more than along the frame's axes.
MIN_WALLS_M = 10.0
WALLS_RATIO = 2.0
#: Metres walked before the angle is judged (and pinned); the THÖR lab's recording of 1.6 km
#: shows its 43° walls.
MIN_WALKED_M = 1000.0


@dataclass(frozen=True, slots=True)
class Alignment:
    """An estimate of the cells' angle (:func:`estimate`), as pinned in ``grid.json``.

    Attributes
    ----------
    angle_deg : float
        The angle chosen for ``linkage.angle_deg`` (0: the frame's axes).
    walking_deg, walking_share, walked_m : float
        The heading walked most (modulo 90°, in [-45°, 45°)), the share of the metres walked
        near it and the metres walked (:func:`treadmap.linkage.heading_of`).
    walls_m, axes_m : float
        Straight wall seen at the walking heading and along the frame's axes (metres; 0 when
        the heading alone ruled the angle out).
    days : tuple of str
        First and last day of the window it was estimated on.
    """

    angle_deg: float
    walking_deg: float
    walking_share: float
    walked_m: float
    walls_m: float
    axes_m: float
    days: tuple[str, str]

    def describe(self) -> str:
        """One line for the refresh's output."""
        where = (f"the cells laid at {self.angle_deg:g}° to the positioning frame"
                 if self.angle_deg else "the cells kept on the positioning frame's axes")
        return (f"{where} (linkage.auto_angle, days {self.days[0]}..{self.days[1]}): people "
                f"walk mostly at {self.walking_deg:g}° ({self.walking_share:.0%} of "
                f"{self.walked_m:,.0f} m), {self.walls_m:.0f} m of straight wall seen there "
                f"and {self.axes_m:.0f} m along the axes; pinned in {GRID_FILE}")


def heading_qualifies(walking_deg: float, share: float) -> bool:
    """Whether a walking heading is off the axes and stands out enough to lay cells along."""
    return abs(walking_deg) >= MIN_ANGLE_DEG and share >= MIN_SHARE


def choose_angle(walking_deg: float, share: float, walls_m: float, axes_m: float) -> float:
    """The cells' angle: the walking heading where walls run along it, else 0 (the axes).

    Parameters
    ----------
    walking_deg, share : float
        The heading walked most and its share (:func:`treadmap.linkage.heading_of`).
    walls_m, axes_m : float
        Straight wall the walked floor shows at that heading and along the frame's axes.

    Examples
    --------
    A lab at 43° to its motion-capture frame, and an office whose main path crosses a hall
    diagonally:

    >>> choose_angle(43.4, 0.15, walls_m=43.5, axes_m=0.0)
    43.4
    >>> choose_angle(28.4, 0.13, walls_m=7.0, axes_m=3.6)
    0.0
    >>> choose_angle(1.5, 0.2, walls_m=50.0, axes_m=0.0)   # near enough to the axes
    0.0
    """
    if not heading_qualifies(walking_deg, share):
        return 0.0
    if walls_m >= MIN_WALLS_M and walls_m >= WALLS_RATIO * axes_m:
        return float(walking_deg)
    return 0.0


def _walls_of_window(settings: Settings, day_files: list[Path],
                     walking_deg: float) -> tuple[float, float]:
    """Straight wall at *walking_deg* and along the axes in the walked floor of the window's
    Linkage Diagram with the cells on the frame's axes (votes made here, not stored)."""
    from treadmap.linkage import window_of_days
    from treadmap.model import Grid
    from treadmap.topology.movement import movement_space
    from treadmap.topology.walked import walked_floor, walls_along

    lk = settings.linkage
    ld = window_of_days(day_files, grid=Grid(lk.cell, lk.origin_x, lk.origin_y, 0.0), lt=lk.lt,
                        ll=lk.ll, keep=lk.keep, min_persons=settings.privacy.min_persons)
    if not ld.linked.any():
        return 0.0, 0.0
    try:
        space = movement_space(ld)
    except TopologyError:
        return 0.0, 0.0
    floor = walked_floor(space)
    return walls_along(space, walking_deg, floor=floor), walls_along(space, 0.0, floor=floor)


def estimate(settings: Settings, days: list[str]) -> Alignment | None:
    """The cells' angle from the archived sightings of *days* (:func:`choose_angle`), or
    None when they hold under ``MIN_WALKED_M`` of walking (too little to tell).

    The headings come from every day's raw sightings (``jobs/linkage_headings.sql``); the
    walls, only when the heading qualifies, from those days' Linkage Diagram on the frame's
    axes. Days whose raw sightings retention has removed, and damaged day files (which the
    votes report), are left out.
    """
    import pyarrow.parquet as pq

    from treadmap import ingest
    from treadmap.linkage import heading_histogram, heading_of
    from treadmap.pipeline import damaged_file_error

    lk = settings.linkage
    hist = np.zeros((3, 90))
    files: list[Path] = []
    for f in (ingest.day_file(settings.state, d) for d in days):
        if not f.is_file():
            continue
        try:
            hist += heading_histogram(pq.read_table(f, columns=["person", "t", "x", "y"]),
                                      lt=lk.lt)
        except (OSError, InputError):  # left out here; the votes report it
            continue
        except Exception as exc:
            if damaged_file_error(exc):  # a damaged Parquet file, as compute_daily_votes says
                continue
            raise
        files.append(f)
    if not files:
        return None
    walking, share, walked = heading_of(hist)
    if walked < MIN_WALKED_M:
        return None
    walls = axes = 0.0
    if heading_qualifies(walking, share):
        walls, axes = _walls_of_window(settings, files, walking)
    return Alignment(angle_deg=choose_angle(walking, share, walls, axes), walking_deg=walking,
                     walking_share=round(share, 4), walked_m=round(walked, 1),
                     walls_m=round(walls, 2), axes_m=round(axes, 2), days=(days[0], days[-1]))


def read_pinned(state_dir: Path) -> Alignment | None:
    """The alignment pinned under *state_dir*, or None when none is.

    Raises
    ------
    ConfigError
        The file exists but is not a pinned alignment (named, with what is wrong).
    """
    path = Path(state_dir) / GRID_FILE
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        days = data["days"]
        out = Alignment(angle_deg=float(data["angle_deg"]),
                        walking_deg=float(data["walking_deg"]),
                        walking_share=float(data["walking_share"]),
                        walked_m=float(data["walked_m"]), walls_m=float(data["walls_m"]),
                        axes_m=float(data["axes_m"]), days=(str(days[0]), str(days[1])))
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise ConfigError(f"{path}: not a pinned cell-grid angle ({type(exc).__name__}: "
                          f"{exc}); delete it to estimate the angle again") from None
    if not np.isfinite(out.angle_deg) or not -90.0 < out.angle_deg < 90.0:
        raise ConfigError(f"{path}: angle_deg must be finite and within (-90, 90), got "
                          f"{out.angle_deg!r}; delete the file to estimate it again")
    return out


def pin(state_dir: Path, alignment: Alignment) -> Path:
    """Write *alignment* to ``<state_dir>/grid.json`` (atomically) and return the path."""
    path = Path(state_dir) / GRID_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{GRID_FILE}.tmp")
    body = dataclasses.asdict(alignment)
    body["days"] = list(alignment.days)
    tmp.write_text(json.dumps(body, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def _auto(settings: Settings) -> bool:
    lk = settings.linkage
    return bool(lk.auto_angle) and lk.angle_deg == 0.0


def _with_angle(settings: Settings, pinned: Alignment) -> Settings:
    """*settings* carrying the *pinned* angle (in place; returned for chaining)."""
    if pinned.angle_deg:
        settings.linkage = dataclasses.replace(settings.linkage, angle_deg=pinned.angle_deg)
    return settings


def apply_pinned(settings: Settings) -> Settings:
    """*settings* with ``linkage.angle_deg`` set to the pinned angle, where ``auto_angle`` is
    on, no angle is configured and one is pinned (in place; returned for chaining)."""
    if _auto(settings):
        pinned = read_pinned(settings.state)
        if pinned is not None:
            _with_angle(settings, pinned)
    return settings


def align(settings: Settings, days: list[str]) -> tuple[Settings, list[str], list[str]]:
    """Settings for the refresh of the archive *days* (the epoch window), with notes and
    warnings for the operator.

    Where ``auto_angle`` is on, no angle is configured and none is pinned yet, the angle is
    estimated on *days* (:func:`estimate`) and pinned; *settings* then carry it (changed in
    place, as :func:`apply_pinned` does, so that a caller's later steps use the same grid).
    A non-zero angle is not pinned while a day's votes would have to stay on the old grid
    (its raw sightings retired): those votes cannot be made again.
    """
    if not _auto(settings) or not days:
        return settings, [], []
    pinned = read_pinned(settings.state)
    if pinned is not None:
        return _with_angle(settings, pinned), [], []
    found = estimate(settings, days)
    if found is None:
        return settings, [], []
    if found.angle_deg:
        from treadmap import ingest, pipeline

        retired = [d for d in pipeline.vote_days(settings)
                   if not ingest.day_file(settings.state, d).is_file()]
        if retired:
            return settings, [], [(f"the walls seem to run at {found.angle_deg:g}° to the "
                              f"positioning frame, but the cells stay on its axes: "
                              f"{len(retired)} day(s) of votes (from {retired[0]}) have no "
                              "raw sightings left to vote again; set linkage.angle_deg to "
                              "change the grid")]
    pin(settings.state, found)
    return _with_angle(settings, found), [found.describe()], []
