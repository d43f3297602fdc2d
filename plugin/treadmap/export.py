"""The GeoJSON export contract: regions, doorways and objects of one floor.

A GeoJSON FeatureCollection (RFC 7946 structure) in the floor's metric frame — metres, x right,
y up; for raster inputs the origin is the image's bottom-left corner (ROS map_server
convention) — whose features carry ``properties.feature_type``:

``region``
    Polygon/MultiPolygon; ``id``, ``area_m2``, ``kind`` (room|corridor|unknown), ``label``.
``doorway``
    LineString across the opening; ``id``, ``width_m``, ``clearance_m``, ``connects``
    [regionId, regionId], ``confidence``; ``found_by`` (when known) names the evidence that
    proposed it (:data:`treadmap.topology.critical.SOURCES`).
``object``
    Polygon; ``id``, ``kind`` (e.g. table|obstacle), ``size_m`` [w, h].

The output is deterministic: features sorted by (feature type, id), coordinates rounded,
exterior rings counter-clockwise, keys sorted — identical topologies give byte-identical files.
The JSON Schema is ``schemas/export.schema.json``; :func:`read_geojson` reads a file back as a
:class:`treadmap.evaluate.Prediction` for the scorer.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from functools import cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import jsonschema
from shapely.geometry import LineString, MultiPolygon, Polygon, shape
from shapely.geometry.polygon import orient

from treadmap.errors import InputError
from treadmap.evaluate import PredictedDoorway, Prediction
from treadmap.model import Topology
from treadmap.resources import schema

try:
    _version = version("treadmap")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    _version = "0+unknown"
#: Decimal places of exported coordinates (0.1 mm).
COORD_DECIMALS = 4
#: Default note on the coordinate frame written into ``metadata.crs_note``.
DEFAULT_CRS_NOTE = (
    "local metric floor frame: metres, x right, y up; raster inputs have their origin at the "
    "image's bottom-left corner (ROS map_server convention); not WGS84"
)
_TYPE_ORDER = {"region": 0, "doorway": 1, "object": 2}


def _num(v: float, nd: int = COORD_DECIMALS) -> float:
    """Round for output; ``-0.0`` becomes ``0.0`` so equal values print identically."""
    r = round(float(v), nd)
    return 0.0 if r == 0 else r


def _opt_num(v: float | None, nd: int = COORD_DECIMALS) -> float | None:
    if v is None or not math.isfinite(float(v)):
        return None
    return _num(v, nd)


def _ring(coords: Any) -> list[list[float]]:
    return [[_num(x), _num(y)] for x, y, *_ in coords]


def _polygon_coords(p: Polygon) -> list[list[list[float]]]:
    p = orient(p, sign=1.0)
    return [_ring(p.exterior.coords)] + [_ring(r.coords) for r in p.interiors]


def _geometry(geom: Polygon | MultiPolygon) -> dict[str, Any]:
    if isinstance(geom, MultiPolygon):
        parts = sorted(
            (g for g in geom.geoms if not g.is_empty), key=lambda g: (g.bounds, g.area)
        )
        return {"type": "MultiPolygon", "coordinates": [_polygon_coords(g) for g in parts]}
    if isinstance(geom, Polygon):
        return {"type": "Polygon", "coordinates": _polygon_coords(geom)}
    raise InputError(f"region geometry must be a Polygon or MultiPolygon, got {geom.geom_type}")


def to_geojson(topology: Topology, *, crs_note: str = DEFAULT_CRS_NOTE) -> dict[str, Any]:
    """Build the export FeatureCollection of *topology*.

    Parameters
    ----------
    topology : Topology
        Regions, doorways and objects of one epoch (paper §5, Fig. 11–12).
    crs_note : str, keyword-only
        Description of the coordinate frame, stored in ``metadata.crs_note``.

    Returns
    -------
    dict
        A GeoJSON FeatureCollection valid against ``schemas/export.schema.json``.
    """
    features: list[dict[str, Any]] = []
    for r in topology.regions:
        if r.polygon.is_empty:
            continue
        features.append({
            "type": "Feature",
            "id": r.id,
            "geometry": _geometry(r.polygon),
            "properties": {
                "feature_type": "region",
                "id": r.id,
                "area_m2": _num(r.area_m2),
                "kind": r.kind,
                "label": r.label,
                "confidence": _num(min(max(r.confidence, 0.0), 1.0)),
            },
        })
    for d in topology.doorways:
        features.append({
            "type": "Feature",
            "id": d.id,
            "geometry": {"type": "LineString", "coordinates": _ring(d.line.coords)},
            "properties": {
                "feature_type": "doorway",
                "id": d.id,
                "width_m": _num(max(d.width_m, 0.0)),
                "clearance_m": _num(max(d.clearance_m, 0.0)),
                "connects": [str(d.connects[0]), str(d.connects[1])],
                "confidence": _num(min(max(d.confidence, 0.0), 1.0)),
                "flow": _num(max(d.flow, 0.0)),
                **({"found_by": d.found_by} if d.found_by else {}),
            },
        })
    for o in topology.objects:
        features.append({
            "type": "Feature",
            "id": o.id,
            "geometry": {"type": "Polygon", "coordinates": _polygon_coords(o.polygon)},
            "properties": {
                "feature_type": "object",
                "id": o.id,
                "kind": o.kind,
                "size_m": [_num(max(o.size_m[0], 0.0)), _num(max(o.size_m[1], 0.0))],
                "orientation_deg": _num(o.orientation_deg, 2),
                "region": o.region,
                "mean_height_m": _opt_num(o.mean_height_m, 3),
            },
        })
    features.sort(key=lambda f: (_TYPE_ORDER[f["properties"]["feature_type"]], f["id"]))
    meta: dict[str, Any] = {
        "crs_note": crs_note,
        "units": "m",
        "generator": f"treadmap {_version}",
        "schema": "export.schema.json",
    }
    for key, value in sorted(topology.meta.items()):
        if key not in meta and isinstance(value, str | int | bool) and not isinstance(value, float):
            meta[key] = value
        elif key not in meta and isinstance(value, float) and math.isfinite(value):
            meta[key] = _num(value, 6)
    return {"type": "FeatureCollection", "metadata": meta, "features": features}


def dumps(doc: dict[str, Any]) -> str:
    """Serialise an export document deterministically (sorted keys, compact, newline)."""
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False) + "\n"


@cache
def _validator() -> jsonschema.protocols.Validator:
    sch = json.loads(schema("export", ".schema.json"))
    cls = jsonschema.validators.validator_for(sch)
    cls.check_schema(sch)
    return cls(sch)


def validate_geojson(doc: Any, *, source: str = "GeoJSON export") -> None:
    """Validate *doc* against ``schemas/export.schema.json``.

    Raises
    ------
    InputError
        Naming *source*, the JSON path of the first offending element and the reason.
    """
    errors = sorted(_validator().iter_errors(doc), key=lambda e: list(e.absolute_path))
    if errors:
        e = errors[0]
        where = "/".join(str(p) for p in e.absolute_path) or "(root)"
        best = jsonschema.exceptions.best_match([e])
        raise InputError(f"{source}: invalid at {where}: {best.message}")
    ids: set[str] = set()
    for i, f in enumerate(doc["features"]):
        fid = f["properties"]["id"]
        if fid in ids:
            raise InputError(f"{source}: invalid at features/{i}: duplicate id {fid!r}")
        ids.add(fid)


def write_geojson(
    topology: Topology, path: Path | str, *, crs_note: str = DEFAULT_CRS_NOTE
) -> Path:
    """Write the export of *topology* to *path* atomically; return the path.

    The document is validated against the schema before it is written.
    """
    doc = to_geojson(topology, crs_note=crs_note)
    validate_geojson(doc, source=str(path))
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=p.name + ".", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(dumps(doc))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; an export is a normal file
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def prediction_from_geojson(doc: dict[str, Any], *, source: str = "GeoJSON") -> Prediction:
    """Turn a validated export document into a vector :class:`Prediction`."""
    regions: list[tuple[str, Polygon | MultiPolygon]] = []
    doorways: list[PredictedDoorway] = []
    for i, f in enumerate(doc["features"]):
        props = f["properties"]
        ftype = props["feature_type"]
        try:
            geom = shape(f["geometry"])
        except (ValueError, TypeError, AttributeError) as exc:
            raise InputError(
                f"{source}: features/{i} ({props['id']}): bad geometry: {exc}"
            ) from None
        if ftype == "region":
            if not geom.is_valid:
                geom = geom.buffer(0)
            if not isinstance(geom, Polygon | MultiPolygon):
                raise InputError(f"{source}: features/{i} ({props['id']}): region is not a polygon")
            regions.append((str(props["id"]), geom))
        elif ftype == "doorway":
            if not isinstance(geom, LineString) or geom.length == 0 and len(geom.coords) < 1:
                raise InputError(f"{source}: features/{i} ({props['id']}): doorway is not a line")
            mid = geom.interpolate(0.5, normalized=True)
            a, b = props["connects"]
            doorways.append(
                PredictedDoorway(
                    x=float(mid.x),
                    y=float(mid.y),
                    width_m=float(props["width_m"]),
                    connects=(str(a), str(b)),
                    id=str(props["id"]),
                )
            )
    regions.sort(key=lambda r: r[0])
    return Prediction(regions=regions, doorways=doorways, source=source)


def read_geojson(path: Path | str) -> Prediction:
    """Read an export file as a :class:`Prediction` (regions rasterised later by the scorer).

    Raises
    ------
    InputError
        The file is missing, not JSON, or does not follow ``schemas/export.schema.json``.
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{p}: no such GeoJSON file") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{p}: not a readable JSON file: {exc}") from None
    validate_geojson(doc, source=str(p))
    return prediction_from_geojson(doc, source=str(p))
