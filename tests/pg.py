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
import contextlib
import dataclasses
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


# ---------------------------------------------------------------- a lost COMMIT reply
@dataclasses.dataclass
class _Wire:
    """One proxied connection: whether the server's next answer is to be lost, and what of it came."""

    drop: bool = False
    reply: bytes = b""


class LostReply:
    """A TCP proxy in front of a PostgreSQL server that loses one COMMIT's reply.

    It forwards both ways, byte for byte, and reads the client's side of the wire protocol
    (startup, then typed messages: ``Q`` simple queries, ``P`` parses). Once :meth:`arm`\\ ed
    with a pattern, the first transaction whose statements match it is let through to its
    COMMIT; the server commits and answers, and the proxy then closes both sides of that
    connection instead of passing the answer on — the client sees its connection die with
    the COMMIT's outcome unknown, while the server has committed. Later connections pass
    untouched. It listens on ``listen`` (a free port) and runs in threads of the test process.
    """

    SSL_CODES = (80877103, 80877104)  # SSLRequest, GSSENCRequest: answered with one byte, untyped

    def __init__(self, target: tuple[str, int], listen: str = "127.0.0.1") -> None:
        import re
        import threading

        self._re = re
        self.target = target
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind((listen, 0))
        self._server.listen(64)
        self.host, self.port = self._server.getsockname()
        self._pattern: re.Pattern[bytes] | None = None
        self._lock = threading.Lock()
        self.dropped = threading.Event()
        """Set once a COMMIT was answered by the server and its answer lost."""
        self.dropped_statement = b""
        """The statement of the transaction whose COMMIT reply was lost."""
        self._sockets: list[socket.socket] = []
        self._closed = False
        threading.Thread(target=self._accept, daemon=True).start()

    def url(self, url: str) -> str:
        """``url`` (a database of the target server) reached through this proxy."""
        return url.replace(f"{self.target[0]}:{self.target[1]}", f"{self.host}:{self.port}")

    def arm(self, pattern: bytes) -> None:
        """Lose the reply to the COMMIT of the next transaction with a statement matching
        ``pattern`` (a regular expression over the statement's bytes)."""
        with self._lock:
            self._pattern = self._re.compile(pattern)
            self.dropped.clear()

    def close(self) -> None:
        self._closed = True
        for s in [self._server, *self._sockets]:
            with contextlib.suppress(OSError):
                s.close()

    def __enter__(self) -> LostReply:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- the pumps
    def _accept(self) -> None:
        import threading

        while not self._closed:
            try:
                client, _ = self._server.accept()
            except OSError:
                return
            try:
                upstream = socket.create_connection(self.target, timeout=10)
            except OSError:
                client.close()
                continue
            upstream.settimeout(None)
            self._sockets += [client, upstream]
            state = _Wire()
            threading.Thread(target=self._client_side, args=(client, upstream, state), daemon=True).start()
            threading.Thread(target=self._server_side, args=(client, upstream, state), daemon=True).start()

    @staticmethod
    def _read(sock: socket.socket, n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = sock.recv(n - len(data))
            if not chunk:
                raise EOFError
            data += chunk
        return data

    def _client_side(self, client: socket.socket, upstream: socket.socket, state: _Wire) -> None:
        """Client → server, message by message."""
        import struct

        matched = b""
        try:
            while True:  # untyped startup messages: SSL/GSS requests, then StartupMessage
                head = self._read(client, 8)
                length, code = struct.unpack("!II", head)
                upstream.sendall(head + self._read(client, length - 8))
                if code not in self.SSL_CODES:
                    break
            while True:
                head = self._read(client, 5)
                kind, length = head[:1], struct.unpack("!I", head[1:])[0]
                body = self._read(client, length - 4)
                if kind in (b"Q", b"P"):
                    statement = body.split(b"\0", 2)[1 if kind == b"P" else 0]
                    word = statement.strip().upper()
                    with self._lock:
                        if word.startswith(b"COMMIT") and matched and self._pattern is not None:
                            self._pattern = None  # once
                            self.dropped_statement = matched
                            state.drop = True
                        elif word.startswith((b"COMMIT", b"ROLLBACK")):
                            matched = b""
                        elif self._pattern is not None and self._pattern.search(statement):
                            matched = statement
                upstream.sendall(head + body)
        except (EOFError, OSError):
            pass
        finally:
            self._shut(client, upstream)

    def _server_side(self, client: socket.socket, upstream: socket.socket, state: _Wire) -> None:
        """Server → client; after a COMMIT to lose, read the server's answer up to its
        ReadyForQuery (the commit is done then) and close instead of passing it on."""
        import struct

        try:
            while True:
                data = upstream.recv(65536)
                if not data:
                    return
                if not state.drop:
                    client.sendall(data)
                    continue
                reply = state.reply = state.reply + data
                at = 0
                while at + 5 <= len(reply):
                    kind, length = reply[at:at + 1], struct.unpack("!I", reply[at + 1:at + 5])[0]
                    if kind == b"Z" and at + 1 + length <= len(reply):
                        self.dropped.set()
                        return  # answered, and lost: both sides closed below
                    at += 1 + length
        except OSError:
            pass
        finally:
            self._shut(client, upstream)

    @staticmethod
    def _shut(*socks: socket.socket) -> None:
        for s in socks:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            with contextlib.suppress(OSError):
                s.close()
