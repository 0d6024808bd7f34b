"""Bit-identical behaviour of the curricula env, pinned by recorded trajectories.

A long measurement resumes with whatever code is current, so a speed-up of the env must not
change a single bit of what it returns. ``fixtures/env_trajectories.npz`` was recorded with
the env as it was before the step-cost work of issue 16 (commit 4ee970e): for every phase ×
curriculum (and Reach-Hold's ``velocity`` penalty), one env plays several episodes in a row
— random actions to the episode's end, the scripted controller's actions (recorded once and
stored, so the cube is touched, grasped, lifted and placed), actions beyond [−1, 1] cut
short by a reset, and in Grasp a forced warm start — and every reset and step is stored:
the observation vector, a digest of the image, the reward, every reward term by name,
``terminated``, ``truncated`` and the ``info`` flags. The test replays the stored actions
and asserts exact equality (``np.array_equal``, no tolerance).

Re-record only for an intended change of behaviour (and say so in the commit):
``python tests/families/curricula/test_env_trajectories.py --write``.
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tactile_rl.families.curricula.env import CurriculaEnv

FIXTURE = Path(__file__).parent / "fixtures" / "env_trajectories.npz"

CASES: tuple[tuple[str, str, str], ...] = tuple(
    (phase, curriculum, "displacement")
    for phase in ("reach", "reach_hold", "grasp", "pick_place")
    for curriculum in ("all", "developed", "random")
) + (("reach_hold", "all", "velocity"),)
"""(phase, curriculum, hold_penalty) of every recorded env."""


def case_key(phase: str, curriculum: str, hold_penalty: str) -> str:
    return f"{phase}-{curriculum}-{hold_penalty}"


def _digest(image: np.ndarray) -> bytes:
    return hashlib.sha1(np.ascontiguousarray(image).tobytes()).digest()


def scripted_actions(phase: str, seed: int, options: dict[str, Any] | None) -> np.ndarray:
    """The scripted controller's actions for one episode (played in an env of its own)."""
    from tactile_rl.families.curricula.scripted import controller_for, read_state

    env = CurriculaEnv(phase, sensors="developed")
    try:
        env.reset(seed=seed, options=options)
        ctl = controller_for(env)
        ctl.reset()
        out = []
        for _ in range(env.max_episode_steps):
            a = ctl.act(read_state(env)).astype(np.float32)
            out.append(a)
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                break
        return np.array(out, dtype=np.float32)
    finally:
        env.close()


def episodes(phase: str) -> list[tuple[int, dict[str, Any] | None, np.ndarray]]:
    """(seed, reset options, actions) of the episodes one env plays in a row."""
    steps = 300 if phase in ("grasp", "pick_place") else 200
    rng = np.random.default_rng(16)
    out: list[tuple[int, dict[str, Any] | None, np.ndarray]] = [
        (11, None, rng.uniform(-1, 1, (steps, 5)).astype(np.float32)),
        (12, None, scripted_actions(phase, 12, None)),
        (13, None, rng.uniform(-1.5, 1.5, (40, 5)).astype(np.float32)),
    ]
    if phase == "grasp":
        out.append((14, {"warm_start": True}, scripted_actions(phase, 14, {"warm_start": True})))
    return out


def play(phase: str, curriculum: str, hold_penalty: str,
         plan: list[tuple[int, dict[str, Any] | None, np.ndarray]]) -> dict[str, np.ndarray]:
    """Play ``plan`` in one env; every reset and step as flat arrays (row 0 of an episode is
    its reset: reward 0, no terms)."""
    env = CurriculaEnv(phase, sensors=curriculum, hold_penalty=hold_penalty)
    vectors, images, rewards, flags, streaks, terms, labels = [], [], [], [], [], [], []
    try:
        for seed, options, actions in plan:
            obs, info = env.reset(seed=seed, options=options)
            vectors.append(obs["vector"])
            images.append(_digest(obs["image"]))
            rewards.append(0.0)
            flags.append([0, 0, int(info["is_success"]), 0, int(info["warm_start"])])
            streaks.append(0)
            terms.append(np.zeros(0))
            labels.append("reset|" + ",".join(info["sensors_on"]))
            for a in actions:
                obs, reward, terminated, truncated, info = env.step(a)
                vectors.append(obs["vector"])
                images.append(_digest(obs["image"]))
                rewards.append(reward)
                flags.append([int(terminated), int(truncated), int(info["is_success"]),
                              int(info["success_now"]), 0])
                streaks.append(info["success_streak"])
                terms.append(np.array(list(info["reward_terms"].values()), dtype=np.float64))
                labels.append(",".join(info["reward_terms"]) + "|" + ",".join(info["sensors_on"])
                              + "|" + ",".join(sorted(info)))
                if terminated or truncated:
                    break
    finally:
        env.close()
    width = max(len(t) for t in terms)
    term_rows = np.full((len(terms), width), np.nan)
    for i, t in enumerate(terms):
        term_rows[i, : len(t)] = t
    return {
        "vector": np.array(vectors), "image_sha1": np.array(images, dtype="S20"),
        "reward": np.array(rewards, dtype=np.float64), "flags": np.array(flags, dtype=np.int64),
        "streak": np.array(streaks, dtype=np.int64), "terms": term_rows,
        "labels": np.array(labels),
        "vector_dtype": np.array(str(np.asarray(vectors[0]).dtype)),
        "image_dtype_shape": np.array(f"{obs['image'].dtype}{obs['image'].shape}"),
    }


def write_fixture() -> None:
    arrays: dict[str, np.ndarray] = {}
    plans = {phase: episodes(phase) for phase in {c[0] for c in CASES}}
    for phase, plan in plans.items():
        for i, (seed, options, actions) in enumerate(plan):
            arrays[f"plan/{phase}/{i}/actions"] = actions
            arrays[f"plan/{phase}/{i}/seed"] = np.array(seed)
            arrays[f"plan/{phase}/{i}/warm_start"] = np.array(
                -1 if options is None else int(options["warm_start"]))
    for case in CASES:
        for name, value in play(*case, plans[case[0]]).items():
            arrays[f"{case_key(*case)}/{name}"] = value
    FIXTURE.parent.mkdir(exist_ok=True)
    np.savez_compressed(FIXTURE, **arrays)  # type: ignore[arg-type]


def stored_plan(data: Any, phase: str) -> list[tuple[int, dict[str, Any] | None, np.ndarray]]:
    out: list[tuple[int, dict[str, Any] | None, np.ndarray]] = []
    i = 0
    while f"plan/{phase}/{i}/actions" in data:
        warm = int(data[f"plan/{phase}/{i}/warm_start"])
        options = None if warm < 0 else {"warm_start": bool(warm)}
        out.append((int(data[f"plan/{phase}/{i}/seed"]), options, data[f"plan/{phase}/{i}/actions"]))
        i += 1
    return out


@pytest.mark.parametrize("case", CASES, ids=[case_key(*c) for c in CASES])
def test_env_reproduces_the_recorded_trajectories_bit_for_bit(case: tuple[str, str, str]) -> None:
    with np.load(FIXTURE) as data:
        plan = stored_plan(data, case[0])
        expected = {name.split("/", 1)[1]: data[name] for name in data.files
                    if name.startswith(case_key(*case) + "/")}
    got = play(*case, plan)
    assert set(got) == set(expected)
    for name, want in expected.items():
        have = got[name]
        assert have.shape == want.shape, (name, have.shape, want.shape)
        if name == "terms":
            same = np.array_equal(have, want, equal_nan=True)
        else:
            same = np.array_equal(have, want)
        if not same:
            rows = np.flatnonzero([not np.array_equal(h, w, equal_nan=True)
                                   for h, w in zip(have, want, strict=True)])
            pytest.fail(f"{name} differs from the recording first at row {rows[0]} "
                        f"({len(rows)} of {len(want)} rows differ)")


def test_the_recording_exercises_contacts_grasps_and_the_camera() -> None:
    """The recorded episodes are not trivial: the cube is grasped and placed, Grasp succeeds,
    a warm start happens, episodes end by truncation and by termination, the camera sees."""
    with np.load(FIXTURE) as data:
        grasp = data["grasp-all-displacement/flags"]
        place = data["pick_place-all-displacement/flags"]
        vec = data["grasp-all-displacement/vector"]
        images = data["pick_place-all-displacement/image_sha1"]
        assert grasp[:, 2].any() and grasp[:, 4].any()  # success, warm start
        assert place[:, 0].any() and place[:, 1].any()  # terminated (placed), truncated
        assert (vec[:, 19] > 0).any() and (vec[:, 21] > 0).any()  # both pads touched the cube
        assert len(set(images.tolist())) > 100


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="(Re-)record the env trajectory fixture.")
    parser.add_argument("--write", action="store_true", required=True)
    parser.parse_args()
    write_fixture()
    print(f"wrote {FIXTURE} ({FIXTURE.stat().st_size / 1e3:.0f} kB)")
