"""Runner benchmarks: pool overhead per run, and 8 independent runs on 2 workers vs 1.

    python benchmarks/runner_pool.py [--repeats 3]

Overhead per run (claim → done, excluding the family's work) is measured by difference:
(wall of N2 trivial runs − wall of N1 trivial runs) / (N2 − N1), so process start-up and
imports cancel out. The speed-up runs 8 CPU-bound synthetic runs with 1 and with 2 worker
processes, in alternation, and reports the median ratio.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from _common import median, timed, use_synthetic_family, write_registry  # noqa: E402

from tactile_rl.runner.executor import Executor, InlineExecutor, LocalPoolExecutor  # noqa: E402
from tactile_rl.runner.worker import WorkerConfig  # noqa: E402
from tactile_rl.specs import load_registry  # noqa: E402
from tactile_rl.store import Store  # noqa: E402


def prepare(root: Path, runs: int, steps: int, work: int) -> tuple[Store, list[int], WorkerConfig]:
    root.mkdir(parents=True, exist_ok=True)
    registry = load_registry(write_registry(root / "experiments.toml", steps, work))
    store = Store.open(f"sqlite:///{root / 'results.db'}")
    ids = store.enqueue(registry.expand(["B0"], list(range(runs)), "tiny")).queued
    config = WorkerConfig(db_url=store.url, runs_root=str(root / "runs"))
    return store, ids, config


def run_batch(root: Path, executor: Executor, runs: int, steps: int, work: int) -> float:
    store, ids, config = prepare(root, runs, steps, work)
    seconds = timed(lambda: executor.execute(config, ids, lambda e: None))
    assert all(r.status == "done" for r in store.list_runs(ids))
    store.close()
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--work", type=int, default=4000, help="matrix products per step of the CPU-bound runs")
    args = parser.parse_args()
    use_synthetic_family()
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        overheads = []
        for r in range(args.repeats):
            small = run_batch(base / f"o{r}a", InlineExecutor(), 10, 1, 0)
            large = run_batch(base / f"o{r}b", InlineExecutor(), 60, 1, 0)
            overheads.append((large - small) / 50)
        print(f"pool overhead per run (claim to done, trivial family work): median {median(overheads) * 1000:.1f} ms "
              f"over {args.repeats} repeats {[round(o * 1000, 1) for o in overheads]}")

        one, two = [], []
        load_before = os.getloadavg()
        for r in range(args.repeats):
            one.append(run_batch(base / f"s{r}a", LocalPoolExecutor(1), 8, 10, args.work))
            two.append(run_batch(base / f"s{r}b", LocalPoolExecutor(2), 8, 10, args.work))
        ratios = [a / b for a, b in zip(one, two, strict=True)]
        print(f"load average before/after: {load_before} / {os.getloadavg()}")
        print(f"8 runs: 1 worker median {median(one):.2f} s, 2 workers median {median(two):.2f} s, "
              f"speed-up median {median(ratios):.2f}x (per repeat {[round(x, 2) for x in ratios]})")


if __name__ == "__main__":
    main()
