"""A throwaway PostgreSQL server for tests: ``initdb`` + ``pg_ctl`` in a temporary folder.

The server binaries come from ``pg_config --bindir`` (Debian's ``postgresql-15`` puts them
in ``/usr/lib/postgresql/15/bin``; ``.ci/run`` installs the package where it is missing).
PostgreSQL refuses to run as root, so as root the server runs as the ``postgres`` system
user through ``runuser``. It listens on a free loopback port with ``trust`` auth, keeps
its data in a temporary folder owned by that user, and is removed on :meth:`stop`.

Missing binaries raise :class:`PostgresUnavailable` with what to install: tests that use
the server fail loudly instead of skipping.
"""

from __future__ import annotations

import atexit
import itertools
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

SERVER_USER = "postgres"
"""System user the server runs as when the tests run as root."""
START_TIMEOUT_S = 60


class PostgresUnavailable(RuntimeError):
    """No PostgreSQL server binaries on this machine."""


def server_bindir() -> Path:
    """The folder with ``initdb`` and ``pg_ctl``: ``pg_config --bindir``, else Debian's layout."""
    candidates: list[Path] = []
    try:
        out = subprocess.run(["pg_config", "--bindir"], capture_output=True, text=True, check=True, timeout=10)
        candidates.append(Path(out.stdout.strip()))
    except (OSError, subprocess.SubprocessError):
        pass
    candidates.extend(sorted(Path("/usr/lib/postgresql").glob("*/bin"), reverse=True))
    for path in candidates:
        if (path / "initdb").exists() and (path / "pg_ctl").exists():
            return path
    raise PostgresUnavailable(
        "PostgreSQL server binaries not found (no initdb under `pg_config --bindir`); "
        "install them with `apt-get install -y postgresql-15` (.ci/run does this)"
    )


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class PostgresServer:
    """One server process; :meth:`create_database` hands out fresh, empty databases."""

    def __init__(self, *, durable: bool = False) -> None:
        """``durable``: keep PostgreSQL's fsync on (benchmarks); tests switch it off for speed."""
        self.bindir = server_bindir()
        self.durable = durable
        self.port = 0
        self._options = ""
        self.root: Path | None = None
        self._as_user = os.geteuid() == 0
        self._names = itertools.count()

    # ---------------------------------------------------------------- lifecycle
    def _cmd(self, *args: str) -> list[str]:
        return ["runuser", "-u", SERVER_USER, "--", *args] if self._as_user else list(args)

    def start(self) -> PostgresServer:
        self.root = Path(tempfile.mkdtemp(prefix="trl-pg-"))
        if self._as_user:
            user = pwd.getpwnam(SERVER_USER)
            os.chown(self.root, user.pw_uid, user.pw_gid)
        data = self.root / "data"
        subprocess.run(
            self._cmd(str(self.bindir / "initdb"), "-D", str(data), "-U", "postgres", "--auth=trust",
                      "-E", "UTF8", "--locale=C", "--no-sync"),
            check=True, capture_output=True, text=True, timeout=120,
        )
        options = [f"-c unix_socket_directories={self.root}", "-c listen_addresses=127.0.0.1",
                   "-c max_connections=200"]
        if not self.durable:
            options += ["-c fsync=off", "-c synchronous_commit=off", "-c full_page_writes=off"]
        last_error = ""
        for _ in range(3):  # a free port can be taken between the probe and the bind
            self.port = _free_port()
            result = subprocess.run(
                self._cmd(str(self.bindir / "pg_ctl"), "-D", str(data), "-l", str(self.root / "server.log"),
                          "-w", "-t", str(START_TIMEOUT_S), "-o", " ".join([f"-p {self.port}", *options]), "start"),
                capture_output=True, text=True, timeout=START_TIMEOUT_S + 30,
            )
            if result.returncode == 0:
                self._options = " ".join([f"-p {self.port}", *options])
                atexit.register(self.stop)
                return self
            last_error = (result.stdout + result.stderr).strip() + "\n" + self._log_tail()
        self._remove()
        raise RuntimeError(f"PostgreSQL did not start: {last_error}")

    def restart(self) -> None:
        """``pg_ctl restart -m fast``: every connection is cut, the server comes back on its port."""
        assert self.root is not None
        subprocess.run(
            self._cmd(str(self.bindir / "pg_ctl"), "-D", str(self.root / "data"), "-l", str(self.root / "server.log"),
                      "-m", "fast", "-w", "-t", str(START_TIMEOUT_S), "-o", self._options, "restart"),
            check=True, capture_output=True, text=True, timeout=START_TIMEOUT_S + 30,
        )

    def stop(self) -> None:
        if self.root is None:
            return
        subprocess.run(
            self._cmd(str(self.bindir / "pg_ctl"), "-D", str(self.root / "data"), "-m", "immediate", "-w", "stop"),
            capture_output=True, timeout=60, check=False,
        )
        self._remove()

    def _remove(self) -> None:
        if self.root is not None:
            shutil.rmtree(self.root, ignore_errors=True)
            self.root = None

    def _log_tail(self) -> str:
        assert self.root is not None
        log = self.root / "server.log"
        return "\n".join(log.read_text(errors="replace").splitlines()[-10:]) if log.exists() else ""

    def __enter__(self) -> PostgresServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---------------------------------------------------------------- databases
    def url(self, database: str = "postgres") -> str:
        """SQLAlchemy URL of ``database`` on this server (psycopg 3 driver)."""
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{database}"

    def _admin(self, sql: str) -> None:
        import psycopg

        deadline = time.monotonic() + 10
        while True:
            try:
                with psycopg.connect(host="127.0.0.1", port=self.port, user="postgres",
                                     dbname="postgres", autocommit=True) as conn:
                    conn.execute(sql.encode())  # names come from this class, not from input
                return
            except psycopg.OperationalError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

    def create_database(self) -> str:
        """A new empty database; returns its SQLAlchemy URL."""
        name = f"trl_test_{os.getpid()}_{next(self._names)}"
        self._admin(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def drop_database(self, url: str) -> None:
        name = url.rsplit("/", 1)[1]
        self._admin(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
