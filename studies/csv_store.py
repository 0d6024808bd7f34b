"""Rebuild a metrics-only store from committed CSVs of per-epoch (or per-evaluation) rows, so
that ``trl report`` draws the docs' figures from it as it draws any store. Two kinds:
``fetchpush`` (the tactile agent check) and ``trust`` (the curricula trust check).

**fetchpush.**
The docs' FetchPush figure (``docs/img/tactile_fetchpush.png``) was drawn from runs whose store
is not committed; what is committed is their epochs, ``docs/results/tactile-fetchpush.csv``
(one row per run and epoch: ``run_id, seed, budget, status, epoch, test_success_rate,
epoch_cpu_s, epoch_wall_s, cpu_s, wall_s``). This writes those epochs into a new store, through
the store's own API, as runs of the registry experiment ``fetchpush`` with the registry's
settings at each row's budget (the CSV holds no settings), and the report's ``fetchpush``
analysis draws them::

    python studies/csv_store.py fetchpush docs/results/tactile-fetchpush.csv --db sqlite:///fetchpush-csv.db
    trl --db sqlite:///fetchpush-csv.db report figures --only fetchpush --include-unfinished \\
        --out docs/img --format png      # docs/img/tactile_fetchpush_paper.png
    trl --db sqlite:///fetchpush-csv.db report tables --only fetchpush --include-unfinished --format markdown

Each run keeps its seed, budget and status (a run the CSV calls ``running`` or ``queued`` is
stored ``interrupted``: a rebuilt run has no worker) and gets a warning (``trl show RUN``) that
names the CSV; the code version the store records for it is this checkout's, the CSV holding
none of the code that trained it. The store is for reports only: it has no checkpoints, so
``trl run`` on it would start its runs again. The store must not hold runs of the experiment
yet (it refuses, naming them), so a CSV is never merged into a store of real runs.

**trust.** The curricula trust check's CSVs, one row per evaluation of Phase 1A (Reach) as the
retired ``scripts/curricula_trust_check.py --out`` wrote them (``curriculum, n_envs, seed,
timesteps, success_rate, mean_reward, train_s, …``; the first CSVs lack ``curriculum`` and
``n_envs``: developed, 8 envs), become runs of the registry experiments ``trust-<curriculum>``
at the budget whose ``n_envs`` is the row's (8: ``small``, 96: ``paper``), with the
evaluation layout the script used (10 evaluation envs, 20 episodes, 10 evaluations: the
``small`` budget's, so there the settings are the registry's)::

    python studies/csv_store.py trust docs/results/curricula-trust.csv docs/results/curricula-trust-96envs.csv \
        --db sqlite:///trust-csv.db
    trl --db sqlite:///trust-csv.db report tables --only trust --format markdown
    python studies/csv_store.py trust docs/results/curricula-1a-developed.csv docs/results/curricula-1a-all.csv \
        --db sqlite:///1a-csv.db      # developed beside all, seed 0
    trl --db sqlite:///1a-csv.db report tables --only trust --format markdown

A run is ``done``, with a warning naming its CSV; one experiment, seed and budget twice
(in two CSVs) is refused, as is a store that already holds trust runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from tactile_rl.families.tactile.analyses import (
    EPOCH_COLUMNS,
    EPOCH_CPU,
    EPOCH_WALL,
    FETCHPUSH,
    FETCHPUSH_TASK,
)
from tactile_rl.specs import RunKey, default_registry_path, load_registry, settings_to_json
from tactile_rl.store import RunStatus, Store, display_url

FETCHPUSH_METRICS = {"test_success_rate": "test/success_rate", "epoch_cpu_s": EPOCH_CPU,
                     "epoch_wall_s": EPOCH_WALL}
"""The CSV's columns → the metric keys ``agent.train`` logs (step = epoch − 1)."""
WORKER = "studies/csv_store.py"
KEPT_STATUSES = {RunStatus.DONE, RunStatus.FAILED, RunStatus.INTERRUPTED, RunStatus.STOPPED}


def read_epochs(path: Path) -> pd.DataFrame:
    """The epochs of a CSV of :data:`~tactile_rl.families.tactile.analyses.EPOCH_COLUMNS`,
    sorted by seed, run and epoch; ``ValueError`` naming the missing columns if it is not one."""
    frame = pd.read_csv(path)
    missing = [c for c in EPOCH_COLUMNS if c not in frame]
    if missing:
        raise ValueError(f"{path} is not a CSV of FetchPush epochs (no {', '.join(missing)})")
    frame = frame[EPOCH_COLUMNS].sort_values(["seed", "run_id", "epoch"]).reset_index(drop=True)
    frame["status"] = frame["status"].astype(str)
    frame["budget"] = frame["budget"].astype(str)
    return frame


def metric_rows(epochs: pd.DataFrame) -> list[tuple[int, str, float, float]]:
    """One run's epochs as the store's metric rows ``(step, key, value, wall_s)``: step =
    epoch − 1, a row per column of :data:`FETCHPUSH_METRICS` that is not empty, ``wall_s`` the
    run's cumulative wall seconds at that epoch (0 where unknown)."""
    rows: list[tuple[int, str, float, float]] = []
    for r in epochs.itertuples(index=False):
        wall = float(r.wall_s) if pd.notna(r.wall_s) else 0.0
        for column, key in FETCHPUSH_METRICS.items():
            value = getattr(r, column)
            if pd.notna(value):
                rows.append((int(r.epoch) - 1, key, float(value), wall))
    return rows


def stored_status(status: str) -> RunStatus:
    """The status a rebuilt run ends with: the CSV's where a run can end so, else ``interrupted``."""
    try:
        kept = RunStatus(status)
    except ValueError:
        return RunStatus.INTERRUPTED
    return kept if kept in KEPT_STATUSES else RunStatus.INTERRUPTED


def fetchpush_store(csv: Path, db: str, registry: str | Path | None = None) -> list[int]:
    """Write the epochs of ``csv`` into the store at ``db`` as ``fetchpush`` runs (see the
    module's text); returns the new run ids, in the CSV's run order. ``ValueError`` where the
    CSV is not one, holds no epochs, or the store already holds ``fetchpush`` runs."""
    epochs = read_epochs(csv)
    if epochs.empty:
        raise ValueError(f"{csv} holds no epochs")
    reg = load_registry(default_registry_path(registry))
    if FETCHPUSH not in reg.experiments:
        raise ValueError(f"the registry {reg.path} has no experiment {FETCHPUSH!r}")
    spec = reg.experiments[FETCHPUSH]
    store = Store.open(db)
    try:
        held = store.runs_frame(family="tactile")
        held = held[held["experiment"] == FETCHPUSH]
        if len(held):
            raise ValueError(f"{display_url(db)} already holds {FETCHPUSH} runs ({', '.join(map(str, held['run_id']))}); "
                             "rebuild into a new store")
        ids: list[int] = []
        for (csv_run, seed, budget), rows in epochs.groupby(["run_id", "seed", "budget"], sort=False):
            settings = settings_to_json(reg.resolve_settings(spec, FETCHPUSH_TASK, str(budget)))
            key = RunKey(FETCHPUSH, "tactile", FETCHPUSH_TASK, int(seed), str(budget), settings)
            [run_id] = store.enqueue([key]).queued
            run = store.claim_next(WORKER, run_ids=[run_id])
            assert run is not None and run.lease is not None
            store.write_metrics(run.lease, metric_rows(rows))
            status = str(rows["status"].iloc[-1])
            store.add_warning(run.lease, f"rebuilt by {WORKER} from {csv} (its run {csv_run}, status {status}): "
                                         "metrics only, the CSV's epochs; no checkpoint; the code version is the "
                                         "rebuilding checkout's")
            store.finish(run.lease, stored_status(status))
            ids.append(run_id)
        return ids
    finally:
        store.close()


# ------------------------------------------------------------------ the curricula trust check
TRUST_COLUMNS = ("seed", "timesteps", "success_rate", "train_s")
"""The columns every trust CSV has; ``success_final_step``, ``mean_reward`` and
``train_cpu_s`` are stored where a CSV has them."""
TRUST_METRICS = ("success_rate", "success_final_step", "mean_reward", "timesteps", "train_s", "train_cpu_s")
"""The CSV's columns stored as ``reach/<column>`` (what an evaluation logs)."""
TRUST_EVALS = {"n_eval_envs": 10, "eval_episodes": 20, "evals_per_phase": 10}
"""The evaluation layout ``scripts/curricula_trust_check.py`` used at every env count."""


def read_trust(path: Path) -> pd.DataFrame:
    """The evaluations of a trust CSV, with ``curriculum`` and ``n_envs`` filled in where the
    CSV predates them (developed, 8 envs); ``ValueError`` naming missing columns."""
    frame = pd.read_csv(path)
    missing = [c for c in TRUST_COLUMNS if c not in frame]
    if missing:
        raise ValueError(f"{path} is not a CSV of the trust check (no {', '.join(missing)})")
    if "curriculum" not in frame:
        frame["curriculum"] = "developed"
    if "n_envs" not in frame:
        frame["n_envs"] = 8
    return frame.sort_values(["curriculum", "n_envs", "seed", "timesteps"]).reset_index(drop=True)


def trust_store(csvs: Sequence[Path], db: str, registry: str | Path | None = None) -> list[int]:
    """Write the evaluations of ``csvs`` into the store at ``db`` as ``trust-<curriculum>``
    runs (see the module's text); returns the new run ids."""
    from tactile_rl.families.curricula.analyses import TRUST

    reg = load_registry(default_registry_path(registry))
    plans: list[tuple[Path, RunKey, pd.DataFrame]] = []
    for csv in csvs:
        frame = read_trust(csv)
        if frame.empty:
            raise ValueError(f"{csv} holds no evaluations")
        for (curriculum, n_envs, seed), rows in frame.groupby(["curriculum", "n_envs", "seed"], sort=True):
            experiment = f"trust-{curriculum}"
            if experiment not in reg.experiments or experiment not in TRUST:
                raise ValueError(f"{csv}: no trust experiment for curriculum {curriculum!r} (the registry has "
                                 f"{', '.join(e for e in TRUST if e in reg.experiments)})")
            spec = reg.experiments[experiment]
            budgets = [b for b in reg.budgets
                       if reg.resolve_settings(spec, "chain", b).n_envs == int(n_envs)]
            if not budgets:
                raise ValueError(f"{csv}: no budget of {experiment} trains on {n_envs} envs")
            settings = dataclasses.replace(reg.resolve_settings(spec, "chain", budgets[0]), **TRUST_EVALS)
            key = RunKey(experiment, "curricula", "chain", int(seed), budgets[0], settings_to_json(settings))
            if any((k.experiment, k.seed, k.budget) == (key.experiment, key.seed, key.budget) for _, k, _ in plans):
                raise ValueError(f"{experiment} seed {seed} at {budgets[0]} is in two of the CSVs; rebuild them "
                                 "into separate stores")
            plans.append((csv, key, rows))
    store = Store.open(db)
    try:
        held = store.runs_frame(family="curricula")
        held = held[held["experiment"].isin(list(TRUST))]
        if len(held):
            raise ValueError(f"{display_url(db)} already holds trust runs ({', '.join(map(str, held['run_id']))}); "
                             "rebuild into a new store")
        ids: list[int] = []
        for csv, key, rows in plans:
            [run_id] = store.enqueue([key]).queued
            run = store.claim_next(WORKER, run_ids=[run_id])
            assert run is not None and run.lease is not None
            metrics = [(int(r["timesteps"]), f"reach/{column}", float(r[column]), float(r["train_s"]))
                       for _, r in rows.iterrows() for column in TRUST_METRICS
                       if column in r and pd.notna(r[column])]
            store.write_metrics(run.lease, metrics)
            store.add_warning(run.lease, f"rebuilt by {WORKER} from {csv}: metrics only, the CSV's evaluations of "
                                         "scripts/curricula_trust_check.py; no checkpoint; the code version is the "
                                         "rebuilding checkout's")
            store.finish(run.lease, RunStatus.DONE)
            ids.append(run_id)
        return ids
    finally:
        store.close()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    sub = parser.add_subparsers(dest="kind", required=True)
    fetchpush = sub.add_parser("fetchpush", help="docs/results/tactile-fetchpush.csv → fetchpush runs")
    fetchpush.add_argument("csv", type=Path)
    trust = sub.add_parser("trust", help="docs/results/curricula-trust*.csv, curricula-1a-*.csv → trust-* runs")
    trust.add_argument("csvs", type=Path, nargs="+")
    for command in (fetchpush, trust):
        command.add_argument("--db", required=True, help="the new store (a SQLAlchemy URL)")
        command.add_argument("--experiments", default=None, help="the registry (default: trl's)")
    args = parser.parse_args(argv)
    try:
        if args.kind == "fetchpush":
            ids, what = fetchpush_store(args.csv, args.db, args.experiments), FETCHPUSH
        else:
            ids, what = trust_store(args.csvs, args.db, args.experiments), "trust"
    except (OSError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {len(ids)} {what} runs ({', '.join(map(str, ids))}) into {display_url(args.db)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
