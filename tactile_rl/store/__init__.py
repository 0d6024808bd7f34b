"""The results store (SQLAlchemy 2): runs, metrics, artifacts. The only package that holds SQL.

:class:`Store` (``store.py``) is the façade; its parts are ``engine.py``, ``schema.py``,
``queue.py``, ``reads.py`` and ``records.py``.
"""

from tactile_rl.store.engine import sqlite_file
from tactile_rl.store.models import AttemptStatus, RunStatus
from tactile_rl.store.queue import worker_name
from tactile_rl.store.records import (
    AttemptInfo,
    CheckpointRef,
    EnqueueResult,
    HeldRun,
    Lease,
    RunInfo,
    RunLost,
    StoreError,
)
from tactile_rl.store.schema import SCHEMA_VERSION
from tactile_rl.store.store import Store
from tactile_rl.store.urls import display_url

__all__ = ["SCHEMA_VERSION", "AttemptInfo", "CheckpointRef", "AttemptStatus", "EnqueueResult", "HeldRun", "Lease", "RunInfo",
           "RunLost", "RunStatus", "Store", "StoreError", "display_url", "sqlite_file", "worker_name"]
