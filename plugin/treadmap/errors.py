"""One exception hierarchy for treadmap.

Every error the project raises on purpose derives from :class:`TreadmapError`, so the CLI can turn
any of them into a clear one-line message and a non-zero exit code, and library users can catch
one type.
"""

from __future__ import annotations


class TreadmapError(Exception):
    """Base class of every error treadmap raises on purpose."""

    exit_code: int = 1


class ConfigError(TreadmapError):
    """A configuration file, environment variable or option is invalid."""

    exit_code = 2


class InputError(TreadmapError):
    """An input file is unreadable, lacks a column, or holds no usable row.

    The message names the file (and the row or field where one is at fault).
    """

    exit_code = 3


class ArchiveError(TreadmapError):
    """The sightings archive or the DuckDB state is damaged or inconsistent."""

    exit_code = 4


class TopologyError(TreadmapError):
    """The topology stage cannot build a model from its input (e.g. no linked space)."""

    exit_code = 5


class GraphError(TreadmapError):
    """The Neo4j world model is unreachable, refuses a query, or is inconsistent."""

    exit_code = 6


class NotFoundError(GraphError):
    """A space, doorway or epoch named by the user does not exist.

    Attributes
    ----------
    candidates : list of str
        Near matches to offer the user.
    """

    exit_code = 7

    def __init__(self, message: str, candidates: list[str] | None = None) -> None:
        super().__init__(message)
        self.candidates = candidates or []


class LockHeldError(TreadmapError):
    """Another refresh holds the refresh lock."""

    exit_code = 8


class ServerError(TreadmapError):
    """The managed Neo4j server cannot be built, started or stopped."""

    exit_code = 9
