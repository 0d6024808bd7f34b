"""The agent check on FetchPush (issue 15 part 1): the peer task's env, the registry
experiment ``fetchpush`` at the paper's layout, a tiny run of it through the runner, the
tactile report's own tables and figures blind to it, and its ``fetchpush`` analysis on that
store (``trl report … --only fetchpush``)."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tactile_rl.cli import main
from tactile_rl.families.tactile import FAMILY, paper
from tactile_rl.families.tactile.envs import make_env
from tactile_rl.specs import PACKAGED_REGISTRY, SpecError, load_registry
from tactile_rl.store import Store

# --- the registry -----------------------------------------------------------------------


def test_fetchpush_is_the_papers_per_epoch_layout_at_gamma_0_98_and_t_50() -> None:
    registry = load_registry(PACKAGED_REGISTRY)
    exp = registry.experiments["fetchpush"]
    assert (exp.family, exp.tasks, exp.in_group) == ("tactile", ("FetchPush",), False)
    assert "fetchpush" not in registry.groups()["tactile"]  # `trl run tactile` leaves it out
    ours = registry.resolve_settings(exp, "FetchPush", "paper")
    assert (ours.condition, ours.gamma, ours.max_episode_steps, ours.epochs) == ("E1", 0.98, 50, 20)
    assert ours.gamma == pytest.approx(1 - 1 / ours.max_episode_steps)  # baselines' γ = 1 − 1/T
    assert (ours.workers, ours.rollouts_per_worker, ours.cycles, ours.batches_per_cycle,
            ours.batch_size, ours.test_rollouts, ours.replay) == (19, 2, 50, 40, 256, 10, "per_worker")
    # Everything else is what an E1 paper run of the hand uses, the paper's agent.
    hand = registry.resolve_settings(registry.experiments["E1"], "BlockRotateXYZ", "paper")
    assert dataclasses.replace(ours, epochs=hand.epochs, gamma=0.99, max_episode_steps=100) == hand
    assert registry.resolve_settings(exp, "FetchPush", "tiny").epochs == 2


def test_the_family_knows_fetchpush_beside_the_papers_four_tasks() -> None:
    assert FAMILY.tasks == (*paper.TASKS, "FetchPush", "FetchReach")
    assert paper.TASKS == ("Egg", "BlockRotateXYZ", "PenRotate", "Block")  # the report's rows


def test_an_experiment_with_touch_on_fetchpush_fails_when_the_registry_loads(tmp_path: Path) -> None:
    path = tmp_path / "experiments.toml"
    budgets = "".join(f"[families.tactile.budgets.{b}]\nepochs = 1\n" for b in ("tiny", "small", "paper"))
    path.write_text('schema = 1\n[families.tactile]\ntitle = "t"\n' + budgets + '[[experiments]]\nid = "x"\n'
                    'family = "tactile"\ntasks = ["FetchPush"]\nsettings = { condition = "E2" }\n')
    with pytest.raises(SpecError, match=r"experiment 'x', budget tiny, task FetchPush: FetchPush has no "
                                        r"touch sensors, so E1 \(no sensors\) is its only condition; got 'E2'"):
        load_registry(path)


# --- the env ----------------------------------------------------------------------------


def test_make_env_fetchpush_is_the_plain_fetch_env_seeded_as_the_hand_envs() -> None:
    env = make_env("FetchPush", "E1", seed=0)
    space = env.observation_space
    assert {k: space[k].shape for k in ("observation", "achieved_goal", "desired_goal")} == {  # type: ignore[index]
        "observation": (25,), "achieved_goal": (3,), "desired_goal": (3,)}
    assert env.action_space.shape == (4,)
    again = make_env("FetchPush", "E1", seed=0)
    other = make_env("FetchPush", "E1", seed=1)
    truncated = []
    for step in range(50):
        action = env.action_space.sample()
        assert np.array_equal(action, again.action_space.sample())  # the action space seeded too
        obs, reward, terminated, trunc, info = env.step(action)
        obs_again, *_ = again.step(action)
        np.testing.assert_array_equal(obs["observation"], obs_again["observation"])
        if step == 0:
            assert not np.array_equal(obs["desired_goal"], other.step(action)[0]["desired_goal"])
        assert reward == env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)  # type: ignore[attr-defined]
        assert not terminated and "is_success" in info
        truncated.append(trunc)
    assert truncated == [False] * 49 + [True]  # T = 50, FetchPush's own limit


def test_make_env_refuses_touch_on_fetchpush_in_one_line() -> None:
    with pytest.raises(ValueError) as error:
        make_env("FetchPush", "E2")
    assert str(error.value) == "FetchPush has no touch sensors, so E1 (no sensors) is its only condition; got 'E2'"
    assert "\n" not in str(error.value)


def test_a_fetchpush_run_resumes_from_its_checkpoint_bit_for_bit(tmp_path: Path) -> None:
    import functools

    from tactile_rl.families.base import MemoryRecorder
    from tactile_rl.families.tactile.agent import train

    registry = load_registry(PACKAGED_REGISTRY)
    settings = dataclasses.replace(registry.resolve_settings(registry.experiments["fetchpush"], "FetchPush", "tiny"),
                                   epochs=3)
    env_fn = functools.partial(make_env, "FetchPush", "E1", max_episode_steps=settings.max_episode_steps)
    whole, parts = MemoryRecorder(), MemoryRecorder()
    train(env_fn, settings, 0, whole, tmp_path / "whole")
    train(env_fn, settings, 0, parts, tmp_path / "parts", stop_after_epochs=2)
    checkpoint = [path for kind, path in parts.artifacts if kind == "checkpoint"][-1]
    train(env_fn, settings, 0, parts, tmp_path / "parts", resume_from=checkpoint)
    keys = ["test/success_rate", "test/mean_q", "train/critic_loss", "train/actor_loss", "train/timesteps"]
    frames = [f[f["key"].isin(keys)][["step", "key", "value"]].reset_index(drop=True)
              for f in (whole.frame(), parts.frame())]
    assert len(frames[0]) == 3 * len(keys)
    pd.testing.assert_frame_equal(frames[0], frames[1])


# --- a tiny run through the runner, the report, the analysis ----------------------------


@dataclasses.dataclass(frozen=True)
class TinyStore:
    db: str
    tmp: Path
    tables_before: list[dict[str, object]]
    """The tactile tables of the store before the fetchpush run (JSON rows)."""
    figures_before: list[str]


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TinyStore]:
    """A store with one tiny E1 run on Egg, the tactile report of it, then one tiny fetchpush run."""
    tmp = tmp_path_factory.mktemp("fetchpush")
    db = f"sqlite:///{tmp / 'results.db'}"
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(tmp)
        assert main(["--db", db, "run", "E1", "--task", "Egg", "--budget", "tiny", "--seeds", "1"]) == 0
        tables, figures = _report(db, tmp / "before")
        assert main(["--db", db, "run", "fetchpush", "--budget", "tiny", "--seeds", "1"]) == 0
        yield TinyStore(db, tmp, tables, figures)


def _report(db: str, figures: Path) -> tuple[list[dict[str, object]], list[str]]:
    """The tactile tables (JSON) and the names of the figures the report writes."""
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["--db", db, "report", "tables", "--family", "tactile", "--format", "json"]) == 0
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["--db", db, "report", "figures", "--family", "tactile", "--out", str(figures),
                     "--format", "svg"]) == 0
    return json.loads(out.getvalue()), sorted(p.name for p in figures.glob("*.svg"))


def test_a_tiny_fetchpush_run_records_test_success_per_epoch(store: TinyStore) -> None:
    opened = Store.open(store.db, create=False)
    try:
        runs = opened.runs_frame(family="tactile")
        run = runs[runs["experiment"] == "fetchpush"].iloc[0]
        assert (run["task"], run["budget"], str(run["status"])) == ("FetchPush", "tiny", "done")
        assert (run["settings"]["gamma"], run["settings"]["max_episode_steps"]) == (0.98, 50)
        metrics = opened.metrics_frame([int(run["run_id"])], keys=["test/success_rate", "time/epoch_cpu_s"])
    finally:
        opened.close()
    success = metrics[metrics["key"].astype(str) == "test/success_rate"]
    assert list(success["step"]) == [0, 1]  # the tiny budget's 2 epochs
    assert success["value"].between(0.0, 1.0).all()
    assert (metrics[metrics["key"].astype(str) == "time/epoch_cpu_s"]["value"] > 0).all()


def test_the_tactile_report_of_a_store_with_fetchpush_runs_is_unchanged(store: TinyStore) -> None:
    after_tables, after_figures = _report(store.db, store.tmp / "after")
    assert [str(t["title"]).split(" — ")[0] for t in store.tables_before] == ["Table 4", "Table 5"]
    # the family's own tables and figures as before; the fetchpush analysis's after them
    assert after_tables[:2] == store.tables_before  # provenance too: experiments E1 · … · seeds 0
    assert after_tables[0]["provenance"] == f"experiments E1 · budget tiny · seeds 0 · store {store.db}"
    assert [str(t["title"]).split(" — ")[0] for t in after_tables[2:]] == ["FetchPush agent check (tiny)"] * 2
    assert '"FetchPush"' not in json.dumps(after_tables[:2])
    assert store.figures_before == ["tactile_fig4_success_rate_tiny.svg", "tactile_fig5_mean_q_tiny.svg"]
    assert after_figures == sorted([*store.figures_before, "tactile_fetchpush_tiny.svg"])


def test_the_fetchpush_analysis_draws_the_tiny_store(store: TinyStore, capsys: pytest.CaptureFixture[str]) -> None:
    figures = store.tmp / "only"
    assert main(["--db", store.db, "report", "figures", "--only", "fetchpush", "--out", str(figures),
                 "--format", "svg"]) == 0
    assert sorted(p.name for p in figures.iterdir()) == ["tactile_fetchpush_tiny.svg"]
    text = (figures / "tactile_fetchpush_tiny.svg").read_text()
    assert f"experiments fetchpush · budget tiny · seeds 0 · store {store.db} · code trl" in text
    assert "SB3's peer run (docs/results/tactile-fetchpush-sb3.csv) is at the paper's layout" in text
    capsys.readouterr()
    assert main(["--db", store.db, "report", "tables", "--only", "fetchpush", "--format", "json"]) == 0
    per_epoch, levels = json.loads(capsys.readouterr().out)
    rows = per_epoch["records"]
    assert [r["epoch"] for r in rows] == [1, 2] and {r["seeds"] for r in rows} == {1}
    assert rows[0]["baselines #591 (published)"] == pytest.approx(paper.FETCHPUSH_BASELINES_591[0])
    assert "SB3 median (peer)" not in rows[0]  # the peer ran the paper's layout, not tiny's
    assert levels["title"].startswith("FetchPush agent check (tiny) — the first epoch")
