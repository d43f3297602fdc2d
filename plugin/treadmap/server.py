"""The managed Neo4j server: build the launcher once, start, stop and probe it.

treadmap runs Neo4j Community 5.26 LTS embedded in a tiny Java launcher
(``plugin/treadmap/neo4j_launcher``). :func:`build` compiles it and resolves the Neo4j jars from
Maven Central once per machine into a cache (``$TREADMAP_NEO4J_CACHE``, else
``$XDG_CACHE_HOME/treadmap/neo4j-5.26.30``, else ``~/.cache/treadmap/neo4j-5.26.30``); at run
time only ``java`` is needed. :func:`start` launches it detached with the Bolt connector on a free
loopback port (HTTP off, usage reporting off, bounded heap and page cache, data under
``<state>/neo4j/``) and reports it ready only once a Bolt ``RETURN 1`` answers; the pid, port and
URI are kept in ``<state>/neo4j/server.json``. :func:`stop` sends SIGTERM (the launcher's shutdown
hook closes the store cleanly) and waits.

Neo4j Community is GPL-3.0; the launcher's licence obligations are in
``neo4j_launcher/LICENSES.md``. treadmap itself only talks to it over Bolt.
"""

from __future__ import annotations

import hashlib
import ipaddress
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from filelock import FileLock, Timeout

from treadmap.config import Settings
from treadmap.errors import ConfigError, ServerError

#: The Neo4j release the launcher embeds (Maven Central ``org.neo4j:neo4j``).
NEO4J_VERSION = "5.26.30"
#: Fully qualified name of the launcher's main class.
MAIN_CLASS = "treadmap.launcher.Launcher"
#: JVM options of the launcher (``TREADMAP_NEO4J_JVM_OPTS`` adds more, e.g. another GC).
JVM_OPTIONS: tuple[str, ...] = ("-XX:+UseSerialGC", "-Dfile.encoding=UTF-8")
#: How long the one-time Maven build may take (seconds).
BUILD_TIMEOUT_S = 1800.0

Progress = Callable[[str], None]


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


@dataclass(frozen=True, slots=True)
class ServerInfo:
    """A running managed server, as recorded in ``<state>/neo4j/server.json``."""

    pid: int
    host: str
    port: int
    auth: bool
    neo4j: str
    home: str
    started_at: float

    @property
    def uri(self) -> str:
        """The Bolt URI of the server."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"bolt://{host}:{self.port}"


# --------------------------------------------------------------------------- build


def launcher_source() -> Path:
    """Return the launcher's source folder (``pom.xml`` + ``src/``)."""
    return Path(__file__).resolve().parent / "neo4j_launcher"


def cache_dir() -> Path:
    """Return the per-machine cache that holds the built launcher and the Neo4j jars."""
    explicit = os.environ.get("TREADMAP_NEO4J_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "treadmap" / f"neo4j-{NEO4J_VERSION}"


def _source_digest(src: Path) -> str:
    h = hashlib.sha256()
    files = [src / "pom.xml", *sorted((src / "src").rglob("*.java"))]
    for f in files:
        h.update(f.relative_to(src).as_posix().encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def is_built(cache: Path | None = None) -> bool:
    """Return whether the launcher in *cache* is built from the current sources."""
    cache = cache_dir() if cache is None else cache
    stamp = cache / "BUILT"
    try:
        return stamp.read_text(encoding="utf-8").strip() == _source_digest(launcher_source())
    except OSError:
        return False


def build(
    *,
    cache: Path | None = None,
    force: bool = False,
    progress: Progress | None = _stderr,
    timeout: float = BUILD_TIMEOUT_S,
) -> Path:
    """Build the launcher once: compile it and copy the Neo4j jars from Maven Central.

    Idempotent and safe to call concurrently (a file lock serialises builds; the result is
    renamed into place atomically). Later calls return at once.

    Parameters
    ----------
    cache : path, optional
        Target folder (default :func:`cache_dir`).
    force : bool
        Rebuild even when the stamp matches.
    progress : callable, optional
        Receives human-readable progress messages.
    timeout : float
        Seconds the Maven run may take.

    Returns
    -------
    Path
        The cache folder, holding ``classes/`` and ``lib/``.
    """
    cache = cache_dir() if cache is None else cache
    if not force and is_built(cache):
        return cache
    src = launcher_source()
    cache.parent.mkdir(parents=True, exist_ok=True)
    lock = FileLock(str(cache) + ".lock")
    try:
        lock.acquire(timeout=timeout)
    except Timeout:
        raise ServerError(
            f"another process has been building {cache} for {timeout:.0f} s"
        ) from None
    try:
        if not force and is_built(cache):
            return cache
        mvn = shutil.which("mvn")
        if mvn is None:
            raise ServerError(
                "the Neo4j launcher is not built yet and Maven (mvn) is not installed: "
                "install Maven (apt-get install maven) once, then run `treadmap neo4j start` again"
            )
        tmp = cache.with_name(cache.name + f".build-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        if progress:
            progress(
                f"building the Neo4j {NEO4J_VERSION} launcher into {cache} "
                "(once per machine; Maven fetches ~130 MB of jars, this can take a few minutes)..."
            )
        cmd = [
            mvn, "-q", "-B", "-f", str(src / "pom.xml"), f"-Dtreadmap.out={tmp}",
            "compile", "dependency:copy-dependencies",
        ]
        t0 = time.monotonic()
        try:
            proc = subprocess.run(
                cmd, capture_output=True, text=True, timeout=timeout, check=False,
                stdin=subprocess.DEVNULL,
            )
        except subprocess.TimeoutExpired:
            shutil.rmtree(tmp, ignore_errors=True)
            raise ServerError(f"building the Neo4j launcher took over {timeout:.0f} s") from None
        if proc.returncode != 0 or not (tmp / "classes").is_dir() or not (tmp / "lib").is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
            tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-15:])
            raise ServerError(
                f"building the Neo4j launcher failed (mvn exit {proc.returncode}):\n{tail}"
            )
        (tmp / "BUILT").write_text(_source_digest(src) + "\n", encoding="utf-8")
        old = cache.with_name(cache.name + f".old-{os.getpid()}")
        if cache.exists():
            cache.rename(old)
        tmp.rename(cache)
        shutil.rmtree(old, ignore_errors=True)
        if progress:
            n = len(list((cache / "lib").glob("*.jar")))
            progress(f"built the Neo4j launcher ({n} jars) in {time.monotonic() - t0:.0f} s")
        return cache
    finally:
        lock.release()


def _jvm_options() -> list[str]:
    """:data:`JVM_OPTIONS` plus ``TREADMAP_NEO4J_JVM_OPTS`` (whose GC choice, if any, wins)."""
    extra = os.environ.get("TREADMAP_NEO4J_JVM_OPTS", "").split()
    own = [o for o in JVM_OPTIONS
           if not (o.startswith("-XX:+Use") and o.endswith("GC")
                   and any(e.startswith("-XX:+Use") and e.endswith("GC") for e in extra))]
    return own + extra


def java_binary() -> str:
    """Return the ``java`` executable (``$JAVA_HOME/bin/java``, else ``java`` on PATH)."""
    home = os.environ.get("JAVA_HOME")
    if home and (Path(home) / "bin" / "java").is_file():
        return str(Path(home) / "bin" / "java")
    found = shutil.which("java") or ("/usr/bin/java" if Path("/usr/bin/java").is_file() else None)
    if found is None:
        raise ServerError(
            "no Java runtime: install Java 17 (apt-get install openjdk-17-jre-headless)"
        )
    return found


# --------------------------------------------------------------------------- state files


def home_of(state: Path) -> Path:
    """Return the managed server's home (config, data, logs) under the state directory."""
    return Path(state) / "neo4j"


def status_file(state: Path) -> Path:
    """Return the path of the status file of the managed server."""
    return home_of(state) / "server.json"


def _alive(pid: int) -> bool:
    try:
        done, _ = os.waitpid(pid, os.WNOHANG)  # reap our own child if it has exited
        if done == pid:
            return False
    except ChildProcessError:
        pass
    except OSError:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        if stat.rsplit(")", 1)[1].split()[0] == "Z":
            return False
    except (OSError, IndexError):
        pass
    return True


def _is_launcher(pid: int, home: Path) -> bool:
    """Whether *pid* is our launcher for *home* (guards against a reused pid)."""
    try:
        args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return _alive(pid)
    text = [a.decode(errors="replace") for a in args]
    return MAIN_CLASS in text and str(home) in text


def read_status(state: Path) -> ServerInfo | None:
    """Return the recorded server when its process still runs, else ``None``."""
    path = status_file(state)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        info = ServerInfo(**data)
    except (OSError, ValueError, TypeError):
        return None
    if not _alive(info.pid) or not _is_launcher(info.pid, Path(info.home)):
        return None
    return info


def probe(uri: str, *, auth: tuple[str, str] | None = None, timeout: float = 5.0) -> bool:
    """Return whether a Bolt ``RETURN 1`` answers at *uri*."""
    from neo4j import GraphDatabase
    from neo4j.exceptions import Neo4jError, ServiceUnavailable

    try:
        with GraphDatabase.driver(
            uri, auth=auth, connection_timeout=timeout, max_connection_lifetime=60,
            connection_acquisition_timeout=timeout, notifications_min_severity="OFF",
        ) as driver, driver.session() as session:
            return bool(session.run("RETURN 1 AS ok").single(strict=True)["ok"] == 1)
    except (ServiceUnavailable, Neo4jError, OSError):
        return False
    except Exception:  # noqa: BLE001 - any driver failure means "not ready"
        return False


def _auth(settings: Settings) -> tuple[str, str] | None:
    """Credentials of the managed server: the launcher sets the password of user ``neo4j``."""
    return ("neo4j", settings.neo4j.password) if settings.neo4j.auth else None


def status(settings: Settings, *, check: bool = True) -> ServerInfo | None:
    """Return the running managed server of *settings*' state dir, or ``None``.

    With *check*, the server counts as running only when a Bolt query answers.
    """
    info = read_status(settings.state)
    if info is None:
        return None
    if check and not probe(info.uri, auth=_auth(settings), timeout=3.0):
        return None
    return info


# --------------------------------------------------------------------------- start / stop


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        try:
            return all(ipaddress.ip_address(a[4][0]).is_loopback
                       for a in socket.getaddrinfo(host, None))
        except OSError:
            return False


def check_bind(settings: Settings) -> None:
    """Refuse a non-loopback bind unless auth is on (and a password is set)."""
    n = settings.neo4j
    if not _is_loopback(n.bind) and not n.auth:
        raise ConfigError(
            f"neo4j.bind = {n.bind!r} is not a loopback address: refusing to expose an "
            "unauthenticated Neo4j; set neo4j.auth = true (TREADMAP_NEO4J_AUTH) and a password "
            "(TREADMAP_NEO4J_PASSWORD), or bind 127.0.0.1"
        )
    if n.auth and len(n.password) < 8:
        raise ConfigError("neo4j.auth = true needs a password of at least 8 characters "
                          "(TREADMAP_NEO4J_PASSWORD)")


def _log_tail(path: Path, lines: int = 12) -> str:
    try:
        return "\n".join(path.read_text(encoding="utf-8", errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


def start(
    settings: Settings,
    *,
    timeout: float = 180.0,
    progress: Progress | None = _stderr,
    build_timeout: float = BUILD_TIMEOUT_S,
    watch_pid: int | None = None,
) -> ServerInfo:
    """Start the managed server for *settings* (or return the one already running).

    Builds the launcher first when needed. Returns only when a Bolt ``RETURN 1`` answers.
    With *watch_pid* the server shuts itself down cleanly when that process ends (the test
    fixture ties it to the pytest process, so a killed session leaves no server behind).

    Raises
    ------
    ConfigError
        A non-loopback bind without auth.
    ServerError
        Build failure, Java missing, or the server did not come up within *timeout*.
    """
    check_bind(settings)
    home = home_of(settings.state).resolve()
    home.mkdir(parents=True, exist_ok=True)
    with FileLock(str(home / ".start.lock")):
        running = status(settings)
        if running is not None:
            return running
        stale = read_status(settings.state)
        if stale is not None:  # process alive but not answering: stop it first
            _terminate(stale.pid, timeout=30.0)
        status_file(settings.state).unlink(missing_ok=True)
        cache = build(progress=progress, timeout=build_timeout)
        java = java_binary()
        info_path = home / "launcher.json"
        info_path.unlink(missing_ok=True)
        cmd = [
            java, f"-Xmx{settings.neo4j.heap}", *_jvm_options(),
            "-cp", f"{cache / 'classes'}{os.pathsep}{cache / 'lib'}/*",
            MAIN_CLASS, "--home", str(home), "--bind", settings.neo4j.bind,
            "--port", str(settings.neo4j.port), "--pagecache", settings.neo4j.pagecache,
            "--info", str(info_path),
        ]
        if watch_pid:
            cmd += ["--watch-pid", str(int(watch_pid))]
        env = dict(os.environ)
        env.pop("TREADMAP_NEO4J_PASSWORD", None)
        if settings.neo4j.auth:
            cmd.append("--auth")
            env["TREADMAP_NEO4J_PASSWORD"] = settings.neo4j.password
        log = home / "launcher.log"
        if progress:
            progress(f"starting Neo4j {NEO4J_VERSION} (data in {home})...")
        t0 = time.monotonic()
        with open(log, "ab") as out:
            proc = subprocess.Popen(  # noqa: S603 - fixed argv
                cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                start_new_session=True, close_fds=True, env=env, cwd=str(home),
            )
        port = None
        while time.monotonic() - t0 < timeout:
            if proc.poll() is not None:
                raise ServerError(
                    f"Neo4j exited during start (code {proc.returncode}); log {log}:\n"
                    f"{_log_tail(log)}"
                )
            if port is None and info_path.is_file():
                try:
                    port = int(json.loads(info_path.read_text(encoding="utf-8"))["port"])
                except (OSError, ValueError, KeyError):
                    port = None
            if port is not None:
                host = settings.neo4j.bind
                uri = ServerInfo(proc.pid, host, port, False, "", "", 0.0).uri
                if probe(uri, auth=_auth(settings), timeout=3.0):
                    info = ServerInfo(
                        pid=proc.pid, host=host, port=port, auth=settings.neo4j.auth,
                        neo4j=NEO4J_VERSION, home=str(home), started_at=time.time(),
                    )
                    tmp = status_file(settings.state).with_suffix(".json.tmp")
                    tmp.write_text(json.dumps(asdict(info), indent=1) + "\n", encoding="utf-8")
                    tmp.replace(status_file(settings.state))
                    if progress:
                        progress(f"Neo4j ready at {info.uri} (pid {info.pid}, "
                                 f"{time.monotonic() - t0:.1f} s)")
                    return info
            time.sleep(0.2)
        _terminate(proc.pid, timeout=30.0)
        raise ServerError(
            f"Neo4j did not answer within {timeout:.0f} s; log {log}:\n{_log_tail(log)}"
        )


def _terminate(pid: int, *, timeout: float) -> None:
    try:
        os.kill(pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not _alive(pid):
            return
        time.sleep(0.05)
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        return
    for _ in range(100):
        if not _alive(pid):
            return
        time.sleep(0.05)
    raise ServerError(f"Neo4j (pid {pid}) did not stop")


def stop(settings: Settings, *, timeout: float = 60.0) -> ServerInfo | None:
    """Stop the managed server (SIGTERM, clean shutdown; SIGKILL after *timeout*).

    Returns the server that was stopped, or ``None`` when none ran.
    """
    home = home_of(settings.state)
    if not home.is_dir():
        return None
    with FileLock(str(home / ".start.lock")):
        info = read_status(settings.state)
        if info is not None:
            _terminate(info.pid, timeout=timeout)
        status_file(settings.state).unlink(missing_ok=True)
        return info


def ensure_running(settings: Settings, *, console: object | None = None) -> ServerInfo | None:
    """Start the managed server unless an external one is configured or it already runs.

    Returns the managed server, or ``None`` when ``[neo4j] uri`` names an external one.
    *console* (a ``rich`` console) receives the progress messages when given.
    """
    if settings.neo4j.uri:
        return None
    progress: Progress = _stderr
    if console is not None and hasattr(console, "print"):
        printer = console.print

        def progress(message: str) -> None:
            printer(message)

    return start(settings, progress=progress)
