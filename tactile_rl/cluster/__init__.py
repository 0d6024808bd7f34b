"""A cluster rehearsed on one machine: hosts as Linux network namespaces (``rehearsal.py``).

Used by ``scripts/cluster_rehearsal.py`` (docs/cluster.md, *Try a cluster on one machine*)
and by the tests under ``tests/cluster/``.
"""
