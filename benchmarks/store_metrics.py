"""Store benchmarks: batched metric writes (rows/s) and `trl report tables` over 1,000,000 rows.

    python benchmarks/store_metrics.py [--rows 1000000] [--repeats 3]
    python benchmarks/store_metrics.py --postgres [--writes-only]   # a throwaway PostgreSQL 15
    python benchmarks/store_metrics.py --db postgresql+psycopg://USER@HOST/DB --writes-only

Writes go through the same path a run uses (StoreRecorder.log → batched, fenced
Store.write_metrics; SQLite in WAL mode by default). ``--db`` points them at another
store: a scratch database, since each repeat adds a run (contour Q, task default, seed
900000 + repeat, tiny budget; repeats of the script redo those runs). ``--postgres`` starts a
throwaway PostgreSQL server for the benchmark (tests/pg.py; fsync on, as a real server),
removed afterwards. The report store is built from one real
contour seed (Q and CLUP) at the chosen budget (default paper), whose metric rows are
then replicated under further seeds (through the store's own API) until it holds the
requested number of rows; the timed command is the real CLI in a fresh process,
median of repeats.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from _common import median  # noqa: E402

from tactile_rl.runner.worker import StoreRecorder, WorkerConfig  # noqa: E402
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry  # noqa: E402
from tactile_rl.store import RunStatus, Store  # noqa: E402

BENCH_SEED = 900_000
"""Seeds of the runs the write benchmark adds to a given ``--db`` (far from any study's)."""


def bench_writes(url: str, rows: int, repeat: int) -> float:
    store = Store.open(url)
    key = load_registry(PACKAGED_REGISTRY).expand(["Q"], [BENCH_SEED + repeat], "tiny")[0]
    (run_id,) = store.enqueue([key], force=True).all_ids
    run = store.claim_next("bench", [run_id])
    assert run is not None, f"run {run_id} is held by another worker"
    config = WorkerConfig(db_url=store.url, runs_root=tempfile.gettempdir())  # the recorder writes no files
    recorder = StoreRecorder(store, run, config, lambda e: None)
    keys_per_step = 5
    t0 = time.perf_counter()
    for step in range(rows // keys_per_step):
        recorder.log(step, {"reward": 1.0, "cumulative_reward": float(step), "state": 1.0, "action": 2.0, "label": 0.0})
    recorder.flush()
    seconds = time.perf_counter() - t0
    assert store.metric_count(run.id) == rows // keys_per_step * keys_per_step
    store.close()
    return rows / seconds


def build_report_store(root: Path, rows: int, budget: str) -> str:
    db = f"sqlite:///{root / 'report.db'}"
    env = {**os.environ, "TRL_DB": db}
    subprocess.run([sys.executable, "-m", "tactile_rl.cli", "run", "contour", "--budget", budget, "--seeds", "1"],
                   check=True, env=env, cwd=root, capture_output=True)
    store = Store.open(db)
    registry = load_registry(PACKAGED_REGISTRY)
    base = store.metrics_frame()
    runs = store.runs_frame()
    per_seed = {(r.experiment, r.seed): r.run_id for r in runs.itertuples()}
    total = len(base)
    seed = 1
    while total < rows:
        for exp in ("Q", "CLUP"):
            template = base[base["run_id"] == per_seed[(exp, 0)]]
            key = registry.expand([exp], [seed], budget)[0]
            (run_id,) = store.enqueue([key]).queued
            run = store.claim_next("bench", [run_id])
            assert run is not None
            store.write_metrics(run.lease, list(template[["step", "key", "value", "wall_s"]].itertuples(index=False, name=None)))
            store.finish(run.lease, RunStatus.DONE)
            total += len(template)
        seed += 1
    store.close()
    print(f"report store: {total:,} metric rows in {2 * seed} {budget}-budget runs ({seed} seeds × Q, CLUP)")
    return db


def bench_report(root: Path, db: str, repeats: int) -> list[float]:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "tactile_rl.cli", "--db", db, "report", "tables"],
                       check=True, cwd=root, capture_output=True)
        times.append(time.perf_counter() - t0)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rows", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--budget", default="paper", help="budget of the template contour runs")
    parser.add_argument("--db", help="store URL for the write benchmark (a scratch database); default a new SQLite file")
    parser.add_argument("--postgres", action="store_true", help="run the write benchmark on a throwaway PostgreSQL server")
    parser.add_argument("--writes-only", action="store_true", help="skip the report benchmark")
    args = parser.parse_args()
    if args.db and args.postgres:
        parser.error("give --db or --postgres, not both")
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
        root = Path(tmp)
        url = args.db or f"sqlite:///{root / 'writes.db'}"
        if args.postgres:
            sys.path.insert(0, str(Path(__file__).parents[1]))
            from tests.pg import PostgresServer

            server = stack.enter_context(PostgresServer(durable=True))
            url = server.create_database()
        rates = [bench_writes(url, 200_000, i) for i in range(args.repeats)]
        backend = url.split(":", 1)[0]
        print(f"batched metric writes ({backend}): median {median(rates):,.0f} rows/s "
              f"(200,000 rows, {args.repeats} repeats {[round(r) for r in rates]})")
        if args.writes_only:
            return
        db = build_report_store(root, args.rows, args.budget)
        times = bench_report(root, db, args.repeats)
        print(f"trl report tables over the store: median {median(times):.2f} s (whole CLI process, {args.repeats} repeats {[round(t, 2) for t in times]})")


if __name__ == "__main__":
    main()
