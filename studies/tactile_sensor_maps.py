"""Regenerate the tactile study's stored sensor data from the compiled upstream model.

Writes ``tactile_rl/families/tactile/data/sensor_map.json`` (sensors, sites, bodies, the
16 groups of Table 2, the E3 neighbour graph, the paper's names), ``paper_names.csv`` and
``dense_map.json`` (E6's cells, ``dense.py``'s rule). The four task models share the hand;
the script checks they give the same map. ``--check`` runs the 92-sensor and the dense
hand side by side (:func:`compare_with_92`), the measurements in ``docs/tactile.md``.

    python studies/tactile_sensor_maps.py            # regenerate the data
    python studies/tactile_sensor_maps.py --check    # E6 vs the 92-sensor hand, per task
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import mujoco
import numpy as np

from tactile_rl.families.tactile import dense, sensors
from tactile_rl.families.tactile.envs import TASKS, make_upstream


def write_sensor_map(smap: sensors.SensorMap, directory: Path = sensors.DATA_DIR) -> None:
    """Store ``smap`` as ``sensor_map.json`` and the name table as ``paper_names.csv``."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / sensors.MAP_PATH.name).write_text(json.dumps(smap.to_json(), indent=1) + "\n")
    with (directory / sensors.NAMES_PATH.name).open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["index", "paper_name", "sensor", "site", "group"])
        for i, name in enumerate(smap.paper_names):
            writer.writerow([i, name, smap.sensors[i], smap.sites[i],
                             smap.groups[smap.group_of[i]]])


def compare_with_92(task: str, steps: int = 300, seed: int = 0) -> dict[str, float]:
    """Run the 92-sensor and the dense env of ``task`` in lockstep on uniform random
    actions from ``seed`` and measure how the dense hand relates to the 92-sensor one.

    Returns: ``max_qpos_gap`` (largest |Δqpos| over the run; 0 = identical physics),
    ``active`` (parent-sensor steps with a reading > 0), ``box_activity_agreement`` /
    ``sphere_activity_agreement`` (share of parent-steps where "some cell > 0" equals
    "parent > 0"), ``box_cell_above_parent`` (cell readings above their box parent's; 0
    expected), ``box_sum_ratio`` / ``sphere_sum_ratio`` (mean over active parent-steps of
    Σ cells ÷ parent) and ``total_ratio`` (Σ of all dense readings ÷ Σ of all 92).
    """
    base, hand = make_upstream(task), make_upstream(task, dense=True)
    model = base.unwrapped.model  # type: ignore[attr-defined]
    box = np.array([
        int(model.site_type[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s)]) == int(mujoco.mjtGeom.mjGEOM_BOX)
        for s in sensors.sensor_map().sites
    ])
    parents = dense.parent_index()
    a, _ = base.reset(seed=seed)
    b, _ = hand.reset(seed=seed)
    rng = np.random.default_rng(seed)
    gap, above = 0.0, 0
    touch, pooled = [], []
    for _ in range(steps):
        action = rng.uniform(-1.0, 1.0, size=20)
        a, _, _, truncated, _ = base.step(action)
        b, *_ = hand.step(action)
        gap = max(gap, float(np.abs(base.unwrapped.data.qpos  # type: ignore[attr-defined]
                                    - hand.unwrapped.data.qpos).max()))  # type: ignore[attr-defined]
        parent_values, cell_values = a["observation"][-92:], b["observation"][-len(parents):]
        above += int(np.sum((cell_values > parent_values[parents] + 1e-12) & box[parents]))
        touch.append(parent_values)
        pooled.append(dense.pool_to_parents(cell_values))
        if truncated:
            base.reset()
            hand.reset()
    base.close()
    hand.close()
    t, p = np.array(touch), np.array(pooled)
    active = t > 0
    return {
        "max_qpos_gap": gap,
        "active": float(active.sum()),
        "box_activity_agreement": float(((p > 0) == active)[:, box].mean()),
        "sphere_activity_agreement": float(((p > 0) == active)[:, ~box].mean()),
        "box_cell_above_parent": float(above),
        "box_sum_ratio": float((p[active & box] / t[active & box]).mean()),
        "sphere_sum_ratio": float((p[active & ~box] / t[active & ~box]).mean()),
        "total_ratio": float(p.sum() / t.sum()),
    }


def derive_for(task: str) -> sensors.SensorMap:
    env = make_upstream(task)
    model = env.unwrapped.model  # type: ignore[attr-defined]
    data = mujoco.MjData(model)  # default pose qpos0: the palm and metacarpal as modelled
    mujoco.mj_forward(model, data)
    smap = sensors.derive_sensor_map(model, data)
    env.close()
    return smap


def check(steps: int, seed: int) -> None:
    """Print how the dense hand relates to the 92-sensor one (:func:`compare_with_92`)."""
    print(f"E6 vs 92 sensors, {steps} random-action steps per task, seed {seed}\n")
    print("| task | max abs(qpos gap) | active parent-steps | box activity agreement "
          "| sphere activity agreement | box cells above parent | box sum/parent "
          "| sphere sum/parent | total dense/92 |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for task in TASKS:
        r = compare_with_92(task, steps, seed)
        print(f"| {task} | {r['max_qpos_gap']:g} | {r['active']:.0f} "
              f"| {r['box_activity_agreement']:.4f} | {r['sphere_activity_agreement']:.4f} "
              f"| {r['box_cell_above_parent']:.0f} | {r['box_sum_ratio']:.3f} "
              f"| {r['sphere_sum_ratio']:.3f} | {r['total_ratio']:.3f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description="regenerate the tactile sensor data")
    parser.add_argument("--check", action="store_true",
                        help="instead, compare the dense hand with the 92-sensor one")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.check:
        check(args.steps, args.seed)
        return
    maps = {task: derive_for(task) for task in TASKS}
    first = maps[TASKS[0]]
    for task, smap in maps.items():
        if smap != first:
            raise SystemExit(f"the sensor map of {task} differs from {TASKS[0]}'s")
    write_sensor_map(first)
    sensors.sensor_map.cache_clear()
    env = make_upstream(TASKS[0])
    layout = dense.dense_layout(env.unwrapped.model)  # type: ignore[attr-defined]
    dense.DENSE_MAP_PATH.write_text(json.dumps(dense.layout_json(layout)) + "\n")
    sizes = [first.group_of.count(g) for g in range(len(first.groups))]
    edges = sum(len(n) for n in first.neighbours) // 2
    print(f"{len(first.sensors)} sensors, {len(first.groups)} groups "
          f"({', '.join(f'{g} {s}' for g, s in zip(first.groups, sizes, strict=True))}), "
          f"{edges} neighbour pairs; E6: {len(layout)} dense sensors "
          f"(edge {dense.CELL_EDGE_M * 1000:g} mm, paper {dense.PAPER_DENSE_COUNT}) "
          f"→ {sensors.DATA_DIR}")


if __name__ == "__main__":
    main()
