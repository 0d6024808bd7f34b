"""The chain's stop point (``Job.stop_at`` in chain timesteps, through the shared loop): the
chain stops at the first chunk boundary at or past it, and going on from there gives the
uninterrupted chain's metrics."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from tactile_rl.families.base import MemoryRecorder, StopPointReached
from tactile_rl.families.curricula.ppo import train_chain
from tests.families.curricula.test_ppo import comparable, tiny


def test_a_chain_stopped_at_a_phase_boundary_goes_on_to_the_uninterrupted_chains_metrics(tmp_path: Path) -> None:
    # reach-hold then grasp, two chunks of 16 timesteps each: the boundary lies at 32
    s = tiny(phases=("reach_hold", "grasp"), n_steps=16, batch_size=16, evals_per_phase=2,
             timesteps={"reach": 1, "reach_hold": 32, "grasp": 32, "pick_place": 1})
    whole = MemoryRecorder()
    train_chain(s, 5, whole, tmp_path / "whole")

    first = MemoryRecorder()
    with pytest.raises(StopPointReached) as stopped:
        train_chain(s, 5, first, tmp_path / "parts", stop_at=20)  # inside chunk 2: it ends at 32
    assert stopped.value.mark == 32
    steps = first.frame().query("key == 'chain/timesteps'")["value"].tolist()
    assert steps == [16.0, 32.0]  # reach-hold only; grasp never started
    assert (tmp_path / "parts" / "phase_reach_hold.ckpt").is_file()  # the phase's model kept
    resume = [p for kind, p in first.artifacts if kind == "checkpoint"][-1]

    # at or past the point: nothing trains
    again = MemoryRecorder()
    with pytest.raises(StopPointReached):
        train_chain(s, 5, again, tmp_path / "parts", resume_from=resume, stop_at=32)
    # nothing trains, and the next phase is not entered (no `grasp/entered` row, no envs built)
    assert again.artifacts == [] and again.frame().empty

    rest = MemoryRecorder()
    train_chain(s, 5, rest, tmp_path / "parts", resume_from=resume)
    parts = pd.concat([first.frame(), rest.frame()], ignore_index=True)
    pd.testing.assert_frame_equal(comparable(whole.frame()), comparable(parts))
