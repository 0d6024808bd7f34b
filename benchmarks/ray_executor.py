"""Ray executor benchmarks: overhead per run against the local pool, and 8 runs on a
2-node local Ray cluster against 1 node.

    python benchmarks/ray_executor.py overhead [--repeats 3]
    python benchmarks/ray_executor.py nodes [--repeats 3] [--work 1500] [--step-s 1.0] [--only cpu|sleep]

overhead: trivial runs (1 step, no work) through the local pool (2 workers) and through a
  warm local Ray instance (2 CPUs), SQLite store. Per-run cost is measured by difference,
  (wall of 120 runs − wall of 20 runs) / 100, so start-up cancels out; the figure is Ray's
  per-run cost minus the pool's, median of the repeats.
nodes: 8 runs on a ``ray.cluster_utils.Cluster`` (a head with 0 CPUs for the driver's
  actor, and worker nodes of 1 CPU each), PostgreSQL store (tests/pg.py's throwaway
  server: SQLite is refused on more than one node), with 1 and with 2 worker nodes, in
  alternation. Two workloads: CPU-bound runs (``--work`` matrix products per step) and
  sleeping runs (``--step-s`` seconds per step, no CPU). On a 2-core machine the CPU-bound
  ratio is capped by the cores (and by whatever else runs); the sleeping one shows what
  the executor itself spreads over nodes.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parents[1]))

from _common import median, timed, use_synthetic_family  # noqa: E402

from tactile_rl.runner.executor import Executor, LocalPoolExecutor  # noqa: E402
from tactile_rl.runner.ray_executor import RayExecutor  # noqa: E402
from tactile_rl.runner.worker import WorkerConfig  # noqa: E402
from tactile_rl.specs import load_registry  # noqa: E402
from tactile_rl.store import Store  # noqa: E402


def write_registry(path: Path, steps: int, work: int, step_s: float) -> Path:
    lines = ["schema = 1", "[families.synthetic]"]
    for budget in ("tiny", "small", "paper"):
        lines += [f"[families.synthetic.budgets.{budget}]", f"steps = {steps}", f"work = {work}",
                  f"step_s = {step_s}", "checkpoint_every = 0"]
    lines += ["[[experiments]]", 'id = "B0"', 'family = "synthetic"', 'tasks = ["work"]']
    path.write_text("\n".join(lines) + "\n")
    return path


def run_batch(root: Path, url: str, executor: Executor, runs: int, steps: int, work: int, step_s: float) -> float:
    root.mkdir(parents=True, exist_ok=True)
    registry = load_registry(write_registry(root / "experiments.toml", steps, work, step_s))
    store = Store.open(url)
    ids = store.enqueue(registry.expand(["B0"], list(range(runs)), "tiny")).queued
    config = WorkerConfig(db_url=url, runs_root=str(root / "runs"))
    with executor:
        seconds = timed(lambda: executor.execute(config, ids, lambda e: None))
    assert all(r.status == "done" for r in store.list_runs(ids)), [r.status for r in store.list_runs(ids)]
    store.close()
    return seconds


def overhead(repeats: int, small: int = 20, large: int = 120) -> None:
    import ray

    ray.init(num_cpus=2, include_dashboard=False, configure_logging=False)  # warm, as on a cluster
    try:
        with tempfile.TemporaryDirectory() as tmp:
            base = Path(tmp)
            per_run: dict[str, list[float]] = {"pool": [], "ray": []}
            for r in range(repeats):
                for name, make in (("pool", lambda: LocalPoolExecutor(2)), ("ray", lambda: RayExecutor())):
                    walls = [run_batch(base / f"{name}{r}-{n}", f"sqlite:///{base / f'{name}{r}-{n}.db'}", make(), n, 1, 0, 0.0)
                             for n in (small, large)]
                    per_run[name].append((walls[1] - walls[0]) / (large - small))
            extra = [(a - b) * 1000 for a, b in zip(per_run["ray"], per_run["pool"], strict=True)]
            print(f"load average after: {os.getloadavg()} (2 cores on this machine)")
            print(f"per run: pool median {median(per_run['pool']) * 1000:.1f} ms, Ray median {median(per_run['ray']) * 1000:.1f} ms "
                  f"(2 workers / 2 CPUs, trivial runs, SQLite, {repeats} repeats)")
            print(f"Ray executor overhead over the local pool: median {median(extra):.1f} ms per run "
                  f"(per repeat {[round(x, 1) for x in extra]})")
    finally:
        ray.shutdown()


def nodes(repeats: int, work: int, step_s: float, kinds: tuple[str, ...] = ("cpu", "sleep")) -> None:
    import ray
    from ray.cluster_utils import Cluster

    from tests.pg import PostgresServer

    with PostgresServer() as pg, tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        load_before = os.getloadavg()
        results: dict[str, dict[int, list[float]]] = {"cpu": {1: [], 2: []}, "sleep": {1: [], 2: []}}
        for r in range(repeats):
            for n_nodes in (1, 2):
                cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0, "include_dashboard": False})
                for _ in range(n_nodes):
                    cluster.add_node(num_cpus=1)
                cluster.wait_for_nodes()
                try:
                    for kind, (steps, w, s) in (("cpu", (10, work, 0.0)), ("sleep", (8, 0, step_s))):
                        if kind not in kinds:
                            continue
                        url = pg.create_database()
                        executor = RayExecutor(cluster.address)
                        results[kind][n_nodes].append(run_batch(base / f"{kind}{r}-{n_nodes}", url, executor, 8, steps, w, s))
                finally:
                    if ray.is_initialized():
                        ray.shutdown()
                    cluster.shutdown()
        print(f"load average before/after: {load_before} / {os.getloadavg()} (2 cores on this machine)")
        for kind, label in (("cpu", f"CPU-bound ({work} products per step)"), ("sleep", f"sleeping ({step_s} s per step)")):
            if kind not in kinds:
                continue
            one, two = results[kind][1], results[kind][2]
            ratios = [a / b for a, b in zip(one, two, strict=True)]
            print(f"8 {label} runs: 1 node median {median(one):.2f} s, 2 nodes median {median(two):.2f} s, "
                  f"speed-up median {median(ratios):.2f}x (per repeat {[round(x, 2) for x in ratios]})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=("overhead", "nodes"))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--work", type=int, default=1500, help="matrix products per step of the CPU-bound runs")
    parser.add_argument("--step-s", type=float, default=1.0, help="seconds per step of the sleeping runs")
    parser.add_argument("--only", choices=("cpu", "sleep"), help="measure one workload only")
    args = parser.parse_args()
    use_synthetic_family()
    if args.what == "overhead":
        overhead(args.repeats)
    else:
        nodes(args.repeats, args.work, args.step_s, (args.only,) if args.only else ("cpu", "sleep"))


if __name__ == "__main__":
    main()
