"""The results store (SQLAlchemy 2): runs, metrics, artifacts. The only module that holds SQL."""

from tactile_rl.store.models import AttemptStatus, RunStatus
from tactile_rl.store.schema import SCHEMA_VERSION
from tactile_rl.store.store import (
    AttemptInfo,
    CheckpointRef,
    EnqueueResult,
    HeldRun,
    Lease,
    RunInfo,
    RunLost,
    Store,
    StoreError,
    worker_name,
)
from tactile_rl.store.urls import display_url

__all__ = ["SCHEMA_VERSION", "AttemptInfo", "CheckpointRef", "AttemptStatus", "EnqueueResult", "HeldRun", "Lease", "RunInfo",
           "RunLost", "RunStatus", "Store", "StoreError", "display_url", "worker_name"]
