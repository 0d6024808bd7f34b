"""A chain that continues another run's (the registry's ``needs``: ``phase23-*`` after
``phase1-*``): the same transfer, seeds and metrics as one run of the whole chain, the chain's
counters going on from the needed run's, and a needed run trained otherwise refused by name."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from tactile_rl.families.base import Job, MemoryRecorder, StopPointReached
from tactile_rl.families.checkpoint import read_checkpoint as read_checkpoint_file
from tactile_rl.families.curricula import experiment
from tactile_rl.families.curricula import policy as net
from tactile_rl.families.curricula.ppo import (
    ChainState,
    _chain_start,
    _Phase,
    build_model,
    make_env,
    read_continuation,
    save_checkpoint,
    stream_seed,
    train_chain,
)
from tactile_rl.families.curricula.settings import (
    CURRICULA,
    CurriculaSettings,
    check_continues,
    check_needs,
    continuation_difference,
)
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry
from tests.families.curricula.test_ppo import comparable

REGISTRY = load_registry(PACKAGED_REGISTRY)
SEED = 3
TWO_CHUNKS: dict[str, Any] = {"n_steps": 16, "batch_size": 16, "evals_per_phase": 2}
"""The tiny budget with two chunks per phase: every phase reseeds and checkpoints mid-phase."""
SHORT_PHASE1: dict[str, Any] = {**TWO_CHUNKS, "timesteps": {"reach": 16, "reach_hold": 16, "grasp": 32, "pick_place": 32}}
"""Two chunks in Grasp and Pick-and-Place, one 16-step rollout each in Reach and Reach-Hold (which
run twice in the test: in the whole chain and in phase 1)."""


def resolved(exp: str, budget: str = "tiny", **changes: Any) -> CurriculaSettings:
    settings = REGISTRY.resolve_settings(REGISTRY.experiments[exp], "chain", budget)
    return dataclasses.replace(settings, **changes)


def run_job(exp: str, settings: CurriculaSettings, run_dir: Path, *, needs: dict[str, Path | None] | None = None,
            resume_from: Path | None = None, stop_at: int | None = None) -> MemoryRecorder:
    """One run through the family's entry point, as a worker calls it."""
    rec = MemoryRecorder()
    job = Job(experiment=exp, family="curricula", task="chain", seed=SEED, budget="tiny", settings=settings,
              run_dir=run_dir, cache_dir=run_dir.parent / "_cache", resume_from=resume_from,
              needs=needs or {}, stop_at=stop_at)
    experiment.run(job, rec)
    return rec


def last_checkpoint(rec: MemoryRecorder) -> Path:
    return [p for kind, p in rec.artifacts if kind == "checkpoint"][-1]


def fake_needed(path: Path, settings: CurriculaSettings, *, chunks_done: int = 1,
                seed: int = SEED, **state: Any) -> Path:
    """A checkpoint that ends ``settings``' chain (Reach-Hold, one chunk at tiny) without
    training: a fresh Reach-Hold model and the counters given."""
    venv = DummyVecEnv([lambda: make_env("reach_hold", settings.curriculum, settings.dropout_p)])
    model = build_model(settings, "reach_hold", venv, seed=stream_seed(seed, 1, 0), chain_timesteps_before=32)
    model.num_timesteps = 32
    chain = ChainState(phase_index=len(settings.phases) - 1, chunks_done=chunks_done,
                       chain_timesteps_before=32, **state)
    written = save_checkpoint(path, model, None, chain, settings, seed)
    venv.close()
    return written


# --- the registry ------------------------------------------------------------------------


@pytest.mark.parametrize("curriculum", CURRICULA)
def test_phase23_is_the_whole_chain_after_phase1_at_every_budget(curriculum: str) -> None:
    exp = REGISTRY.experiments[f"phase23-{curriculum}"]
    assert exp.needs == (f"phase1-{curriculum}",) and exp.groups == ("phase23",) and not exp.in_group
    assert exp.tasks == ("chain",)
    for budget in REGISTRY.budgets:
        ours = resolved(exp.id, budget)
        needed = resolved(f"phase1-{curriculum}", budget)
        whole = resolved(curriculum, budget)
        assert ours.phases == ("grasp", "pick_place")
        # the whole chain's settings (Table 4's random values included), the phase-1 study's vec_env
        assert ours == dataclasses.replace(whole, phases=ours.phases, vec_env=needed.vec_env)
        check_continues(needed, ours)  # the phase-1 run trains Reach and Reach-Hold as the chain would
        check_needs("chain", ours, {f"phase1-{curriculum}": needed})
    assert REGISTRY.groups()["phase23"] == ["phase23-all", "phase23-random", "phase23-developed"]
    assert not {"phase23-all", "phase23-random", "phase23-developed"} & set(REGISTRY.groups()["curricula"])


# --- what may differ, and what is refused -----------------------------------------------


def test_only_what_the_needed_run_never_reads_may_differ() -> None:
    needed, ours = resolved("phase1-random"), resolved("phase23-random")
    assert needed.ent_coef["grasp"] != ours.ent_coef["grasp"]  # random's Table 4 value: phase 2 only
    assert continuation_difference(needed, ours) is None
    assert continuation_difference(dataclasses.replace(needed, vec_env="subproc"), ours) is None
    # another entropy decay window matters only where its phase is one the needed run trains
    assert continuation_difference(dataclasses.replace(needed, ent_decay_steps=(5, 9)), ours) is None
    # a checkpoint written before solver_iterations existed reads as its neutral value (50)
    old = dataclasses.asdict(needed)
    del old["solver_iterations"]
    assert continuation_difference(old, ours) is None


@pytest.mark.parametrize(
    ("change", "named"),
    [
        ({"hold_penalty": "velocity"}, "hold_penalty = 'velocity' there, 'displacement' here"),
        ({"learning_rate": {"reach": 1e-3, "reach_hold": 1e-4, "grasp": 5e-5, "pick_place": 1e-4}},
         "learning_rate.reach = 0.001 there, 0.0003 here"),
        ({"timesteps": {"reach": 64, "reach_hold": 32, "grasp": 32, "pick_place": 32}},
         "timesteps.reach = 64 there, 32 here"),
        ({"n_envs": 2, "batch_size": 64}, "n_envs = 2 there, 1 here"),
        ({"ent_decay_phase": "reach_hold"}, "ent_decay_phase = 'reach_hold' there, 'pick_place' here"),
        ({"phases": ("reach", "grasp")}, "phases = ['reach', 'grasp'] there, ['grasp', 'pick_place'] here"),
        ({"curriculum": "all"}, "curriculum = 'all' there, 'developed' here"),
    ],
)
def test_a_needed_run_trained_otherwise_is_refused_naming_the_first_field(change: dict[str, Any], named: str) -> None:
    needed, ours = dataclasses.replace(resolved("phase1-developed"), **change), resolved("phase23-developed")
    with pytest.raises(ValueError) as refused:
        check_continues(needed, ours, needed_name="phase1-developed")
    message = str(refused.value)
    assert named in message and message.startswith("phase1-developed did not train its phases")
    assert "\n" not in message


def test_a_run_continues_one_needed_run_and_its_final_checkpoint_only(tmp_path: Path) -> None:
    s = resolved("phase23-developed")
    with pytest.raises(ValueError, match="continues the chain of one run it needs, not 2"):
        check_needs("chain", s, {"a": resolved("phase1-developed"), "b": resolved("phase1-developed")})
    with pytest.raises(ValueError, match="needs 2: a, b"):
        run_job("phase23-developed", s, tmp_path / "two", needs={"a": tmp_path / "x", "b": tmp_path / "y"})
    with pytest.raises(ValueError, match="whose run recorded no checkpoint"):
        run_job("phase23-developed", s, tmp_path / "none", needs={"phase1-developed": None})
    # a mid-phase checkpoint of the needed run (a fallback after a damaged final one) is no chain's end
    mid = fake_needed(tmp_path / "mid", resolved("phase1-developed", **TWO_CHUNKS), chunks_done=1)
    with pytest.raises(ValueError, match=r"does not end its chain: it stands in phase reach_hold after chunk 1 "
                                         r"\(the chain ends after chunk 2 of reach_hold\)"):
        read_continuation(mid, resolved("phase23-developed", **TWO_CHUNKS), SEED, "phase1-developed")
    other_seed = fake_needed(tmp_path / "seed", resolved("phase1-developed"), seed=SEED + 1)
    with pytest.raises(ValueError, match=f"belongs to seed {SEED + 1}, this run is seed {SEED}"):
        read_continuation(other_seed, s, SEED)


def test_the_run_fails_in_one_line_naming_the_field_a_phase1_run_differs_in(tmp_path: Path) -> None:
    needed = fake_needed(tmp_path / "needed", resolved("phase1-developed", hold_penalty="velocity"))
    with pytest.raises(ValueError) as refused:
        run_job("phase23-developed", resolved("phase23-developed"), tmp_path / "run",
                needs={"phase1-developed": needed})
    message = str(refused.value)
    assert message.startswith(f"phase1-developed ({needed}) did not train its phases as this chain would have: "
                              "hold_penalty = 'velocity' there, 'displacement' here")
    assert "\n" not in message
    assert not (tmp_path / "run").exists()  # refused before anything was written


# --- the transfer into Grasp -------------------------------------------------------------


@pytest.mark.parametrize("curriculum", ["all", "developed"])
def test_grasp_enters_from_the_needed_reach_hold_model_by_table_4(tmp_path: Path, curriculum: str) -> None:
    needed_settings, s = resolved(f"phase1-{curriculum}"), resolved(f"phase23-{curriculum}")
    path = fake_needed(tmp_path / "needed", needed_settings, train_s_before=5.0, phase_train_s=2.0,
                       train_cpu_before=4.0, phase_train_cpu_s=1.5)
    continuation = read_continuation(path, s, SEED)
    assert continuation.before == ("reach", "reach_hold") and continuation.previous.phase == "reach_hold"
    state, previous, payload = _chain_start(s, SEED, None, continuation)
    assert payload is None and previous is continuation.previous
    # the counters go on from the needed run's totals
    assert (state.phase_index, state.chunks_done, state.chain_timesteps_before) == (0, 0, 64)
    assert (state.train_s_before, state.train_cpu_before) == (7.0, 5.5)
    rec = MemoryRecorder()
    phase = _Phase(s, 0, SEED, state, previous, None, rec, "cpu", [], continuation.before)
    assert phase.chain_index == 2  # Grasp's index in the whole chain: its seeds are the whole chain's
    model, envs = phase.opened()
    try:
        reach_hold = read_checkpoint_file(path).tensors["policy"]
        fresh = build_model(s, "grasp", envs.train, stream_seed(SEED, 2, 0), 64).policy.state_dict()
        own = model.policy.state_dict()
        for key, value in own.items():
            if key.startswith(net.PI_KEYS + net.VF_KEYS):  # both heads reset: the fresh model's own
                assert th.equal(value, fresh[key]), key
            elif key.startswith("features_extractor.") and not (
                    curriculum == "developed" and key == "features_extractor.vector.0.weight"):
                assert th.equal(value, reach_hold[key]), key  # the feature extractor kept
        assert float(model.policy.log_std.detach().abs().max()) == 0.0  # log σ := 0
        # developed: touch, ultrasonic and object position (vector 19:27) switched on, their weights zeroed
        first = own["features_extractor.vector.0.weight"]
        if curriculum == "developed":
            assert float(first[:, 19:27].abs().max()) == 0.0
            assert th.equal(first[:, :19], reach_hold["features_extractor.vector.0.weight"][:, :19])
        # the CNN unfrozen on transfer (developed: frozen until the camera comes on in Pick-and-Place)
        assert net.cnn_is_frozen(model.policy) == (curriculum == "developed")
        # a new VecNormalize, observations and rewards, clip 10 (Reach-Hold had none to seed it)
        assert envs.normalizer is not None and envs.normalizer.norm_reward
        assert envs.normalizer.clip_obs == envs.normalizer.clip_reward == 10.0
        assert envs.normalizer.obs_rms["vector"].count < 1e-3 and envs.normalizer.ret_rms.count < 1e-3
        assert rec.rows == [(64, "grasp/entered", 1.0, rec.rows[0][3])]
    finally:
        phase.close()


# --- the strongest check: phase1 + phase23 = one run of the whole chain -------------------


def test_phase1_then_phase23_trains_what_one_run_of_the_whole_chain_trains(tmp_path: Path) -> None:
    whole_settings = resolved("developed", **SHORT_PHASE1)
    needed_settings = resolved("phase1-developed", **SHORT_PHASE1)
    ours = resolved("phase23-developed", **SHORT_PHASE1)
    whole = run_job("developed", whole_settings, tmp_path / "whole")
    phase1 = run_job("phase1-developed", needed_settings, tmp_path / "phase1")
    needs: dict[str, Path | None] = {"phase1-developed": last_checkpoint(phase1)}
    # phase23 in three attempts, as the runner would resume it: stopped inside Grasp (after its
    # first chunk, at 32 + 16), at the Grasp → Pick-and-Place boundary (64), then to its end
    frames: list[pd.DataFrame] = []
    resume: Path | None = None
    for stop_at in (48, 64, None):
        rec = MemoryRecorder()
        run_dir = tmp_path / "phase23"
        job = Job(experiment="phase23-developed", family="curricula", task="chain", seed=SEED, budget="tiny",
                  settings=ours, run_dir=run_dir, cache_dir=tmp_path / "_cache", resume_from=resume,
                  needs=needs, stop_at=stop_at)
        if stop_at is None:
            experiment.run(job, rec)
        else:
            with pytest.raises(StopPointReached) as stopped:
                experiment.run(job, rec)
            assert stopped.value.mark == stop_at
        frames.append(rec.frame())
        resume = last_checkpoint(rec)
    phase23 = pd.concat(frames, ignore_index=True)
    assert resume is not None

    # every metric but wall-clock, CPU and checkpoint sizes, at the same steps in the same order:
    # Reach and Reach-Hold from phase1, Grasp and Pick-and-Place (success, rewards, reward terms,
    # losses, KL, gradient norms, chain/timesteps, chain/phase_index …) from phase23
    split = pd.concat([phase1.frame(), phase23], ignore_index=True)
    pd.testing.assert_frame_equal(comparable(whole.frame()), comparable(split))
    assert {"grasp/entered", "grasp/success_rate", "pick_place/policy_loss", "pick_place/terms/grasp"} <= set(
        phase23["key"])
    steps = phase23.query("key == 'chain/timesteps'")["value"].tolist()
    assert steps == [48.0, 64.0, 80.0, 96.0]  # going on from phase1's 32
    assert phase23.query("key == 'chain/phase_index'")["value"].tolist() == [2.0, 2.0, 3.0, 3.0]

    # the final weights, VecNormalize statistics and counters are the whole chain's
    a = read_checkpoint_file(last_checkpoint(whole))
    b = read_checkpoint_file(resume)
    assert a.tensors["policy"].keys() == b.tensors["policy"].keys()
    assert all(th.equal(a.tensors["policy"][k], b.tensors["policy"][k]) for k in a.tensors["policy"])
    # VecNormalize's statistics and NumPy's RNG state at the end (every array of the file)
    assert a.arrays.keys() == b.arrays.keys() and any(k.startswith("vecnorm/") for k in a.arrays)
    assert all((a.arrays[k] == b.arrays[k]).all() for k in a.arrays)
    assert a.meta["num_timesteps"] == b.meta["num_timesteps"]
    assert a.meta["chain"]["chain_timesteps_before"] == b.meta["chain"]["chain_timesteps_before"] == 64
    assert b.meta["continues"] == ["reach", "reach_hold"] and "continues" not in a.meta
    # the phases' final models are kept in the run that trained them
    assert sorted(p.name for p in (tmp_path / "phase23").glob("phase_*.ckpt")) == [
        "phase_grasp.ckpt", "phase_pick_place.ckpt"]


def test_the_chains_time_axes_count_the_needed_runs_training(tmp_path: Path) -> None:
    """Figure 4's offset: chain/train_s and chain/train_cpu_s of a continuing run start from
    the needed run's totals, as one run of the whole chain adds its phases' seconds. (And the
    registry's random runs, as they are at tiny, equal the whole random chain.)"""
    # random: its phase-1 run lacks the chain's Table 4 values for Grasp and Pick-and-Place,
    # which its training never reads, so the registry's own settings continue it
    phase1 = run_job("phase1-random", resolved("phase1-random"), tmp_path / "phase1")
    first = phase1.frame().drop_duplicates("key", keep="last").set_index("key")["value"]
    phase23 = run_job("phase23-random", resolved("phase23-random"), tmp_path / "phase23",
                      needs={"phase1-random": last_checkpoint(phase1)})
    rows = phase23.frame()

    def values(key: str) -> list[float]:
        return rows.loc[rows["key"] == key, "value"].tolist()

    grasp_s, place_s = values("grasp/train_s")[-1], values("pick_place/train_s")[-1]
    grasp_cpu, place_cpu = values("grasp/train_cpu_s")[-1], values("pick_place/train_cpu_s")[-1]
    assert values("chain/train_s") == [first["chain/train_s"] + grasp_s, first["chain/train_s"] + grasp_s + place_s]
    assert values("chain/train_cpu_s") == [first["chain/train_cpu_s"] + grasp_cpu,
                                           first["chain/train_cpu_s"] + grasp_cpu + place_cpu]
    assert first["chain/train_s"] > 0 and first["chain/train_cpu_s"] > 0
    assert values("chain/timesteps") == [first["chain/timesteps"] + 32, first["chain/timesteps"] + 64] == [96, 128]
    assert phase23.last_progress is not None and phase23.last_progress[:2] == (128, 128)  # the whole chain's
    whole = run_job("random", resolved("random"), tmp_path / "whole")
    split = pd.concat([phase1.frame(), rows], ignore_index=True)
    pd.testing.assert_frame_equal(comparable(whole.frame()), comparable(split))


def test_a_continuing_runs_checkpoint_resumes_only_with_the_same_needs(tmp_path: Path) -> None:
    needed = fake_needed(tmp_path / "needed", resolved("phase1-developed"))
    s = resolved("phase23-developed")
    rec = MemoryRecorder()
    train_chain(s, SEED, rec, tmp_path / "run", continue_from=needed, stop_after_chunks=1)
    own = last_checkpoint(rec)
    with pytest.raises(ValueError, match=r"continues a chain after \['reach', 'reach_hold'\], this run after "
                                         r"no phases"):
        train_chain(s, SEED, MemoryRecorder(), tmp_path / "run", resume_from=own)


def test_a_phase23_whose_phase1_trained_otherwise_is_refused_when_the_registry_loads(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from tactile_rl.cli import main

    shipped = PACKAGED_REGISTRY.read_text(encoding="utf-8")
    old = 'settings = { curriculum = "developed", phases = ["reach", "reach_hold"], vec_env = "dummy" }'
    assert shipped.count(old) == 1  # phase1-developed's line
    bad = tmp_path / "experiments.toml"
    bad.write_text(shipped.replace(old, old[:-2] + ', hold_penalty = "velocity" }'), encoding="utf-8")
    assert main(["--experiments", str(bad), "list"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "experiment 'phase23-developed'" in line
    assert "phase1-developed did not train its phases as this chain would have: hold_penalty = 'velocity'" in line
