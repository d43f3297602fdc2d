"""Loaders turning the real pedestrian data sets in ``../shared/data`` into the sightings contract.

:func:`load` returns a :class:`pyarrow.Table` with columns ``person`` (string), ``t``
(timestamp[us, UTC]), ``x``, ``y`` (float64, metres), ``z`` (float64, nullable) and ``floor``
(string, nullable), sorted by (person, t). Every person id is prefixed with the format and the
file stem (``juelich:040_c_56_h-:17``) so ids from different files never collide. Where a data
set has only frame numbers or relative times, times are placed on a documented synthetic
epoch (below) using the frame rate from the data set's PROVENANCE.md.

Formats and frames
------------------
``juelich``
    PeTrack text files ``id frame x y z`` (``#`` comments) of the Jülich/Wuppertal experiments.
    Units from the header (``x/m``, ``x/cm``; a header without units means metres); files
    without any header follow the HERMES convention of PROVENANCE.md (centimetres, 16 fps).
    Frame rate from the ``framerate:`` header line. Frame: the experiment's own metric frame
    (as in the files, y up). ``z`` is the head height (metres). Epoch :data:`JUELICH_EPOCH`.
``edinburgh``
    Informatics Forum ``tracks.DDMon.txt`` (Matlab-like ``TRACK.Rn=[[x y frame];...]``).
    Pixels of the 640×480 overhead image, 24.7 mm/px (README): ``x_m = (x + 0.5)·0.0247``,
    ``y_m = (480 − y − 0.5)·0.0247`` — metres with the origin at the image's bottom-left
    corner, x right, y up (the project's raster convention). Frames at 9 fps from midnight UTC
    of the file's day (year 2009 from 24 Aug, else 2010, as in ``days.txt``).
``thor``
    THÖR CSV rows ``time_s, track_id, x_m, y_m, speed, angle`` (no header): metres in the
    motion-capture frame of the Örebro lab. Relative seconds from :data:`THOR_EPOCH`.
``ms-indoor``
    Microsoft Indoor Location Competition traces: ``unix_time_ms TYPE_WAYPOINT x_m y_m``
    rows (tab separated) — real UTC times, metres in the floor's local frame (origin
    bottom-left of ``floor_image.png``, y up). ``floor`` is ``SITE/FLOORNAME``.

A directory is loaded as all its files of the format (sorted; for ``ms-indoor`` only the
``path_waypoints`` traces, since the full sample traces repeat them).
"""

from __future__ import annotations

import datetime as dt
import io
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from treadmap.errors import InputError

#: Synthetic start of every Jülich run (the files carry frame numbers only).
JUELICH_EPOCH = dt.datetime(2020, 1, 1, tzinfo=dt.UTC)
#: Synthetic start of every THÖR run (the files carry relative seconds only).
THOR_EPOCH = dt.datetime(2019, 1, 1, tzinfo=dt.UTC)
#: Edinburgh: metres per image pixel on the ground (README) and frame rate (PROVENANCE).
EDINBURGH_M_PER_PX = 0.0247
EDINBURGH_FPS = 9.0
EDINBURGH_IMAGE_ROWS = 480
#: Jülich files without a header (HERMES ``uo-*`` runs): centimetres at 16 fps.
HERMES_FPS = 16.0

SCHEMA = pa.schema(
    [
        pa.field("person", pa.string(), nullable=False),
        pa.field("t", pa.timestamp("us", tz="UTC"), nullable=False),
        pa.field("x", pa.float64(), nullable=False),
        pa.field("y", pa.float64(), nullable=False),
        pa.field("z", pa.float64()),
        pa.field("floor", pa.string()),
    ]
)

_MONTHS = {
    m: i
    for i, m in enumerate(
        ["Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"],
        start=1,
    )
}


def _us(epoch: dt.datetime) -> int:
    return int(epoch.timestamp()) * 1_000_000 + epoch.microsecond


def _table(
    person: list[str] | npt.NDArray[np.object_],
    t_us: npt.NDArray[np.int64],
    x: npt.NDArray[np.float64],
    y: npt.NDArray[np.float64],
    z: npt.NDArray[np.float64] | None,
    floor: list[str | None] | None = None,
) -> pa.Table:
    n = len(t_us)
    return pa.table(
        {
            "person": pa.array(list(person), type=pa.string()),
            "t": pa.array(np.asarray(t_us, dtype=np.int64), type=pa.timestamp("us", tz="UTC")),
            "x": pa.array(np.asarray(x, dtype=np.float64)),
            "y": pa.array(np.asarray(y, dtype=np.float64)),
            "z": pa.array(np.asarray(z, dtype=np.float64))
            if z is not None
            else pa.nulls(n, pa.float64()),
            "floor": pa.array(floor, type=pa.string())
            if floor is not None
            else pa.nulls(n, pa.string()),
        },
        schema=SCHEMA,
    )


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="strict")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read: {exc}") from None


def _numeric_rows(
    path: Path, text: str, *, min_cols: int, sep: str | None
) -> npt.NDArray[np.float64]:
    """Parse the non-comment lines of ``text`` as numbers, naming the first bad line."""
    rows: list[list[float]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split(sep) if sep else s.split()
        if len(parts) < min_cols:
            raise InputError(
                f"{path}:{lineno}: expected at least {min_cols} columns, got {len(parts)}"
            )
        try:
            vals = [float(v) for v in parts[:min_cols]]
        except ValueError:
            raise InputError(f"{path}:{lineno}: not a number in {s[:60]!r}") from None
        if not all(np.isfinite(vals)):
            raise InputError(f"{path}:{lineno}: non-finite value in {s[:60]!r}")
        rows.append(vals)
    if not rows:
        raise InputError(f"{path}: no data rows")
    return np.asarray(rows, dtype=np.float64)


def _fast_rows(path: Path, text: str, *, min_cols: int, sep: str | None) -> npt.NDArray[np.float64]:
    """``numpy.loadtxt`` of the data rows; on failure, re-parse slowly to name the bad line."""
    try:
        data = np.loadtxt(io.StringIO(text), comments="#", delimiter=sep, ndmin=2, dtype=np.float64)
    except ValueError:
        _numeric_rows(path, text, min_cols=min_cols, sep=sep)  # raises, naming the line
        raise InputError(f"{path}: rows have differing numbers of columns") from None
    if data.shape[0] == 0:
        raise InputError(f"{path}: no data rows")
    if data.shape[1] < min_cols:
        raise InputError(f"{path}: expected at least {min_cols} columns, got {data.shape[1]}")
    bad = ~np.isfinite(data).all(axis=1)
    if bad.any():
        _numeric_rows(path, text, min_cols=data.shape[1], sep=sep)
        raise InputError(f"{path}: data row {int(np.argmax(bad)) + 1}: non-finite value")
    return data


# --------------------------------------------------------------------------- Jülich / PeTrack
def read_juelich(
    path: Path,
    *,
    fps: float | None = None,
    unit: str | None = None,
    epoch: dt.datetime = JUELICH_EPOCH,
) -> pa.Table:
    """One PeTrack trajectory file (``id frame x y [z]``); see the module docstring."""
    text = _read_text(path)
    header = "\n".join(line for line in text.splitlines() if line.lstrip().startswith("#"))
    if unit is None:
        unit = "cm" if not header or re.search(r"\bx\s*/\s*cm\b", header, re.I) else "m"
    if unit not in ("m", "cm"):
        raise InputError(f"{path}: unit must be 'm' or 'cm', got {unit!r}")
    if fps is None:
        m = re.search(r"frame\s*rate\s*:?\s*([0-9]+(?:\.[0-9]*)?)", header, re.I)
        if m:
            fps = float(m.group(1))
        elif not header:
            fps = HERMES_FPS
        else:
            raise InputError(f"{path}: no 'framerate:' header line; pass the frame rate")
    if fps <= 0:
        raise InputError(f"{path}: frame rate must be positive, got {fps}")
    data = _fast_rows(path, text, min_cols=4, sep=None)
    z = data[:, 4] if data.shape[1] >= 5 else None
    scale = 0.01 if unit == "cm" else 1.0
    ids = data[:, 0].astype(np.int64)
    frames = data[:, 1]
    t_us = _us(epoch) + np.round(frames / fps * 1e6).astype(np.int64)
    names = np.array([f"juelich:{path.stem}:{i}" for i in ids], dtype=object)
    return _table(
        names, t_us, data[:, 2] * scale, data[:, 3] * scale, None if z is None else z * scale
    )


# --------------------------------------------------------------------------- Edinburgh
_TRACK = re.compile(r"TRACK\.R(\d+)\s*=\s*\[(.*?)\]\s*\]\s*;", re.S)
_TRIPLE = re.compile(r"\[\s*(-?\d+(?:\.\d*)?)\s+(-?\d+(?:\.\d*)?)\s+(-?\d+(?:\.\d*)?)\s*")


def edinburgh_epoch(path: Path) -> dt.datetime:
    """Midnight UTC of the day named in ``tracks.DDMon.txt`` (2009 from 24 Aug, else 2010)."""
    m = re.search(r"(\d{1,2})([A-Z][a-z]{2})", path.name)
    if not m or m.group(2) not in _MONTHS:
        raise InputError(
            f"{path}: cannot tell the day from the file name (expected tracks.DDMon.txt)"
        )
    day, month = int(m.group(1)), _MONTHS[m.group(2)]
    year = 2009 if (month, day) >= (8, 24) else 2010
    return dt.datetime(year, month, day, tzinfo=dt.UTC)


def read_edinburgh(
    path: Path, *, fps: float = EDINBURGH_FPS, epoch: dt.datetime | None = None
) -> pa.Table:
    """One Edinburgh Informatics Forum tracks file; see the module docstring."""
    text = _read_text(path)
    start = epoch or edinburgh_epoch(path)
    names: list[str] = []
    cols: list[npt.NDArray[np.float64]] = []
    for m in _TRACK.finditer(text):
        body = m.group(2) + "]"
        pts = _TRIPLE.findall(body)
        n_open = body.count("[")
        if len(pts) != n_open:
            lineno = text.count("\n", 0, m.start()) + 1
            raise InputError(f"{path}:{lineno}: TRACK.R{m.group(1)} has a malformed point")
        if not pts:
            continue
        arr = np.asarray(pts, dtype=np.float64)
        cols.append(arr)
        names.extend([f"edinburgh:{path.stem}:R{m.group(1)}"] * len(arr))
    if not cols:
        raise InputError(f"{path}: no TRACK.Rn=[...] entries (not an Edinburgh tracks file?)")
    a = np.concatenate(cols)
    x = (a[:, 0] + 0.5) * EDINBURGH_M_PER_PX
    y = (EDINBURGH_IMAGE_ROWS - a[:, 1] - 0.5) * EDINBURGH_M_PER_PX
    t_us = _us(start) + np.round(a[:, 2] / fps * 1e6).astype(np.int64)
    return _table(names, t_us, x, y, None)


# --------------------------------------------------------------------------- THÖR
def read_thor(path: Path, *, epoch: dt.datetime = THOR_EPOCH) -> pa.Table:
    """One THÖR CSV (``time_s, track_id, x_m, y_m, ...``); see the module docstring."""
    text = _read_text(path)
    data = _fast_rows(path, text, min_cols=4, sep=",")
    t_us = _us(epoch) + np.round(data[:, 0] * 1e6).astype(np.int64)
    names = np.array([f"thor:{path.stem}:{int(i)}" for i in data[:, 1]], dtype=object)
    return _table(names, t_us, data[:, 2], data[:, 3], None)


# --------------------------------------------------------------------------- MS indoor (malls)
def read_ms_indoor(path: Path) -> pa.Table:
    """One Indoor Location Competition trace: its ``TYPE_WAYPOINT`` rows (see module docstring)."""
    text = _read_text(path)
    floor_name = None
    site_id = None
    t: list[int] = []
    xs: list[float] = []
    ys: list[float] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        parts = line.rstrip("\n").split("\t")
        if parts and parts[0] == "#":
            for p in parts[1:]:
                if p.startswith("FloorName:"):
                    floor_name = p.split(":", 1)[1]
                elif p.startswith("SiteID:"):
                    site_id = p.split(":", 1)[1]
            continue
        if len(parts) >= 2 and parts[1] == "TYPE_WAYPOINT":
            if len(parts) < 4:
                raise InputError(f"{path}:{lineno}: TYPE_WAYPOINT row needs time, x and y")
            try:
                ti, xi, yi = int(parts[0]), float(parts[2]), float(parts[3])
            except ValueError:
                raise InputError(f"{path}:{lineno}: bad TYPE_WAYPOINT row {line[:60]!r}") from None
            if not (np.isfinite(xi) and np.isfinite(yi)):
                raise InputError(f"{path}:{lineno}: non-finite waypoint")
            t.append(ti)
            xs.append(xi)
            ys.append(yi)
    if not t:
        raise InputError(f"{path}: no TYPE_WAYPOINT rows (not an indoor-location trace?)")
    if path.parent.name == "path_waypoints" or path.parent.name.startswith("path_data"):
        site = path.parent.parent.parent.name
        floor_name = floor_name or path.parent.parent.name
    else:
        site = site_id or "site"
    floor = f"{site}/{floor_name or 'unknown'}"
    name = f"ms-indoor:{floor}:{path.stem}"
    t_us = np.asarray(t, dtype=np.int64) * 1000
    return _table([name] * len(t), t_us, np.asarray(xs), np.asarray(ys), None, [floor] * len(t))


# --------------------------------------------------------------------------- dispatch
_Reader = Callable[[Path], pa.Table]

FORMATS: dict[str, tuple[_Reader, Callable[[Path], list[Path]]]] = {
    "juelich": (
        read_juelich,
        lambda d: sorted(p for p in d.rglob("*.txt") if "licen" not in p.name.lower()),
    ),
    "edinburgh": (read_edinburgh, lambda d: sorted(d.rglob("tracks.*.txt"))),
    "thor": (read_thor, lambda d: sorted(p for p in d.rglob("*.csv") if "cliff" not in p.name)),
    "ms-indoor": (
        read_ms_indoor,
        lambda d: (
            sorted(d.rglob("path_waypoints/*.txt"))
            or sorted(p for p in d.rglob("*.txt") if p.name not in ("MISSING_TRACES.txt",))
        ),
    ),
}


def load(format: str, path: Path | str) -> pa.Table:
    """Read a real data set file (or a directory of them) into the sightings contract.

    Parameters
    ----------
    format : str
        One of ``juelich``, ``edinburgh``, ``thor``, ``ms-indoor``.
    path : path
        A file, or a directory whose files of that format are all read.

    Returns
    -------
    pyarrow.Table
        Columns person, t, x, y, z, floor; sorted by (person, t).

    Raises
    ------
    InputError
        Unknown format, missing/unreadable file, or a malformed row (named by file and line).
    """
    if format not in FORMATS:
        raise InputError(f"unknown format {format!r}; one of: {', '.join(sorted(FORMATS))}")
    reader, finder = FORMATS[format]
    p = Path(path)
    if p.is_dir():
        files = finder(p)
        if not files:
            raise InputError(f"{p}: no {format} files in this directory")
    elif p.exists():
        files = [p]
    else:
        raise InputError(f"{p}: no such file or directory")
    tables = [reader(f) for f in files]
    table = pa.concat_tables(tables) if len(tables) > 1 else tables[0]
    return table.sort_by([("person", "ascending"), ("t", "ascending")])
