"""Session-scoped fixtures that run a REAL managed Neo4j for the tests (no mocks).

The server is started once per test session on a temporary state directory and a free loopback
port, and stopped at the end. On a fresh machine the first start builds the launcher (Maven
resolves the Neo4j jars once into ``~/.cache/treadmap``), which can take a few minutes.

Fixtures
--------
neo4j_settings
    :class:`~treadmap.config.Settings` whose state directory holds the running server.
world
    A :class:`~treadmap.world.WorldClient` on an emptied database (function scope).
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from treadmap import server, world
from treadmap.config import Settings, load_settings


@pytest.fixture(scope="session")
def neo4j_settings(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Settings]:
    """Start the managed Neo4j once for the session; stop it afterwards."""
    state = tmp_path_factory.mktemp("neo4j-state")
    settings = load_settings(None, env={}, state=state)
    settings.neo4j.heap = "768m"
    settings.neo4j.pagecache = "128m"
    try:
        server.start(settings, timeout=240.0, build_timeout=1800.0, watch_pid=os.getpid())
    except Exception as exc:  # noqa: BLE001 - report why the integration tests cannot run
        pytest.fail(f"cannot start the managed Neo4j for the tests: {exc}")
    try:
        yield settings
    finally:
        server.stop(settings)


@pytest.fixture
def world_client(neo4j_settings: Settings) -> Iterator[world.WorldClient]:
    """A client of the session's server, on an empty database."""
    client = world.connect(neo4j_settings)
    client.wipe()
    try:
        yield client
    finally:
        client.close()
