"""The cluster of namespaced hosts (tests/netns.py), one for the session's cluster tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tactile_rl.cluster.rehearsal import Cluster
from tests.netns import hosts


@pytest.fixture(scope="session")
def cluster() -> Iterator[Cluster]:
    """head + driver, worker1, worker2 (1 CPU each), db (PostgreSQL, password required), s3 (moto)."""
    yield from hosts(workers=2)
