"""Provenance beyond ``ReportData.provenance()``: the code version the runs were made with.

It lives in the families' layer, as :mod:`tactile_rl.families.figures` does, so that a family's
report or analysis names the code version without importing upwards (``docs/architecture.md``,
Layers); the report layer keeps importing it as :mod:`tactile_rl.report.provenance`. It imports
nothing of the project.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd


def code_versions(runs: pd.DataFrame) -> str:
    """``code trl 0.1.0 @ 1a2b3c4d5e6f``: the package version and git revision the store
    recorded for ``runs`` (when each was queued), each distinct pair once, sorted; ``code
    version not recorded`` where the frame lacks them (a frame built by hand).

    ``runs``: :attr:`ReportData.runs` as ``report.build.report_data`` builds it (columns
    ``package_version`` and ``git_revision``; a revision may be None outside a checkout).

    Example: ``data.provenance(["E1", "E2"]) + " · " + code_versions(data.runs)``.
    """
    if "package_version" not in runs.columns:
        return "code version not recorded"
    revisions = runs["git_revision"] if "git_revision" in runs.columns else [None] * len(runs)
    pairs = sorted({(str(v), str(g) if isinstance(g, str) and g else "")
                    for v, g in zip(runs["package_version"], revisions, strict=True)})
    if not pairs:
        return "code version not recorded"
    return "code " + ", ".join(f"trl {v}" + (f" @ {g}" if g else "") for v, g in pairs)
