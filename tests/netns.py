"""Namespaced hosts for the tests: a cluster on one machine (``tactile_rl/cluster/rehearsal.py``,
the same code ``scripts/cluster_rehearsal.py`` runs), or one line saying why not.

``hosts()`` builds the head (Ray's head node and the driver), two worker hosts, a PostgreSQL
host and an S3 host, each a network namespace with its own address in 198.18.0.0/24, on a
bridge in a namespace of its own; without root (or without iproute2) the tests that use it
skip with the reason.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tactile_rl.cluster import rehearsal
from tactile_rl.cluster.rehearsal import Cluster

SENTINEL = "S3ntinel-cluster-pw"
"""The store's password on the namespaced cluster: found nowhere Ray can be read."""


def hosts(**kwargs: object) -> Iterator[Cluster]:
    """The namespaced cluster for a fixture (``yield from hosts()``), stopped afterwards."""
    why = rehearsal.unavailable()
    if why:
        pytest.skip(f"namespaced hosts unavailable: {why}")
    with rehearsal.cluster(password=SENTINEL, **kwargs) as cluster:
        yield cluster
