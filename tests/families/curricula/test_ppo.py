"""PPO on the transfer chain: Table 4's per-phase settings, the chain's metrics and
checkpoints, bit-identical resume mid-phase and at a phase boundary, mismatch errors."""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv

from tactile_rl.families.base import MemoryRecorder
from tactile_rl.families.checkpoint import CheckpointError
from tactile_rl.families.checkpoint import read_checkpoint as read_checkpoint_file
from tactile_rl.families.curricula import policy as net
from tactile_rl.families.curricula.ppo import (
    ChainState,
    PhaseResult,
    _wrap_normalize,
    build_model,
    chunk_rollouts,
    entropy_coef,
    make_env,
    read_checkpoint,
    save_checkpoint,
    train_chain,
    warmup_lr,
)
from tactile_rl.families.curricula.settings import PHASES, CurriculaSettings, Phase
from tactile_rl.specs import PACKAGED_REGISTRY, load_registry


def tiny(**changes: object) -> CurriculaSettings:
    registry = load_registry(PACKAGED_REGISTRY)
    base = registry.resolve_settings(registry.experiments["developed"], "chain", "tiny")
    return dataclasses.replace(base, **changes)


TIME_KEYS = ("/train_s", "/train_cpu_s", "/fps", "/eval_s", "/checkpoint_s", "/checkpoint_bytes")
"""Measurements of this machine (wall-clock, CPU, file sizes holding them), not of the learning."""


def comparable(frame: pd.DataFrame) -> pd.DataFrame:
    """Metrics without the wall-clock ones, in logging order."""
    keep = ~frame["key"].str.endswith(TIME_KEYS)
    return frame.loc[keep, ["step", "key", "value"]].reset_index(drop=True)


def test_table_4_learning_rate_warm_up_and_entropy_decay() -> None:
    lr = warmup_lr(5e-5, 0.1)
    assert lr(1.0) == pytest.approx(5e-5 / 20)
    assert lr(0.95) == pytest.approx(5e-5 * (1 / 20 + 19 / 20 * 0.5))
    assert lr(0.9) == pytest.approx(5e-5) and lr(0.0) == pytest.approx(5e-5)
    assert warmup_lr(3e-4, 0.0)(1.0) == 3e-4
    window = (7_500_000, 12_500_000)
    assert entropy_coef(0.03, 7_000_000, window) == 0.03
    assert entropy_coef(0.03, 10_000_000, window) == pytest.approx(0.015)
    assert entropy_coef(0.03, 13_000_000, window) == 0.0
    assert entropy_coef(0.005, 10**9, None) == 0.005


def test_phases_split_into_whole_rollouts_and_evaluation_chunks() -> None:
    s = CurriculaSettings()
    reach = chunk_rollouts(s, "reach")  # 5e5 / (96 · 512) → 11 rollouts in 11 chunks ≤ 25
    assert sum(reach) == math.ceil(500_000 / (96 * 512)) == 11 and reach == [1] * 11
    place = chunk_rollouts(s, "pick_place")
    assert sum(place) == math.ceil(10_000_000 / (96 * 512)) and len(place) == 25
    assert max(place) - min(place) <= 1
    assert chunk_rollouts(tiny(), "grasp") == [1]


@pytest.mark.parametrize("phase", PHASES)
def test_each_phase_model_has_table_4_values(phase: Phase) -> None:
    s = CurriculaSettings(n_steps=16, batch_size=16)
    venv = DummyVecEnv([lambda: make_env(phase, "all", 0.15)])
    m = build_model(s, phase, venv, seed=0, chain_timesteps_before=0)
    assert m.n_epochs == s.n_epochs[phase] and m.target_kl == s.target_kl[phase]
    assert m.vf_coef == s.vf_coef[phase] and m.ent_coef == s.ent_coef[phase]
    eta0 = s.learning_rate[phase]
    assert m.lr_schedule(1.0) == pytest.approx(eta0 / 20 if phase in ("grasp", "pick_place") else eta0)
    assert m.ent_window == ((7_500_000, 12_500_000) if phase == "pick_place" else None)
    venv.close()


def test_vecnormalize_is_new_in_grasp_and_obs_seeded_in_pick_and_place() -> None:
    s = CurriculaSettings()
    raw = DummyVecEnv([lambda: make_env("grasp", "all", 0.15)])
    assert _wrap_normalize(raw, s, "reach", None) is None
    grasp = _wrap_normalize(raw, s, "grasp", None)
    assert grasp is not None and grasp.norm_obs_keys == ["vector"] and grasp.clip_obs == 10.0
    grasp.reset()
    for _ in range(5):
        grasp.step(np.array([grasp.action_space.sample()]))
    grasp.ret_rms.update(th.ones(3).numpy())
    previous = PhaseResult("grasp", {}, None, {"obs_rms": grasp.obs_rms, "ret_rms": grasp.ret_rms})
    place = _wrap_normalize(raw, s, "pick_place", previous)
    assert place is not None
    assert (place.obs_rms["vector"].mean == grasp.obs_rms["vector"].mean).all()
    assert place.obs_rms["vector"] is not grasp.obs_rms["vector"]
    assert place.ret_rms.count < 1e-3  # reward statistics reset
    raw.close()


def test_the_whole_chain_logs_every_phase_and_checkpoints(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    rec = MemoryRecorder()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    train_chain(tiny(), 0, rec, tmp_path)
    assert list((tmp_path / "tmp").glob("SB3-*")) == []  # no SB3-<time> log folder per learn call
    frame = rec.frame()
    keys = set(frame["key"])
    for phase in PHASES:
        for key in ("success_rate", "success_final_step", "mean_reward", "mean_length", "timesteps", "train_s",
                    "train_cpu_s", "fps", "learning_rate", "ent_coef", "approx_kl", "clip_fraction",
                    "epochs_run", "explained_variance", "grad_norm", "log_std", "policy_loss", "value_loss"):
            assert f"{phase}/{key}" in keys, (phase, key)
        assert any(k.startswith(f"{phase}/terms/") for k in keys)
        assert read_checkpoint_file(tmp_path / f"phase_{phase}.ckpt").meta["phase"] == phase
    # the reward terms' per-episode sums add up to the mean episode reward
    last = frame.drop_duplicates("key", keep="last").set_index("key")["value"]
    terms = sum(v for k, v in last.items() if str(k).startswith("pick_place/terms/"))
    assert terms == pytest.approx(last["pick_place/mean_reward"], rel=1e-4, abs=1e-3)
    # developed: entering grasp and pick-and-place is logged; chain time only grows
    assert {"reach_hold/entered", "grasp/entered", "pick_place/entered"} <= keys
    chain = frame[frame["key"] == "chain/timesteps"]["value"].tolist()
    assert chain == [32.0, 64.0, 96.0, 128.0]
    # the chain's training CPU time is the sum of the phases' (and positive)
    phase_cpu = [float(frame[frame["key"] == f"{p}/train_cpu_s"]["value"].iloc[-1]) for p in PHASES]
    chain_cpu = frame[frame["key"] == "chain/train_cpu_s"]["value"].tolist()
    assert all(c > 0 for c in phase_cpu)
    assert chain_cpu == pytest.approx(list(np.cumsum(phase_cpu)))
    assert [k for k, _ in rec.artifacts].count("checkpoint") == 4
    assert [k for k, _ in rec.artifacts].count("model") == 4
    # developed: the CNN stays frozen through grasp; grasp's new inputs start from zero
    reach = read_checkpoint_file(tmp_path / "phase_reach.ckpt").tensors["policy"]
    grasp = read_checkpoint_file(tmp_path / "phase_grasp.ckpt").tensors["policy"]
    cnn = [k for k in reach if k.startswith("features_extractor.cnn.")]
    assert cnn and all(th.equal(reach[k], grasp[k]) for k in cnn)
    new_cols = grasp["features_extractor.vector.0.weight"][:, 19:27].abs().max()
    assert float(new_cols) < 0.01 < float(reach["features_extractor.vector.0.weight"][:, 19:27].abs().max())


def _split_run(s: CurriculaSettings, tmp: Path, stops: list[int | None]) -> tuple[pd.DataFrame, Path]:
    frames = []
    resume = None
    for stop in stops:
        rec = MemoryRecorder()
        train_chain(s, 5, rec, tmp, resume_from=resume, stop_after_chunks=stop)
        frames.append(rec.frame())
        resume = [p for kind, p in rec.artifacts if kind == "checkpoint"][-1]
    assert resume is not None
    # the last two recorded checkpoints are left on disk, each under its own name
    left = sorted(tmp.glob("checkpoint-*"))
    assert left[-1] == resume and len(left) == 2 and all(p.suffix == ".ckpt" for p in left)
    return pd.concat(frames, ignore_index=True), resume


def test_a_killed_chain_resumes_mid_phase_and_at_a_boundary_bit_identically(tmp_path: Path) -> None:
    s = tiny(phases=("reach_hold", "grasp"), n_steps=16, batch_size=16, evals_per_phase=2,
             timesteps={"reach": 1, "reach_hold": 32, "grasp": 32, "pick_place": 1})
    whole, whole_ckpt = _split_run(s, tmp_path / "whole", [None])
    # stop after chunk 1 (mid reach-hold), after chunk 2 (the phase boundary), then finish
    parts, parts_ckpt = _split_run(s, tmp_path / "parts", [1, 1, None])
    pd.testing.assert_frame_equal(comparable(whole), comparable(parts))
    assert comparable(parts).duplicated(["step", "key"]).sum() == 0
    a, b = read_checkpoint_file(whole_ckpt), read_checkpoint_file(parts_ckpt)
    assert a.tensors["policy"].keys() == b.tensors["policy"].keys()
    assert all(th.equal(a.tensors["policy"][k], b.tensors["policy"][k]) for k in a.tensors["policy"])
    assert (a.arrays["vecnorm/obs/vector/mean"] == b.arrays["vecnorm/obs/vector/mean"]).all()
    assert a.meta["vecnorm"]["obs"]["keys"]["vector"] == b.meta["vecnorm"]["obs"]["keys"]["vector"] > 0


def test_a_checkpoint_of_other_settings_or_seed_is_refused(tmp_path: Path) -> None:
    s = tiny(phases=("reach",))
    venv = DummyVecEnv([lambda: make_env("reach", "developed", 0.15)])
    model = build_model(s, "reach", venv, seed=0, chain_timesteps_before=0)
    path = save_checkpoint(tmp_path / "checkpoint", model, None, ChainState(), s, seed=0)
    venv.close()
    assert path == tmp_path / "checkpoint.ckpt"
    assert read_checkpoint(path, s, 0)["phase"] == "reach"
    with pytest.raises(ValueError, match="n_envs = 1, this run has 4"):
        read_checkpoint(path, dataclasses.replace(s, n_envs=4), 0)
    with pytest.raises(ValueError, match="seed 0, this run is seed 1"):
        train_chain(s, 1, MemoryRecorder(), tmp_path, resume_from=path)
    with pytest.raises(CheckpointError, match="does not exist"):
        read_checkpoint(tmp_path / "nothing", s, 0)


def test_frozen_cnn_features_kept_from_collection_train_like_every_minibatch(
        monkeypatch: pytest.MonkeyPatch) -> None:
    s = CurriculaSettings(n_steps=16, batch_size=8)
    params = []
    calls: list[tuple[int, ...]] = []
    real = net.frozen_image_features

    def counted(policy: object, images: object) -> object:
        calls.append(images.shape)  # type: ignore[attr-defined]
        return real(policy, images)  # type: ignore[arg-type]

    monkeypatch.setattr(net, "frozen_image_features", counted)
    for cache in (True, False):
        venv = DummyVecEnv([lambda: make_env("reach", "all", 0.15)])
        m = build_model(dataclasses.replace(s, cache_frozen_image_features=cache), "reach", venv,
                        seed=3, chain_timesteps_before=0)
        net.set_cnn_trainable(m.policy, False)
        m.learn(16)
        stored = m.rollout_buffer.observations
        assert isinstance(stored, dict)
        assert set(stored) == ({"vector", "image_features"} if cache else {"vector", "image"})
        params.append({k: v.clone() for k, v in m.policy.state_dict().items()})
        venv.close()
    assert calls == []  # the collection step's own features: the CNN never runs again
    cached, plain = params
    assert all(th.allclose(cached[k], plain[k], atol=1e-5) for k in cached)
    moved = [k for k in cached if k.startswith("mlp_extractor.")]
    assert moved


def test_the_buffer_keeps_the_features_of_the_collected_images_not_the_images() -> None:
    """The features the collection step kept are those of its images: here, at 16 envs, equal
    to a second pass over the recorded images; the images themselves are not stored."""
    s = CurriculaSettings(n_steps=4, batch_size=32, n_envs=16)
    venv = DummyVecEnv([lambda: make_env("reach", "random", 0.15)] * 16)
    m = build_model(s, "reach", venv, seed=5, chain_timesteps_before=0)
    net.set_cnn_trainable(m.policy, False)
    buffer = m.rollout_buffer
    assert isinstance(buffer, net.FrozenFeatureRolloutBuffer)
    images: list[np.ndarray] = []
    add = buffer.add

    def recording(obs: dict[str, np.ndarray], *args: object, **kwargs: object) -> None:
        images.append(np.array(obs["image"], dtype=np.float32))
        add(obs, *args, **kwargs)

    buffer.add = recording  # type: ignore[method-assign]
    m.learn(64)
    assert len(images) == 4 and np.any(np.stack(images) > 0)
    recomputed = net.frozen_image_features(m.policy, np.stack(images))  # (steps, envs, 32)
    # PPO's epochs flattened the buffer env by env (SB3's swap_and_flatten).
    assert np.array_equal(buffer.observations["image_features"], recomputed.swapaxes(0, 1).reshape(64, 32))
    assert buffer.observations["image_features"].nbytes == 4 * 16 * 32 * 4
    venv.close()


def test_a_feature_buffer_refuses_a_cnn_that_trains() -> None:
    venv = DummyVecEnv([lambda: make_env("reach", "all", 0.15)])
    m = build_model(CurriculaSettings(n_steps=8, batch_size=8), "reach", venv, seed=0, chain_timesteps_before=0)
    net.set_cnn_trainable(m.policy, True)
    with pytest.raises(RuntimeError, match="the CNN trains in this phase"):
        m.learn(8)
    venv.close()


def test_every_update_is_logged_at_its_own_chain_timestep(tmp_path: Path) -> None:
    # Reach alone, 2 evaluations of 2 updates each (rollouts of 64 steps, minibatches of 32)
    s = tiny(phases=("reach",), n_steps=64, batch_size=32, evals_per_phase=2,
             timesteps={"reach": 256, "reach_hold": 1, "grasp": 1, "pick_place": 1})
    rec = MemoryRecorder()
    model = train_chain(s, 0, rec, tmp_path)
    assert model is not None
    frame = rec.frame()
    assert frame.duplicated(["step", "key"]).sum() == 0
    by_key = {k: g.set_index("step")["value"] for k, g in frame.groupby("key")}
    # diagnostics at every update, evaluations at the end of each chunk
    for key in ("epochs_run", "approx_kl", "clip_fraction", "explained_variance", "grad_norm",
                "grad_norm_max", "log_std", "std", "value_loss", "policy_loss", "learning_rate"):
        assert by_key[f"reach/{key}"].index.tolist() == [64, 128, 192, 256], key
    for key in ("success_rate", "success_final_step", "mean_reward", "timesteps"):
        assert by_key[f"reach/{key}"].index.tolist() == [128, 256], key
    epochs = by_key["reach/epochs_run"]
    assert ((epochs > 0) & (epochs <= s.n_epochs["reach"])).all()
    assert np.isfinite(by_key["reach/explained_variance"]).all()
    norms, peaks = by_key["reach/grad_norm"], by_key["reach/grad_norm_max"]
    assert np.isfinite(norms).all() and (norms > 0).all() and (peaks >= norms).all()
    # log σ and σ after the last update are the policy's own
    log_std = model.policy.log_std.detach()
    assert by_key["reach/log_std"][256] == pytest.approx(float(log_std.mean()), abs=1e-7)
    assert by_key["reach/std"][256] == pytest.approx(float(th.exp(log_std).mean()), abs=1e-6)
    assert by_key["reach/log_std"][64] != by_key["reach/log_std"][256]  # it moves with the updates
    assert by_key["reach/learning_rate"][64] == pytest.approx(3e-4)
    # success at the last step implies success at some step
    assert (by_key["reach/success_final_step"] <= by_key["reach/success_rate"]).all()


def test_grad_norm_is_the_norm_sb3_clips(monkeypatch: pytest.MonkeyPatch) -> None:
    s = CurriculaSettings(n_steps=32, batch_size=16, max_grad_norm=0.5)
    venv = DummyVecEnv([lambda: make_env("reach", "developed", 0.15)])
    model = build_model(s, "reach", venv, seed=1, chain_timesteps_before=0)
    clipped: list[float] = []
    real = th.nn.utils.clip_grad_norm_

    def recording(parameters: object, max_norm: float, *args: object, **kwargs: object) -> th.Tensor:
        total = real(parameters, max_norm, *args, **kwargs)  # type: ignore[arg-type]
        clipped.append(float(total))
        return total

    monkeypatch.setattr(th.nn.utils, "clip_grad_norm_", recording)
    model.learn(64)  # two updates of 5 epochs × 2 minibatches, unless the KL stop ends one early
    venv.close()
    (_, first), (_, second) = model.update_log
    steps = [round(u["epochs_run"] * 2) for u in (first, second)]
    assert len(clipped) == sum(steps) and all(1 <= n <= 10 for n in steps)
    assert first["grad_norm"] == pytest.approx(float(np.mean(clipped[:steps[0]])), rel=1e-5)
    assert second["grad_norm_max"] == pytest.approx(max(clipped[steps[0]:]), rel=1e-5)
    assert max(clipped) > s.max_grad_norm  # the norm before the clip, not after it


def test_the_kl_stop_shows_in_epochs_run(capsys: pytest.CaptureFixture[str]) -> None:
    s = CurriculaSettings(n_steps=64, batch_size=16, target_kl={p: 1e-9 for p in PHASES})
    venv = DummyVecEnv([lambda: make_env("reach", "developed", 0.15)])
    model = build_model(s, "reach", venv, seed=2, chain_timesteps_before=0)
    model.verbose = 1  # SB3 prints its early stop
    model.learn(64)
    venv.close()
    assert "Early stopping at step 0 due to reaching max kl" in capsys.readouterr().out
    ((_, stats),) = model.update_log
    # stopped in the first of 5 epochs, after at least one of its 4 minibatches stepped
    assert 0.25 <= stats["epochs_run"] < 1.0 and stats["epochs_run"] * 4 == int(stats["epochs_run"] * 4)


def test_an_old_curricula_checkpoint_folder_converts_to_the_same_state(tmp_path: Path) -> None:
    """`trl checkpoint convert`'s curricula path: a trl 0.1 folder (one pickled state.pt) is
    rewritten through the same layout writer as a live checkpoint and reads back equal."""
    from tactile_rl.families.legacy import convert

    s = tiny(phases=("reach",))
    venv = DummyVecEnv([lambda: make_env("reach", "developed", 0.15)])
    model = build_model(s, "reach", venv, seed=0, chain_timesteps_before=0)
    new = read_checkpoint(save_checkpoint(tmp_path / "new", model, None, ChainState(), s, seed=0), s, 0)
    venv.close()
    ckpt = new["rng"]
    n = ckpt.meta["rng"]["numpy"]
    version, internal, gauss = ckpt.meta["rng"]["python"]
    old = tmp_path / "checkpoint-00000032"
    old.mkdir()
    th.save({"format": 1, "settings": dataclasses.asdict(s), "seed": 0, "chain": new["chain"],
             "phase": "reach", "num_timesteps": new["num_timesteps"], "n_updates": new["n_updates"],
             "policy": new["policy"], "optimizer": new["optimizer"], "vecnorm": None,
             "rng": {"python": (version, tuple(internal), gauss),
                     "numpy": (n["name"], ckpt.arrays["rng/numpy_keys"], n["pos"], n["has_gauss"], n["cached"]),
                     "torch": ckpt.tensors["rng/torch"]}}, old / "state.pt")
    converted = read_checkpoint(convert(old), s, 0)
    assert converted["phase"] == "reach" and converted["chain"] == new["chain"]
    assert all(th.equal(converted["policy"][k], v) for k, v in new["policy"].items())
    assert converted["rng"].meta["rng"] == ckpt.meta["rng"]


def test_kl_early_stop_off_hands_sb3_no_target_kl() -> None:
    venv = DummyVecEnv([lambda: make_env("reach", "developed", 0.15)])
    on = build_model(tiny(phases=("reach",)), "reach", venv, seed=0, chain_timesteps_before=0)
    off = build_model(tiny(phases=("reach",), kl_early_stop=False), "reach", venv, seed=0, chain_timesteps_before=0)
    venv.close()
    assert on.target_kl == 0.05
    assert off.target_kl is None
