"""Shared fixtures: locations of the third-party data in ../shared/data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

pytest_plugins = ["neo4j_fixture"]

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("TREADMAP_SHARED_DATA", ROOT.parent / "shared" / "data"))


def shared_path(*parts: str) -> Path:
    """Return a path under ../shared/data, skipping the test when it is absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"shared data {p} not present (needs ../shared/data from the project root)")
    return p


@pytest.fixture
def shared() -> type:
    """Access to :func:`shared_path` as a fixture."""

    class _Shared:
        path = staticmethod(shared_path)

    return _Shared
