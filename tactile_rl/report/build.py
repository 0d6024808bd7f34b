"""Gathering: each family's finished runs (and, asked, its unfinished ones) from the store, handed to the family's
``tables`` and ``figures``. Besides ``trl export``'s writers, the only report module that reads the store."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from tactile_rl.families import get_family, known_families
from tactile_rl.families.base import (
    DEFAULT_BUDGETS,
    FamilyContract,
    ReportData,
    ReportTable,
    report_keys_of,
)
from tactile_rl.store import RunStatus, Store, display_url

if TYPE_CHECKING:
    import pandas as pd


def report_data(store: Store, family: str, include_unfinished: bool = False,
                budgets: Sequence[str] = DEFAULT_BUDGETS) -> ReportData | None:
    """Every done run of ``family`` with the metrics its reports read; None if there are none.

    ``include_unfinished``: also runs not done yet (running, queued again after a lost or
    requeued attempt, interrupted, failed) that have logged metrics, read as they stand;
    their status stays in ``runs`` and :meth:`ReportData.provenance` names them.
    ``budgets``: the registry's budgets, in the order the reports list them. The store is
    named as it was opened (``store.url``, a relative SQLite path stays relative), its
    password masked."""
    statuses = None if include_unfinished else [RunStatus.DONE]
    runs = store.runs_frame(family=family, statuses=statuses)
    if runs.empty:
        return None
    fam = get_family(family)
    metrics = store.metrics_frame(runs["run_id"].tolist(), keys=report_keys_of(fam))
    if include_unfinished:  # a run that has logged nothing yet draws nothing and sets no settings
        logged = set(metrics["run_id"])
        runs = runs[(runs["status"] == RunStatus.DONE) | runs["run_id"].isin(logged)].reset_index(drop=True)
    runs, superseded = newest_settings(runs)
    if runs.empty:
        return None
    ids = runs["run_id"].tolist()
    metrics = metrics[metrics["run_id"].isin(ids)].reset_index(drop=True)
    artifacts = store.artifacts_frame(ids)
    return ReportData(runs=runs, metrics=metrics, artifacts=artifacts, source=display_url(store.url),
                      budgets=tuple(budgets), superseded=superseded)


def newest_settings(runs: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``runs`` split into the runs a report draws and the ones it leaves out: of each
    experiment, task and budget, only the runs with the settings of its newest run (the
    highest id) are drawn.

    A store keeps the runs of an experiment's earlier settings (an edited
    ``experiments.toml``, a field a new version added) under other settings hashes, and
    pooling them with the new runs would mix two configurations in one median, or count a
    seed twice. Returns ``(drawn, left_out)``, both in the order of ``runs``.
    """
    if runs.empty:
        return runs, runs.iloc[0:0]
    group = ["experiment", "task", "budget"]
    newest = runs.loc[runs.groupby(group)["run_id"].idxmax(), [*group, "settings_hash"]]
    merged = runs.merge(newest.rename(columns={"settings_hash": "_newest"}), on=group, how="left")
    keep = (merged["settings_hash"] == merged["_newest"]).to_numpy()
    return runs[keep].reset_index(drop=True), runs[~keep].reset_index(drop=True)


def families_with_reports(family: str | None) -> list[str]:
    names = [family] if family else list(known_families())
    return [n for n in names if get_family(n).tables is not None or get_family(n).figures is not None]


def _families_data(store: Store, family: str | None, include_unfinished: bool,
                   budgets: Sequence[str]) -> Iterator[tuple[FamilyContract, ReportData]]:
    """Each family with a report (``family`` alone if given) and the runs it has to report."""
    for name in families_with_reports(family):
        data = report_data(store, name, include_unfinished, budgets)
        if data is not None:
            yield get_family(name), data


def build_tables(store: Store, family: str | None = None, include_unfinished: bool = False,
                 budgets: Sequence[str] = DEFAULT_BUDGETS) -> list[ReportTable]:
    tables: list[ReportTable] = []
    for fam, data in _families_data(store, family, include_unfinished, budgets):
        if fam.tables is not None:
            tables.extend(fam.tables(data))
    return tables


def build_figures(store: Store, out_dir: Path, fmt: str, family: str | None = None,
                  include_unfinished: bool = False, budgets: Sequence[str] = DEFAULT_BUDGETS) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for fam, data in _families_data(store, family, include_unfinished, budgets):
        if fam.figures is not None:
            paths.extend(fam.figures(data, out_dir, fmt))
    return paths
