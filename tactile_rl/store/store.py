"""The results store: the only code that talks SQL (through SQLAlchemy, never string-built).

:class:`Store` is a façade over the store's parts, each in its own module:

- ``engine.py``: the URL's checks, the engine, SQLite's WAL / busy timeout / ``BEGIN IMMEDIATE``;
- ``schema.py``: the schema's version and its ordered list of migrations;
- ``queue.py``: enqueue, claim, leases and fencing, requeues, the dependency graph, the
  writes a lease fences (metrics, artifacts, warnings);
- ``reads.py``: runs, attempts, metrics and artifacts read back, as data and as frames;
- ``records.py``: the plain data the store hands out, and its errors.

``tactile_rl.store`` exports the names a caller needs.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.exc import DatabaseError, OperationalError

from tactile_rl.store.engine import create_store_engine, retry_locked, sqlite_file
from tactile_rl.store.models import RunStatus, utcnow
from tactile_rl.store.queue import QueueMixin, git_revision, worker_name
from tactile_rl.store.reads import ReadsMixin
from tactile_rl.store.records import StoreError
from tactile_rl.store.schema import SchemaError, ensure_schema
from tactile_rl.store.urls import display_url, scrub

# Store, and the helpers commands import from here (their homes: queue.py, models.py).
__all__ = ["Store", "git_revision", "utcnow", "worker_name"]

log = logging.getLogger("tactile_rl.store")
"""Where ``Store.open`` says what a migration it applied has to tell (one line each, as a
warning: without a handler configured, Python prints it on stderr as it is)."""


def _remove_empty(path: Path) -> None:
    """Remove the SQLite file a failed open created (a full disk leaves it at 0 bytes), and its
    WAL and shared-memory files, where it is still empty: an empty file holds nothing of anyone's
    (another process that created it at the same moment and wrote its schema made it longer)."""
    try:
        if path.stat().st_size == 0:
            path.unlink()
            for suffix in ("-wal", "-shm", "-journal"):
                side = path.with_name(path.name + suffix)
                if side.exists() and side.stat().st_size == 0:
                    side.unlink()
    except OSError:
        pass


class Store(QueueMixin, ReadsMixin):
    """A results database at a SQLAlchemy URL; ``Store.open`` validates it."""

    def __init__(self, engine: Engine, url: str, clock: Callable[[], datetime] = utcnow) -> None:
        self.engine = engine
        self.url = url
        self.clock = clock
        """Now, in UTC without tzinfo: what claims, heartbeats, finishes, requeues and lease
        checks read (``utcnow``; a test passes a clock it advances instead of sleeping)."""
        self.has_schema = False
        """False for a store opened with ``create=False`` that holds no trl schema yet."""
        self._unconfirmed: dict[tuple[Any, ...], Any] = {}
        self.notices: list[str] = []
        """What the migrations this open applied had to tell (each also logged as a warning):
        e.g. how many duplicate metric rows schema 5 moved aside."""

    @classmethod
    def open(cls, url: str, *, create: bool = True, read_only: bool = False,
             clock: Callable[[], datetime] = utcnow) -> Store:
        """Connect, check the URL is a usable database, create the schema if missing.
        ``read_only`` (an existing SQLite file, ``create`` False): read it without writing
        (:func:`~tactile_rl.store.engine.create_store_engine`). ``clock``: :attr:`clock`."""
        engine = create_store_engine(url, read_only=read_only and not create)
        store = cls(engine, url, clock)
        new_file = sqlite_file(url) if engine.dialect.name == "sqlite" else None
        if new_file is not None and new_file.exists():
            new_file = None
        try:
            if engine.dialect.name == "sqlite" and read_only and not create:
                store._check_readable()  # a read-only engine migrates nothing (_open_to_read decides)
            elif engine.dialect.name == "sqlite":
                retry_locked(lambda: store._ensure_schema(create))
            else:
                store._ensure_schema(create)
        except (OperationalError, DatabaseError) as exc:
            reason = str(exc.orig) if getattr(exc, "orig", None) else str(exc)
            engine.dispose()
            if new_file is not None:
                _remove_empty(new_file)
            raise StoreError(f"--db {display_url(url)}: cannot open the store ({scrub(reason.splitlines()[0], url)})") from None
        for notice in store.notices:
            log.warning("warning: --db %s: %s", display_url(url), notice)
        return store

    @classmethod
    def open_existing(cls, url: str, *, read_only: bool = False) -> Store | None:
        """The store at ``url`` if trl has written to it, else None and nothing created: a SQLite
        file that does not exist yet (its folder must, else a :class:`StoreError`), or a server
        database without trl's schema. What reading commands open (``trl status``), with
        ``read_only``: a SQLite file is then read without being written (a store of another
        user, on a read-only mount), unless it needs a migration and can be written."""
        try:
            path = sqlite_file(url)
        except Exception:  # Store.open words the error
            path = None
        if path is not None and not path.exists():
            if not path.resolve().parent.is_dir():
                raise StoreError(f"--db {display_url(url)}: directory {path.resolve().parent} does not exist")
            return None
        store = cls._open_to_read(url, path) if read_only and path is not None else cls.open(url, create=False)
        if not store.has_schema:  # a server database that trl has not written to yet
            store.close()
            return None
        return store

    @classmethod
    def _open_to_read(cls, url: str, path: Path) -> Store:
        """The SQLite store at ``path``, read-only where its schema is this trl's; one of an older
        schema is opened to be migrated where it can be written, else a one-line error."""
        from tactile_rl.store.schema import SCHEMA_VERSION, stored_version

        store = cls.open(url, create=False, read_only=True)
        version = stored_version(store.engine)
        if version is None or version >= SCHEMA_VERSION:
            return store
        store.close()
        if not os.access(path, os.W_OK) or not os.access(path.resolve().parent, os.W_OK):
            raise StoreError(f"--db {display_url(url)}: the store is of schema {version} and read-only here; this trl "
                             f"reads schema {SCHEMA_VERSION}: open it once where it can be written (any trl command) "
                             "to migrate it")
        return cls.open(url, create=False)

    def _check_readable(self) -> None:
        """A store opened read-only: whether it holds trl's schema (:attr:`has_schema`), nothing
        written; a store of a newer schema than this trl's is a :class:`StoreError`, as on a
        writable open. An older one is for the caller to migrate where it can be written."""
        from tactile_rl.store.schema import SCHEMA_VERSION, stored_version

        version = stored_version(self.engine)
        if version is not None and version > SCHEMA_VERSION:
            raise StoreError(f"--db {display_url(self.url)}: store schema version {version}, this trl reads up to "
                             f"{SCHEMA_VERSION}; use the trl version that wrote it")
        self.has_schema = version is not None

    def _ensure_schema(self, create: bool) -> None:
        """Create the schema in a new store (``create``) or migrate an older one
        (``schema.py``: one ordered list of migrations)."""
        try:
            self.has_schema = ensure_schema(self.engine, display_url(self.url), create, self.notices)
        except SchemaError as exc:
            raise StoreError(str(exc)) from None

    def status_rows(self) -> list[dict[str, Any]]:
        """What ``trl status`` lists: runs per (family, experiment, budget, status)
        (:meth:`status_counts`), each row with the experiments its runs ``needs`` and, for
        queued runs, how many are ``waiting`` on a run they need that is not done
        (:meth:`waiting_counts`)."""
        rows = self.status_counts()
        links = self.waiting_counts()
        for row in rows:
            waiting, needs = links.get((row["experiment"], row["budget"]), (0, []))
            row["needs"] = needs
            row["waiting"] = waiting if row["status"] == RunStatus.QUEUED else 0
        return rows

    def close(self) -> None:
        self.engine.dispose()
