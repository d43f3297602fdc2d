"""Configuration: ``treadmap.toml`` (or ``--config``) overridden by ``TREADMAP_*`` variables.

Every key ``[section] key = value`` can be overridden by ``TREADMAP_SECTION_KEY``; a few
top-level shortcuts exist: ``TREADMAP_STATE`` (state directory) and ``TREADMAP_NEO4J_URI``,
``TREADMAP_NEO4J_USER``, ``TREADMAP_NEO4J_PASSWORD``.

Examples
--------
>>> s = load_settings(env={"TREADMAP_LINKAGE_LT": "4.0"}, path=None)
>>> s.linkage.lt
4.0
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, get_type_hints

from treadmap.errors import ConfigError
from treadmap.model import Grid


@dataclass
class LinkageSettings:
    """Linkage Diagram parameters (paper §4)."""

    cell: float = 0.3
    origin_x: float = 0.0
    origin_y: float = 0.0
    #: The cells run at this angle (degrees, anticlockwise) to the positioning frame's axes:
    #: set it to the angle of the building's main walls (``treadmap tune`` estimates it from
    #: the walking directions) when the frame does not run along them.
    angle_deg: float = 0.0
    #: While ``angle_deg`` is 0, the first refresh with enough walking estimates it and pins
    #: it in ``<state>/grid.json`` (:mod:`treadmap.alignment`); false keeps the frame's axes.
    auto_angle: bool = True
    lt: float = 5.0
    ll: float = 0.4
    keep: float = 0.6
    epoch_days: int = 27
    #: Cell phases: the votes are also cast on grids whose origin lies ``k / phases`` of a
    #: cell further along both of the grid's axes (k = 1 … phases − 1), and an epoch keeps the
    #: rooms and doorways most phases agree on (:mod:`treadmap.topology.consensus`): where the
    #: cell boundaries fall moves single rooms as much as any change of method. 1: one grid.
    phases: int = 4

    @property
    def grid(self) -> Grid:
        """The cell grid these settings describe."""
        return Grid(self.cell, self.origin_x, self.origin_y, self.angle_deg)

    def phase_grid(self, k: int) -> Grid:
        """The grid of cell phase *k* (0: :attr:`grid`): its origin moved ``k / phases`` of a
        cell along both of the grid's axes.

        >>> g = LinkageSettings(phases=4, angle_deg=90.0).phase_grid(2)
        >>> round(g.ox, 6), round(g.oy, 6), g.angle_deg
        (-0.15, 0.15, 90.0)
        """
        if self.phases < 1:
            raise ConfigError(f"[linkage] phases: expected at least 1, got {self.phases}")
        if not 0 <= k < self.phases:
            raise ConfigError(f"cell phase {k} out of range 0..{self.phases - 1}")
        if k == 0:
            return self.grid
        s = k * self.cell / self.phases
        t = math.radians(self.angle_deg)
        return Grid(self.cell, self.origin_x + (math.cos(t) - math.sin(t)) * s,
                    self.origin_y + (math.sin(t) + math.cos(t)) * s, self.angle_deg)


@dataclass
class IngestSettings:
    """Sightings contract: column names and the outlier speed limit."""

    person: str = "person"
    t: str = "t"
    x: str = "x"
    y: str = "y"
    z: str = "z"
    floor: str = "floor"
    max_speed: float = 10.0
    #: Reflection spikes: a sighting at least ``spike_m`` from both time neighbours (each within
    #: ``spike_window_s``) while those two lie within ``spike_m / 2`` of each other is a
    #: reflection (the tag cannot go out and back like that). 0 disables the rule.
    spike_m: float = 1.0
    spike_window_s: float = 2.5
    #: Sightings dated more than this many seconds after the ingest clock are quarantined.
    max_future_s: float = 300.0
    #: Multiply x, y, z by this to get metres (e.g. 0.001 for a millimetre feed).
    scale: float = 1.0
    #: A Parquet file with more rows is ingested this many rows at a time, so that memory
    #: stays bounded (about 0.5 kB per row in flight) however large the export.
    batch_rows: int = 2_000_000


@dataclass
class TopologySettings:
    """Topology stage parameters (paper §5)."""

    door_width: float = 1.5
    resolution: float = 0.05
    min_room_area: float = 1.0
    #: A critical line is a door when both regions it joins are this many times wider.
    door_ratio: float = 1.5


@dataclass
class Neo4jSettings:
    """The Neo4j world model: an external server, or the managed one when ``uri`` is empty."""

    uri: str = ""
    user: str = "neo4j"
    password: str = ""
    database: str = "neo4j"
    bind: str = "127.0.0.1"
    port: int = 0
    auth: bool = False
    heap: str = "512m"
    pagecache: str = "256m"


@dataclass
class ScheduleSettings:
    """APScheduler cron trigger (UTC) for the nightly refresh."""

    cron: str = "0 2 * * *"
    misfire_grace_hours: float = 12.0
    #: Seconds a refresh waits for the refresh lock held by another (0: fail at once, <0: ever).
    lock_timeout: float = 0.0


@dataclass
class DriftSettings:
    """Change detection between epochs."""

    persist_epochs: int = 2
    min_overlap: float = 0.5


@dataclass
class AlertSettings:
    """Alert sinks."""

    log: bool = True
    jsonl: str = ""
    webhook: str = ""
    webhook_retries: int = 3


@dataclass
class PrivacySettings:
    """Privacy controls."""

    min_persons: int = 1


@dataclass
class RetentionSettings:
    """Archive retention: raw sightings older than ``raw_days`` are deleted (0 keeps all)."""

    raw_days: int = 0


@dataclass
class Settings:
    """All of treadmap's settings."""

    state: Path = Path(".treadmap")
    linkage: LinkageSettings = field(default_factory=LinkageSettings)
    ingest: IngestSettings = field(default_factory=IngestSettings)
    topology: TopologySettings = field(default_factory=TopologySettings)
    neo4j: Neo4jSettings = field(default_factory=Neo4jSettings)
    schedule: ScheduleSettings = field(default_factory=ScheduleSettings)
    drift: DriftSettings = field(default_factory=DriftSettings)
    alerts: AlertSettings = field(default_factory=AlertSettings)
    privacy: PrivacySettings = field(default_factory=PrivacySettings)
    retention: RetentionSettings = field(default_factory=RetentionSettings)
    source: Path | None = None


def _coerce(value: Any, typ: Any, where: str) -> Any:
    try:
        if typ is bool:
            if isinstance(value, bool):
                return value
            text = str(value).strip().lower()
            if text in ("1", "true", "yes", "on"):
                return True
            if text in ("0", "false", "no", "off"):
                return False
            raise ValueError(value)
        if typ is int:
            if isinstance(value, bool):
                raise ValueError(value)
            return int(value)
        if typ is float:
            if isinstance(value, bool):
                raise ValueError(value)
            return float(value)
        if typ is str:
            return str(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected {typ.__name__}, got {value!r}") from None
    return value


def _apply(section: Any, values: Mapping[str, Any], where: str) -> None:
    hints = get_type_hints(type(section))
    names = {f.name for f in dataclasses.fields(section)}
    for key, value in values.items():
        if key not in names:
            raise ConfigError(f"{where}: unknown key {key!r} (known: {', '.join(sorted(names))})")
        setattr(section, key, _coerce(value, hints[key], f"{where}.{key}"))


def load_settings(
    path: Path | str | None = "treadmap.toml",
    *,
    env: Mapping[str, str] | None = None,
    state: Path | str | None = None,
) -> Settings:
    """Load settings from *path* (skipped when absent) and environment overrides.

    Parameters
    ----------
    path : path or None
        A TOML file. The default ``treadmap.toml`` is read only when it exists; an explicitly
        named file that does not exist is an error.
    env : mapping, optional
        Environment to read ``TREADMAP_*`` overrides from (default ``os.environ``).
    state : path, optional
        State directory given on the command line; wins over everything else.
    """
    env = os.environ if env is None else env
    settings = Settings()
    sections = {
        f.name: getattr(settings, f.name)
        for f in dataclasses.fields(settings)
        if dataclasses.is_dataclass(getattr(settings, f.name))
    }
    if path is not None:
        p = Path(path)
        if p.is_file():
            try:
                data = tomllib.loads(p.read_text(encoding="utf-8"))
            except (OSError, tomllib.TOMLDecodeError) as exc:
                raise ConfigError(f"{p}: cannot read configuration: {exc}") from None
            settings.source = p
            for key, value in data.items():
                if key == "state":
                    settings.state = Path(str(value))
                elif key in sections and isinstance(value, dict):
                    _apply(sections[key], value, f"{p}: [{key}]")
                else:
                    raise ConfigError(f"{p}: unknown section or key {key!r}")
        elif str(path) != "treadmap.toml":
            raise ConfigError(f"configuration file {p} does not exist")
    for name, value in sorted(env.items()):
        if not name.startswith("TREADMAP_"):
            continue
        rest = name[len("TREADMAP_") :].lower()
        if rest == "state":
            settings.state = Path(value)
            continue
        sec, _, key = rest.partition("_")
        if sec in sections and key:
            _apply(sections[sec], {key: value}, f"environment {name}")
    if state is not None:
        settings.state = Path(state)
    if settings.linkage.phases < 1:
        raise ConfigError(f"[linkage] phases: expected at least 1, got {settings.linkage.phases}")
    # the cells' angle a refresh pinned for this state (linkage.auto_angle)
    from treadmap.alignment import apply_pinned

    return apply_pinned(settings)
