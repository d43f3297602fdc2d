"""Ingest sightings into the archive: read, validate, quarantine, pseudonymise, partition by day.

The archive is the record (the DuckDB file is a rebuildable cache): Parquet files
``<state>/archive/day=YYYY-MM-DD/sightings.parquet``, one per UTC day, sorted by ``(person, t)``
so the nightly job streams a day without a global re-sort. Person identifiers are replaced at
ingest by a keyed hash (HMAC-SHA256 with a key generated once and stored 0600 in the state
directory); the raw identifier is never written anywhere.

Bad input is never silently dropped and never stops good rows: every refused row goes to the
quarantine (``<state>/quarantine/*.parquet``) with its file, row number, reason and detail.
Reasons: ``missing_value``, ``wrong_type``, ``unparsable_time``, ``time_without_zone``,
``non_finite``, ``malformed_row``, ``duplicate``, ``speed_outlier`` (an impossible jump) and
``reflection_spike`` (out and back between two sightings; see :func:`reflection_spikes`),
``future_time`` (dated after the ingest clock: a skewed clock) and ``wrong_unit`` (a whole file
whose implied walking speed says it is not in metres; see :func:`implied_speed`).
"""

from __future__ import annotations

import csv
import datetime as dt
import hashlib
import hmac
import json
import os
import secrets
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import duckdb
import numba
import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from treadmap import resources
from treadmap.config import IngestSettings, Settings
from treadmap.errors import InputError

#: Schema of an archive day file.
ARCHIVE_SCHEMA = pa.schema(
    [
        pa.field("person", pa.string(), nullable=False),
        pa.field("t", pa.timestamp("us", tz="UTC"), nullable=False),
        pa.field("x", pa.float64(), nullable=False),
        pa.field("y", pa.float64(), nullable=False),
        pa.field("z", pa.float64()),
        pa.field("floor", pa.string()),
    ]
)

QUARANTINE_SCHEMA = pa.schema(
    [
        pa.field("file", pa.string()),
        pa.field("row", pa.int64()),
        pa.field("reason", pa.string()),
        pa.field("detail", pa.string()),
        pa.field("person", pa.string()),
        pa.field("values", pa.string()),
        pa.field("ingested_at", pa.timestamp("us", tz="UTC")),
    ]
)

#: Compression of archive day files: LZ4 decodes ~17 % cheaper than zstd in the nightly scan,
#: which is dominated by Parquet decoding (see ``bench/bench_votes.py``).
ARCHIVE_COMPRESSION = "lz4"
ARCHIVE_ROW_GROUP = 1 << 20

_FIELDS = ("person", "t", "x", "y", "z", "floor")
_REQUIRED = ("person", "t", "x", "y")
_SUFFIX_FORMATS = {
    ".csv": "csv",
    ".tsv": "csv",
    ".parquet": "parquet",
    ".pq": "parquet",
    ".jsonl": "jsonl",
    ".ndjson": "jsonl",
    ".json": "jsonl",
}


@dataclass(slots=True)
class ReadResult:
    """Valid rows of one input file plus its refused rows.

    Attributes
    ----------
    table : pyarrow.Table
        Valid rows: ``row`` (1-based data row in the file), ``person`` (raw id, never archived),
        ``t`` (timestamp UTC), ``x``, ``y``, ``z``, ``floor``.
    quarantine : list of dict
        Refused rows with ``row``, ``reason``, ``detail``, ``person`` (raw, pseudonymised before
        it is written) and ``values`` (the row's other fields as JSON).
    rows_read : int
        Rows found in the file.
    """

    file: str
    table: pa.Table
    quarantine: list[dict[str, object]] = field(default_factory=list)
    rows_read: int = 0


@dataclass(slots=True)
class IngestReport:
    """What one ``treadmap ingest`` did."""

    files: int = 0
    rows_read: int = 0
    accepted: int = 0
    skipped_files: list[str] = field(default_factory=list)
    failed_files: dict[str, str] = field(default_factory=dict)
    reasons: Counter[str] = field(default_factory=Counter)
    days: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# State-directory paths


def archive_dir(state: Path) -> Path:
    """Directory of the day-partitioned sightings archive."""
    return state / "archive"


def day_file(state: Path, day: str) -> Path:
    """The archive file of one UTC day (``YYYY-MM-DD``)."""
    return archive_dir(state) / f"day={day}" / "sightings.parquet"


def archived_days(state: Path) -> list[str]:
    """Sorted list of days that have an archive file."""
    base = archive_dir(state)
    if not base.is_dir():
        return []
    return sorted(
        p.name.removeprefix("day=")
        for p in base.glob("day=*")
        if (p / "sightings.parquet").is_file()
    )


def _connect() -> duckdb.DuckDBPyConnection:
    con = duckdb.connect()
    con.execute("SET TimeZone = 'UTC'")
    return con


def _write_atomic_parquet(
    table: pa.Table, path: Path, *, compression: str = "zstd", row_group_size: int | None = None
) -> None:
    """Write *table* to *path* via a temporary file and an atomic rename (crash safe)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp, compression=compression, row_group_size=row_group_size)
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------------
# Pseudonymisation


def pseudonym_key(state: Path) -> bytes:
    """Return the state's pseudonymisation key, generating it (mode 0600) on first use."""
    path = state / "pseudonym.key"
    if path.is_file():
        key = bytes.fromhex(path.read_text().strip())
        if len(key) < 16:
            raise InputError(f"{path}: pseudonymisation key is damaged")
        return key
    state.mkdir(parents=True, exist_ok=True)
    key = secrets.token_bytes(32)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(key.hex())
    return key


def pseudonymise(ids: Iterable[str], key: bytes) -> dict[str, str]:
    """Map raw person ids to 16-hex-digit keyed hashes (HMAC-SHA256).

    >>> pseudonymise(["alice"], b"k" * 32)["alice"] == pseudonymise(["alice"], b"k" * 32)["alice"]
    True
    """
    return {
        pid: hmac.new(key, pid.encode("utf-8"), hashlib.sha256).hexdigest()[:16] for pid in set(ids)
    }


# --------------------------------------------------------------------------------------------
# Reading


def detect_format(path: Path) -> str:
    """Infer ``csv``, ``parquet`` or ``jsonl`` from a file name."""
    fmt = _SUFFIX_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise InputError(
            f"{path}: cannot tell the format from the suffix {path.suffix!r} "
            "(expected .csv, .parquet or .jsonl)"
        )
    return fmt


def _column_map(names: Sequence[str], columns: IngestSettings, path: Path) -> dict[str, str]:
    wanted = {f: getattr(columns, f) for f in _FIELDS}
    present = set(names)
    missing = [f"{wanted[f]!r}" for f in _REQUIRED if wanted[f] not in present]
    if missing:
        raise InputError(
            f"{path}: missing column {', '.join(missing)} (columns present: {', '.join(names)})"
        )
    return {f: wanted[f] for f in _FIELDS if wanted[f] in present}


def _as_text(col: pa.ChunkedArray) -> pa.ChunkedArray:
    """Render a column as text for validation; timestamps become epoch seconds."""
    if pa.types.is_timestamp(col.type):
        # A naive Parquet timestamp is taken as UTC.
        micros = pc.cast(pc.cast(col, pa.timestamp("us", tz=col.type.tz)), pa.int64())
        return pc.cast(pc.divide(pc.cast(micros, pa.float64()), 1e6), pa.string())
    if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
        return col
    return pc.cast(col, pa.string())


def _first_line(exc: BaseException) -> str:
    """The first line of *exc*'s message, or its type's name when it has none."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _raw_from_table(table: pa.Table, columns: IngestSettings, path: Path, *,
                    first_row: int = 1) -> pa.Table:
    mapping = _column_map(table.column_names, columns, path)
    n = table.num_rows
    out = {"row": pa.array(np.arange(first_row, first_row + n, dtype=np.int64))}
    for f in _FIELDS:
        out[f] = _as_text(table[mapping[f]]) if f in mapping else pa.nulls(n, pa.string())
    return pa.table(out)


def _read_csv(path: Path, columns: IngestSettings) -> tuple[pa.Table, list[dict[str, object]]]:
    with open(path, newline="", encoding="utf-8-sig") as fh:
        header = next(csv.reader(fh), None)
    if not header:
        raise InputError(f"{path}: empty CSV file (no header row)")
    malformed: list[dict[str, object]] = []

    def on_invalid(row: pacsv.InvalidRow) -> str:
        malformed.append(
            {
                "row": (row.number - 1) if row.number is not None else None,
                "reason": "malformed_row",
                "detail": f"expected {row.expected_columns} fields, found {row.actual_columns}",
                "person": None,
                "values": json.dumps({"text": row.text[:200]}),
            }
        )
        return "skip"

    delimiter = "\t" if path.suffix.lower() == ".tsv" else ","
    table = pacsv.read_csv(
        path,
        read_options=pacsv.ReadOptions(encoding="utf-8", use_threads=False),
        parse_options=pacsv.ParseOptions(delimiter=delimiter, invalid_row_handler=on_invalid),
        convert_options=pacsv.ConvertOptions(
            column_types={name: pa.string() for name in header},
            strings_can_be_null=True,
            null_values=[""],
        ),
    )
    raw = _raw_from_table(table, columns, path)
    if malformed:
        # Row numbers must count the skipped rows too: renumber by file line.
        bad_lines = sorted(int(m["row"]) for m in malformed if m["row"] is not None)  # type: ignore[call-overload]
        rows = np.arange(1, raw.num_rows + 1, dtype=np.int64)
        for line in bad_lines:
            rows[rows >= line] += 1
        raw = raw.set_column(0, "row", pa.array(rows))
    return raw, malformed


def _read_jsonl(path: Path, columns: IngestSettings) -> tuple[pa.Table, list[dict[str, object]]]:
    records: list[dict[str, object]] = []
    rows: list[int] = []
    bad: list[dict[str, object]] = []
    names: set[str] = set()
    with open(path, encoding="utf-8") as fh:
        for number, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            try:
                obj = json.loads(line)
                if not isinstance(obj, dict):
                    raise ValueError("not a JSON object")
            except ValueError as exc:
                bad.append(
                    {
                        "row": number,
                        "reason": "malformed_row",
                        "detail": f"invalid JSON: {exc}",
                        "person": None,
                        "values": json.dumps({"text": line[:200]}),
                    }
                )
                continue
            names.update(obj)
            records.append(obj)
            rows.append(number)
    if not records and not bad:
        raise InputError(f"{path}: empty JSON Lines file")
    mapping = _column_map(sorted(names), columns, path) if records else {}
    data: dict[str, list[str | None]] = {f: [] for f in _FIELDS}
    for obj in records:
        for f in _FIELDS:
            v = obj.get(mapping[f]) if f in mapping else None
            data[f].append(None if v is None else (v if isinstance(v, str) else json.dumps(v)))
    table = pa.table(
        {"row": pa.array(rows, pa.int64()), **{f: pa.array(data[f], pa.string()) for f in _FIELDS}}
    )
    return table, bad


def _read_raw(
    path: Path, columns: IngestSettings, fmt: str | None
) -> tuple[pa.Table, list[dict[str, object]]]:
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if not path.is_file():
        raise InputError(f"{path}: not a regular file")
    kind = fmt or detect_format(path)
    try:
        if kind == "csv":
            return _read_csv(path, columns)
        if kind == "jsonl":
            return _read_jsonl(path, columns)
        if kind == "parquet":
            return _raw_from_table(pq.read_table(path), columns, path), []
    except InputError:
        raise
    except (OSError, pa.ArrowException, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: unreadable {kind} file: {_first_line(exc)}") from None
    raise InputError(f"{path}: unknown input format {kind!r}")


def _validate(
    con: duckdb.DuckDBPyConnection, raw: pa.Table
) -> tuple[pa.Table, list[dict[str, object]]]:
    con.register("raw_rows", raw)
    judged = con.sql(resources.sql("ingest_validate")).to_arrow_table()
    con.unregister("raw_rows")
    reason = judged["reason"]
    bad_mask = pc.is_valid(reason)
    bad = judged.filter(bad_mask)
    good = judged.filter(pc.invert(bad_mask)).drop_columns(["reason", "detail"])
    raw_by_row = {r: i for i, r in enumerate(raw["row"].to_pylist())} if bad.num_rows else {}
    quarantine = []
    for rec in bad.to_pylist():
        src = raw.slice(raw_by_row[rec["row"]], 1).to_pylist()[0]
        quarantine.append(
            {
                "row": rec["row"],
                "reason": rec["reason"],
                "detail": rec["detail"],
                "person": src["person"],
                "values": json.dumps({k: src[k] for k in ("t", "x", "y", "z", "floor")}),
            }
        )
    return good, quarantine


def read_sightings(
    path: Path | str,
    *,
    columns: IngestSettings | None = None,
    fmt: str | None = None,
    table: pa.Table | None = None,
) -> ReadResult:
    """Read and validate one sightings file against the contract.

    Parameters
    ----------
    path : path
        CSV, Parquet or JSON Lines file with columns person, t, x, y and optional z, floor
        (names configurable through *columns*).
    columns : IngestSettings, keyword-only
        Column names of the input schema.
    fmt : str, keyword-only
        Force ``csv``, ``parquet`` or ``jsonl`` instead of guessing from the suffix.
    table : pyarrow.Table, keyword-only
        Already-loaded contract table (e.g. from :func:`treadmap.datasets.load`); *path* then
        only names it in messages.

    Raises
    ------
    InputError
        The file is missing or unreadable, or lacks a required column.
    """
    p = Path(path)
    columns = columns or IngestSettings()
    if table is not None:
        raw = _raw_from_table(table, IngestSettings(), p)
        malformed: list[dict[str, object]] = []
    else:
        raw, malformed = _read_raw(p, columns, fmt)
    return _judge(p, raw, malformed)


def _judge(p: Path, raw: pa.Table, malformed: list[dict[str, object]]) -> ReadResult:
    """Validate the raw text rows of *p* and find duplicates (:func:`read_sightings`)."""
    con = _connect()
    good, quarantine = _validate(con, raw)
    con.register("valid_rows", good)
    dups = con.sql(resources.sql("ingest_duplicates")).to_arrow_table()
    con.unregister("valid_rows")
    if dups.num_rows:
        dup_rows = set(dups["row"].to_pylist())
        keep = pc.invert(pc.is_in(good["row"], value_set=dups["row"]))
        for rec in good.filter(pc.invert(keep)).to_pylist():
            quarantine.append(
                {
                    "row": rec["row"],
                    "reason": "duplicate",
                    "person": rec["person"],
                    "detail": f"duplicate of (person, t={rec['t'].isoformat()}); first kept",
                    "values": json.dumps({"x": rec["x"], "y": rec["y"]}),
                }
            )
        good = good.filter(keep)
        del dup_rows
    quarantine.extend(malformed)
    quarantine.sort(key=lambda q: (q["row"] is None, q["row"] or 0))
    rows_read = raw.num_rows + len(malformed)
    return ReadResult(file=str(p), table=good, quarantine=quarantine, rows_read=rows_read)


# --------------------------------------------------------------------------------------------
# Speed outliers


def _track_arrays(
    table: pa.Table,
) -> tuple[
    npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]
]:
    """Person codes, times (s) and coordinates of a (person, t)-sorted table as numpy arrays."""
    persons = pc.dictionary_encode(table["person"]).combine_chunks().indices
    pid = np.asarray(persons.to_numpy(zero_copy_only=False), dtype=np.int64)
    t = np.asarray(pc.cast(table["t"], pa.int64()).to_numpy(), dtype=np.float64) / 1e6
    x = np.asarray(table["x"].to_numpy(), dtype=np.float64)
    y = np.asarray(table["y"].to_numpy(), dtype=np.float64)
    return pid, t, x, y


@numba.njit(cache=True)
def _outlier_kernel(
    pid: npt.NDArray[np.int64],
    t: npt.NDArray[np.float64],
    x: npt.NDArray[np.float64],
    y: npt.NDArray[np.float64],
    vmax: float,
    lookahead: int,
) -> npt.NDArray[np.bool_]:  # pragma: no cover - compiled
    n = t.shape[0]
    bad = np.zeros(n, dtype=np.bool_)
    last = -1
    for i in range(n):
        if last < 0 or pid[i] != pid[last]:
            last = i
            continue
        dtt = t[i] - t[last]
        d = np.hypot(x[i] - x[last], y[i] - y[last])
        if d <= vmax * dtt:
            last = i
            continue
        # Too fast from the last good sighting. It is an outlier (a reflection) when the track
        # comes back: the next decisive sighting is reachable from the last good one but not
        # from this one.
        returns = False
        for j in range(i + 1, min(n, i + 1 + lookahead)):
            if pid[j] != pid[last]:
                break
            from_last = np.hypot(x[j] - x[last], y[j] - y[last]) <= vmax * (t[j] - t[last])
            from_here = np.hypot(x[j] - x[i], y[j] - y[i]) <= vmax * (t[j] - t[i])
            if from_last and not from_here:
                returns = True
                break
            if from_here and not from_last:
                break
        if returns:
            bad[i] = True
        else:
            last = i  # a real relocation (e.g. after a dead spot): accept it
    return bad


def speed_outliers(
    table: pa.Table, *, max_speed: float, lookahead: int = 8
) -> npt.NDArray[np.bool_]:
    """Flag sightings that imply a physically impossible jump (speed above *max_speed*).

    A sighting too far from the previous good one is an outlier when the first of the next
    *lookahead* sightings that tells them apart is consistent with that good one and not with
    it — the signature of a reflection a few metres off; otherwise the track has genuinely
    moved on (e.g. out of a dead spot) and the sighting is kept.
    *table* must be sorted by (person, t).
    """
    if table.num_rows == 0:
        return np.zeros(0, dtype=np.bool_)
    pid, t, x, y = _track_arrays(table)
    return np.asarray(_outlier_kernel(pid, t, x, y, float(max_speed), int(lookahead)))


@numba.njit(cache=True)
def _spike_kernel(
    pid: npt.NDArray[np.int64],
    t: npt.NDArray[np.float64],
    x: npt.NDArray[np.float64],
    y: npt.NDArray[np.float64],
    spike: float,
    window: float,
) -> npt.NDArray[np.bool_]:  # pragma: no cover - compiled
    n = t.shape[0]
    bad = np.zeros(n, dtype=np.bool_)
    for i in range(1, n - 1):
        a, b = i - 1, i + 1
        if pid[a] != pid[i] or pid[b] != pid[i]:
            continue
        if t[i] - t[a] > window or t[b] - t[i] > window:
            continue
        d_in = np.hypot(x[i] - x[a], y[i] - y[a])
        d_out = np.hypot(x[b] - x[i], y[b] - y[i])
        d_ab = np.hypot(x[b] - x[a], y[b] - y[a])
        if d_in >= spike and d_out >= spike and d_ab <= 0.5 * spike:
            bad[i] = True
    return bad


def reflection_spikes(
    table: pa.Table, *, spike_m: float, window_s: float
) -> npt.NDArray[np.bool_]:
    """Flag out-and-back spikes: the signature of an ultrasonic reflection (paper §3–4).

    A sighting is a spike when it lies at least *spike_m* from both its time neighbours (each
    within *window_s* seconds) while the two neighbours lie within ``spike_m / 2`` of each
    other: walking people move on, they do not jump a metre away and back between two
    sightings. Reflections of 1–5 m pass any plausible speed limit at 1 Hz, yet linked out and
    back they would vote for cell edges through walls. *table* must be sorted by (person, t).
    """
    if table.num_rows < 3 or spike_m <= 0:
        return np.zeros(table.num_rows, dtype=np.bool_)
    pid, t, x, y = _track_arrays(table)
    return np.asarray(_spike_kernel(pid, t, x, y, float(spike_m), float(window_s)))


def implied_speed(table: pa.Table, *, max_gap_s: float = 10.0) -> float:
    """Median speed (m/s) implied by consecutive sightings of the same person.

    People walk at about 1 m/s and sit still most of the time, so in metres this is well
    under 2 m/s; a feed in millimetres or centimetres shows up as hundreds or thousands.
    *table* must be sorted by (person, t). Returns 0 when no pair is within *max_gap_s*.
    """
    if table.num_rows < 2:
        return 0.0
    person, t, x, y = _track_arrays(table)
    gaps = np.diff(t)
    ok = (person[1:] == person[:-1]) & (gaps > 0) & (gaps <= max_gap_s)
    if not ok.any():
        return 0.0
    return float(np.median(np.hypot(np.diff(x), np.diff(y))[ok] / gaps[ok]))


# --------------------------------------------------------------------------------------------
# Archive writing


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _manifest_path(state: Path) -> Path:
    return state / "ingested.jsonl"


def _ingested_digests(state: Path) -> set[str]:
    path = _manifest_path(state)
    if not path.is_file():
        return set()
    out = set()
    for line in path.read_text().splitlines():
        if line.strip():
            out.add(json.loads(line)["sha256"])
    return out


def _append_manifest(state: Path, record: dict[str, object]) -> None:
    path = _manifest_path(state)
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(json.dumps(record, sort_keys=True) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def _write_quarantine(state: Path, file: str, rows: list[dict[str, object]], key: bytes) -> None:
    if not rows:
        return
    names = pseudonymise([str(r["person"]) for r in rows if r.get("person") is not None], key)
    now = dt.datetime.now(dt.UTC)
    table = pa.Table.from_pylist(
        [
            {
                "file": file,
                "row": r.get("row"),
                "reason": r["reason"],
                "detail": r.get("detail"),
                "person": names.get(str(r["person"])) if r.get("person") is not None else None,
                "values": r.get("values"),
                "ingested_at": now,
            }
            for r in rows
        ],
        schema=QUARANTINE_SCHEMA,
    )
    digest = hashlib.sha256(f"{file}{now.isoformat()}{os.getpid()}".encode()).hexdigest()[:12]
    _write_atomic_parquet(table, state / "quarantine" / f"{now:%Y%m%dT%H%M%S}-{digest}.parquet")


def _merge_into_archive(
    con: duckdb.DuckDBPyConnection, state: Path, new: pa.Table
) -> tuple[list[str], pa.Table]:
    """Merge pseudonymised rows into their day files; return days touched and rows refused as
    already archived (exact (person, t) duplicates of archived sightings)."""
    days = pc.strftime(new["t"], format="%Y-%m-%d")
    new = new.append_column("day", days)
    touched: list[str] = []
    refused: list[pa.Table] = []
    for day in sorted(set(days.to_pylist())):
        part = new.filter(pc.equal(new["day"], day))
        target = day_file(state, day)
        if target.is_file():
            try:
                old = pq.read_table(target, schema=ARCHIVE_SCHEMA)
            except (OSError, pa.ArrowException) as exc:
                raise InputError(
                    f"{target}: archive day file is unreadable ({exc}); refusing to overwrite it"
                ) from None
            keys = pc.binary_join_element_wise(
                old["person"], pc.cast(pc.cast(old["t"], pa.int64()), pa.string()), "|"
            )
            new_keys = pc.binary_join_element_wise(
                part["person"], pc.cast(pc.cast(part["t"], pa.int64()), pa.string()), "|"
            )
            seen = pc.is_in(new_keys, value_set=keys)
            refused.append(part.filter(seen))
            part = part.filter(pc.invert(seen))
            if part.num_rows == 0:
                continue
        else:
            old = ARCHIVE_SCHEMA.empty_table()
        con.register("old_day", old)
        con.register(
            "new_day",
            part.select(["person", "t", "x", "y", "z", "floor", "row"]).rename_columns(
                ["person", "t", "x", "y", "z", "floor", "ord"]
            ),
        )
        merged = con.sql(resources.sql("ingest_merge_day")).to_arrow_table()
        con.unregister("old_day")
        con.unregister("new_day")
        _write_atomic_parquet(
            merged.cast(ARCHIVE_SCHEMA), target,
            compression=ARCHIVE_COMPRESSION, row_group_size=ARCHIVE_ROW_GROUP,
        )
        touched.append(day)
    gone = pa.concat_tables(refused) if refused else new.slice(0, 0)
    return touched, gone


def ingest_table(
    settings: Settings,
    result: ReadResult,
    *,
    key: bytes | None = None,
) -> tuple[int, list[str], Counter[str]]:
    """Archive the valid rows of *result*; quarantine everything refused.

    Returns the number of rows archived, the days touched and the counts per refusal reason.
    """
    state = settings.state
    key = key or pseudonym_key(state)
    good = result.table
    quarantine = list(result.quarantine)
    if good.num_rows and settings.ingest.scale != 1.0:
        for name in ("x", "y", "z"):
            i = good.column_names.index(name)
            good = good.set_column(i, name, pc.multiply(good[name], settings.ingest.scale))
    if good.num_rows:
        raw_person = good["person"]
        encoded = pc.dictionary_encode(raw_person).combine_chunks()
        names = pseudonymise(encoded.dictionary.to_pylist(), key)
        mapped = pa.array([names[p] for p in encoded.dictionary.to_pylist()], pa.string())
        good = good.set_column(
            good.column_names.index("person"), "person", pc.take(mapped, encoded.indices)
        )
        order = pc.sort_indices(
            good, sort_keys=[("person", "ascending"), ("t", "ascending"), ("row", "ascending")]
        )
        good = good.take(order)
        raw_person = raw_person.take(order)
        lim = settings.ingest

        def refuse(
            mask: npt.NDArray[np.bool_], reason: str, detail: Any, *, person: bool, at: bool
        ) -> None:
            """Move the rows of *mask* from *good* to the quarantine."""
            nonlocal good, raw_person
            flagged = good.filter(pa.array(mask)).to_pylist()
            pids = raw_person.filter(pa.array(mask)).to_pylist()
            for rec, pid in zip(flagged, pids, strict=True):
                values = {"x": rec["x"], "y": rec["y"]}
                if at:
                    values = {"t": rec["t"].isoformat(), **values}
                quarantine.append(
                    {"row": rec["row"], "reason": reason, "person": pid if person else None,
                     "detail": detail(rec), "values": json.dumps(values)}
                )
            keep = pa.array(~mask)
            good, raw_person = good.filter(keep), raw_person.filter(keep)

        now_us = int(dt.datetime.now(dt.UTC).timestamp() * 1e6)
        limit = now_us + int(lim.max_future_s * 1e6)
        future = np.asarray(pc.cast(good["t"], pa.int64()).to_numpy()) > limit
        speed = implied_speed(good.filter(pa.array(~future)))
        if speed > lim.max_speed:
            # The whole file is in another unit: refuse it rather than archive nonsense.
            message = (
                f"median speed between consecutive sightings is {speed:.0f} m/s: coordinates "
                "look like millimetres or centimetres; convert them to metres or set [ingest] scale"
            )
            refuse(np.ones(good.num_rows, dtype=np.bool_), "wrong_unit", lambda _: message,
                   person=False, at=False)
            future = future[:0]
        if future.any():
            refuse(future, "future_time",
                   lambda r: f"t={r['t'].isoformat()} is more than {lim.max_future_s:g} s after "
                   "the ingest clock", person=False, at=False)
        bad = speed_outliers(good, max_speed=lim.max_speed)
        if bad.any():
            refuse(bad, "speed_outlier", lambda _: f"implies more than {lim.max_speed:g} m/s",
                   person=True, at=True)
        spikes = reflection_spikes(good, spike_m=lim.spike_m, window_s=lim.spike_window_s)
        if spikes.any():
            refuse(spikes, "reflection_spike",
                   lambda _: f"{lim.spike_m:g} m out and back between two sightings",
                   person=True, at=True)
    con = _connect()
    days: list[str] = []
    if good.num_rows:
        days, already = _merge_into_archive(con, state, good)
        # Raw ids are gone already: these rows carry pseudonyms.
        for rec in already.to_pylist():
            quarantine.append(
                {
                    "row": rec["row"],
                    "reason": "duplicate",
                    "person": None,
                    "detail": "(person, t) already archived; archived sighting kept",
                    "values": json.dumps({"t": rec["t"].isoformat(), "x": rec["x"], "y": rec["y"]}),
                }
            )
        accepted = good.num_rows - already.num_rows
    else:
        accepted = 0
    _write_quarantine(state, result.file, quarantine, key)
    return accepted, days, Counter(str(q["reason"]) for q in quarantine)


def _parquet_rows(path: Path) -> int:
    """Rows of a Parquet file from its footer (0 when unreadable: the whole-file reader then
    names the error)."""
    try:
        return int(pq.ParquetFile(path).metadata.num_rows)
    except (OSError, pa.ArrowException):
        return 0


def _archive_result(settings: Settings, result: ReadResult, key: bytes, report: IngestReport,
                   touched: set[str]) -> int:
    """Archive *result* (:func:`ingest_table`) and count it in *report* and the days
    *touched*; returns the rows archived."""
    accepted, days, reasons = ingest_table(settings, result, key=key)
    report.rows_read += result.rows_read
    report.accepted += accepted
    report.reasons.update(reasons)
    touched.update(days)
    return accepted


def _ingest_parquet_batches(settings: Settings, path: Path, key: bytes, report: IngestReport,
                            touched: set[str]) -> tuple[int, int, str | None]:
    """Ingest a large Parquet file ``settings.ingest.batch_rows`` rows at a time.

    Each batch goes through the same checks as a whole file, keeping the file's row numbers;
    a sighting repeating one of an earlier batch is refused as already archived, so the first
    is kept as in a whole file. Speed and spike checks see one batch of a track at a time.
    Returns (rows read, rows archived, error): *error* is a one-line message when the file or
    one of its batches cannot be read (the rows of the batches before stay archived).
    """
    columns = settings.ingest
    try:
        pf = pq.ParquetFile(path)
        _column_map(pf.schema_arrow.names, columns, path)
    except InputError as exc:
        return 0, 0, str(exc)
    except (OSError, pa.ArrowException) as exc:
        return 0, 0, f"{path}: unreadable parquet file: {_first_line(exc)}"
    batches = pf.iter_batches(batch_size=columns.batch_rows)
    rows_read = accepted = 0
    while True:
        try:
            batch = next(batches, None)
        except (OSError, pa.ArrowException) as exc:
            done = f"; rows 1-{rows_read} are archived" if rows_read else ""
            return rows_read, accepted, (f"{path}: unreadable parquet file after row "
                                         f"{rows_read}: {_first_line(exc)}{done}")
        if batch is None:
            return rows_read, accepted, None
        raw = _raw_from_table(pa.Table.from_batches([batch]), columns, path,
                              first_row=rows_read + 1)
        result = _judge(path, raw, [])
        accepted += _archive_result(settings, result, key, report, touched)
        rows_read += result.rows_read


def ingest_paths(
    settings: Settings,
    paths: Sequence[Path],
    *,
    fmt: str | None = None,
    dataset: str | None = None,
) -> IngestReport:
    """Ingest every file in *paths* (the ``treadmap ingest`` command).

    Parameters
    ----------
    fmt : {'csv', 'parquet', 'jsonl'}, optional
        Force the file format of contract files.
    dataset : str, optional
        A real-data format of :mod:`treadmap.datasets` (``juelich``, ``edinburgh``, ``thor``,
        ``ms-indoor``) converted to the contract first.

    An identical file (same SHA-256) already ingested is skipped, so ingesting twice adds
    nothing; an unreadable file is reported and the others are still ingested.
    """
    state = settings.state
    state.mkdir(parents=True, exist_ok=True)
    key = pseudonym_key(state)
    report = IngestReport()
    done = _ingested_digests(state)
    touched: set[str] = set()
    for path in paths:
        p = Path(path)
        report.files += 1
        try:
            digest = _file_digest(p) if p.is_file() else None
            if digest is not None and digest in done:
                report.skipped_files.append(str(p))
                continue
            result: ReadResult | None = None
            if dataset is not None:
                from treadmap import datasets

                result = read_sightings(p, table=datasets.load(dataset, p))
            elif ((fmt or detect_format(p)) != "parquet"
                  or _parquet_rows(p) <= settings.ingest.batch_rows):
                result = read_sightings(p, columns=settings.ingest, fmt=fmt)
            # else a large Parquet file: read batch by batch below, each archived before the next
        except InputError as exc:
            report.failed_files[str(p)] = str(exc)
            continue
        if result is None:
            rows_read, accepted, error = _ingest_parquet_batches(settings, p, key, report,
                                                                 touched)
            if error is not None:
                report.failed_files[str(p)] = error
                continue
        else:
            rows_read = result.rows_read
            accepted = _archive_result(settings, result, key, report, touched)
        if digest is not None:
            _append_manifest(
                state,
                {
                    "file": str(p),
                    "sha256": digest,
                    "rows": rows_read,
                    "accepted": accepted,
                    "at": dt.datetime.now(dt.UTC).isoformat(),
                },
            )
            done.add(digest)
    report.days = sorted(touched)
    return report


def quarantine_table(state: Path) -> pa.Table:
    """All quarantined rows of the state, oldest first."""
    files = sorted((state / "quarantine").glob("*.parquet"))
    if not files:
        return QUARANTINE_SCHEMA.empty_table()
    return pa.concat_tables([pq.read_table(f, schema=QUARANTINE_SCHEMA) for f in files])
