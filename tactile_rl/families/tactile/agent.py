"""DDPG + HER with the paper's settings, built on Stable-Baselines3 (paper §2.3).

The paper's agent is OpenAI baselines' HER (Plappert et al. 2018). This module extends
SB3's :class:`~stable_baselines3.DDPG` at its seams — a features extractor, a replay-buffer
subclass (:mod:`.her`), an overridden ``_sample_action`` and ``train`` — so that one
gradient step, one exploration step and one normaliser update are baselines' own:

- actor and critic ``layers × hidden`` ReLU (3 × 256), Glorot-uniform weights, zero biases;
  the actor ends in tanh; both see ``[norm(observation), norm(desired_goal)]``
  (:class:`GoalObsExtractor`), the critic also the action in [−1, 1];
- inputs clipped to ±``clip_obs`` (200), normalised by running statistics
  (:mod:`.normalizer`, updated after every cycle from HER-relabelled transitions of the
  episodes just collected), clipped to ±``clip_norm`` (5);
- critic target ``clip(r + γ Q'(s', π'(s')), −1/(1−γ), 0)``; actor loss
  ``−mean Q(s, π(s)) + action_l2 · mean(π(s)²)``; both gradients from the same batch and
  the same parameters, then one Adam step each (lr 1e-3);
- target networks ``θ' ← polyak θ' + (1 − polyak) θ`` once per cycle (after its batches);
- exploration: ``π(s) + noise_eps · N(0, 1)`` clipped to [−1, 1], replaced with
  probability ``random_eps`` by a uniform action;
- HER ``future`` relabelling with probability ``her_future_p`` (0.8).

Training is organised in the paper's units (:func:`train`): an epoch is ``cycles`` cycles;
a cycle is one episode on each of ``workers × rollouts_per_worker`` vectorised
environments followed by ``batches_per_cycle`` gradient batches and one target update;
after every epoch ``test_rollouts`` deterministic episodes per worker give
``test/success_rate`` and ``test/mean_q``, and a checkpoint is written from which
:func:`train` resumes bit-identically.

How baselines' 19 MPI workers map onto one process (there is no MPI here):

- **Environments.** Worker ``w`` ran ``rollouts_per_worker`` envs side by side; we run all
  ``workers × rollouts_per_worker`` envs in one vectorised env, so a cycle collects the same
  number of episodes.
- **Gradient batches.** Each worker computed the gradient of its own ``batch_size`` samples
  and MPI averaged the gradients before one Adam step. The mean of equal-size batch means
  is the mean over their union, so one batch of ``workers × batch_size`` transitions gives
  that gradient (``pool_worker_batches=True``, the default); ``False`` uses ``batch_size``.
- **Normaliser.** MPI summed the workers' statistics: one pooled normaliser is the same.
- **Replay buffer.** Each worker held ``buffer_size`` transitions of its own episodes and
  sampled its batch from those only. ``replay = "per_worker"`` (the paper budget) keeps
  ``workers × buffer_size`` transitions and draws ``batch_size`` of every batch from each
  worker's episodes; ``replay = "pooled"`` holds ``buffer_size`` in all, for small
  machines (:mod:`.her`: compact episode storage and what each costs).
- **Test rollouts.** Baselines' evaluator runs ``rollout_batch_size`` (2) envs per worker
  for ``n_test_rollouts`` (10) rounds: 20 episodes per worker, 380 per epoch at 19 workers
  (the paper's text says 10 per worker). We do the same: ``test_rollouts`` rounds on
  ``workers × rollouts_per_worker`` envs.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import DDPG
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv
from torch import nn

from tactile_rl.families.base import Recorder
from tactile_rl.families.checkpoint import (
    Checkpoint,
    CheckpointError,
    RngParts,
    global_rng_state,
    read_checkpoint,
    restore_global_rng,
    write_checkpoint,
)
from tactile_rl.families.loop import Checkpoints, Chunk, Pending, Stop, run_chunks
from tactile_rl.families.tactile.callbacks import CycleCallback
from tactile_rl.families.tactile.her import EpisodeReplayBuffer
from tactile_rl.families.tactile.normalizer import RunningNormalizer
from tactile_rl.families.tactile.settings import TactileSettings

# --- network input ----------------------------------------------------------------------


class GoalObsExtractor(BaseFeaturesExtractor):
    """``[norm(observation), norm(desired_goal)]``: what baselines' actor and critic see.

    ``achieved_goal`` is not an input (baselines feeds ``o`` and ``g`` only). Input: a dict
    of float tensors ``(batch, obs_dim)`` / ``(batch, goal_dim)``; output
    ``(batch, obs_dim + goal_dim)``.
    """

    def __init__(self, observation_space: spaces.Dict, clip_obs: float = 200.0,
                 clip_norm: float = 5.0) -> None:
        obs_shape, goal_shape = observation_space["observation"].shape, observation_space["desired_goal"].shape
        assert obs_shape is not None and goal_shape is not None, "goal envs have Box entries"
        obs_dim, goal_dim = int(np.prod(obs_shape)), int(np.prod(goal_shape))
        super().__init__(observation_space, features_dim=obs_dim + goal_dim)
        self.obs_norm = RunningNormalizer(obs_dim, clip_obs, clip_norm)
        self.goal_norm = RunningNormalizer(goal_dim, clip_obs, clip_norm)

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        return th.cat(
            [self.obs_norm(observations["observation"]), self.goal_norm(observations["desired_goal"])],
            dim=1,
        )


# --- the algorithm ----------------------------------------------------------------------


class PaperDDPG(DDPG):
    """SB3 DDPG whose exploration, normaliser and gradient step are baselines' HER.

    Build it with :func:`make_agent`. ``train_freq`` must be one episode (``T`` steps of the
    vectorised env) so that every ``train`` call is one cycle.
    """

    replay_buffer: EpisodeReplayBuffer  # type: ignore[assignment]  # SB3 types it ReplayBuffer

    def __init__(self, *args: Any, action_l2: float = 1.0, random_eps: float = 0.3,
                 noise_eps: float = 0.2, lr_actor: float = 1e-3, lr_critic: float = 1e-3,
                 clip_return: float | None = None, **kwargs: Any) -> None:
        self.action_l2 = float(action_l2)
        self.random_eps = float(random_eps)
        self.noise_eps = float(noise_eps)
        self.lr_actor = float(lr_actor)
        self.lr_critic = float(lr_critic)
        self._clip_return = clip_return
        super().__init__(*args, **kwargs)
        # SB3's default logger makes an empty tempdir/SB3-<time> folder at every ``learn``
        # call, one per epoch; this one writes nothing.
        self.set_logger(Logger(folder=None, output_formats=[]))

    def _setup_model(self) -> None:
        super()._setup_model()
        self.clip_return = (1.0 / (1.0 - self.gamma)) if self._clip_return is None else float(self._clip_return)
        # Baselines' dense layers: Glorot-uniform kernels, zero biases.
        for net in (self.actor, self.critic):
            for module in net.modules():
                if isinstance(module, nn.Linear):
                    nn.init.xavier_uniform_(module.weight)
                    nn.init.zeros_(module.bias)
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic_target.load_state_dict(self.critic.state_dict())
        for group in self.actor.optimizer.param_groups:
            group["lr"] = self.lr_actor
        for group in self.critic.optimizer.param_groups:
            group["lr"] = self.lr_critic
        self.explore_rng = np.random.default_rng(self.seed)
        # Rows of episodes the buffer had written when the normaliser last read it.
        self.norm_rows = 0
        self.cycle_losses: list[tuple[float, float]] = []
        """(critic, actor) loss, mean over each cycle's batches, since the last epoch."""

    # -- acting ----------------------------------------------------------------------------

    @th.no_grad()
    def policy_action(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The actor's deterministic action in [−1, 1], shape ``(n_envs, action_dim)``."""
        obs_tensor, _ = self.policy.obs_to_tensor(obs)
        return self.actor(obs_tensor).cpu().numpy()

    @th.no_grad()
    def q_value(self, obs: dict[str, np.ndarray], action: np.ndarray) -> np.ndarray:
        """The critic's ``Q(s, a)`` for a batch (``action`` in [−1, 1]), shape ``(batch,)``."""
        obs_tensor, _ = self.policy.obs_to_tensor(obs)
        act = th.as_tensor(np.asarray(action, dtype=np.float32), device=self.device)
        return self.critic(obs_tensor, act)[0].squeeze(1).cpu().numpy()

    def _sample_action(self, learning_starts: int, action_noise: Any = None,
                       n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Baselines' exploration (``ddpg._get_actions``), in the scaled space [−1, 1]."""
        assert self._last_obs is not None and isinstance(self._last_obs, dict)
        scaled = self.policy_action(self._last_obs).astype(np.float64)
        scaled = np.clip(scaled + self.noise_eps * self.explore_rng.standard_normal(scaled.shape), -1.0, 1.0)
        random_rows = self.explore_rng.random(n_envs) < self.random_eps
        scaled[random_rows] = self.explore_rng.uniform(-1.0, 1.0, size=(int(random_rows.sum()), scaled.shape[1]))
        scaled = scaled.astype(np.float32)
        return self.policy.unscale_action(scaled), scaled

    # -- learning --------------------------------------------------------------------------

    def update_normalizer(self) -> None:
        """Feed the normaliser HER-relabelled transitions of the episodes added since the
        last call (``T × episodes`` of them, ``T × rollouts_per_worker`` from each worker,
        as baselines' ``store_episode`` does on every worker before MPI sums them)."""
        buffer = self.replay_buffer
        new_rows = buffer.rows_written - self.norm_rows
        if new_rows <= 0:
            return
        if buffer.t != 0:
            raise RuntimeError(
                "a cycle ended inside an episode: the environment's time limit must equal "
                "settings.max_episode_steps (every env must truncate after exactly T steps)"
            )
        new_rows = min(new_rows, buffer.filled)
        batch = buffer.sample_recent(new_rows, new_rows * buffer.T * self.n_envs)
        extractor = self.actor.features_extractor
        assert isinstance(extractor, GoalObsExtractor)
        extractor.obs_norm.update(batch.observations["observation"].cpu().numpy())
        extractor.goal_norm.update(batch.observations["desired_goal"].cpu().numpy())
        # Target networks use the same statistics (baselines shares o_stats / g_stats).
        self.actor_target.features_extractor.load_state_dict(extractor.state_dict())
        self.norm_rows = int(buffer.rows_written)

    def critic_target_values(self, data: DictReplayBufferSamples) -> th.Tensor:
        """``clip(r + γ (1 − done) Q'(s', π'(s')), −clip_return, 0)``, shape ``(batch, 1)``.

        ``done`` is 0 for time-limit ends (SB3's timeout handling), so with the hand envs,
        which never terminate, this is baselines' target without a done mask.
        """
        with th.no_grad():
            next_features = self.actor_target.features_extractor(data.next_observations)
            next_pi = _mlp(self.actor_target.mu, next_features)
            next_q = _mlp(self.critic_target.q_networks[0], th.cat([next_features, next_pi], dim=1))
            target = data.rewards + (1.0 - data.dones) * self.gamma * next_q
            return th.clamp(target, -self.clip_return, 0.0)

    def losses(self, data: DictReplayBufferSamples) -> tuple[th.Tensor, th.Tensor]:
        """``(critic_loss, actor_loss)`` of one batch at the current parameters.

        Critic: mean squared error to :meth:`critic_target_values`. Actor:
        ``−mean Q(s, π(s)) + action_l2 · mean(π(s)²)`` (π in [−1, 1], i.e. baselines' π/max_u).

        The same operations as SB3's ``critic(obs, a)`` / ``actor(obs)`` calls
        (:meth:`reference_losses`), bit for bit (``test_fast_paths.py``), with less work: the
        normalised inputs of ``s`` are computed once for the three passes that read them
        and those of ``s'`` once for both target networks (SB3 renormalises for every
        call; actor and critic share the extractor, targets share the target's), and
        the ReLUs work in place on their linear layer's fresh output.
        """
        target = self.critic_target_values(data)
        features = self.actor.features_extractor(data.observations)
        critic_net = self.critic.q_networks[0]
        critic_loss = F.mse_loss(_mlp(critic_net, th.cat([features, data.actions], dim=1)), target)
        pi = _mlp(self.actor.mu, features)
        q_pi = _mlp(critic_net, th.cat([features, pi], dim=1))
        actor_loss = -q_pi.mean() + self.action_l2 * pi.square().mean()
        return critic_loss, actor_loss

    def reference_losses(self, data: DictReplayBufferSamples) -> tuple[th.Tensor, th.Tensor]:
        """:meth:`losses` through SB3's own forward calls, as before it was fused: kept
        only to show the two equal (``test_fast_paths.py``) and to time the old path
        (``benchmarks/tactile_epoch_profile.py --compare``)."""
        with th.no_grad():
            next_q = self.critic_target(data.next_observations, self.actor_target(data.next_observations))[0]
            target = th.clamp(data.rewards + (1.0 - data.dones) * self.gamma * next_q, -self.clip_return, 0.0)
        critic_loss = F.mse_loss(self.critic(data.observations, data.actions)[0], target)
        pi = self.actor(data.observations)
        actor_loss = -self.critic(data.observations, pi)[0].mean() + self.action_l2 * pi.square().mean()
        return critic_loss, actor_loss

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        """One cycle's learning: normaliser update, ``gradient_steps`` batches, target update."""
        self.update_normalizer()
        self.policy.set_training_mode(True)
        actor_params = list(self.actor.parameters())
        critic_losses, actor_losses = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size)
            critic_loss, actor_loss = self.losses(data)
            # Both gradients at the same parameters, as baselines computes them in one pass.
            actor_grads = th.autograd.grad(actor_loss, actor_params)
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            for param, grad in zip(actor_params, actor_grads, strict=True):
                param.grad = grad
            self.critic.optimizer.step()
            self.actor.optimizer.step()
            critic_losses.append(critic_loss.item())
            actor_losses.append(actor_loss.item())
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
        self.policy.set_training_mode(False)
        if critic_losses:
            self.cycle_losses.append((float(np.mean(critic_losses)), float(np.mean(actor_losses))))


def _mlp(net: nn.Module, x: th.Tensor) -> th.Tensor:
    """``net(x)`` for SB3's ``Linear``/``ReLU``/``Tanh`` stacks, each ReLU in place on the
    fresh output of the layer before it (that output is saved by no backward pass, so
    autograd allows it): the same values as ``net(x)`` without a second buffer per layer."""
    fresh = False  # whether x is a linear layer's own output (never the caller's tensor)
    for module in net.children():
        if isinstance(module, nn.Linear):
            x, fresh = F.linear(x, module.weight, module.bias), True
        elif isinstance(module, nn.ReLU) and fresh:
            x, fresh = th.relu_(x), False
        else:
            x, fresh = module(x), False
    return x


def gradient_batch_size(settings: TactileSettings, pool_worker_batches: bool = True) -> int:
    """Transitions per gradient step: ``workers × batch_size`` when the workers' MPI-averaged
    gradients are pooled into one batch (see the module docstring), else ``batch_size``."""
    return settings.batch_size * (settings.workers if pool_worker_batches else 1)


def make_agent(env: VecEnv, settings: TactileSettings, seed: int, *,
               pool_worker_batches: bool = True, device: str = "cpu") -> PaperDDPG:
    """The paper's agent on ``env`` (a VecEnv of ``workers × rollouts_per_worker`` goal envs)."""
    s = settings
    return PaperDDPG(
        "MultiInputPolicy",
        env,
        learning_rate=s.lr_actor,
        buffer_size=s.buffer_size,
        learning_starts=0,
        batch_size=gradient_batch_size(s, pool_worker_batches),
        tau=1.0 - s.polyak,
        gamma=s.gamma,
        train_freq=(s.max_episode_steps, "step"),
        gradient_steps=s.batches_per_cycle,
        action_noise=None,
        replay_buffer_class=EpisodeReplayBuffer,
        replay_buffer_kwargs={"future_p": s.her_future_p, "episode_length": s.max_episode_steps,
                              "workers": s.workers, "replay": s.replay, "env": env},
        policy_kwargs={
            "net_arch": [s.hidden] * s.layers,
            "activation_fn": nn.ReLU,
            "features_extractor_class": GoalObsExtractor,
            "features_extractor_kwargs": {"clip_obs": s.clip_obs, "clip_norm": s.clip_norm},
            "share_features_extractor": True,
            "n_critics": 1,
        },
        action_l2=s.action_l2,
        random_eps=s.random_eps,
        noise_eps=s.noise_eps,
        lr_actor=s.lr_actor,
        lr_critic=s.lr_critic,
        seed=seed,
        device=device,
        verbose=0,
    )


# --- testing ----------------------------------------------------------------------------


def evaluate(model: PaperDDPG, env: VecEnv, rounds: int, max_episode_steps: int) -> dict[str, float]:
    """``rounds`` deterministic episodes on every env of ``env`` (baselines' test rollouts).

    Returns ``success_rate`` (fraction of episodes whose last step is a success) and
    ``mean_q`` (mean critic value ``Q(s, π(s))`` over every step of every episode).
    """
    successes: list[float] = []
    q_values: list[np.ndarray] = []
    for _ in range(rounds):
        obs = env.reset()
        for t in range(max_episode_steps):
            assert isinstance(obs, dict)
            action = model.policy_action(obs)
            q_values.append(model.q_value(obs, action))
            obs, _, dones, infos = env.step(model.policy.unscale_action(action))
            if t == max_episode_steps - 1:
                if not np.all(dones):
                    raise RuntimeError("test episodes did not end after max_episode_steps steps")
                successes.extend(float(info.get("is_success", 0.0)) for info in infos)
    return {"success_rate": float(np.mean(successes)), "mean_q": float(np.mean(np.concatenate(q_values)))}


# --- checkpoints ------------------------------------------------------------------------


def save_checkpoint(model: PaperDDPG, path: Path, epochs_done: int, extra: dict[str, Any]) -> Path:
    """Write everything :func:`load_checkpoint` needs to resume after ``epochs_done`` epochs,
    as one checkpoint file (``families/checkpoint.py``: no pickle inside); returns its path.

    It holds the weights with the normaliser's statistics and both Adam states (torch
    tensors), the replay buffer's stored rows and counters (arrays), the step counters, the
    RNG states as data, and ``extra`` (JSON: the settings and seed).
    """
    counters = {"epochs_done": epochs_done, "num_timesteps": model.num_timesteps,
                "n_updates": model._n_updates, "episode_num": model._episode_num,
                "norm_rows": model.norm_rows}
    return write_agent_checkpoint(path, counters, model.explore_rng.bit_generator.state,
                                  model.replay_buffer, model.get_parameters(), extra, global_rng_state())


def write_agent_checkpoint(path: Path, counters: dict[str, int], explore_rng: Mapping[str, Any], buffer: Any,
                           params: dict[str, Any], extra: dict[str, Any], rng: RngParts) -> Path:
    """The tactile checkpoint layout, written once for :func:`save_checkpoint` and for the
    conversion of old checkpoints (``families/legacy.py``): ``counters`` (epochs_done,
    num_timesteps, n_updates, episode_num, norm_rows), the exploration generator's state, a
    replay buffer with ``to_arrays()``, the parameters (``get_parameters()``), ``extra``."""
    rng_meta, rng_arrays, rng_tensors = rng
    buffer_meta, buffer_arrays = buffer.to_arrays()
    meta = {"family": "tactile", **{k: int(v) for k, v in counters.items()}, "explore_rng": dict(explore_rng),
            "replay": buffer_meta, "extra": extra, **rng_meta}
    arrays = {**{f"replay/{k}": v for k, v in buffer_arrays.items()}, **rng_arrays}
    return write_checkpoint(path, meta, arrays, {"params": params, **rng_tensors})


def _read(path: Path, *, tensors: bool = True) -> Checkpoint:
    ckpt = read_checkpoint(Path(path), tensors=tensors)
    if ckpt.meta.get("family") != "tactile":
        raise CheckpointError(f"checkpoint {path} is not a tactile agent checkpoint "
                              f"(family {ckpt.meta.get('family')!r})")
    return ckpt


def load_checkpoint(model: PaperDDPG, path: Path) -> dict[str, Any]:
    """Restore ``model`` (built by :func:`make_agent` with the same settings) from a
    checkpoint file; returns its metadata (``epochs_done``, ``extra`` …)."""
    ckpt = _read(path)
    meta = ckpt.meta
    buffer = model.replay_buffer
    stored = {k[len("replay/"):]: v for k, v in ckpt.arrays.items() if k.startswith("replay/")}
    try:
        buffer.load_arrays(meta["replay"], stored)
    except ValueError as exc:
        raise CheckpointError(f"checkpoint {path}: {exc}") from None
    model.set_parameters(ckpt.tensors["params"], exact_match=True, device=model.device)
    model.num_timesteps = int(meta["num_timesteps"])
    model._n_updates = int(meta["n_updates"])
    model._episode_num = int(meta["episode_num"])
    model.norm_rows = int(meta["norm_rows"])
    restore_global_rng(ckpt)
    model.explore_rng.bit_generator.state = meta["explore_rng"]
    return meta


def checkpoint_settings(path: Path) -> dict[str, Any]:
    """The settings a checkpoint's agent was trained with (as :func:`train` saved them)."""
    settings = dict(_read(path, tensors=False).meta["extra"]["settings"])
    # JSON has no tuples: give tuple-typed fields back their type.
    for f in dataclasses.fields(TactileSettings):
        if isinstance(settings.get(f.name), list):
            settings[f.name] = tuple(settings[f.name])
    return settings


def load_weights(model: PaperDDPG, path: Path) -> dict[str, Any]:
    """Only the networks, normaliser statistics and optimiser states of a checkpoint: for
    probing or testing a trained agent (E11) without its replay buffer. ``model`` may be
    built with a small ``buffer_size``; returns the checkpoint's metadata."""
    ckpt = _read(path)
    model.set_parameters(ckpt.tensors["params"], exact_match=True, device=model.device)
    return ckpt.meta


# --- the training entry point -----------------------------------------------------------


def _epoch_seed(seed: int, epoch: int, stream: int) -> int:
    """Seed of the env stream ``stream`` (0 train, 1 test) at the start of ``epoch``.

    Every env is reseeded at each epoch boundary, so an epoch's episodes depend only on
    ``(seed, epoch)`` and the learner's state — what makes resuming exact.
    """
    return int(np.random.SeedSequence([seed, epoch, stream]).generate_state(1)[0] % (2**31 - 1000))


def _vec_env(env_fn: Callable[[], gym.Env], n: int, kind: str) -> VecEnv:
    if kind == "dummy":
        return DummyVecEnv([env_fn] * n)
    if kind == "subproc":
        return SubprocVecEnv([env_fn] * n)
    raise ValueError(f"unknown vec_env {kind!r}; valid: dummy, subproc")


def train(
    env_fn: Callable[[], gym.Env],
    settings: TactileSettings,
    seed: int,
    recorder: Recorder,
    run_dir: Path,
    resume_from: Path | None = None,
    *,
    device: str = "cpu",
    stop_after_epochs: int | None = None,
    stop_at: int | None = None,
    checkpoint_every_s: float = 0.0,
) -> PaperDDPG:
    """Train DDPG + HER for ``settings.epochs`` epochs; returns the trained agent.

    ``env_fn``: builds one goal-dict env that truncates after ``settings.max_episode_steps``
    steps (e.g. ``lambda: make_env(task, condition, max_episode_steps=T)``); it is called
    ``workers × rollouts_per_worker`` times for training and as often again for testing.
    How gradients pool (``pool_worker_batches``), the replay layout (``replay``) and how the
    envs are stepped (``vec_env``) come from ``settings``.
    Each epoch is a chunk of the shared loop (``families/loop.py``): after every epoch ``e``
    (0-based) it logs at step ``e``: ``test/success_rate``, ``test/mean_q``,
    ``train/success_rate``, ``train/critic_loss``, ``train/actor_loss``, ``train/episodes``
    and ``train/timesteps`` (cumulative), ``time/epoch_s`` (wall) and ``time/epoch_cpu_s``
    (CPU seconds of this process, all its threads), and the loop's ``time/checkpoint_s`` and
    ``time/checkpoint_bytes``; writes the checkpoint file
    ``run_dir/checkpoint-<epochs done>.ckpt`` (a new file each epoch; the runner keeps the
    two newest once the new one is recorded) and records it as artifact ``checkpoint``.
    ``resume_from``: such a checkpoint; training continues after its last epoch and, with
    the same settings and seed, reproduces the uninterrupted run bit for bit.
    ``stop_at``: the run's stop point in epochs done (``Job.stop_at``): no epoch past it, then
    :class:`~tactile_rl.families.base.StopPointReached`. ``stop_after_epochs``: return after
    that many epochs of this call (tests, scripts). ``checkpoint_every_s``: write a checkpoint
    only once that many wall-clock seconds have passed since the last (and at the end or a
    stop), not after every epoch (``families/loop.py`` ``Checkpoints``).
    """
    s = settings
    n_envs = s.workers * s.rollouts_per_worker
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    train_env = _vec_env(env_fn, n_envs, s.vec_env)
    # Baselines' evaluator: the same number of envs per worker as its rollout worker.
    test_env = _vec_env(env_fn, n_envs, s.vec_env)
    try:
        model = make_agent(train_env, s, seed, pool_worker_batches=s.pool_worker_batches, device=device)
        start_epoch = 0
        if resume_from is not None:
            start_epoch = int(load_checkpoint(model, Path(resume_from))["epochs_done"])
        # The simulator, torch and SB3 leave ~3·10⁵ long-lived Python objects that every full
        # garbage collection would walk; freezing them saves ~10 % of a paper-size gradient
        # step (HER allocates thousands of small objects per batch). Undone when we return.
        gc.collect()
        gc.freeze()
        try:
            run_chunks(_epochs(model, train_env, test_env, s, seed, start_epoch, recorder), recorder, run_dir,
                       Stop(at=stop_at, after_chunks=stop_after_epochs), Checkpoints(checkpoint_every_s))
        finally:
            gc.unfreeze()
    finally:
        train_env.close()
        test_env.close()
    return model


def _epochs(model: PaperDDPG, train_env: VecEnv, test_env: VecEnv, s: TactileSettings, seed: int,
            start_epoch: int, recorder: Recorder) -> Iterator[Pending]:
    """The epochs from ``start_epoch`` on, as chunks of the shared loop (not trained until called)."""
    for epoch in range(start_epoch, s.epochs):
        yield Pending(epoch, functools.partial(_epoch, model, train_env, test_env, s, seed, epoch, recorder))


def _epoch(model: PaperDDPG, train_env: VecEnv, test_env: VecEnv, s: TactileSettings, seed: int,
           epoch: int, recorder: Recorder) -> Chunk:
    """Train and test epoch ``epoch`` (0-based): ``cycles`` cycles (progress after each), then
    the test rollouts."""
    n_envs, T = s.workers * s.rollouts_per_worker, s.max_episode_steps
    t0, c0 = time.perf_counter(), time.process_time()
    train_env.seed(_epoch_seed(seed, epoch, 0))
    model._last_obs = None  # reset (with the seeds above) at the start of learn()
    callback = CycleCallback(recorder, epoch * s.cycles, s.epochs * s.cycles)
    model.learn(total_timesteps=s.cycles * n_envs * T, callback=callback,
                # None: SB3 then never dumps its own logs (we log per epoch).
                reset_num_timesteps=False, log_interval=None)  # type: ignore[arg-type]
    test_env.seed(_epoch_seed(seed, epoch, 1))
    test = evaluate(model, test_env, s.test_rollouts, T)
    losses = np.array(model.cycle_losses).reshape(-1, 2)
    model.cycle_losses.clear()
    values = {
        "test/success_rate": test["success_rate"],
        "test/mean_q": test["mean_q"],
        "train/success_rate": callback.success_rate,
        "train/critic_loss": float(losses[:, 0].mean()) if len(losses) else float("nan"),
        "train/actor_loss": float(losses[:, 1].mean()) if len(losses) else float("nan"),
        "train/episodes": float(model.num_timesteps // T),
        "train/timesteps": float(model.num_timesteps),
        "time/epoch_s": time.perf_counter() - t0,
        "time/epoch_cpu_s": time.process_time() - c0,
    }
    extra = {"settings": dataclasses.asdict(s), "seed": seed}
    return Chunk(
        mark=epoch + 1, rows=[(epoch, values)],
        save=lambda path: save_checkpoint(model, path, epoch + 1, extra),
        progress=((epoch + 1) * s.cycles, s.epochs * s.cycles, "cycle"),
        show={"test_success": test["success_rate"]},
    )
