"""The results store (SQLAlchemy 2): runs, metrics, artifacts. The only module that holds SQL."""

from tactile_rl.store.models import SCHEMA_VERSION, RunStatus
from tactile_rl.store.store import EnqueueResult, RunInfo, Store, StoreError, worker_name

__all__ = ["SCHEMA_VERSION", "RunStatus", "EnqueueResult", "RunInfo", "Store", "StoreError", "worker_name"]
