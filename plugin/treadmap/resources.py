"""Load the SQL, Cypher and schema files shipped with treadmap by name.

The files live at the repository top level (``jobs/``, ``queries/``, ``schemas/``) and are copied
into the wheel under ``treadmap/_resources/``; this module finds them in either place so an
editable install and a wheel behave the same.
"""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

from treadmap.errors import TreadmapError

_KINDS = ("jobs", "queries", "schemas")
_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")


@cache
def resource_dir(kind: str) -> Path:
    """Return the directory holding resources of *kind* (``jobs``, ``queries`` or ``schemas``)."""
    if kind not in _KINDS:
        raise TreadmapError(f"unknown resource kind {kind!r}; expected one of {_KINDS}")
    here = Path(__file__).resolve().parent
    for candidate in (here / "_resources" / kind, here.parents[1] / kind):
        if candidate.is_dir():
            return candidate
    raise TreadmapError(f"resource directory {kind!r} not found next to {here}")


@cache
def load(kind: str, name: str, suffix: str) -> str:
    """Return the text of resource *name* (without suffix) of *kind*.

    Examples
    --------
    >>> "SELECT" in load("jobs", "linkage_occupancy", ".sql").upper()
    True
    """
    if not _NAME.match(name):
        raise TreadmapError(f"invalid resource name {name!r}")
    path = resource_dir(kind) / f"{name}{suffix}"
    if not path.is_file():
        raise TreadmapError(f"resource {kind}/{name}{suffix} not found")
    return path.read_text(encoding="utf-8")


def sql(name: str) -> str:
    """Return the SQL text of ``jobs/<name>.sql``."""
    return load("jobs", name, ".sql")


def cypher(name: str) -> str:
    """Return the Cypher text of ``queries/<name>.cypher`` (header comments stripped by Neo4j)."""
    return load("queries", name, ".cypher")


def schema(name: str, suffix: str) -> str:
    """Return the text of ``schemas/<name><suffix>``."""
    return load("schemas", name, suffix)


_SECTION = re.compile(r"^--\s*name:\s*([A-Za-z0-9_]+)\s*$", re.MULTILINE)


@cache
def statements(kind: str, name: str, suffix: str) -> dict[str, str]:
    """Split a resource file into named statements.

    A file may hold several statements, each introduced by a ``-- name: NAME`` line (the
    convention of aiosql/yesql), so related statements live together.
    """
    text = load(kind, name, suffix)
    parts = _SECTION.split(text)
    found = {parts[i]: parts[i + 1].strip().rstrip(";") for i in range(1, len(parts) - 1, 2)}
    if not found:
        raise TreadmapError(f"resource {kind}/{name}{suffix} has no '-- name:' sections")
    return found


def statement(file: str, name: str) -> str:
    """Return statement *name* of ``jobs/<file>.sql``."""
    found = statements("jobs", file, ".sql")
    if name not in found:
        raise TreadmapError(f"jobs/{file}.sql has no statement {name!r} (has: {sorted(found)})")
    return found[name]
