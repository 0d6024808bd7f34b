"""``scripts/tactile_fetchpush_sb3.py``: SB3's own DDPG + HER on the real FetchPush-v4, at a
tiny layout — the model it builds has the ``fetchpush`` runs' settings, an epoch is the
layout's env steps and gradient steps, every epoch lands in the CSV as it ends, and a seed
already in the CSV is refused unless replaced."""

from __future__ import annotations

import csv
import tempfile
from pathlib import Path
from types import ModuleType

import pytest

from tests.scripts import load_script


@pytest.fixture(scope="module")
def script() -> ModuleType:
    return load_script("tactile_fetchpush_sb3")


def test_the_paper_layout_and_the_per_step_tau(script: ModuleType) -> None:
    layout = script.Layout.paper()
    assert (layout.envs, layout.rollouts_per_env, layout.cycles, layout.batches) == (19, 2, 50, 40)
    assert layout.envs * layout.batch_per_env == 4864 and layout.envs * layout.test_episodes_per_env == 380
    tau = script.per_step_tau(0.95, 40)
    assert tau == pytest.approx(0.0012815, rel=1e-4)
    assert (1.0 - tau) ** 40 == pytest.approx(0.95)


def test_the_model_has_the_runs_settings_and_an_epoch_its_steps(script: ModuleType) -> None:
    layout = script.Layout(envs=2, cycles=3, batches=2, test_episodes_per_env=1, hidden=16)
    model, train, test = script.build(layout, seed=0, max_episode_steps=50)
    try:
        assert model.gamma == pytest.approx(0.98) and model.batch_size == 512
        assert model.replay_buffer.her_ratio == pytest.approx(0.8)
        assert model.learning_rate == pytest.approx(1e-3) and model.action_noise._sigma.tolist() == [0.2] * 4
        model.learn(total_timesteps=600)  # 3 cycles of 2 episodes × 50 steps on 2 envs
        assert model.num_timesteps == 600 and model._n_updates == 6
        success = script.evaluate(model, train, test, 1, 50)
        assert 0.0 <= success <= 1.0 and success * 2 == round(success * 2)  # 2 episodes
    finally:
        train.close()
        test.close()


def test_each_epoch_is_a_row_and_a_stored_seed_is_refused(script: ModuleType, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str],
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    out = tmp_path / "sb3.csv"
    tiny = ["--envs", "2", "--cycles", "1", "--batches", "1", "--test-episodes", "1", "--hidden", "8",
            "--csv", str(out)]
    assert script.main(["--seed", "3", "--epochs", "2", *tiny]) == 0
    with out.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["seed"], r["epoch"]) for r in rows] == [("3", "1"), ("3", "2")]
    assert all(float(r["epoch_cpu_s"]) > 0 for r in rows)
    assert float(rows[1]["cpu_s"]) == pytest.approx(float(rows[0]["epoch_cpu_s"]) + float(rows[1]["epoch_cpu_s"]))
    assert script.main(["--seed", "3", "--epochs", "1", *tiny]) == 2
    assert "already has rows of seed 3" in capsys.readouterr().err
    assert len(out.read_text().splitlines()) == 3  # nothing lost
    assert script.main(["--seed", "3", "--epochs", "1", "--replace", *tiny]) == 0
    assert script.seeds_in(out) == {3} and len(out.read_text().splitlines()) == 2
    assert script.main(["--seed", "4", "--epochs", "0", *tiny]) == 2
    assert list(tmp_path.glob("SB3-*")) == []  # SB3's default logger would leave a folder per learn()
