"""Store benchmarks: batched metric writes (rows/s) and `trl report tables` over 1,000,000 rows.

    python benchmarks/store_metrics.py [--rows 1000000] [--repeats 3]

Writes go through the same path a run uses (StoreRecorder.log → batched
Store.write_metrics into SQLite in WAL mode). The report store is built from one real
contour seed (Q and CLUP) at the chosen budget (default paper), whose metric rows are
then replicated under further seeds (through the store's own API) until it holds the
requested number of rows; the timed command is the real CLI in a fresh process,
median of repeats.
"""

from __future__ import annotations

import argparse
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


def bench_writes(root: Path, rows: int) -> float:
    store = Store.open(f"sqlite:///{root / 'writes.db'}")
    key = load_registry(PACKAGED_REGISTRY).expand(["Q"], [0], "tiny")[0]
    store.enqueue([key])
    run = store.claim_next("bench")
    assert run is not None
    config = WorkerConfig(db_url=store.url, runs_root=str(root))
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
            store.write_metrics(run.id, list(template[["step", "key", "value", "wall_s"]].itertuples(index=False, name=None)))
            store.finish(run.id, "bench", RunStatus.DONE)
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
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        rates = []
        for i in range(args.repeats):
            (root / f"w{i}").mkdir()
            rates.append(bench_writes(root / f"w{i}", 200_000))
        print(f"batched metric writes: median {median(rates):,.0f} rows/s (200,000 rows, {args.repeats} repeats)")
        db = build_report_store(root, args.rows, args.budget)
        times = bench_report(root, db, args.repeats)
        print(f"trl report tables over the store: median {median(times):.2f} s (whole CLI process, {args.repeats} repeats {[round(t, 2) for t in times]})")


if __name__ == "__main__":
    main()
