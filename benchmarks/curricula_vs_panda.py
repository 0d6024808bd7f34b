"""Stepping rate of the curricula arm env against panda-gym's PandaReach-v3 and
PandaPickAndPlace-v3 (issue 16, part 4), with random actions, in one run.

Every configuration — each phase × curriculum of ``CurriculaEnv`` and the two panda-gym envs
— has its own env, created once. A *block* steps every configuration ``--steps`` times with
uniform random actions in [−1, 1] (the same sequence for all of ours; panda-gym's from its
own action space, seeded), in chunks of 50 steps that take turns (so every configuration
meets the same drift of machine load), in a rotating order; resets are not timed (ours at the end of
its episode, panda-gym's every 50 steps, its registered TimeLimit, or when it terminates).
The timed call is the unwrapped env's ``step`` (no Gymnasium wrappers on either side), in
CPU time of the calling thread (``time.thread_time``), which a shared machine disturbs far
less than wall-clock time. A configuration's rate is steps / CPU seconds within a block; its
ratio to panda-gym is taken within the same block, and the table quotes medians over blocks.

``physics`` rows are the floor under any env code: raw PyBullet stepping of our world with
the same actions (the six motor commands and 10 ``stepSimulation`` per control step, nothing
read), and the same plus one bare 64 × 64 ``getCameraImage`` from the wrist camera's pose
(what a camera-on step cannot avoid while it renders the same image).
``--solver-iterations N …`` adds ``physics (solver N)`` rows: the same raw stepping with
PyBullet's constraint solver at N iterations per step instead of its default 50, which the
env uses and the paper does not state; and ``developed (solver N)`` and ``all (solver N)``
rows, the env itself with the setting ``solver_iterations = N`` (a change of every
trajectory, off by default; a ``--baseline`` commit without the setting has no such rows).

``--baseline COMMIT`` measures the env code of that commit too, in the same run: blocks
alternate between two worker processes, one importing this checkout's ``tactile_rl``, the
other a copy of it in a temporary folder (first on ``PYTHONPATH``) whose env modules
(:data:`ENV_MODULES`) are that commit's, each with panda-gym beside it, so old and new are both compared with panda-gym under the same
load. Needs panda-gym (``pip install -e ".[bench]"``).

    python benchmarks/curricula_vs_panda.py                          # 5 blocks of 400 steps
    python benchmarks/curricula_vs_panda.py --baseline 4ee970e --blocks 7
    python benchmarks/curricula_vs_panda.py --phases reach pick_place --solver-iterations 20 10
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import export_env_baseline

PHASES = ("reach", "reach_hold", "grasp", "pick_place")
CURRICULA = ("all", "developed", "random")
PANDA = {"reach": "PandaReach-v3", "reach_hold": "PandaReach-v3",
         "grasp": "PandaPickAndPlace-v3", "pick_place": "PandaPickAndPlace-v3"}
"""Which panda-gym env each phase is set against (the issue: Reach ↔ PandaReach-v3,
Pick-and-Place ↔ PandaPickAndPlace-v3; Reach-Hold and Grasp beside the nearer of the two)."""
PANDA_EPISODE_STEPS = 50
_clock = time.thread_time


class Ours:
    def __init__(self, phase: str, curriculum: str, solver_iterations: int | None = None) -> None:
        from tactile_rl.families.curricula.env import CurriculaEnv

        if solver_iterations is None:  # the env's default (a baseline commit may lack the setting)
            self.env = CurriculaEnv(phase, sensors=curriculum)
        else:
            self.env = CurriculaEnv(phase, sensors=curriculum, solver_iterations=solver_iterations)
        self.env.reset(seed=0)

    def block(self, actions: np.ndarray, seed: int) -> float:
        env = self.env
        total = 0.0
        for a in actions:
            t0 = _clock()
            _, _, terminated, truncated, _ = env.step(a)
            total += _clock() - t0
            if terminated or truncated:
                env.reset()
        return total


class Physics(Ours):
    """Raw PyBullet on our world (``camera``: plus a bare wrist-camera render per step;
    ``solver_iterations``: the constraint solver's iterations, PyBullet's 50 if None)."""

    def __init__(self, phase: str, camera: bool, solver_iterations: int | None = None) -> None:
        super().__init__(phase, "all" if camera else "developed")
        self.camera = camera
        if solver_iterations is not None:
            import pybullet as pb

            pb.setPhysicsEngineParameter(numSolverIterations=solver_iterations,
                                         physicsClientId=self.env.world.client)

    def block(self, actions: np.ndarray, seed: int) -> float:
        import pybullet as pb

        from tactile_rl.families.curricula.robot import (
            ACTION_HALF_RANGE_RAD,
            ACTION_MID_RAD,
            MAX_JOINT_VELOCITY_RAD_S,
        )

        env = self.env
        env.reset(seed=seed)  # a chunk is shorter than an episode
        arm, c = env.arm, env.world.client
        uid, joints, forces = arm.uid, arm.joints, arm._forces
        cam_link = arm.link_index["camera_link"]
        proj = env.camera.projection if env.camera is not None else None
        targets = [(ACTION_MID_RAD + np.clip(a, -1, 1) * ACTION_HALF_RANGE_RAD).tolist() for a in actions]
        total, steps = 0.0, 0
        for t in targets:
            t.append(-t[4])
            t0 = _clock()
            for j, target, force in zip(joints, t, forces, strict=True):
                pb.setJointMotorControl2(uid, j, pb.POSITION_CONTROL, targetPosition=target, force=force,
                                         maxVelocity=MAX_JOINT_VELOCITY_RAD_S, physicsClientId=c)
            for _ in range(10):
                pb.stepSimulation(physicsClientId=c)
            if self.camera:
                state = pb.getLinkState(uid, cam_link, physicsClientId=c)
                eye, r = state[4], pb.getMatrixFromQuaternion(state[5])
                view = pb.computeViewMatrix(eye, (eye[0] + r[2], eye[1] + r[5], eye[2] + r[8]),
                                            (r[0], r[3], r[6]), physicsClientId=c)
                pb.getCameraImage(64, 64, view, proj, renderer=pb.ER_TINY_RENDERER,
                                  flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=c)
            total += _clock() - t0
            steps += 1
            if steps % env.max_episode_steps == 0:
                env.reset()
        return total


class Panda:
    def __init__(self, env_id: str) -> None:
        import gymnasium as gym
        import panda_gym  # noqa: F401  registers the ids

        self.env = gym.make(env_id).unwrapped
        self.env.reset(seed=0)

    def block(self, actions: np.ndarray, seed: int) -> float:
        env = self.env
        env.reset(seed=seed)  # a chunk is one of its episodes
        env.action_space.seed(seed)
        acts = [env.action_space.sample() for _ in range(len(actions))]
        total = 0.0
        for i, a in enumerate(acts):
            t0 = _clock()
            _, _, terminated, _, _ = env.step(a)
            total += _clock() - t0
            if terminated or (i + 1) % PANDA_EPISODE_STEPS == 0:
                env.reset()
        return total


def worker(steps: int, blocks: list[int], phases: list[str],
           solver_iterations: tuple[int, ...] = ()) -> dict[str, list[float]]:
    """Rates (steps per CPU second) of every configuration in each block."""
    configs: dict[str, Any] = {}
    for env_id in sorted({PANDA[p] for p in phases}):
        configs[env_id] = Panda(env_id)
    for phase in phases:
        for curriculum in CURRICULA:
            configs[f"{phase}/{curriculum}"] = Ours(phase, curriculum)
        configs[f"{phase}/physics"] = Physics(phase, camera=False)
        configs[f"{phase}/physics+camera"] = Physics(phase, camera=True)
        for n in solver_iterations:
            configs[f"{phase}/physics (solver {n})"] = Physics(phase, camera=False, solver_iterations=n)
            if _env_has_solver_setting():
                for curriculum in ("developed", "all"):
                    configs[f"{phase}/{curriculum} (solver {n})"] = Ours(phase, curriculum, solver_iterations=n)
    names = list(configs)
    rates: dict[str, list[float]] = {k: [] for k in names}
    for b in blocks:
        actions = np.random.default_rng(1000 + b).uniform(-1, 1, (steps, 5)).astype(np.float32)
        for name in names:
            if isinstance(configs[name], Ours) and not isinstance(configs[name], Physics):
                configs[name].env.reset(seed=b)
        k = b % len(names)
        cpu = dict.fromkeys(names, 0.0)
        for i, start in enumerate(range(0, steps, PANDA_EPISODE_STEPS)):
            chunk = actions[start:start + PANDA_EPISODE_STEPS]
            for name in names[k:] + names[:k]:
                cpu[name] += configs[name].block(chunk, seed=1000 * b + i)
        for name in names:
            rates[name].append(steps / cpu[name])
    return rates


def _env_has_solver_setting() -> bool:
    """Whether the env code imported here has ``solver_iterations`` (a ``--baseline`` commit
    may not)."""
    import inspect

    from tactile_rl.families.curricula.env import CurriculaEnv

    return "solver_iterations" in inspect.signature(CurriculaEnv).parameters


def _run_worker(pythonpath: str | None, args: argparse.Namespace, block: int) -> dict[str, list[float]]:
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, __file__, "--worker", "--steps", str(args.steps), "--block", str(block),
           "--phases", *args.phases, "--solver-iterations", *map(str, args.solver_iterations)]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _table(label: str, rates: dict[str, list[float]], phases: list[str], solver_iterations: tuple[int, ...] = ()) -> None:
    print(f"\n{label}: steps per CPU second, median over blocks (ratio to panda-gym within a block)")
    for env_id in sorted({PANDA[p] for p in phases}):
        print(f"  {env_id:34s} {statistics.median(rates[env_id]):8,.0f}")
    for phase in phases:
        panda = rates[PANDA[phase]]
        solver_rows = [f"{kind} (solver {n})" for n in solver_iterations for kind in ("physics", "developed", "all")]
        for name in (*CURRICULA, "physics", "physics+camera", *solver_rows):
            key = f"{phase}/{name}"
            if key not in rates:
                continue  # an env without the setting (a baseline commit)
            ratios = [o / p for o, p in zip(rates[key], panda, strict=True)]
            print(f"  {key:34s} {statistics.median(rates[key]):8,.0f}   × {PANDA[phase]}: "
                  f"{statistics.median(ratios):5.2f} (blocks {min(ratios):.2f}–{max(ratios):.2f})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=400, help="steps per configuration per block")
    parser.add_argument("--blocks", type=int, default=5)
    parser.add_argument("--phases", nargs="+", default=list(PHASES), choices=PHASES)
    parser.add_argument("--baseline", help="also measure the env code of this commit (git)")
    parser.add_argument("--solver-iterations", type=int, nargs="*", default=[],
                        help="also time raw physics at these solver iterations (PyBullet's default: 50)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--block", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.steps, [args.block], args.phases, tuple(args.solver_iterations))))
        return
    print(f"{args.blocks} blocks × {args.steps} random-action steps per configuration; "
          f"load average at start {os.getloadavg()[0]:.1f} ({os.cpu_count()} CPUs)")
    codes: dict[str, str | None] = {"this checkout": None}
    with tempfile.TemporaryDirectory() as tmp:
        if args.baseline:
            export_env_baseline(args.baseline, Path(tmp))
            codes = {f"baseline {args.baseline}": tmp, "this checkout": None}
        results: dict[str, dict[str, list[float]]] = {k: {} for k in codes}
        for b in range(args.blocks):
            order = list(codes) if b % 2 == 0 else list(codes)[::-1]
            for label in order:
                for key, values in _run_worker(codes[label], args, b).items():
                    results[label].setdefault(key, []).extend(values)
    for label, rates in results.items():
        _table(label, rates, args.phases, tuple(args.solver_iterations))
    print(f"\nload average at end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
