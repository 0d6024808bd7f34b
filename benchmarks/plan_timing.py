"""How long ``trl plan`` takes on a fresh store and the second time, and how its tactile
epoch cost compares with measured epochs.

For each family, in a new temporary folder (a fresh SQLite store):
``trl plan <family> --seeds 5 --budget paper --json`` twice, as real processes, with the
wall-clock of each and the load average before it. Then, on the tactile store (its
cost measurements now cached), the plan's CPU-minutes per paper epoch of E1 and E2 on
BlockRotateXYZ against the epochs measured on the E1-curve / E2-curve runs (the median of
epochs 4–10, ``docs/results.md``: 9.5 and 10.2 CPU-minutes on one core).

    python benchmarks/plan_timing.py
    python benchmarks/plan_timing.py --families tactile
    python benchmarks/plan_timing.py --families --curricula-small   # only the curricula check below

``--curricula-small`` also sets the plan's training CPU per phase of the curricula ``small``
runs (the cost parts of ``families/curricula/costs.py``, measured here) beside the training
CPU seconds those runs logged (``train_cpu_s``, docs/results/curricula-training.md).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

MEASURED_EPOCH_CPU_MIN = {"E1": 9.5, "E2": 10.2}
"""CPU-minutes per paper epoch of E1-curve and E2-curve on BlockRotateXYZ (median of epochs
4–10, seed 0, docs/results.md)."""
TRL = [sys.executable, "-m", "tactile_rl.cli"]
MEASURED_SMALL_TRAIN_CPU_S = {
    ("all", "reach"): 1040, ("all", "reach_hold"): 256, ("developed", "reach"): 386,
    ("developed", "reach_hold"): 81, ("developed", "grasp"): 209, ("developed", "pick_place"): 1018,
}
"""Training CPU seconds per phase of the ``small`` runs, seed 0 (docs/results/curricula-training.md)."""


def curricula_small() -> None:
    from tactile_rl.families.curricula.costs import cost_parts
    from tactile_rl.specs import default_registry_path, load_registry, settings_from_json

    registry = load_registry(default_registry_path(None))
    rates: dict[tuple[str, str], float] = {}
    print("\n| curricula small, seed 0 | plan training CPU-s | measured train_cpu_s | plan / measured |")
    print("|---|---:|---:|---:|")
    for key in registry.expand(["all", "developed"], [0], "small", None):
        settings = settings_from_json("curricula", key.settings)
        parts = cost_parts(key.task, settings)
        for i, phase in enumerate(settings.phases):
            measured = MEASURED_SMALL_TRAIN_CPU_S.get((key.experiment, phase))
            if measured is None:
                continue
            train = [p for j, p in enumerate(parts[4 * i:4 * i + 4]) if j != 1]  # all but evaluation steps
            for p in train:
                if (p.name, p.class_json) not in rates:
                    rates[(p.name, p.class_json)] = p.measure().cpu_s_per_item
            planned = sum(p.items * rates[(p.name, p.class_json)] for p in train)
            print(f"| {key.experiment} {phase} | {planned:.0f} | {measured} | {planned / measured:.2f} |")


def plan(store: Path, *args: str) -> tuple[float, float, dict]:
    """(wall seconds, load average before, the JSON plan) of one ``trl plan`` process."""
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    out = subprocess.run([*TRL, "--db", f"sqlite:///{store}", "plan", *args, "--json"], capture_output=True,
                         text=True, check=True)
    return time.perf_counter() - t0, load, json.loads(out.stdout)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--families", nargs="*", default=["tactile", "curricula", "contour"])
    parser.add_argument("--curricula-small", action="store_true", help="also the curricula small-run check")
    args = parser.parse_args(argv)
    print(f"{os.cpu_count()} CPUs; registry {Path('experiments.toml').resolve()}\n")
    if args.families:
        print("| family | first call (fresh store) | second call | cost classes measured | plan CPU-days |")
        print("|---|---:|---:|---:|---:|")
    stores: dict[str, Path] = {}
    with tempfile.TemporaryDirectory(prefix="trl-plan-timing-") as tmp:
        for family in args.families:
            store = Path(tmp) / f"{family}.db"
            stores[family] = store
            first_s, first_load, first = plan(store, family, "--seeds", "5", "--budget", "paper")
            second_s, second_load, second = plan(store, family, "--seeds", "5", "--budget", "paper")
            measured = sum(c["source"] == "measured now" for c in first["measurements"])
            again = sum(c["source"] == "measured now" for c in second["measurements"])
            assert again == 0, f"the second plan of {family} measured {again} classes again"
            print(f"| {family} | {first_s:.1f} s (load {first_load:.1f}) | {second_s:.1f} s (load {second_load:.1f}) "
                  f"| {measured} | {first['cpu_days']:,.1f} |")
        if "tactile" in stores:
            print("\n| run | plan CPU-min per paper epoch | measured (E*-curve, epochs 4–10) | plan / measured |")
            print("|---|---:|---:|---:|")
            _, _, curve = plan(stores["tactile"], "E1", "E2", "--task", "BlockRotateXYZ", "--seeds", "1",
                               "--budget", "paper")
            for row in curve["rows"]:
                epochs = row["units_per_run"] / 50  # units are cycles, 50 per paper epoch
                per_epoch = row["cpu_hours_per_run"] * 60 / epochs
                measured_min = MEASURED_EPOCH_CPU_MIN[row["experiment"]]
                print(f"| {row['experiment']} BlockRotateXYZ | {per_epoch:.2f} | {measured_min} | "
                      f"{per_epoch / measured_min:.2f} |")
            for c in curve["measurements"]:
                print(f"  #{c['index']} {c['part']} {c['cost_class']}: {c['detail']} (load {c['load_average']:.1f})")
    if args.curricula_small:
        curricula_small()


if __name__ == "__main__":
    main()
