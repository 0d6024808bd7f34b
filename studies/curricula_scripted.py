"""Success rates of the scripted controller (IK + grasp state machine) in every curriculum phase.

    python studies/curricula_scripted.py                    # 50 seeded episodes per phase
    python studies/curricula_scripted.py --episodes 10 --phases grasp pick_place
    python studies/curricula_scripted.py --first-seed 50 --episodes 100 --phases pick_place
    python studies/curricula_scripted.py --solver-iterations 10   # cheaper physics (not the default)

Episode i of a phase is ``env.reset(seed=i)``; the controller reads the simulator's
privileged state (:func:`tactile_rl.families.curricula.scripted.read_state`) and acts
through the env's action space and the paper's rescaling. Success is the env's own
``info["is_success"]`` at the episode's end (the phase's criterion from
``rewards.PHASE_TABLE`` held at some step). Targets (issue #3): reach ≥ 95 %,
grasp-and-lift ≥ 80 %, pick-and-place ≥ 60 %; the exit status is 1 if one is missed.

Note for the world / robot (C1): with the world as committed — tables at r = 0.20 m,
3 cm cube facing the arm, pads μ_lat 2.0, gripper torque 0.3 N·m with the gear-coupled
mimic finger — nothing in the world stops the targets; the arm reaches the farthest
jittered cube (r = 0.228 m) only with the gripper tilted 7.5° off vertical, and
destinations beyond q_1's ±π stop are placed by reaching over the shoulder.

Sensors do not change the physics; by default every vector sensor is on and the camera
off, so the run measures the controller, not the renderer (``--sensors all`` renders too).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import gymnasium as gym

import tactile_rl.families.curricula  # noqa: F401  registers the Gymnasium ids
from tactile_rl.families.curricula import scripted
from tactile_rl.families.curricula.registration import GYM_IDS
from tactile_rl.families.curricula.sensors import SENSOR_NAMES
from tactile_rl.families.curricula.world import SOLVER_ITERATIONS

TARGETS = {"reach": 0.95, "reach_hold": 0.95, "grasp": 0.80, "pick_place": 0.60}
"""Success-rate targets of issue #3 (Reach-Hold shares Reach's)."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50, help="seeded episodes per phase")
    parser.add_argument("--first-seed", type=int, default=0, help="seed of the first episode (then +1 each)")
    parser.add_argument("--phases", nargs="+", default=list(GYM_IDS), choices=list(GYM_IDS))
    parser.add_argument("--sensors", default="vector",
                        help="'vector' (all but the camera), or any env sensors argument ('all', 'developed')")
    parser.add_argument("--solver-iterations", type=int, default=SOLVER_ITERATIONS,
                        help=f"PyBullet constraint-solver iterations per physics step (default {SOLVER_ITERATIONS}, "
                             "PyBullet's and every measured run's)")
    args = parser.parse_args(argv)
    sensors: object = [n for n in SENSOR_NAMES if n != "rgbd"] if args.sensors == "vector" else args.sensors

    print("| phase | successes | rate | target | mean steps | warm starts (ok) | over the shoulder (ok) | wall s | failed seeds |")
    print("|---|---|---|---|---|---|---|---|---|")
    missed = False
    for phase in args.phases:
        env = gym.make(GYM_IDS[phase], sensors=sensors, solver_iterations=args.solver_iterations)
        controller = scripted.controller_for(env)
        t0 = time.perf_counter()
        seeds = range(args.first_seed, args.first_seed + args.episodes)
        results = [scripted.run_episode(env, controller, seed) for seed in seeds]
        wall = time.perf_counter() - t0
        env.close()
        ok = sum(r.success for r in results)
        rate = ok / len(results)
        warm = [r for r in results if r.warm_start]
        back = [r for r in results if r.over_shoulder]
        failed = [r.seed for r in results if not r.success]
        missed |= rate < TARGETS[phase]
        print(
            f"| {phase} | {ok}/{len(results)} | {rate:.0%} | ≥ {TARGETS[phase]:.0%} | "
            f"{statistics.mean(r.steps for r in results):.0f} | "
            f"{len(warm)} ({sum(r.success for r in warm)}) | "
            f"{len(back)} ({sum(r.success for r in back)}) | {wall:.1f} | "
            f"{', '.join(map(str, failed)) or '—'} |",
            flush=True,
        )
        for r in results:
            if not r.success:
                print(f"    seed {r.seed}: stages {' → '.join(r.stages)}, {r.steps} steps", file=sys.stderr)
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
