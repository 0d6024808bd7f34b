"""PPO on the transfer chain: one phase after another, checkpointed, resumable.

Paper: Methods → PPO Hyperparameters and Transfer Chain (Table 4), Sensor Curricula.

:class:`CurriculaPPO` is SB3's PPO with two overrides: the learning-rate schedule reads
the phase's own progress even when ``learn`` is called in chunks, and ``train`` sets the
entropy coefficient from the phase's schedule before each update. :func:`train_chain`
runs the phases of one run in order:

1. **Entry.** A fresh model for the phase (Table 4's values, seeded from the run's seed
   and the phase), then :func:`.policy.transfer` from the previous phase (its head resets),
   log σ := 0 with the policy head, the developed curriculum's zero-init of inputs just
   switched on, the CNN frozen or not, VecNormalize new / obs-seeded / none.
2. **Chunks.** The phase's rollouts are split into ``evals_per_phase`` chunks. Before each
   chunk every training env is reseeded from (seed, phase, chunk) and reset, so a chunk
   depends only on the learner's state — which is what makes a resumed run continue
   bit-identically. (An episode in flight at a chunk boundary is cut there; GAE
   bootstraps it from the value of its last observation, as at any rollout's end.)
3. **After each chunk**: a deterministic evaluation, metrics, and a checkpoint (model,
   Adam, VecNormalize statistics, RNG states, counters, settings), recorded as artifact
   ``checkpoint`` (one file, ``families/checkpoint.py``). A phase's last checkpoint is also
   kept as ``phase_<name>.ckpt`` (artifact ``model``).

Metrics (step = the chain's cumulative training timesteps), per phase ``P``.

At every evaluation (the end of each chunk): ``P/success_rate`` (the success criterion held
at some step of the episode), ``P/success_final_step`` (it holds at the episode's last
step), ``P/mean_reward``, ``P/mean_length`` (evaluation episodes), ``P/terms/<term>`` (mean
per-episode sum of each reward term of ``info["reward_terms"]``, they add up to
``P/mean_reward``), ``P/timesteps`` (phase-local), ``P/train_s`` (phase-local training
wall-clock: collection + updates, no evaluation), ``P/train_cpu_s`` (the same span's CPU
time of this process, all its threads: with ``vec_env = "subproc"`` the env workers' CPU is
not in it; unlike wall-clock it does not grow when other jobs share the machine),
``P/fps`` (the chunk's training steps per second), ``P/eval_s``; chain-wide
``chain/timesteps``, ``chain/train_s`` (cumulative training wall-clock: the x axis of
Figures 4–5), ``chain/train_cpu_s`` (cumulative training CPU time),
``chain/phase_index`` and ``chain/success_rate`` (the evaluated phase's ``P/success_rate``:
one key that follows a run through its phases; the run summary shows its last value).

At every PPO update (one rollout), at the chain timestep where the update ran (the last
update of a chunk shares the evaluation's step): :data:`UPDATE_STATS` as
:meth:`CurriculaPPO.train` measures them — ``P/epochs_run``, ``P/approx_kl``,
``P/clip_fraction``, ``P/explained_variance``, ``P/grad_norm``, ``P/grad_norm_max``,
``P/log_std``, ``P/std``, ``P/entropy_loss``, ``P/policy_loss``, ``P/value_loss``,
``P/learning_rate``, ``P/ent_coef``. That is one row per key and rollout: 11 updates of
Reach at ``paper`` (96 × 512 steps each), 123 at ``small`` (8 × 512).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import shutil
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecNormalize

from tactile_rl.families.base import Recorder
from tactile_rl.families.checkpoint import (
    Checkpoint,
    CheckpointError,
    RngParts,
    global_rng_state,
    restore_global_rng,
    write_checkpoint,
)
from tactile_rl.families.checkpoint import read_checkpoint as read_checkpoint_file
from tactile_rl.families.curricula import policy as net
from tactile_rl.families.curricula.sensors import DEVELOPED_MASKS
from tactile_rl.families.curricula.settings import PHASES, CurriculaSettings, Phase, check_continues
from tactile_rl.families.loop import Checkpoints, Chunk, Pending, Stop, run_chunks

# --- schedules ---------------------------------------------------------------------------


def warmup_lr(eta0: float, warmup_fraction: float) -> Callable[[float], float]:
    """Table 4's schedule as SB3 wants it (a function of progress remaining, 1 → 0): linear
    from η0/20 to η0 over the first ``warmup_fraction`` of the phase, then η0."""
    def schedule(progress_remaining: float) -> float:
        if warmup_fraction <= 0.0:
            return eta0
        done = min(1.0, (1.0 - progress_remaining) / warmup_fraction)
        return eta0 * (1.0 / 20.0 + (1.0 - 1.0 / 20.0) * done)
    return schedule


def entropy_coef(c0: float, timesteps: int, window: tuple[int, int] | None) -> float:
    """c0 before ``window[0]`` timesteps, linearly to 0 at ``window[1]``, 0 after (Table 4)."""
    if window is None:
        return c0
    lo, hi = window
    if timesteps <= lo:
        return c0
    if timesteps >= hi:
        return 0.0
    return c0 * (1.0 - (timesteps - lo) / (hi - lo))


class GradNormMeter:
    """The policy's gradient norm before clipping, at every optimiser step of an update.

    SB3's ``train`` clips the gradients (``clip_grad_norm_`` over the policy's parameters)
    between ``backward`` and ``optimizer.step``, and keeps the norm it computed to itself.
    This meter squares each trainable parameter's gradient as ``backward`` accumulates it
    (``register_post_accumulate_grad_hook``: before the clip) and, when the optimiser is
    about to step, closes that step's sum into one norm — the total 2-norm that
    ``clip_grad_norm_`` measured. ``steps`` counts the optimiser steps, so the minibatch that
    tripped SB3's KL stop (no backward, no step) is not counted. Use as a context manager
    around ``train``; the hooks are removed on exit.
    """

    def __init__(self, policy: th.nn.Module, optimizer: th.optim.Optimizer) -> None:
        self.norms: list[float] = []
        self._squares: list[th.Tensor] = []
        self._params = [p for p in policy.parameters() if p.requires_grad]
        self._optimizer = optimizer
        self._handles: list[Any] = []

    def _accumulated(self, param: th.Tensor) -> None:
        if param.grad is not None:
            self._squares.append(th.linalg.vector_norm(param.grad.detach()) ** 2)

    def _stepping(self, *_: Any) -> None:
        total = th.stack(self._squares).sum() if self._squares else th.zeros(())
        self.norms.append(float(th.sqrt(total)))
        self._squares = []

    @property
    def steps(self) -> int:
        return len(self.norms)

    def __enter__(self) -> GradNormMeter:
        self._handles = [p.register_post_accumulate_grad_hook(self._accumulated) for p in self._params]
        self._handles.append(self._optimizer.register_step_pre_hook(self._stepping))
        return self

    def __exit__(self, *_: Any) -> None:
        for handle in self._handles:
            handle.remove()
        self._handles = []


UPDATE_STATS = ("epochs_run", "approx_kl", "clip_fraction", "explained_variance", "grad_norm",
                "grad_norm_max", "log_std", "std", "entropy_loss", "policy_loss", "value_loss",
                "learning_rate", "ent_coef")
"""What :meth:`CurriculaPPO.train` measures of every PPO update (see its docstring)."""

_SB3_KEYS = {"approx_kl": "train/approx_kl", "clip_fraction": "train/clip_fraction",
             "explained_variance": "train/explained_variance", "std": "train/std",
             "entropy_loss": "train/entropy_loss", "policy_loss": "train/policy_gradient_loss",
             "value_loss": "train/value_loss", "learning_rate": "train/learning_rate"}


class CurriculaPPO(PPO):
    """SB3 PPO that knows its phase: progress against the phase's length, entropy schedule;
    and that measures every update (:attr:`update_log`).

    ``cache_image_features``: for a phase whose CNN stays frozen with the camera on, the
    rollout buffer keeps the CNN's features of each collected step instead of its images
    (:class:`.policy.FrozenFeatureRolloutBuffer`); :meth:`train` refuses if the CNN trains."""

    def __init__(self, *args: Any, phase_timesteps: int, ent_coef0: float,
                 ent_window: tuple[int, int] | None, ent_clock_offset: int = 0,
                 cache_image_features: bool = False, **kwargs: Any) -> None:
        self.cache_image_features = bool(cache_image_features)
        self.phase_timesteps = int(phase_timesteps)
        self.ent_coef0 = float(ent_coef0)
        self.ent_window = ent_window
        self.ent_clock_offset = int(ent_clock_offset)
        self.update_log: list[tuple[int, dict[str, float]]] = []
        """``(num_timesteps, stats)`` of every update since the list was last emptied
        (:func:`train_chain` empties it after each chunk, once it has logged them)."""
        kwargs["ent_coef"] = ent_coef0
        if self.cache_image_features:
            kwargs["rollout_buffer_class"] = net.FrozenFeatureRolloutBuffer
            image_features = kwargs.get("policy_kwargs", {}).get("features_extractor_kwargs", {}).get("image_features", 32)
            kwargs["rollout_buffer_kwargs"] = {"image_features": image_features}
        super().__init__(*args, **kwargs)
        if isinstance(self.rollout_buffer, net.FrozenFeatureRolloutBuffer):
            assert isinstance(self.policy, net.CurriculaPolicy)
            self.rollout_buffer.policy = self.policy
            self.policy.keep_image_features = True
        # SB3's default logger makes an empty tempdir/SB3-<time> folder at every ``learn``
        # call (one per chunk); ours writes nothing and keeps the values for :meth:`train`.
        self.set_logger(Logger(folder=None, output_formats=[]))

    def _update_current_progress_remaining(self, num_timesteps: int, total_timesteps: int) -> None:
        # ``learn`` runs in chunks; the schedules follow the whole phase.
        self._current_progress_remaining = 1.0 - float(num_timesteps) / float(self.phase_timesteps)

    def train(self) -> None:
        """One PPO update (SB3's), measured. Appends to :attr:`update_log`: ``epochs_run``
        (optimiser steps over minibatches per epoch: ``n_epochs`` unless SB3's KL stop —
        approx_kl > 1.5 × target_kl — ended the update early, then the complete epochs plus
        the stopped epoch's fraction), ``grad_norm`` and ``grad_norm_max`` (mean and largest
        gradient 2-norm before clipping over the update's steps), ``log_std`` (the mean of
        the policy's log σ after the update), SB3's ``approx_kl`` (its last epoch's mean,
        the stopping minibatch included), ``clip_fraction``, ``explained_variance`` (of the
        rollout's values for its returns, before the update), ``std``, ``entropy_loss``,
        ``policy_loss``, ``value_loss``, ``learning_rate``, and ``ent_coef``."""
        self.ent_coef = entropy_coef(self.ent_coef0, self.num_timesteps + self.ent_clock_offset,
                                     self.ent_window)
        if isinstance(self.rollout_buffer, net.FrozenFeatureRolloutBuffer) and not net.cnn_is_frozen(self.policy):
            raise RuntimeError("the rollout buffer holds a frozen CNN's features, but the CNN trains in this "
                               "phase: build the model with cache_image_features=False")
        with GradNormMeter(self.policy, self.policy.optimizer) as meter:
            super().train()
        batches = math.ceil(self.rollout_buffer.buffer_size * self.rollout_buffer.n_envs / self.batch_size)
        logged = self.logger.name_to_value
        stats = {name: float(logged[key]) for name, key in _SB3_KEYS.items() if key in logged}
        stats.update({
            "epochs_run": meter.steps / batches,
            "grad_norm": float(np.mean(meter.norms)) if meter.norms else float("nan"),
            "grad_norm_max": max(meter.norms) if meter.norms else float("nan"),
            "log_std": float(self.policy.log_std.detach().mean()),
            "ent_coef": float(self.ent_coef),
        })
        self.update_log.append((int(self.num_timesteps), stats))


# --- environments ------------------------------------------------------------------------


def make_env(phase: str, curriculum: str, dropout_p: float, hold_penalty: str = "displacement",
             solver_iterations: int = 50) -> gym.Env:
    """One training or evaluation env of ``phase`` with the curriculum's sensors."""
    from tactile_rl.families.curricula.env import CurriculaEnv

    return CurriculaEnv(phase, sensors=curriculum, dropout_p=dropout_p, hold_penalty=hold_penalty,
                        solver_iterations=solver_iterations)


def make_vec_env(phase: str, settings: CurriculaSettings, n: int, kind: str) -> VecEnv:
    fn = functools.partial(make_env, phase, settings.curriculum, settings.dropout_p, settings.hold_penalty,
                           settings.solver_iterations)
    if kind == "dummy" or n == 1:
        return DummyVecEnv([fn] * n)
    if kind == "subproc":
        return SubprocVecEnv([fn] * n)
    raise ValueError(f"unknown vec_env {kind!r}; valid: subproc, dummy")


def camera_always_off(curriculum: str, phase: str) -> bool:
    """No episode of this phase renders: the developed curriculum before Pick-and-Place."""
    return curriculum == "developed" and "rgbd" not in DEVELOPED_MASKS[phase]


def stream_seed(*parts: int) -> int:
    """A 31-bit seed of its own stream (run seed, phase, chunk, purpose)."""
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0] % (2**31 - 1000))


# --- evaluation --------------------------------------------------------------------------


def evaluate(model: PPO, env: VecEnv, episodes: int, normalizer: VecNormalize | None) -> dict[str, float]:
    """``episodes`` deterministic episodes spread evenly over ``env``'s envs (a raw VecEnv;
    observations go through ``normalizer``'s statistics without updating them).

    Returns ``success_rate`` (the phase's ``info["is_success"]`` at the episode's end: the
    success criterion held at some step of the episode), ``success_final_step`` (it holds at
    the episode's last step, ``info["success_now"]``: in Reach, the grasp point is within
    5 cm when the episode ends), ``mean_reward`` and ``mean_length`` (raw rewards), and
    ``terms/<name>``: each reward term's per-episode sum, averaged over episodes.
    """
    n = env.num_envs
    targets = np.array([(episodes + i) // n for i in range(n)])
    counts = np.zeros(n, dtype=int)
    ret = np.zeros(n)
    length = np.zeros(n, dtype=int)
    term_sums: list[dict[str, float]] = [{} for _ in range(n)]
    successes: list[float] = []
    final_step: list[float] = []
    returns: list[float] = []
    lengths: list[int] = []
    terms_total: dict[str, float] = {}
    obs = env.reset()
    while (counts < targets).any():
        assert isinstance(obs, dict)
        net_obs = normalizer.normalize_obs(obs) if normalizer is not None else obs
        actions, _ = model.predict(net_obs, deterministic=True)
        obs, rewards, dones, infos = env.step(actions)
        for i in range(n):
            if counts[i] >= targets[i]:
                continue
            ret[i] += rewards[i]
            length[i] += 1
            sums = term_sums[i]
            for k, v in infos[i].get("reward_terms", {}).items():
                sums[k] = sums.get(k, 0.0) + float(v)
            if dones[i]:
                successes.append(float(infos[i].get("is_success", False)))
                final_step.append(float(infos[i].get("success_now", False)))
                returns.append(float(ret[i]))
                lengths.append(int(length[i]))
                for k, v in sums.items():
                    terms_total[k] = terms_total.get(k, 0.0) + v
                counts[i] += 1
                ret[i], length[i], term_sums[i] = 0.0, 0, {}
    out = {"success_rate": float(np.mean(successes)), "success_final_step": float(np.mean(final_step)),
           "mean_reward": float(np.mean(returns)),
           "mean_length": float(np.mean(lengths))}
    for k, v in terms_total.items():
        out[f"terms/{k}"] = v / len(returns)
    return out


# --- checkpoints -------------------------------------------------------------------------


@dataclass
class ChainState:
    """Where the chain stands: what a checkpoint holds besides the model."""

    phase_index: int = 0
    """Index into ``settings.phases`` of the phase in progress (or just finished)."""
    chunks_done: int = 0
    """Chunks of that phase trained."""
    chain_timesteps_before: int = 0
    """Training timesteps of the earlier phases."""
    train_s_before: float = 0.0
    """Training wall-clock of the earlier phases (s)."""
    phase_train_s: float = 0.0
    """Training wall-clock of this phase so far (s)."""
    train_cpu_before: float = 0.0
    """Training CPU time of the earlier phases (s; this process's threads)."""
    phase_train_cpu_s: float = 0.0
    """Training CPU time of this phase so far (s; this process's threads)."""


def _next_phase(state: ChainState, phase_timesteps: int) -> ChainState:
    """The state at the start of the phase after ``state``'s, which trained ``phase_timesteps``."""
    return ChainState(state.phase_index + 1, 0, state.chain_timesteps_before + phase_timesteps,
                      state.train_s_before + state.phase_train_s, 0.0,
                      state.train_cpu_before + state.phase_train_cpu_s, 0.0)


def _vecnorm_state(venv: VecNormalize | None) -> dict[str, Any] | None:
    if venv is None:
        return None
    return {"obs_rms": venv.obs_rms, "ret_rms": venv.ret_rms}


def _rms_parts(prefix: str, rms: Any, arrays: dict[str, np.ndarray]) -> float:
    arrays[f"{prefix}/mean"] = np.asarray(rms.mean, dtype=np.float64)
    arrays[f"{prefix}/var"] = np.asarray(rms.var, dtype=np.float64)
    return float(rms.count)


def _rms_from(prefix: str, count: float, arrays: dict[str, np.ndarray]) -> Any:
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    mean, var = arrays[f"{prefix}/mean"], arrays[f"{prefix}/var"]
    rms = RunningMeanStd(shape=mean.shape)
    rms.mean, rms.var, rms.count = mean.copy(), var.copy(), float(count)
    return rms


def _vecnorm_to_data(vecnorm: dict[str, Any] | None) -> tuple[dict[str, Any] | None, dict[str, np.ndarray]]:
    """VecNormalize's running statistics (which SB3 pickles) as JSON counts and arrays."""
    if vecnorm is None:
        return None, {}
    arrays: dict[str, np.ndarray] = {}
    obs = vecnorm["obs_rms"]
    if isinstance(obs, dict):
        obs_meta: dict[str, Any] = {"keys": {k: _rms_parts(f"vecnorm/obs/{k}", v, arrays) for k, v in obs.items()}}
    else:
        obs_meta = {"single": _rms_parts("vecnorm/obs", obs, arrays)}
    return {"obs": obs_meta, "ret": _rms_parts("vecnorm/ret", vecnorm["ret_rms"], arrays)}, arrays


def _vecnorm_from_data(meta: dict[str, Any] | None, arrays: dict[str, np.ndarray]) -> dict[str, Any] | None:
    if meta is None:
        return None
    obs_meta = meta["obs"]
    if "keys" in obs_meta:
        obs: Any = {k: _rms_from(f"vecnorm/obs/{k}", c, arrays) for k, c in obs_meta["keys"].items()}
    else:
        obs = _rms_from("vecnorm/obs", obs_meta["single"], arrays)
    return {"obs_rms": obs, "ret_rms": _rms_from("vecnorm/ret", meta["ret"], arrays)}


def save_checkpoint(path: Path, model: PPO, venv: VecNormalize | None, state: ChainState,
                    settings: CurriculaSettings, seed: int, continues: tuple[str, ...] = ()) -> Path:
    """Write one checkpoint file (``families/checkpoint.py``: no pickle inside; written
    beside its name and renamed in, so a crash leaves the old or the new); returns its path.
    ``continues``: the phases trained before this run's by the run it continues (needs)."""
    head = {"settings": dataclasses.asdict(settings), "seed": seed, "chain": dataclasses.asdict(state),
            "phase": settings.phases[state.phase_index], "num_timesteps": model.num_timesteps,
            "n_updates": model._n_updates, "continues": list(continues)}
    return write_chain_checkpoint(path, head, _vecnorm_state(venv), model.policy.state_dict(),
                                  model.policy.optimizer.state_dict(), global_rng_state())


def write_chain_checkpoint(path: Path, head: dict[str, Any], vecnorm: dict[str, Any] | None,
                           policy: dict[str, Any], optimizer: dict[str, Any], rng: RngParts) -> Path:
    """The curricula checkpoint layout, written once for :func:`save_checkpoint` and for the
    conversion of old checkpoints (``families/legacy.py``): ``head`` (settings as a dict, seed,
    chain state as a dict, phase, num_timesteps, n_updates), VecNormalize's running
    statistics (``{"obs_rms", "ret_rms"}`` or None), the policy and optimiser state dicts.
    ``head["continues"]`` (optional): the phases of the chain this run continues, written only
    where there are any, so a run that continues none writes what it wrote before."""
    rng_meta, rng_arrays, rng_tensors = rng
    vecnorm_meta, vecnorm_arrays = _vecnorm_to_data(vecnorm)
    continues = {"continues": list(head["continues"])} if head.get("continues") else {}
    meta = {"family": "curricula", "settings": _jsonish(head["settings"]), "seed": int(head["seed"]),
            "chain": head["chain"], "phase": head["phase"], "num_timesteps": int(head["num_timesteps"]),
            "n_updates": int(head["n_updates"]), "vecnorm": vecnorm_meta, **continues, **rng_meta}
    tensors = {"policy": policy, "optimizer": optimizer, **rng_tensors}
    return write_checkpoint(path, meta, {**vecnorm_arrays, **rng_arrays}, tensors)


def read_checkpoint(path: Path, settings: CurriculaSettings, seed: int) -> dict[str, Any]:
    """Load a checkpoint file and check it belongs to these settings and seed
    (``ValueError`` naming the first difference otherwise; :class:`CheckpointError` for a
    damaged or old-layout one). Returns its metadata with ``policy``, ``optimizer``,
    ``vecnorm`` (SB3 running statistics) and ``rng`` (the checkpoint, for
    :func:`_restore_rng`)."""
    path = Path(path)
    ckpt = read_checkpoint_file(path)
    payload = dict(ckpt.meta)
    if payload.get("family") != "curricula":
        raise CheckpointError(f"checkpoint {path} is not a curricula checkpoint (family {payload.get('family')!r})")
    ours = _jsonish(dataclasses.asdict(settings))
    theirs = _jsonish(payload["settings"])
    for key in sorted(set(ours) | set(theirs)):
        if ours.get(key) != theirs.get(key):
            raise ValueError(
                f"checkpoint {path} was written with {key} = {theirs.get(key)!r}, this run has "
                f"{ours.get(key)!r}; run with the checkpoint's settings or start afresh (--force)"
            )
    if int(payload["seed"]) != int(seed):
        raise ValueError(f"checkpoint {path} belongs to seed {payload['seed']}, this run is seed {seed}")
    payload["policy"] = ckpt.tensors["policy"]
    payload["optimizer"] = ckpt.tensors["optimizer"]
    payload["vecnorm"] = _vecnorm_from_data(payload.get("vecnorm"), ckpt.arrays)
    payload["rng"] = ckpt
    return payload


def _jsonish(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonish(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonish(v) for v in value]
    return value


# --- the chain ---------------------------------------------------------------------------


@dataclass
class PhaseResult:
    """What the next phase inherits."""

    phase: str
    policy_state: dict[str, th.Tensor]
    optimizer_state: dict[str, Any] | None
    vecnorm: dict[str, Any] | None


@dataclass(frozen=True)
class Continuation:
    """A run that continues the chain of the run it needs (the registry's ``needs``:
    ``phase23-*`` after ``phase1-*``), from that run's final checkpoint
    (:func:`read_continuation`). The run then trains its phases exactly as a run of the phases
    ``before`` and its own would train them after ``before``: the same transfer into its first
    phase, the same seeds (phase indices count ``before``), and the chain's counters going on
    from the needed run's."""

    path: Path
    """The needed run's final checkpoint."""
    before: tuple[str, ...]
    """The phases trained before this run's, in the chain's order (those the needed run
    continued, then its own)."""
    state: ChainState
    """The chain's counters at the start of this run's first phase (``phase_index`` 0): the
    needed run's timesteps, training wall-clock and CPU seconds."""
    previous: PhaseResult
    """What this run's first phase inherits: the needed run's last phase."""
    rng: Checkpoint
    """The RNG states at the needed run's end, restored before the first phase (as a resume
    at a phase boundary does)."""


def read_continuation(path: Path, settings: CurriculaSettings, seed: int,
                      needed: str = "the needed run") -> Continuation:
    """The final checkpoint of the run ``needed`` as what a run of ``settings`` and ``seed``
    continues from. ``ValueError`` in one line where it may not: another seed, settings that
    differ from this chain's (:func:`.settings.check_continues`: the first differing field
    named), phases that do not all come before this run's, or a checkpoint that does not end
    the needed run's last phase; :class:`CheckpointError` for a damaged or foreign file."""
    path = Path(path)
    ckpt = read_checkpoint_file(path)
    meta = dict(ckpt.meta)
    if meta.get("family") != "curricula":
        raise CheckpointError(f"{needed}'s checkpoint {path} is not a curricula checkpoint "
                              f"(family {meta.get('family')!r})")
    if int(meta["seed"]) != int(seed):
        raise ValueError(f"{needed}'s checkpoint {path} belongs to seed {meta['seed']}, this run is seed {seed}")
    continued = tuple(str(p) for p in meta.get("continues", []))
    check_continues(meta["settings"], settings, before=continued, needed_name=f"{needed} ({path})")
    phases = tuple(str(p) for p in meta["settings"]["phases"])
    state = ChainState(**meta["chain"])
    last = phases[-1]
    chunks = len(chunk_rollouts(settings, last))  # type: ignore[arg-type]  # its sizes equal ours (checked)
    if state.phase_index != len(phases) - 1 or state.chunks_done != chunks:
        raise ValueError(
            f"{needed}'s checkpoint {path} does not end its chain: it stands in phase {meta['phase']} after "
            f"chunk {state.chunks_done} (the chain ends after chunk {chunks} of {last}); a run continues a "
            f"needed run's final checkpoint"
        )
    previous = PhaseResult(last, ckpt.tensors["policy"], ckpt.tensors["optimizer"],
                           _vecnorm_from_data(meta.get("vecnorm"), ckpt.arrays))
    start = dataclasses.replace(_next_phase(state, int(meta["num_timesteps"])), phase_index=0)
    return Continuation(path, continued + phases, start, previous, ckpt)


def rollout_size(settings: CurriculaSettings) -> int:
    return settings.n_steps * settings.n_envs


def chunk_rollouts(settings: CurriculaSettings, phase: Phase) -> list[int]:
    """Rollouts of each chunk of ``phase``: its timesteps rounded up to whole rollouts,
    split as evenly as possible into at most ``evals_per_phase`` chunks."""
    total = max(1, math.ceil(settings.timesteps[phase] / rollout_size(settings)))
    n = min(settings.evals_per_phase, total)
    edges = [round(k * total / n) for k in range(n + 1)]
    return [b - a for a, b in zip(edges, edges[1:], strict=False)]


def phase_timesteps(settings: CurriculaSettings, phase: Phase) -> int:
    """Timesteps the phase actually trains: whole rollouts."""
    return sum(chunk_rollouts(settings, phase)) * rollout_size(settings)


def build_model(settings: CurriculaSettings, phase: Phase, venv: VecEnv, seed: int,
                chain_timesteps_before: int, device: str = "cpu") -> CurriculaPPO:
    """A fresh model for ``phase``, its CNN frozen or trainable as the phase says (Table 4)."""
    s = settings
    window = tuple(s.ent_decay_steps) if s.ent_decay_phase == phase else None
    offset = chain_timesteps_before if s.ent_decay_clock == "chain" else 0
    model = CurriculaPPO(
        net.CurriculaPolicy, venv,
        phase_timesteps=phase_timesteps(s, phase),
        ent_coef0=s.ent_coef[phase], ent_window=window, ent_clock_offset=offset,  # type: ignore[arg-type]
        learning_rate=warmup_lr(s.learning_rate[phase], s.lr_warmup[phase]),
        n_steps=s.n_steps, batch_size=s.batch_size, n_epochs=s.n_epochs[phase],
        gamma=s.gamma, gae_lambda=s.gae_lambda, clip_range=s.clip_range,
        vf_coef=s.vf_coef[phase], max_grad_norm=s.max_grad_norm,
        target_kl=s.target_kl[phase] if s.kl_early_stop else None,
        policy_kwargs=net.policy_kwargs(s.vector_features, s.image_features, s.head_width,
                                        image_off=camera_always_off(s.curriculum, phase)),
        cache_image_features=(s.cache_frozen_image_features and not _cnn_trains(s, phase)
                              and not camera_always_off(s.curriculum, phase)),
        seed=seed, device=device, verbose=0,
    )
    net.set_cnn_trainable(model.policy, _cnn_trains(s, phase))
    return model


def _wrap_normalize(venv: VecEnv, settings: CurriculaSettings, phase: Phase,
                    previous: PhaseResult | None) -> VecNormalize | None:
    mode = settings.normalize[phase]
    if mode == "none":
        return None
    if mode not in ("new", "seed_obs"):
        raise ValueError(f"normalize.{phase} = {mode!r}; valid: none, new, seed_obs")
    vn = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=settings.normalize_clip,
                      clip_reward=settings.normalize_clip, gamma=settings.gamma,
                      norm_obs_keys=list(settings.normalize_keys))
    if mode == "seed_obs" and previous is not None and previous.vecnorm is not None:
        vn.obs_rms = _copy_rms(previous.vecnorm["obs_rms"])
    return vn


def _copy_rms(rms: Any) -> Any:
    import copy

    return copy.deepcopy(rms)


def _restore_rng(ckpt: Checkpoint) -> None:
    restore_global_rng(ckpt)


def train_chain(
    settings: CurriculaSettings,
    seed: int,
    recorder: Recorder,
    run_dir: Path,
    resume_from: Path | None = None,
    *,
    device: str = "cpu",
    stop_after_chunks: int | None = None,
    stop_when: Callable[[Mapping[str, float]], bool] | None = None,
    stop_at: int | None = None,
    continue_from: Path | None = None,
    needed: str = "the needed run",
    checkpoint_every_s: float = 0.0,
) -> PPO | None:
    """Train every phase of ``settings.phases`` in order; returns the last phase's model.

    ``continue_from``: the final checkpoint of the run this one continues (``Job.needs``,
    named ``needed``; :func:`read_continuation` checks it): the first phase enters from that
    run's last phase, the seeds count its phases, and the chain's timesteps and seconds go on
    from its totals — as in one run of both runs' phases. Every attempt passes it, a resumed
    one too.

    ``resume_from``: a checkpoint of this run (same settings and seed, else ``ValueError``);
    training continues after it — mid-phase or at the next phase — and reproduces the
    uninterrupted run's weights and metrics. ``stop_at``: the run's stop point in chain
    timesteps (``Job.stop_at``): no chunk starts at or past it, then
    :class:`~tactile_rl.families.base.StopPointReached`. ``stop_after_chunks``: return after
    that many chunks of this call (tests); the model is then None if none ran. ``stop_when``:
    called with each evaluation's logged values; True ends training there (scripts).
    ``checkpoint_every_s``: a checkpoint once that many wall-clock seconds have passed since the
    last, and at every phase's end, instead of after every chunk (``families/loop.py``).

    Each phase: its environments (:func:`_open_phase_envs`), its model, new or restored
    (:func:`_phase_model`), then chunk by chunk through the shared loop
    (``families/loop.py``): training (:func:`_train_chunk`), an evaluation and the chunk's
    metric rows (:func:`_evaluate`), a checkpoint, and at the phase's end its final model
    (:func:`_keep_phase_model`).
    """
    run_dir = Path(run_dir)
    continuation = None if continue_from is None else read_continuation(continue_from, settings, seed, needed)
    run_dir.mkdir(parents=True, exist_ok=True)
    models: list[CurriculaPPO] = []
    run_chunks(_chain_chunks(settings, seed, recorder, run_dir, resume_from, device, models, continuation),
               recorder, run_dir, Stop(at=stop_at, after_chunks=stop_after_chunks, when=stop_when),
               Checkpoints(checkpoint_every_s))
    return models[-1] if models else None


def _chain_chunks(s: CurriculaSettings, seed: int, recorder: Recorder, run_dir: Path, resume_from: Path | None,
                  device: str, models: list[CurriculaPPO], continuation: Continuation | None = None
                  ) -> Iterator[Pending]:
    """The chain's chunks from where ``resume_from`` left it (or ``continuation``, the needed
    run, for a fresh run that continues one), phase by phase. A phase opens its envs and
    builds its model (appended to ``models``) only when its first chunk runs, so a stop point
    at a phase boundary enters no next phase; its envs close when it ends or when the loop
    closes this generator."""
    state, previous, payload = _chain_start(s, seed, resume_from, continuation)
    before = continuation.before if continuation is not None else ()
    chain_total = sum(phase_timesteps(s, p) for p in s.phases) + (
        continuation.state.chain_timesteps_before if continuation is not None else 0)
    for index in range(state.phase_index, len(s.phases)):
        chunks = chunk_rollouts(s, s.phases[index])
        if payload is None:  # a fresh phase; a mid-phase checkpoint carries this one's state
            state = dataclasses.replace(state, phase_index=index, chunks_done=0,
                                        phase_train_s=0.0, phase_train_cpu_s=0.0)
        phase = _Phase(s, index, seed, state, previous, payload, recorder, device, models, before)
        payload = None
        try:
            for k in range(state.chunks_done, len(chunks)):
                yield Pending(state.chain_timesteps_before + phase.timesteps(),
                              functools.partial(_chunk, phase, k, chain_total, run_dir))
            model, envs = phase.opened()
            previous = PhaseResult(
                s.phases[index], {k: v.clone() for k, v in model.policy.state_dict().items()},
                model.policy.optimizer.state_dict(), _vecnorm_state(envs.normalizer),
            )
            state = _next_phase(state, model.num_timesteps)
        finally:
            phase.close()


class _Phase:
    """One phase of the chain, set up on first use: its envs and its model (new, entered from
    the previous phase, or restored from a mid-phase checkpoint's ``payload``)."""

    def __init__(self, s: CurriculaSettings, index: int, seed: int, state: ChainState,
                 previous: PhaseResult | None, payload: dict[str, Any] | None, recorder: Recorder, device: str,
                 models: list[CurriculaPPO], before: tuple[str, ...] = ()) -> None:
        self.s, self.index, self.seed, self.state = s, index, seed, state
        self.previous, self.payload, self.recorder, self.device, self.models = previous, payload, recorder, device, models
        self.before = before
        """The phases a needed run trained before this run's (:class:`Continuation`)."""
        self.chain_index = len(before) + index
        """The phase's index in the whole chain (``before`` and this run's phases): what its
        seeds and ``chain/phase_index`` count, so that a continued chain seeds its phases as
        one run of all of them does (for a run that continues none, its index in ``phases``)."""
        self.model: CurriculaPPO | None = None
        self.envs: _PhaseEnvs | None = None

    def timesteps(self) -> int:
        """The phase's timesteps trained so far (a mid-phase checkpoint's, before set-up)."""
        if self.model is not None:
            return int(self.model.num_timesteps)
        return int(self.payload["num_timesteps"]) if self.payload is not None else 0

    def opened(self) -> tuple[CurriculaPPO, _PhaseEnvs]:
        if self.model is None or self.envs is None:
            phase = self.s.phases[self.index]
            self.envs = _open_phase_envs(self.s, phase, self.previous)
            self.model = _phase_model(self.s, phase, self.chain_index, self.envs, self.seed, self.state,
                                      self.previous, self.payload, self.recorder, self.device)
            self.models.append(self.model)
        return self.model, self.envs

    def close(self) -> None:
        if self.envs is not None:
            self.envs.train.close()
            self.envs.evaluation.close()


def _chunk(phase_run: _Phase, k: int, chain_total: int, run_dir: Path) -> Chunk:
    """Chunk ``k`` of the phase: train, evaluate, and what the loop saves and logs."""
    model, envs = phase_run.opened()
    s, state, seed, recorder = phase_run.s, phase_run.state, phase_run.seed, phase_run.recorder
    phase, index, before = s.phases[phase_run.index], phase_run.chain_index, phase_run.before
    steps = chunk_rollouts(s, phase)[k] * rollout_size(s)
    dt = _train_chunk(model, envs.train, state, k, steps, stream_seed(seed, index, k, 1))
    chain_steps, rows = _evaluate(model, envs, s, state, phase, index, steps, dt, stream_seed(seed, index, k, 2))
    values = rows[-1][1]
    last = k == len(chunk_rollouts(s, phase)) - 1
    snapshot = dataclasses.replace(state)  # the counters as they are now, for the save
    return Chunk(
        mark=chain_steps, rows=rows,
        save=lambda path: save_checkpoint(path, model, envs.normalizer, snapshot, s, seed, before),
        progress=(chain_steps, chain_total, phase), show={"success": values["chain/success_rate"]},
        # the phase is done: keep its final model
        recorded=functools.partial(_keep_phase_model, run_dir=run_dir, phase=phase, recorder=recorder) if last else None,
    )


def _chain_start(s: CurriculaSettings, seed: int, resume_from: Path | None,
                 continuation: Continuation | None = None
                 ) -> tuple[ChainState, PhaseResult | None, dict[str, Any] | None]:
    """Where the chain starts: ``(state, previous, payload)``.

    No checkpoint: the first phase, nothing inherited — or, continuing a needed run, the
    first phase inheriting that run's last phase, the counters going on from its totals and
    the RNG restored from its checkpoint: what a checkpoint that ends a phase gives. A
    checkpoint that ends a phase: the next phase, inheriting that phase's weights, optimiser
    and normaliser (``previous``), the RNG restored. A mid-phase checkpoint: its state, and
    its ``payload`` for :func:`_phase_model` to restore the model from. A checkpoint of this
    run must continue what ``continuation`` continues (``ValueError`` otherwise)."""
    before = continuation.before if continuation is not None else ()
    if resume_from is None:
        if continuation is None:
            return ChainState(), None, None
        _restore_rng(continuation.rng)
        return dataclasses.replace(continuation.state), continuation.previous, None
    payload = read_checkpoint(Path(resume_from), s, seed)
    continued = tuple(payload.get("continues", []))
    if continued != before:
        raise ValueError(
            f"checkpoint {resume_from} continues a chain after {list(continued) or 'no phases'}, this run "
            f"after {list(before) or 'no phases'} (the runs it needs); run with the runs it was written with "
            f"or start afresh (--force)"
        )
    state = ChainState(**payload["chain"])
    phase = s.phases[state.phase_index]
    if state.chunks_done < len(chunk_rollouts(s, phase)):
        return state, None, payload
    previous = PhaseResult(phase, payload["policy"], payload["optimizer"], payload["vecnorm"])
    state = _next_phase(state, int(payload["num_timesteps"]))
    _restore_rng(payload["rng"])
    return state, previous, None


@dataclass(frozen=True)
class _PhaseEnvs:
    """One phase's environments."""

    train: VecEnv
    """What the model trains on: the normaliser where the phase has one, else the raw envs."""
    normalizer: VecNormalize | None
    """The phase's ``VecNormalize`` (``settings.normalize``), or None."""
    evaluation: VecEnv
    """The evaluation envs (``n_eval_envs``, in process)."""


def _open_phase_envs(s: CurriculaSettings, phase: Phase, previous: PhaseResult | None) -> _PhaseEnvs:
    train_raw = make_vec_env(phase, s, s.n_envs, s.vec_env)
    eval_env = make_vec_env(phase, s, s.n_eval_envs, "dummy")
    venv = _wrap_normalize(train_raw, s, phase, previous)
    return _PhaseEnvs(venv if venv is not None else train_raw, venv, eval_env)


def _phase_model(s: CurriculaSettings, phase: Phase, index: int, envs: _PhaseEnvs, seed: int,
                 state: ChainState, previous: PhaseResult | None, payload: dict[str, Any] | None,
                 recorder: Recorder, device: str) -> CurriculaPPO:
    """The phase's model: restored from a mid-phase checkpoint's ``payload`` (weights,
    optimiser, normaliser statistics, counters, RNG), else built and entered from the
    previous phase (:func:`_enter_phase`); its CNN trainable or frozen as the phase says."""
    model = build_model(s, phase, envs.train, stream_seed(seed, index, 0), state.chain_timesteps_before, device)
    if payload is not None:
        model.policy.load_state_dict(payload["policy"])
        model.policy.optimizer.load_state_dict(payload["optimizer"])
        if envs.normalizer is not None and payload["vecnorm"] is not None:
            envs.normalizer.obs_rms = payload["vecnorm"]["obs_rms"]
            envs.normalizer.ret_rms = payload["vecnorm"]["ret_rms"]
        model.num_timesteps = int(payload["num_timesteps"])
        model._n_updates = int(payload["n_updates"])
        _restore_rng(payload["rng"])
    else:
        _enter_phase(model, s, phase, previous, recorder, state.chain_timesteps_before)
    net.set_cnn_trainable(model.policy, _cnn_trains(s, phase))
    return model


def _train_chunk(model: CurriculaPPO, train_env: VecEnv, state: ChainState, k: int, steps: int,
                 env_seed: int) -> float:
    """Train chunk ``k`` of the phase, ``steps`` timesteps from envs seeded ``env_seed``; adds
    its wall-clock and CPU seconds to ``state`` and counts it done. Returns its wall-clock s."""
    train_env.seed(env_seed)
    model._last_obs = None  # learn() resets with the seeds above
    model.update_log.clear()
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps, reset_num_timesteps=False, progress_bar=False)
    dt = time.perf_counter() - t0
    state.phase_train_s += dt
    state.phase_train_cpu_s += time.process_time() - c0
    state.chunks_done = k + 1
    return dt


def _evaluate(model: CurriculaPPO, envs: _PhaseEnvs, s: CurriculaSettings, state: ChainState,
              phase: Phase, index: int, steps: int, dt: float, eval_seed: int
              ) -> tuple[int, list[tuple[int, dict[str, float]]]]:
    """Evaluate the model after a chunk (envs seeded ``eval_seed``); returns the chain timestep
    and the chunk's rows: each update at its own chain timestep, the last with the evaluation
    and the chain's counters."""
    envs.evaluation.seed(eval_seed)
    t1 = time.perf_counter()
    ev = evaluate(model, envs.evaluation, s.eval_episodes, envs.normalizer)
    eval_s = time.perf_counter() - t1
    chain_steps = state.chain_timesteps_before + model.num_timesteps
    # Every update of the chunk at its own chain timestep; the last one's step is
    # the evaluation's, so its statistics join the evaluation's row.
    updates = [(state.chain_timesteps_before + n, {f"{phase}/{key}": v for key, v in u.items()})
               for n, u in model.update_log]
    values = {f"{phase}/{key}": v for key, v in ev.items()}
    if updates:
        assert updates[-1][0] == chain_steps
        values.update(updates[-1][1])
    values.update({
        f"{phase}/timesteps": float(model.num_timesteps),
        f"{phase}/train_s": state.phase_train_s,
        f"{phase}/train_cpu_s": state.phase_train_cpu_s,
        f"{phase}/fps": steps / dt,
        f"{phase}/eval_s": eval_s,
        "chain/timesteps": float(chain_steps),
        "chain/train_s": state.train_s_before + state.phase_train_s,
        "chain/train_cpu_s": state.train_cpu_before + state.phase_train_cpu_s,
        "chain/phase_index": float(index),
        "chain/success_rate": ev["success_rate"],
    })
    return chain_steps, [*updates[:-1], (chain_steps, values)]


def _keep_phase_model(checkpoint: Path, *, run_dir: Path, phase: Phase, recorder: Recorder) -> None:
    """The phase's last checkpoint copied to ``phase_<phase>.ckpt`` (atomically) and recorded as
    its ``model``: the pruning of older checkpoints never removes it."""
    final = run_dir / f"phase_{phase}{checkpoint.suffix}"
    tmp = final.with_name(final.name + ".tmp")
    shutil.copyfile(checkpoint, tmp)
    os.replace(tmp, final)
    recorder.artifact("model", final)


def _cnn_trains(s: CurriculaSettings, phase: Phase) -> bool:
    if s.curriculum == "developed":
        # Table 4: the CNN stays frozen until the phase that switches the camera on.
        return s.cnn_trainable[phase] and "rgbd" in DEVELOPED_MASKS[phase]
    return s.cnn_trainable[phase]


def _enter_phase(model: PPO, s: CurriculaSettings, phase: Phase, previous: PhaseResult | None,
                 recorder: Recorder, chain_steps: int) -> None:
    """Transfer from the previous phase: head resets, zero-init, optimiser (Table 4)."""
    if previous is None:
        return
    net.transfer(model.policy, previous.policy_state, s.head_reset[phase])
    if s.carry_optimizer and previous.optimizer_state is not None:
        model.policy.optimizer.load_state_dict(previous.optimizer_state)
    if s.curriculum == "developed" and s.zero_init_new_inputs:
        net.zero_init_new_inputs(model.policy, net.newly_on(previous.phase, phase))
    recorder.log(chain_steps, {f"{phase}/entered": 1.0})


__all__ = ["PHASES", "CurriculaPPO", "evaluate", "train_chain"]
