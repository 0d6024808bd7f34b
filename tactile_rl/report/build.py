"""Gathering: each family's finished runs (and, asked, its unfinished ones) from the store, handed to the family's
``tables`` and ``figures`` and its named analyses (``families/<name>/analyses.py``; ``--only NAME``). Besides
``trl export``'s writers, the only report module that reads the store."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from tactile_rl.errors import SpecError
from tactile_rl.families import get_family, known_families
from tactile_rl.families.base import (
    DEFAULT_BUDGETS,
    Analysis,
    FamilyContract,
    ReportData,
    ReportOption,
    ReportTable,
    analyses_of,
    report_keys_of,
    report_options_of,
)
from tactile_rl.store import RunStatus, Store, display_url

if TYPE_CHECKING:
    import pandas as pd

ReportKind = Literal["table", "figure"]
"""What a report draws: ``trl report tables`` or ``trl report figures``."""


def report_data(store: Store, family: str, include_unfinished: bool = False,
                budgets: Sequence[str] = DEFAULT_BUDGETS,
                options: Mapping[str, str] | None = None) -> ReportData | None:
    """Every done run of ``family`` with the metrics its reports read; None if there are none.

    ``include_unfinished``: also runs not done yet (running, queued again after a lost or
    requeued attempt, interrupted, failed) that have logged metrics, read as they stand;
    their status stays in ``runs`` and :meth:`ReportData.provenance` names them.
    ``budgets``: the registry's budgets, in the order the reports list them. The store is
    named as it was opened (``store.url``, a relative SQLite path stays relative), its
    password masked. The metrics are the keys the family's reports and its analyses declare
    (:func:`read_keys`); ``runs`` also holds each run's ``package_version`` and
    ``git_revision`` (the code that queued it; ``report.provenance.code_versions``), and
    ``attempts`` every attempt of those runs (``Store.attempts_frame``)."""
    statuses = None if include_unfinished else [RunStatus.DONE]
    runs = store.runs_frame(family=family, statuses=statuses)
    if runs.empty:
        return None
    fam = get_family(family)
    metrics = store.metrics_frame(runs["run_id"].tolist(), keys=read_keys(fam))
    if include_unfinished:  # a run that has logged nothing yet draws nothing and sets no settings
        logged = set(metrics["run_id"])
        runs = runs[(runs["status"] == RunStatus.DONE) | runs["run_id"].isin(logged)].reset_index(drop=True)
    runs, superseded = newest_settings(runs)
    if runs.empty:
        return None
    ids = runs["run_id"].tolist()
    metrics = metrics[metrics["run_id"].isin(ids)].reset_index(drop=True)
    code = {r.id: (r.package_version, r.git_revision) for r in store.list_runs(ids)}
    runs = runs.assign(package_version=[code[i][0] for i in ids], git_revision=[code[i][1] for i in ids])
    artifacts = store.artifacts_frame(ids)
    declared = report_options_of(fam)
    chosen = {name: value for name, value in (options or {}).items() if name in declared}
    return ReportData(runs=runs, metrics=metrics, artifacts=artifacts, source=display_url(store.url),
                      budgets=tuple(budgets), superseded=superseded, options=chosen, attempts=store.attempts_frame(ids))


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


def read_keys(family: FamilyContract) -> tuple[str, ...] | None:
    """The metric keys a report of ``family`` reads: its ``report_keys`` and those of its
    analyses (:attr:`Analysis.report_keys`), in that order; None (every key) where the family
    declares None."""
    keys = report_keys_of(family)
    if keys is None:
        return None
    extra = [k for analysis in analyses_of(family).values() for k in analysis.report_keys]
    return tuple(dict.fromkeys([*keys, *extra]))


def families_with_reports(family: str | None) -> list[str]:
    names = [family] if family else list(known_families())
    return [n for n in names if get_family(n).tables is not None or get_family(n).figures is not None
            or getattr(get_family(n), "analyses", None) is not None]


def parse_report_options(pairs: Sequence[str], family: str | None = None) -> dict[str, str]:
    """``--option NAME=VALUE`` (repeatable) checked against the report options the families
    declare (``family``'s alone where given): name → value. A malformed pair, a name no family
    declares or a value the option does not take is a :class:`SpecError` in one line that
    names the options there are."""
    declared: dict[str, list[tuple[str, ReportOption]]] = {}
    for name in families_with_reports(family):
        for option, spec in report_options_of(get_family(name)).items():
            declared.setdefault(option, []).append((name, spec))
    where = f" of {family}" if family else ""
    there = "; ".join(f"{o} ({', '.join(f for f, _ in specs)}): {' | '.join(specs[0][1].choices)}"
                      for o, specs in declared.items()) or f"no family{where} declares any"
    chosen: dict[str, str] = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or not name or not value:
            raise SpecError(f"--option {pair!r}: expected NAME=VALUE, e.g. smoothing=trailing; report options: {there}")
        if name not in declared:
            raise SpecError(f"--option {name}: no report option of that name{where}; report options: {there}")
        for fam, spec in declared[name]:
            if value not in spec.choices:
                raise SpecError(f"--option {name}={value!r}: {fam}'s {name} is one of "
                                f"{', '.join(spec.choices)} ({spec.help})")
        chosen[name] = value
    return chosen


def find_analyses(kind: ReportKind, family: str | None = None) -> dict[str, list[tuple[str, Analysis]]]:
    """The named analyses that draw ``kind`` (``"table"`` or ``"figure"``) of ``family`` (every
    family where None): name → ``[(family, analysis)]`` (one name may serve several
    families), in the order families are found and their analyses declared. Imports the
    families' lazily named analyses; ``trl report … --only NAME`` checks NAME against it."""
    attr = {"table": "tables", "figure": "figures"}[kind]
    found: dict[str, list[tuple[str, Analysis]]] = {}
    for name in families_with_reports(family):
        for analysis_name, analysis in analyses_of(get_family(name)).items():
            if getattr(analysis, attr) is not None:
                found.setdefault(analysis_name, []).append((name, analysis))
    return found


def _families_data(store: Store, family: str | None, include_unfinished: bool,
                   budgets: Sequence[str], only: str | None = None, kind: ReportKind = "table",
                   options: Mapping[str, str] | None = None) -> Iterator[tuple[FamilyContract, ReportData]]:
    """Each family with a report (``family`` alone if given; with ``only``, the families that
    have that analysis of ``kind``) and the runs it has to report."""
    names = families_with_reports(family) if only is None else [
        name for name, _ in find_analyses(kind, family).get(only, [])]
    for name in names:
        data = report_data(store, name, include_unfinished, budgets, options)
        if data is not None:
            yield get_family(name), data


def _chosen(family: FamilyContract, only: str | None) -> list[Analysis]:
    """The family's analyses a report draws: all of them, or the one named ``only``."""
    return [a for name, a in analyses_of(family).items() if only is None or name == only]


def family_tables(family: FamilyContract, data: ReportData, only: str | None = None) -> list[ReportTable]:
    """The family's tables of ``data``, then its analyses' tables; ``only``: just the tables
    of the analysis of that name."""
    tables: list[ReportTable] = []
    if only is None and family.tables is not None:
        tables.extend(family.tables(data))
    for analysis in _chosen(family, only):
        if analysis.tables is not None:
            tables.extend(_saying_what_it_shows(t, analysis) for t in analysis.tables(data))
    return tables


def _saying_what_it_shows(table: ReportTable, analysis: Analysis) -> ReportTable:
    """An analysis's table with a "what this shows" line: its own, else the analysis's
    one-line description (what it shows and which runs it reads)."""
    from tactile_rl.report.compare import ComparedTable, shows_of

    if shows_of(table):
        return table
    return ComparedTable(table.title, table.frame, table.provenance, table.note, shows=analysis.description)


def family_figures(family: FamilyContract, data: ReportData, out_dir: Path, fmt: str,
                   only: str | None = None) -> list[Path]:
    """The family's figures of ``data``, then its analyses' figures, written to ``out_dir``
    in ``fmt``; ``only``: just the figures of the analysis of that name. Returns the paths."""
    paths: list[Path] = []
    if only is None and family.figures is not None:
        paths.extend(family.figures(data, out_dir, fmt))
    for analysis in _chosen(family, only):
        if analysis.figures is not None:
            paths.extend(analysis.figures(data, out_dir, fmt))
    return paths


def build_tables(store: Store, family: str | None = None, include_unfinished: bool = False,
                 budgets: Sequence[str] = DEFAULT_BUDGETS, only: str | None = None,
                 options: Mapping[str, str] | None = None) -> list[ReportTable]:
    """Every family's tables, then its analyses' tables; ``only``: just the tables of the
    analysis of that name (the caller has checked it against :func:`find_analyses`);
    ``options``: report options by name (:func:`parse_report_options`)."""
    tables: list[ReportTable] = []
    for fam, data in _families_data(store, family, include_unfinished, budgets, only, "table", options):
        tables.extend(family_tables(fam, data, only))
    return tables


def build_figures(store: Store, out_dir: Path, fmt: str, family: str | None = None,
                  include_unfinished: bool = False, budgets: Sequence[str] = DEFAULT_BUDGETS,
                  only: str | None = None, options: Mapping[str, str] | None = None) -> list[Path]:
    """Every family's figures, then its analyses' figures, written to ``out_dir`` in ``fmt``;
    ``only``: just the figures of the analysis of that name. Returns the paths written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for fam, data in _families_data(store, family, include_unfinished, budgets, only, "figure", options):
        paths.extend(family_figures(fam, data, out_dir, fmt, only))
    return paths
