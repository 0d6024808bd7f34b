"""The tactile run entry point: E1–E10 train and checkpoint, E11 probes the E4 agent it
needs, a run resumes from its checkpoint at the next epoch (tiny settings, short episodes)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

from tactile_rl.families.base import Job, MemoryRecorder
from tactile_rl.families.tactile import FAMILY, sensors
from tactile_rl.families.tactile.settings import E3Noise, TactileSettings
from tactile_rl.specs import default_registry_path, load_registry

FAST = TactileSettings(epochs=2, workers=1, rollouts_per_worker=1, cycles=2, batches_per_cycle=2,
                       test_rollouts=1, batch_size=32, buffer_size=1_000, hidden=16,
                       max_episode_steps=20, probe_episodes=2)
"""The registry's tiny budget with 20-step episodes: every code path in about a second."""
EPOCH_KEYS = {"test/success_rate", "test/mean_q", "train/success_rate", "train/critic_loss",
              "train/actor_loss", "train/episodes", "train/timesteps", "time/epoch_s",
              "time/epoch_cpu_s", "time/checkpoint_s", "time/checkpoint_bytes"}


def _job(tmp: Path, experiment_id: str, settings: TactileSettings, seed: int = 0,
         resume_from: Path | None = None, name: str | None = None,
         needs: dict[str, Path | None] | None = None) -> Job:
    run_dir = tmp / (name or experiment_id)
    run_dir.mkdir(parents=True, exist_ok=True)
    return Job(experiment_id, "tactile", "Egg", seed, "tiny", settings, run_dir, tmp / "_cache",
               resume_from=resume_from, needs=needs or {})


def _run(job: Job) -> tuple[pd.DataFrame, MemoryRecorder]:
    recorder = MemoryRecorder()
    FAMILY.run(job, recorder)
    return recorder.frame(), recorder


def test_the_registry_tiny_budget_is_what_these_tests_shorten() -> None:
    registry = load_registry(default_registry_path(None))
    tiny = registry.resolve_settings(registry.experiments["E4"], "Egg", "tiny")
    assert isinstance(tiny, TactileSettings) and tiny.condition == "E4"
    assert dataclasses.replace(tiny, condition="E1", max_episode_steps=20) == FAST
    assert registry.experiments["E11"].needs == ("E4",)
    e11 = registry.resolve_settings(registry.experiments["E11"], "Egg", "tiny")
    assert e11.condition == "E11" and e11.probe_episodes == 2
    paper = registry.resolve_settings(registry.experiments["E11"], "Egg", "paper")
    assert paper.probe_episodes == 20  # 100 episodes per task over the paper's 5 agents


@pytest.fixture(scope="module")
def e1_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[pd.DataFrame, MemoryRecorder, Path]:
    tmp = tmp_path_factory.mktemp("tactile-e1")
    frame, recorder = _run(_job(tmp, "E1", dataclasses.replace(FAST, epochs=3)))
    return frame, recorder, tmp


def test_a_run_records_test_success_per_epoch_and_a_checkpoint(
        e1_run: tuple[pd.DataFrame, MemoryRecorder, Path]) -> None:
    frame, recorder, tmp = e1_run
    success = frame[frame["key"] == "test/success_rate"]
    assert success["step"].tolist() == [0, 1, 2]
    assert success["value"].between(0.0, 1.0).all()
    assert set(frame["key"]) == EPOCH_KEYS
    # 1 env × 2 cycles × 20 steps per epoch
    assert frame[frame["key"] == "train/timesteps"]["value"].tolist() == [40.0, 80.0, 120.0]
    kinds = [kind for kind, _ in recorder.artifacts]
    assert kinds == ["checkpoint"] * 3
    checkpoint = recorder.artifacts[-1][1]
    assert checkpoint == tmp / "E1" / "checkpoint-00000003.ckpt" and checkpoint.is_file()
    # the shared loop times each checkpoint and logs its size with the epoch's row
    sizes = frame[frame["key"] == "time/checkpoint_bytes"]
    assert sizes["step"].tolist() == [0, 1, 2]
    assert sizes["value"].iloc[-1] == checkpoint.stat().st_size
    assert (frame[frame["key"] == "time/checkpoint_s"]["value"] > 0).all()
    # each epoch wrote a new file; only the two newest stay once the newer one was recorded
    assert sorted(p.name for p in (tmp / "E1").iterdir() if p.name.startswith("checkpoint")) == [
        "checkpoint-00000002.ckpt", checkpoint.name]
    assert recorder.last_progress is not None and recorder.last_progress[:2] == (6, 6)


def test_resume_from_the_checkpoint_continues_at_the_next_epoch(
        e1_run: tuple[pd.DataFrame, MemoryRecorder, Path]) -> None:
    full, _, tmp = e1_run
    first, recorder = _run(_job(tmp, "E1", FAST, name="E1-resumed"))
    assert sorted(set(first["step"])) == [0, 1]
    checkpoint = recorder.artifacts[-1][1]
    rest, _ = _run(_job(tmp, "E1", dataclasses.replace(FAST, epochs=3), resume_from=checkpoint,
                        name="E1-resumed"))
    assert sorted(set(rest["step"])) == [2]
    # exactly the uninterrupted run's third epoch (wall time aside)
    def epoch(frame: pd.DataFrame, step: int) -> pd.Series:
        rows = frame[(frame["step"] == step) & ~frame["key"].str.startswith("time/")]
        return rows.set_index("key")["value"].sort_index()

    pd.testing.assert_series_equal(epoch(rest, 2), epoch(full, 2))
    pd.testing.assert_series_equal(epoch(first, 1), epoch(full, 1))


def test_e11_probes_the_e4_agent_it_needs_for_92_sensors(tmp_path: Path) -> None:
    _, trained = _run(_job(tmp_path, "E4", dataclasses.replace(FAST, condition="E4")))
    checkpoint = trained.artifacts[-1][1]
    settings = dataclasses.replace(FAST, condition="E11")
    frame, recorder = _run(_job(tmp_path, "E11", settings, needs={"E4": checkpoint}))
    assert frame["key"].str.startswith("e11/").all() and set(frame["step"]) == {0}
    assert recorder.artifacts == []  # nothing trained, nothing to checkpoint
    names = sensors.sensor_map().paper_names
    assert len(names) == 92
    values = frame.set_index("key")["value"]
    # One key per value: per sensor its activations, mean |ΔQ| and summed |ΔQ|, and no more.
    metrics = ("activations", "q_difference", "q_total_abs_dq")
    expected = {f"e11/{metric}/{name}" for metric in metrics for name in names}
    assert set(values.index) == expected | {"e11/probe_episodes", "e11/probe_states"}
    assert len(values) == 3 * 92 + 2
    activations = np.array([values[f"e11/activations/{n}"] for n in names])
    total = np.array([values[f"e11/q_total_abs_dq/{n}"] for n in names])
    mean = np.array([values[f"e11/q_difference/{n}"] for n in names])
    steps = settings.probe_episodes * settings.max_episode_steps
    assert values["e11/probe_episodes"] == 2 and values["e11/probe_states"] == steps
    # Activations are whole counts of the probed states, and some sensor was active.
    np.testing.assert_array_equal(activations, np.round(activations))
    assert activations.max() <= steps and activations.sum() > 0
    # They are the probe's own active states: the mean is total / activations where the
    # sensor was active, and nan (with nothing summed) exactly where it never was.
    active = activations > 0
    np.testing.assert_allclose(mean[active], total[active] / activations[active])
    assert np.isnan(mean[~active]).all() and (total[~active] == 0).all()
    assert np.isfinite(mean[active]).all()

    # Died while probing: the next attempt probes the same weights on the same episodes.
    again, _ = _run(_job(tmp_path, "E11", settings, needs={"E4": checkpoint}, name="E11-again"))
    pd.testing.assert_series_equal(again.set_index("key")["value"], values)


def test_e11_without_its_trained_agent_says_what_it_needs(tmp_path: Path) -> None:
    settings = dataclasses.replace(FAST, condition="E11")
    with pytest.raises(ValueError, match='needs = "E4"'):
        _run(_job(tmp_path, "E11", settings))


def test_the_curve_runs_are_the_paper_budget_with_a_replay_that_fits_3_gb() -> None:
    from tactile_rl.families.tactile.her import bytes_per_transition

    registry = load_registry(default_registry_path(None))
    for curve, condition, obs_dim in (("E1-curve", "E1", 61), ("E2-curve", "E2", 153)):
        exp = registry.experiments[curve]
        assert exp.tasks == ("BlockRotateXYZ",)
        ours = registry.resolve_settings(exp, "BlockRotateXYZ", "paper")
        paper = registry.resolve_settings(registry.experiments[condition], "BlockRotateXYZ", "paper")
        assert dataclasses.replace(ours, buffer_size=paper.buffer_size) == paper
        assert (paper.epochs, paper.workers, paper.rollouts_per_worker, paper.cycles,
                paper.batches_per_cycle, paper.batch_size, paper.replay) == (300, 19, 2, 50, 40, 256, "per_worker")
        transitions = ours.buffer_size * ours.workers
        assert transitions == 20 * 190_000  # 20 paper epochs of data
        assert transitions * bytes_per_transition(obs_dim, 7, 20, 100) < 3.0e9


def test_e3_noise_is_a_registry_choice_that_reaches_the_run_env(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from tactile_rl.families.tactile import agent
    from tactile_rl.specs import SpecError

    registry = load_registry(default_registry_path(None))
    assert registry.resolve_settings(registry.experiments["E3"], "Egg", "paper").e3_noise == "every"
    text = default_registry_path(None).read_text()
    for choice, ok in (("touched", True), ("contact", False)):
        path = tmp_path / f"{choice}.toml"
        path.write_text(text.replace('settings = { condition = "E3" }',
                                     f'settings = {{ condition = "E3", e3_noise = "{choice}" }}'))
        if ok:
            mine = load_registry(path)
            assert mine.resolve_settings(mine.experiments["E3"], "Egg", "tiny").e3_noise == choice
        else:
            with pytest.raises(SpecError, match="e3_noise: expected Literal\\['every', 'touched'\\], got str 'contact'"):
                load_registry(path)
    # the run builds its envs with the setting (train itself is replaced: no training here)
    seen: list[str] = []

    def fake_train(env_fn: Callable[[], gym.Env], *args: object, **kwargs: object) -> None:
        seen.append(env_fn().get_wrapper_attr("_touch").keywords["on"])

    monkeypatch.setattr(agent, "train", fake_train)
    choices: tuple[E3Noise, ...] = ("every", "touched")
    for noise in choices:
        _run(_job(tmp_path, "E3", dataclasses.replace(FAST, condition="E3", e3_noise=noise)))
    assert seen == ["every", "touched"]


class _Crash(BaseException):
    """The worker process dying (no handler runs)."""


class _CrashBeforeRecording(MemoryRecorder):
    """Dies after the family wrote checkpoint ``crash_at`` (1-based) but before it is recorded."""

    def __init__(self, crash_at: int) -> None:
        super().__init__()
        self.crash_at = crash_at

    def artifact(self, kind: str, path: Path) -> None:
        if kind == "checkpoint" and len(self.artifacts) + 1 == self.crash_at:
            raise _Crash
        super().artifact(kind, path)


def test_a_crash_between_writing_and_recording_a_checkpoint_resumes_from_what_was_recorded(
        tmp_path: Path) -> None:
    """Fault 5: with one checkpoint path overwritten every epoch, a crash between the write
    and the record left a newer file behind the recorded path than its metric mark says, and
    the resumed run skipped that epoch's metrics. Now the recorded checkpoint is on disk as
    it was recorded, and the resumed run redoes exactly the epochs after it."""
    from tactile_rl.families.checkpoint import read_checkpoint

    settings = dataclasses.replace(FAST, epochs=3)
    crashing = _CrashBeforeRecording(crash_at=2)
    with pytest.raises(_Crash):
        FAMILY.run(_job(tmp_path, "E1", settings), crashing)
    ((kind, recorded),) = crashing.artifacts
    assert kind == "checkpoint"
    assert read_checkpoint(recorded, tensors=False).meta["epochs_done"] == 1  # as recorded
    # The store keeps the rows up to the checkpoint's mark (epoch 0) and rewinds epoch 1's.
    rest, _ = _run(_job(tmp_path, "E1", settings, resume_from=recorded))
    assert sorted(set(rest["step"])) == [1, 2]  # epoch 1 again, then 2: no epoch lost
