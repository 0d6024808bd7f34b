"""Gap 1 of issue 10: can a model of the proximal moves make 155° beat 135° in "high"?

    python studies/contour_proximal_sweep.py [--steps 20000] [--trials 100]

The paper's learners chose 155° in "high"; ours choose 135°. Two hypotheses about steep
upward moves are modelled in the testbed and off by default: they slip more
(``testbed.PROXIMAL_SLIP_GAIN``: slip σ × (1 + g·sin²θ)) and they lift the limp zipper
with the pad (``testbed.PROXIMAL_LIFT``: drag κ × (1 + l·sin²θ)); a narrower proximal pad
(``testbed.PAD_PROXIMAL_MM``) is the third. For each setting, on the calibration seeds
only: the expected immediate reward of 135° and 155° in the true "high" state under random
moves (``reward_table`` of ``studies/contour_calibration.py``), the paper's policy's
closure rate on the industrial and test bags (truth states, 100 trials each) and the center
fraction of random moves.
"""

from __future__ import annotations

import argparse

from contour_calibration import policy_stats, reward_table

from tactile_rl.families.contour import testbed

SETTINGS: tuple[tuple[float, float, float], ...] = (
    # (slip gain g, lift l, proximal pad edge mm); the first row is the model as kept
    (0.0, 0.0, 7.0),
    (1.0, 0.0, 7.0),
    (2.0, 0.0, 7.0),
    (4.0, 0.0, 7.0),
    (1.0, 1.0, 7.0),
    (2.0, 1.0, 7.0),
    (0.0, 0.0, 5.0),
    (2.0, 0.5, 4.5),
)


def measure(gain: float, lift: float, pad: float, steps: int, trials: int) -> dict[str, float]:
    kept = testbed.PROXIMAL_SLIP_GAIN, testbed.PROXIMAL_LIFT, testbed.PAD_PROXIMAL_MM
    testbed.PROXIMAL_SLIP_GAIN, testbed.PROXIMAL_LIFT, testbed.PAD_PROXIMAL_MM = gain, lift, pad
    try:
        mean, _ = reward_table(steps=steps)
        policy = (1, 2, 3)  # the paper's: high → 155°, center → 180°, low → 225°
        industrial = policy_stats("industrial_bag", policy, trials=trials)
        test = policy_stats("test_bag", policy, trials=trials)
        random = policy_stats("industrial_bag", None, trials=trials)
    finally:
        testbed.PROXIMAL_SLIP_GAIN, testbed.PROXIMAL_LIFT, testbed.PAD_PROXIMAL_MM = kept
    return {
        "high_135": float(mean[0, 0]),
        "high_155": float(mean[0, 1]),
        "closure_industrial": industrial["closure_rate"],
        "closure_test": test["closure_rate"],
        "random_center": random["center_fraction"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="random moves per reward table")
    parser.add_argument("--trials", type=int, default=100, help="trials per closure rate")
    args = parser.parse_args()
    print("| slip gain | lift | pad (mm) | high: 135° | high: 155° | closure industrial | "
          "closure test | random center |")
    print("|---|---|---|---|---|---|---|---|")
    for gain, lift, pad in SETTINGS:
        r = measure(gain, lift, pad, args.steps, args.trials)
        print(f"| {gain:g} | {lift:g} | {pad:g} | {r['high_135']:.3f} | {r['high_155']:.3f} | "
              f"{r['closure_industrial']:.2f} | {r['closure_test']:.2f} | "
              f"{r['random_center']:.3f} |", flush=True)


if __name__ == "__main__":
    main()
