"""The managed Neo4j server: build once, loopback-only Bolt, clean stop, restart keeps data."""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import pytest
from shapely.geometry import box

from treadmap import server, world
from treadmap.config import Settings, load_settings
from treadmap.errors import ConfigError, GraphError
from treadmap.model import Region, Topology


def _settings(state: Path, **neo: object) -> Settings:
    s = load_settings(None, env={}, state=state)
    for k, v in neo.items():
        setattr(s.neo4j, k, v)
    return s


def test_non_loopback_bind_needs_auth(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not a loopback"):
        server.check_bind(_settings(tmp_path, bind="0.0.0.0"))
    with pytest.raises(ConfigError, match="password"):
        server.check_bind(_settings(tmp_path, bind="0.0.0.0", auth=True, password="short"))
    server.check_bind(_settings(tmp_path, bind="0.0.0.0", auth=True, password="long-enough-1"))
    for host in ("127.0.0.1", "localhost", "::1", "127.0.0.2"):
        server.check_bind(_settings(tmp_path, bind=host))
    with pytest.raises(ConfigError):  # start refuses before building or launching anything
        server.start(_settings(tmp_path, bind="0.0.0.0"))
    assert not (tmp_path / "neo4j").exists()


def test_no_server_is_a_clear_error(tmp_path: Path) -> None:
    s = _settings(tmp_path)
    assert server.status(s) is None
    with pytest.raises(GraphError, match="treadmap neo4j start"):
        world.connect(s)
    assert server.stop(s) is None
    assert server.ensure_running(_settings(tmp_path, uri="bolt://127.0.0.1:1")) is None


def test_cache_dir_respects_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("TREADMAP_NEO4J_CACHE", str(tmp_path / "c"))
    assert server.cache_dir() == tmp_path / "c"
    assert not server.is_built(tmp_path / "c")
    monkeypatch.delenv("TREADMAP_NEO4J_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert server.cache_dir() == tmp_path / "x" / "treadmap" / f"neo4j-{server.NEO4J_VERSION}"


def _listening_ports(pid: int) -> set[int]:
    """TCP ports the process listens on (from /proc)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "0A" and f[9] in inodes:
                ports.add(int(f[1].rsplit(":", 1)[1], 16))
    return ports


@pytest.mark.neo4j
def test_managed_server_status_and_config(neo4j_settings: Settings) -> None:
    info = server.status(neo4j_settings)
    assert info is not None and info.host == "127.0.0.1" and info.neo4j == "5.26.30"
    recorded = json.loads(server.status_file(neo4j_settings.state).read_text())
    assert recorded["pid"] == info.pid and recorded["port"] == info.port
    assert server.is_built()
    conf = (Path(info.home) / "conf" / "neo4j.conf").read_text()
    for line in ("server.http.enabled=false", "server.https.enabled=false",
                 "dbms.usage_report.enabled=false", "dbms.security.auth_enabled=false",
                 "server.memory.pagecache.size=128m",
                 f"server.bolt.listen_address=127.0.0.1:{neo4j_settings.neo4j.port}"):
        assert line in conf.splitlines()
    assert (Path(info.home) / "data").is_dir()  # data under <state>/neo4j/
    # only Bolt listens: no HTTP, no other connector
    assert _listening_ports(info.pid) == {info.port}
    cmdline = Path(f"/proc/{info.pid}/cmdline").read_bytes().split(b"\0")
    assert b"-Xmx768m" in cmdline
    # starting again returns the running server
    assert server.start(neo4j_settings) == info


@pytest.mark.neo4j
@pytest.mark.slow
def test_auth_server_stops_cleanly_and_keeps_data(tmp_path: Path) -> None:
    s = _settings(tmp_path / "state", auth=True, password="s3cret-pass", heap="384m",
                  pagecache="64m")
    info = server.start(s, timeout=240.0)
    try:
        assert info.auth
        assert not server.probe(info.uri, auth=None)
        assert not server.probe(info.uri, auth=("neo4j", "wrong-password"))
        assert server.probe(info.uri, auth=("neo4j", "s3cret-pass"))
        with world.connect(s) as client:
            client.publish(Topology([Region("A", box(0, 0, 1, 1), 1.0, "room", "Lab")]),
                           epoch="e1", valid_from="2026-01-01", valid_to="2026-01-02")
        stopped = server.stop(s, timeout=30.0)
        assert stopped is not None and stopped.pid == info.pid
        assert not Path(f"/proc/{info.pid}").exists() or \
            Path(f"/proc/{info.pid}/stat").read_text().split()[2] == "Z"
        assert server.status(s) is None and not server.status_file(s.state).exists()
        log = (Path(info.home) / "logs" / "debug.log").read_text()
        assert "Bolt server has been shut down" in log
        # a restart opens the same store: the published epoch is still there; this time the
        # server is tied to another process and stops by itself when that one ends
        watched = subprocess.Popen(["sleep", "600"])
        try:
            again = server.start(s, timeout=240.0, watch_pid=watched.pid)
            with world.connect(s) as client:
                assert client.resolve("Lab").id == "A"
            assert again.pid != info.pid
        finally:
            watched.kill()
            watched.wait()
        deadline = time.monotonic() + 60
        while server.read_status(s.state) is not None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert server.read_status(s.state) is None
    finally:
        server.stop(s)
