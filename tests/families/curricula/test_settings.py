"""Curricula settings: Table 4's defaults, the registry's budgets, and bad input refused at load."""

from __future__ import annotations

import dataclasses
import sqlite3
from pathlib import Path

import pytest

from tactile_rl.cli import main
from tactile_rl.families.curricula.settings import PHASES, CurriculaSettings
from tactile_rl.specs import PACKAGED_REGISTRY, SpecError, load_registry


def test_defaults_are_table_4() -> None:
    s = CurriculaSettings()
    assert (s.n_envs, s.n_eval_envs, s.n_steps, s.batch_size) == (96, 30, 512, 256)
    assert (s.gamma, s.gae_lambda, s.clip_range, s.max_grad_norm) == (0.99, 0.95, 0.2, 0.5)
    assert s.normalize == {"reach": "none", "reach_hold": "none", "grasp": "new", "pick_place": "seed_obs"}
    assert s.cnn_trainable == {"reach": False, "reach_hold": False, "grasp": True, "pick_place": True}
    assert s.head_reset == {"reach": "none", "reach_hold": "value", "grasp": "both", "pick_place": "value"}
    assert s.lr_warmup == {"reach": 0.0, "reach_hold": 0.0, "grasp": 0.1, "pick_place": 0.1}
    assert s.ent_decay_phase == "pick_place" and s.ent_decay_steps == (7_500_000, 12_500_000)
    assert sum(s.timesteps.values()) == 16_500_000


def test_budgets_and_scratch_match_the_chains_length() -> None:
    registry = load_registry(PACKAGED_REGISTRY)
    for budget in ("tiny", "small", "paper"):
        chain = registry.resolve_settings(registry.experiments["all"], "chain", budget)
        scratch = registry.resolve_settings(registry.experiments["scratch"], "pick_place", budget)
        assert scratch.phases == ("pick_place",)
        assert scratch.timesteps["pick_place"] == sum(chain.timesteps[p] for p in chain.phases)
    small = registry.resolve_settings(registry.experiments["developed"], "chain", "small")
    assert small.timesteps["reach"] == 500_000


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"phases": ("grasp", "reach")}, "out of the chain's order"),
        ({"phases": ("reach", "reach")}, "out of the chain's order"),
        ({"phases": ("reach", "lift")}, "unknown phase 'lift'"),
        ({"phases": ()}, "phases is empty"),
        ({"timesteps": {"reach": 0, "reach_hold": 1, "grasp": 1, "pick_place": 1}}, "timesteps.reach = 0"),
        ({"timesteps": {"reach": 5, "reach_hold": 1, "grasp": -3, "pick_place": 1}}, "timesteps.grasp = -3"),
        ({"n_envs": 0}, "n_envs = 0"),
        ({"target_kl": {"reach": 0.0, "reach_hold": 0.15, "grasp": 0.15, "pick_place": 0.15}},
         r"target_kl.reach = 0.0: must be > 0"),
        ({"target_kl": {"reach": 0.05, "reach_hold": 0.15, "grasp": -0.1, "pick_place": 0.15}},
         r"target_kl.grasp = -0.1: must be > 0"),
        ({"target_kl": {"reach": float("nan"), "reach_hold": 0.15, "grasp": 0.15, "pick_place": 0.15}},
         r"target_kl.reach = nan"),
        ({"n_envs": 3, "n_steps": 100, "batch_size": 64},
         r"the rollout n_steps × n_envs = 100 × 3 = 300 is not a multiple of batch_size = 64 "
         r"\(every epoch would end on a truncated minibatch of 44\)"),
        ({"batch_size": 1}, "batch_size = 1: must be > 1"),
        ({"solver_iterations": 0}, "solver_iterations = 0: must be > 0"),
    ],
)
def test_bad_settings_name_what_is_wrong(changes: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        CurriculaSettings(**changes)  # type: ignore[arg-type]


def test_a_phase_left_out_of_the_chain_may_have_zero_timesteps() -> None:
    s = CurriculaSettings(phases=("pick_place",), timesteps={p: 0 for p in PHASES[:3]} | {"pick_place": 5})
    assert s.phases == ("pick_place",)


REGISTRY = (Path(PACKAGED_REGISTRY).read_text())


@pytest.mark.parametrize(
    ("replace", "message"),
    [
        ('settings = { curriculum = "developed" }',
         'settings = { curriculum = "developed", phases = ["grasp", "reach"] }'),
        ('settings = { curriculum = "developed" }',
         'settings = { curriculum = "developed", phases = ["reach", "carry"] }'),
        ('settings = { curriculum = "developed" }',
         'settings = { curriculum = "developed", timesteps = { grasp = 0 } }'),
        ('settings = { curriculum = "developed" }', 'settings = { curriculum = "evolved" }'),
    ],
    ids=["order", "unknown-phase", "zero-timesteps", "unknown-curriculum"],
)
def test_registry_faults_exit_2_at_load_and_leave_the_store(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, replace: str, message: str) -> None:
    assert replace in REGISTRY
    bad = tmp_path / "bad.toml"
    bad.write_text(REGISTRY.replace(replace, message))
    db = tmp_path / "results.db"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE keep (x)")
    con.execute("INSERT INTO keep VALUES (1)")
    con.commit()
    con.close()
    before = db.read_bytes()
    with pytest.raises(SpecError):
        load_registry(bad)
    code = main(["--experiments", str(bad), "--db", f"sqlite:///{db}", "run", "developed",
                 "--budget", "tiny"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1
    assert "developed" in err
    assert db.read_bytes() == before


def test_table_4_sizes_at_every_budget_divide_into_minibatches() -> None:
    registry = load_registry(PACKAGED_REGISTRY)
    for budget in ("tiny", "small", "paper"):
        for exp in ("all", "random", "developed", "scratch"):
            task = registry.experiments[exp].tasks[0]
            s = registry.resolve_settings(registry.experiments[exp], task, budget)
            assert (s.n_steps * s.n_envs) % s.batch_size == 0 and min(s.target_kl.values()) > 0


@pytest.mark.parametrize(
    ("added", "message"),
    [
        ("n_envs = 7\nbatch_size = 1_024\n",
         "the rollout n_steps × n_envs = 512 × 7 = 3584 is not a multiple of batch_size = 1024 "
         "(every epoch would end on a truncated minibatch of 512)"),
        ("n_envs = 8\nn_steps = 100\n", "the rollout n_steps × n_envs = 100 × 8 = 800 is not a multiple of batch_size = 256"),
        ("n_envs = 8\ntarget_kl = { reach = 0.0, reach_hold = 0.15, grasp = 0.15, pick_place = 0.15 }\n",
         "target_kl.reach = 0.0: must be > 0"),
    ],
    ids=["n_envs-vs-batch", "short-rollout-vs-batch", "target_kl-zero"],
)
def test_ppo_sizes_and_target_kl_refused_at_load_by_the_cli(
        capsys: pytest.CaptureFixture[str], tmp_path: Path, added: str, message: str) -> None:
    """The small budget given 7 envs and minibatches of 1,024, rollouts of 100 steps (SB3
    would warn and train on a truncated minibatch every epoch), or a target KL of 0: `trl
    list` and `trl run` refuse the registry at load with the reason, one line, exit 2."""
    small = REGISTRY.index("[families.curricula.budgets.small]")
    assert REGISTRY[small:].count("\nn_envs = 8\n") == 1
    bad = tmp_path / "bad.toml"
    bad.write_text(REGISTRY[:small] + REGISTRY[small:].replace("\nn_envs = 8\n", "\n" + added))
    db = tmp_path / "results.db"
    for argv in (["list"], ["run", "developed", "--budget", "small", "--seeds", "1"]):
        code = main(["--experiments", str(bad), "--db", f"sqlite:///{db}", *argv])
        err = capsys.readouterr().err
        assert code == 2 and err.startswith("error: ") and err.count("\n") == 1, err
        # a rule across fields names the first experiment it fails; a value outside its declared
        # range (target_kl > 0) already the budget table that holds it
        where = "families.curricula.budgets.small: " if "target_kl" in added else "experiment 'all', budget small"
        assert message in err and where in err
    assert not db.exists()


STORED_HASHES = {"phase1-developed": "ee3479fe952b", "phase1-all": "6616eb6fdcff",
                 "phase1-random": "0743c780d231", "reach96-2m": "16703ebebbde"}
"""The settings hashes under which the phase-1 study's runs are stored (paper, seed 0),
queued before ``solver_iterations`` existed."""


def test_a_field_added_at_its_neutral_value_keeps_the_stored_runs_keys() -> None:
    registry = load_registry(PACKAGED_REGISTRY)
    for experiment, stored in STORED_HASHES.items():
        key = registry.expand([experiment], [0], "paper")[-1]
        assert key.settings["solver_iterations"] == 50
        # A new field enters CurriculaSettings.HASH_NEUTRAL with the value that reproduces the
        # code before it, or the change says that stored runs will be queued anew.
        assert key.settings_hash == stored, experiment
        cheaper = dataclasses.replace(key, settings={**key.settings, "solver_iterations": 20})
        assert cheaper.settings_hash != stored  # another value is other settings
    from tactile_rl.families.curricula.world import SOLVER_ITERATIONS

    assert CurriculaSettings().solver_iterations == SOLVER_ITERATIONS == CurriculaSettings.HASH_NEUTRAL[
        "solver_iterations"] == 50  # PyBullet's own default, which every measured run used
