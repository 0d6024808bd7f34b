"""Wall-clock of one contour seed at a budget on one core: classifier + Q + CLUP + trials.

Goal (issue #2, §6): at the ``paper`` budget one seed — training the classifier once,
the Q run and the CLUP run (each 758 actions continuing across trials, then the
evaluation trials) — takes ≤ 60 s on one core.

    python benchmarks/contour_seed.py                  # paper budget, seed 0, 1 repeat
    python benchmarks/contour_seed.py --repeats 3      # median of 3 fresh seeds-worth of work
    python benchmarks/contour_seed.py --budget tiny
    python benchmarks/contour_seed.py --repeats 5 --report out/   # + the study's tables
                                                                  # and figures over the 5 seeds

Each repeat trains the seed's classifier afresh (the ``classifier`` run) and hands it to
the Q and CLUP runs, as ``trl run`` does through their ``needs``. torch and numpy are held
to one thread. Prints per-run seconds and the
median total over repeats; exits non-zero if the median wall-clock exceeds ``--limit``.
The process CPU time is printed beside it: on a machine whose cores are shared it is the
fairer measure of "on one core" (torch is held to one thread).
"""

from __future__ import annotations

import argparse
import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import dataclasses  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402


def _last(frame, key: str) -> float:  # noqa: ANN001 — a metrics frame
    return float(frame[frame["key"] == key]["value"].iloc[-1])


def one_seed(budget: str, seed: int, runs: list[dict], frames: list) -> dict[str, float]:
    """Seconds of each run of one seed (the classifier, then Q and CLUP with it); appends
    the runs and their metric frames (store layout) to ``runs`` and ``frames``."""
    import torch

    from tactile_rl.families.base import Job, MemoryRecorder
    from tactile_rl.families.contour import experiment
    from tactile_rl.specs import load_registry

    torch.set_num_threads(1)
    registry = load_registry(Path(__file__).resolve().parents[1] / "experiments.toml")
    times: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        needs: dict[str, Path | None] = {}
        for exp_id in ("classifier", "Q", "CLUP"):
            settings = registry.resolve_settings(registry.experiments[exp_id], "bag", budget)
            job = Job(
                experiment=exp_id, family="contour", task="bag", seed=seed, budget=budget,
                settings=settings, run_dir=Path(tmp) / exp_id, cache_dir=Path(tmp) / "cache",
                needs=needs,
            )
            job.run_dir.mkdir(parents=True)
            recorder = MemoryRecorder()
            t0, c0 = time.perf_counter(), time.process_time()
            experiment.run(job, recorder)
            times[exp_id] = time.perf_counter() - t0
            times[f"{exp_id}_cpu"] = time.process_time() - c0
            frame = recorder.frame()
            run_id = len(runs) + 1
            runs.append({
                "run_id": run_id, "experiment": exp_id, "task": "bag", "seed": seed,
                "budget": budget, "status": "done", "settings": dataclasses.asdict(settings),
            })
            frames.append(frame.assign(run_id=run_id))
            if exp_id == "classifier":  # what the learning runs are handed (Job.needs)
                needs = {"classifier": dict(recorder.artifacts)["checkpoint"]}
                shown = f"validation accuracy {_last(frame, 'classifier/val_accuracy'):.3f}"
            else:
                shown = f"cumulative reward {_last(frame, 'learning/cumulative_reward'):.0f}"
            print(f"  {exp_id:10s} wall {times[exp_id]:6.1f} s  cpu {times[f'{exp_id}_cpu']:6.1f} s  {shown}")
    times["total"] = times["classifier"] + times["Q"] + times["CLUP"]
    times["total_cpu"] = times["classifier_cpu"] + times["Q_cpu"] + times["CLUP_cpu"]
    return times


def report(runs: list[dict], frames: list, out_dir: Path) -> None:
    """Print every contour table and write the figures, from the runs just made."""
    import pandas as pd

    from tactile_rl.families.base import ReportData
    from tactile_rl.families.contour import figures as contour_figures
    from tactile_rl.families.contour import report as contour_report

    data = ReportData(
        runs=pd.DataFrame(runs),
        metrics=pd.concat(frames, ignore_index=True),
        artifacts=pd.DataFrame(columns=["run_id", "kind", "path"]),
        source="memory (benchmarks/contour_seed.py)",
    )
    pd.set_option("display.width", 200)
    pd.set_option("display.max_columns", 20)
    for table in contour_report.tables(data):
        print(f"\n## {table.title}\n{table.provenance}\n")
        print(table.frame.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
        if table.note:
            print(f"\n{table.note}")
    for path in contour_figures.figures(data, out_dir, "png"):
        print(f"wrote {path}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", default="paper")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--limit", type=float, default=60.0, help="seconds allowed per seed")
    parser.add_argument("--report", type=Path, default=None,
                        help="also print the study's tables over the seeds and write its figures here")
    args = parser.parse_args()
    totals: list[float] = []
    cpus: list[float] = []
    runs: list[dict] = []
    frames: list = []
    for r in range(args.repeats):
        print(f"repeat {r + 1}/{args.repeats} (budget {args.budget}, seed {args.seed + r}):")
        t = one_seed(args.budget, args.seed + r, runs, frames)
        print(
            f"  total wall {t['total']:6.1f} s  cpu {t['total_cpu']:6.1f} s"
            "  (classifier, Q and CLUP)"
        )
        totals.append(t["total"])
        cpus.append(t["total_cpu"])
    if args.report is not None:
        report(runs, frames, args.report)
    med, med_cpu = statistics.median(totals), statistics.median(cpus)
    verdict = "within" if med <= args.limit else "OVER"
    print(
        f"median seed wall-clock {med:.1f} s (process CPU {med_cpu:.1f} s) over {len(totals)}"
        f" repeat(s): {verdict} the {args.limit:.0f} s goal"
    )
    if med > args.limit >= med_cpu:
        print("  (CPU time is within the goal: the wall-clock was lost waiting for a shared core)")
    return 0 if med <= args.limit else 1


if __name__ == "__main__":
    sys.exit(main())
