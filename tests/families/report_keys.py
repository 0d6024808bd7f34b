"""The check each family's report test runs: its tables read only the metric keys its report
module declares (``REPORT_KEYS``, the family's ``report_keys``), so the store's key filter
never hands a table an empty frame."""

from __future__ import annotations

import pandas as pd

from tactile_rl.families.base import FamilyContract, ReportData, keys_filter, report_keys_of


def declared_only(data: ReportData, keys: tuple[str, ...] | None) -> ReportData:
    """``data`` with only the metric rows whose keys ``keys`` asks for: what the store hands
    the report (``Store.metrics_frame(keys=...)``, the same rule as :func:`keys_filter`)."""
    metrics = data.metrics[data.metrics["key"].map(keys_filter(keys))].reset_index(drop=True)
    return ReportData(data.runs, metrics, data.artifacts, data.source, data.budgets)


def assert_tables_read_only_declared_keys(family: FamilyContract, logged: ReportData) -> None:
    """``logged``: runs with every key they logged. The family's tables on exactly the
    declared keys must equal its tables on everything logged (a table that reads a key not
    declared gets no rows for it there and differs), and none may be empty; every declared key
    or pattern must match a logged key, so that the comparison covers it."""
    keys = report_keys_of(family)
    assert keys is not None, f"{family.name}: report_keys declares nothing"
    assert family.tables is not None
    declared = declared_only(logged, keys)
    present = set(declared.metrics["key"])
    for key in keys:
        hit = any(k.startswith(key[:-1]) for k in present) if key.endswith("*") else key in present
        assert hit, f"{family.name}: declared report key {key!r} matches no logged key"
    assert set(logged.metrics["key"]) - present, "the logged data should hold keys the report does not read"
    on_declared = family.tables(declared)
    on_logged = family.tables(logged)
    assert [t.title for t in on_declared] == [t.title for t in on_logged]
    for ours, full in zip(on_declared, on_logged, strict=True):
        assert (ours.note, ours.provenance) == (full.note, full.provenance), ours.title
        pd.testing.assert_frame_equal(ours.frame, full.frame, obj=ours.title)
        assert len(ours.frame) > 0, f"{family.name}: {ours.title} is empty on the declared keys"
