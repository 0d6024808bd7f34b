"""Connecting to a store URL: the checks made before connecting, the engine, SQLite's settings.

SQLite (the default) runs in WAL mode with a busy timeout, and every transaction begins
``IMMEDIATE`` so that concurrent worker processes queue for the write lock instead of
failing with "database is locked" on a read-to-write upgrade.
"""

from __future__ import annotations

import os
import sqlite3
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, OperationalError

from tactile_rl.store.records import StoreError
from tactile_rl.store.urls import display_url, scrub

SQLITE_BUSY_TIMEOUT_S = 60.0
CLUSTER_EXTRA = "pip install 'tactile-rl[cluster]'"
"""What to install for a server database (psycopg 3) and Ray."""


def sqlite_file(url: str | URL) -> Path | None:
    """The file a SQLite URL names (``~`` expanded); None for a server database or an
    in-memory SQLite one. A string that is not a URL raises SQLAlchemy's ``ArgumentError``."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite" or parsed.database in (None, "", ":memory:"):
        return None
    return Path(parsed.database).expanduser()


SECRET_QUERY_KEYS = ("password", "sslpassword")
"""libpq connection parameters that hold a secret, as a URL's query may carry them."""


def without_password(url: str) -> str:
    """``url`` with no password: none in its user part, no ``password`` / ``sslpassword`` in
    its query. Whoever connects with it takes the password from libpq's own mechanisms on its
    machine — ``PGPASSFILE`` or ``~/.pgpass`` (or ``PGPASSWORD``) — as every node of a Ray
    cluster does (docs/cluster.md, step 1). A URL without a password, or one that is not a
    URL, comes back unchanged.

    Example::

        without_password("postgresql+psycopg://trl:s3cret@db:5432/trl")  # 'postgresql+psycopg://trl@db:5432/trl'
    """
    try:
        parsed = make_url(url)
    except ArgumentError:
        return url
    secret = [k for k in parsed.query if k.lower() in SECRET_QUERY_KEYS]
    if parsed.password is None and not secret:
        return url
    bare = URL.create(parsed.drivername, username=parsed.username, host=parsed.host, port=parsed.port,
                      database=parsed.database, query=parsed.query)
    return bare.difference_update_query(secret).render_as_string(hide_password=False)


def create_store_engine(url: str, read_only: bool = False) -> Engine:
    """The engine of the database at ``url``, once the URL is known to be usable: a SQLite
    file's folder exists and is writable, a server database's driver is installed.
    Anything else is a one-line :class:`StoreError`.

    ``read_only`` (an existing SQLite file): opened read-only (SQLite's ``mode=ro``), so that
    a store its reader cannot write (another user's, a read-only mount) can be read; nothing
    is written, not even the WAL switch. A server database is opened as always."""
    try:
        parsed = make_url(url)
    except ArgumentError:
        raise StoreError(f"--db {display_url(url)!r} is not a database URL; use e.g. sqlite:///results.db") from None
    if parsed.get_backend_name() == "sqlite":
        path = sqlite_file(parsed)
        if path is not None and read_only:
            return _read_only_sqlite(path)
        if path is not None:
            _check_sqlite_file(url, path)
            parsed = parsed.set(database=str(path))  # SQLite itself would read ``~`` literally
        engine = create_engine(parsed, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_S, "check_same_thread": False})
        _configure_sqlite(engine)
        return engine
    try:
        return create_engine(url, pool_pre_ping=True)
    except ImportError as exc:
        raise StoreError(_missing_driver(display_url(url), parsed.get_backend_name(), exc)) from None
    except ArgumentError as exc:
        raise StoreError(f"--db {display_url(url)}: cannot use this database URL ({scrub(str(exc), url)})") from None


def _check_sqlite_file(url: str, path: Path) -> None:
    parent = path.resolve().parent
    if not parent.is_dir():
        raise StoreError(f"--db {display_url(url)}: directory {parent} does not exist; create it or choose another path")
    if path.exists() and not os.access(path, os.W_OK):
        raise StoreError(f"--db {display_url(url)}: file is not writable; fix its permissions or choose another path")
    if not path.exists() and not os.access(parent, os.W_OK):
        raise StoreError(f"--db {display_url(url)}: directory {parent} is not writable; choose another path")


def _missing_driver(url: str, backend: str, exc: ImportError) -> str:
    module = exc.name or str(exc)
    if backend != "postgresql":
        return f"--db {url}: the database driver is not installed (no module {module!r}); install it with pip"
    if module == "psycopg":
        return f"--db {url}: the PostgreSQL driver psycopg is not installed; {CLUSTER_EXTRA}"
    return (f"--db {url}: this URL asks for the driver {module!r}, which is not installed; "
            f"use postgresql+psycopg://… (psycopg 3, from {CLUSTER_EXTRA})")


def retry_locked(fn: Callable[[], object], timeout_s: float = SQLITE_BUSY_TIMEOUT_S) -> None:
    """Call ``fn`` until SQLite stops answering "database is locked".

    SQLite's busy timeout does not cover every lock: when a new file is switched to WAL by
    many processes at once, or a lock upgrade would deadlock, it answers at once.
    """
    deadline = time.monotonic() + timeout_s
    delay = 0.005
    while True:
        try:
            fn()
            return
        except (sqlite3.OperationalError, OperationalError) as exc:
            if "locked" not in str(exc) or time.monotonic() > deadline:
                raise
        time.sleep(delay)
        delay = min(delay * 2, 0.2)


def _read_only_sqlite(path: Path) -> Engine:
    """An engine that reads the SQLite file at ``path`` and never writes it. Where its folder
    cannot be written and no WAL index (``-shm``) is there, no process has the file open in WAL
    mode, and SQLite is told the file will not change (``immutable``: it then needs no index)."""
    from urllib.parse import quote

    resolved = path.resolve()
    query = "mode=ro"
    shm = resolved.with_name(resolved.name + "-shm")
    if not shm.exists() and not os.access(resolved.parent, os.W_OK):
        query += "&immutable=1"
    engine = create_engine(f"sqlite:///file:{quote(str(resolved))}?{query}&uri=true",
                           connect_args={"timeout": SQLITE_BUSY_TIMEOUT_S, "check_same_thread": False})

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.isolation_level = None
        cursor = dbapi_conn.cursor()
        cursor.execute("PRAGMA busy_timeout = 60000")
        cursor.execute("PRAGMA query_only = ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        conn.exec_driver_sql("BEGIN")  # deferred: a read takes no write lock

    return engine


def _configure_sqlite(engine: Engine) -> None:
    """WAL, busy timeout, and BEGIN IMMEDIATE for every transaction (SQLAlchemy's pysqlite recipe)."""

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.isolation_level = None  # let us emit BEGIN ourselves
        cursor = dbapi_conn.cursor()
        cursor.execute("PRAGMA busy_timeout = 60000")  # = SQLITE_BUSY_TIMEOUT_S
        retry_locked(lambda: cursor.execute("PRAGMA journal_mode = WAL"))
        cursor.execute("PRAGMA synchronous = NORMAL")
        cursor.execute("PRAGMA foreign_keys = ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE")
