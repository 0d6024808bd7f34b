"""The code version the runs were made with, for the report layer: the names of
:mod:`tactile_rl.families.provenance`, re-exported (the helper lives in the families' layer so
that a family's analyses use it without importing upwards; ``docs/architecture.md``, Layers).
"""

from __future__ import annotations

from tactile_rl.families.provenance import code_versions

__all__ = ["code_versions"]
