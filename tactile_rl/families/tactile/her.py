"""HER replay as baselines stores and samples it: whole episodes, per worker or pooled.

Paper §2.3 (Andrychowicz et al. 2017; baselines ``her/replay_buffer.py`` and
``her/her_sampler.py``), ``future`` strategy: a stored episode and a step ``t`` of it are
drawn uniformly; with probability ``future_p`` (0.8 = baselines' ``replay_k = 4``) the
desired goal is replaced by the achieved goal after a uniformly drawn step
``t' ∈ {t+1, …, T}`` of the same episode, and the reward of every sampled transition is
recomputed with the environment's ``compute_reward(ag[t+1], g)``.

**Compact episode storage.** Baselines keeps, per episode, ``o`` and ``ag`` for the
``T + 1`` states and ``g`` and ``u`` for the ``T`` steps; the next state of step ``t`` is
state ``t + 1`` of the same arrays, so an observation is stored once, not twice as in
SB3's transition buffers. We store the same arrays, as float32 (the touch envs declare
float64; the networks are float32 anyway). Per transition that is
``4 · (obs_dim · (T+1)/T + goal_dim · ((T+1)/T + 1) + action_dim)`` bytes
(:func:`bytes_per_transition`): 383 B for E1 on the hand (observation 61, goals 7,
actions 20), 754 B for E2 (observation 153).

**Per worker or pooled** (``replay`` setting). Baselines' 19 MPI workers each held
``buffer_size`` transitions of their own two envs' episodes and each sampled its
``batch_size`` from its own buffer (``replay = "per_worker"``): 19 × 10⁶ transitions in
all, about 100 paper epochs of data, 14.3 GB for E2 and 7.3 GB for E1 in this layout. With
``replay = "pooled"`` one buffer of ``buffer_size`` transitions holds every env's episodes
(about 5 paper epochs at 10⁶) and batches are drawn from all of them: the setting for
small machines. Both layouts are one ring of *rows*, a row being one episode on every env
(one cycle); the oldest row leaves first, as each worker's FIFO ring in baselines (all
workers write at the same rate). Per worker, sample ``i`` of a batch comes from worker
``i mod workers``, so a batch of ``workers × batch_size`` is exactly baselines' 19 batches.

Storage is allocated with ``np.zeros``, whose pages the OS maps only when first written:
resident memory grows with the episodes stored, up to the full size above. Checkpoints
hold only the rows written, as plain arrays (:meth:`EpisodeReplayBuffer.to_arrays`).
"""

from __future__ import annotations

from typing import Any, get_args

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import BaseBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, ReplayBufferSamples
from stable_baselines3.common.vec_env import VecEnv

from tactile_rl.families.tactile.settings import ReplayKind

REPLAYS: tuple[str, ...] = get_args(ReplayKind)
"""The replay layouts, as ``settings.ReplayKind`` declares them."""


def bytes_per_transition(obs_dim: int, goal_dim: int, action_dim: int, T: int) -> float:
    """Bytes one stored transition costs in :class:`EpisodeReplayBuffer` (float32)."""
    per_episode = (T + 1) * (obs_dim + goal_dim) + T * (goal_dim + action_dim)
    return 4.0 * per_episode / T


def capacity_rows(buffer_size: int, replay: str, n_envs: int, workers: int, T: int) -> int:
    """Rows (one episode on every env) a buffer of ``buffer_size`` transitions holds:
    ``buffer_size`` per worker (``per_worker``) or in all (``pooled``)."""
    if replay not in REPLAYS:
        raise ValueError(f"unknown replay {replay!r}; valid: {', '.join(REPLAYS)}")
    if workers < 1 or n_envs % workers:
        raise ValueError(f"{n_envs} envs cannot be split evenly over {workers} workers")
    envs_per_group = n_envs // workers if replay == "per_worker" else n_envs
    rows = buffer_size // (T * envs_per_group)
    if rows < 1:
        raise ValueError(
            f"buffer_size {buffer_size} holds less than one episode of {T} steps on each of "
            f"{envs_per_group} envs; raise buffer_size to at least {T * envs_per_group}"
        )
    return int(rows)


class EpisodeReplayBuffer(BaseBuffer):
    """Baselines' HER replay buffer behind SB3's ``add``/``sample`` interface.

    ``buffer_size``: transitions, per worker or in all (``replay``); ``episode_length``: T,
    every episode must last exactly T steps on every env (the hand envs truncate at T and
    never terminate); ``workers``: how the ``n_envs`` envs group into baselines' workers
    (``n_envs / workers`` consecutive envs each); ``env``: the VecEnv whose first env's
    ``compute_reward`` rewards relabelled goals (not checkpointed; see :meth:`set_env`).
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space[Any],
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        *,
        episode_length: int,
        workers: int = 1,
        replay: str = "pooled",
        future_p: float = 0.8,
        env: VecEnv | None = None,
    ) -> None:
        if not 0.0 <= future_p <= 1.0:
            raise ValueError(f"future_p must be a probability in [0, 1], got {future_p}")
        if optimize_memory_usage:
            raise ValueError("EpisodeReplayBuffer is already compact; optimize_memory_usage is not supported")
        super().__init__(buffer_size, observation_space, action_space, device=device, n_envs=n_envs)
        T = int(episode_length)
        self.T = T
        self.workers = int(workers)
        self.replay = replay
        self.rows = capacity_rows(buffer_size, replay, n_envs, self.workers, T)
        self.future_p = float(future_p)
        sub = observation_space.spaces
        for key in ("observation", "achieved_goal", "desired_goal"):
            if key not in sub or not isinstance(sub[key], spaces.Box):
                raise ValueError(f"HER needs a goal Dict observation space with a Box {key!r}")
        obs_shape, goal_shape = sub["observation"].shape, sub["desired_goal"].shape
        assert obs_shape is not None and goal_shape is not None, "goal envs have Box entries"
        self.obs_dim, self.goal_dim = int(np.prod(obs_shape)), int(np.prod(goal_shape))
        self._allocate()
        self.t = 0
        """Step of the episode being written into row ``pos``."""
        self.filled = 0
        """Rows holding complete episodes (≤ ``rows``)."""
        self.rows_written = 0
        """Rows completed since the buffer was made (normaliser bookkeeping)."""
        self.env = env

    def _allocate(self) -> None:
        n, T, rows = self.n_envs, self.T, self.rows
        self.obs = np.zeros((rows, n, T + 1, self.obs_dim), dtype=np.float32)
        self.ag = np.zeros((rows, n, T + 1, self.goal_dim), dtype=np.float32)
        self.g = np.zeros((rows, n, T, self.goal_dim), dtype=np.float32)
        self.actions = np.zeros((rows, n, T, self.action_dim), dtype=np.float32)

    # -- what it costs ---------------------------------------------------------------------

    @property
    def capacity(self) -> int:
        """Transitions it can hold (all envs)."""
        return self.rows * self.n_envs * self.T

    @property
    def nbytes(self) -> int:
        """Bytes of storage when full."""
        return int(self.obs.nbytes + self.ag.nbytes + self.g.nbytes + self.actions.nbytes)

    def size(self) -> int:
        """Transitions of complete episodes stored."""
        return self.filled * self.n_envs * self.T

    def set_env(self, env: VecEnv) -> None:
        self.env = env

    # -- writing ---------------------------------------------------------------------------

    def add(
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """One step on every env (SB3's call). Rewards are recomputed when sampled."""
        p, t = self.pos, self.t
        n = self.n_envs
        self.obs[p, :, t] = np.asarray(obs["observation"]).reshape(n, -1)
        self.ag[p, :, t] = np.asarray(obs["achieved_goal"]).reshape(n, -1)
        self.g[p, :, t] = np.asarray(obs["desired_goal"]).reshape(n, -1)
        self.actions[p, :, t] = np.asarray(action).reshape(n, -1)
        done = np.asarray(done, dtype=bool)
        last = t == self.T - 1
        if done.any() != last or (last and not done.all()):
            raise RuntimeError(
                f"an episode ended at step {t + 1} on some env, not after T = {self.T} steps on "
                "every env: the environment's time limit must equal settings.max_episode_steps"
            )
        if not last:
            self.t += 1
            return
        self.obs[p, :, self.T] = np.asarray(next_obs["observation"]).reshape(n, -1)
        self.ag[p, :, self.T] = np.asarray(next_obs["achieved_goal"]).reshape(n, -1)
        self.t = 0
        self.pos = (p + 1) % self.rows
        self.full = self.full or self.pos == 0
        self.filled = min(self.filled + 1, self.rows)
        self.rows_written += 1

    # -- sampling --------------------------------------------------------------------------

    def _envs_for(self, n: int) -> np.ndarray:
        """The env of each of ``n`` samples: uniform, or per worker ``i mod workers``."""
        if self.replay == "per_worker":
            per = self.n_envs // self.workers
            group = np.arange(n) % self.workers
            return group * per + np.random.randint(0, per, size=n)
        return np.random.randint(0, self.n_envs, size=n)

    def _transitions(self, rows: np.ndarray, envs: np.ndarray) -> tuple[DictReplayBufferSamples, np.ndarray]:
        """HER transitions of (row, env) episodes at uniform steps; returns the relabel mask too."""
        n = len(rows)
        t = np.random.randint(0, self.T, size=n)
        relabel = np.random.random_sample(n) < self.future_p
        future_t = t + 1 + (np.random.random_sample(n) * (self.T - t)).astype(np.int64)
        goal = self.g[rows, envs, t]
        goal[relabel] = self.ag[rows[relabel], envs[relabel], future_t[relabel]]
        ag, ag_next = self.ag[rows, envs, t], self.ag[rows, envs, t + 1]
        if self.env is None:
            raise RuntimeError("the replay buffer has no env to compute rewards with; call set_env(env)")
        reward = np.asarray(self.env.env_method("compute_reward", ag_next, goal, {}, indices=[0])[0],
                            dtype=np.float32).reshape(n, 1)

        def tensor(a: np.ndarray) -> th.Tensor:
            return th.as_tensor(a, device=self.device)

        goal_t = tensor(goal)
        samples = DictReplayBufferSamples(
            observations={"observation": tensor(self.obs[rows, envs, t]), "achieved_goal": tensor(ag),
                          "desired_goal": goal_t},
            actions=tensor(self.actions[rows, envs, t]),
            next_observations={"observation": tensor(self.obs[rows, envs, t + 1]),
                               "achieved_goal": tensor(ag_next), "desired_goal": goal_t},
            # Baselines' target has no done mask: the hand envs only ever end by time limit.
            dones=th.zeros((n, 1), device=self.device),
            rewards=tensor(reward),
        )
        return samples, relabel

    def sample(self, batch_size: int, env: Any = None) -> DictReplayBufferSamples:
        """``batch_size`` HER transitions from the stored episodes (see the module docstring)."""
        return self.sample_with_mask(batch_size)[0]

    def _get_samples(self, batch_inds: np.ndarray, env: Any = None) -> ReplayBufferSamples:
        """SB3's abstract hook; this buffer samples through :meth:`sample` only."""
        raise NotImplementedError("EpisodeReplayBuffer samples episodes: use sample()")

    def sample_with_mask(self, batch_size: int) -> tuple[DictReplayBufferSamples, np.ndarray]:
        """:meth:`sample` and which samples were relabelled (tests)."""
        if self.filled == 0:
            raise RuntimeError("the replay buffer holds no complete episode yet: collect one before sampling")
        rows = np.random.randint(0, self.filled, size=batch_size)
        return self._transitions(rows, self._envs_for(batch_size))

    def sample_recent(self, n_rows: int, n: int) -> DictReplayBufferSamples:
        """``n`` HER transitions from the ``n_rows`` rows written last (every env; per worker
        ``n / workers`` each), as baselines feeds its normaliser after every rollout."""
        if not 1 <= n_rows <= self.filled:
            raise RuntimeError(f"sample_recent needs 1 … {self.filled} complete rows, got {n_rows}")
        recent = (self.pos - 1 - np.arange(n_rows)) % self.rows
        rows = recent[np.random.randint(0, n_rows, size=n)]
        return self._transitions(rows, self._envs_for(n))[0]

    # -- checkpoints (plain arrays, no pickle) ----------------------------------------------

    _ARRAYS = ("obs", "ag", "g", "actions")

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The stored rows (only those written) and the counters, as JSON and arrays."""
        meta = {"rows": self.rows, "n_envs": self.n_envs, "T": self.T, "obs_dim": self.obs_dim,
                "goal_dim": self.goal_dim, "action_dim": int(self.action_dim), "replay": self.replay,
                "workers": self.workers, "pos": int(self.pos), "t": int(self.t),
                "filled": int(self.filled), "full": bool(self.full),
                "rows_written": int(self.rows_written)}
        return meta, {key: getattr(self, key)[: self.filled] for key in self._ARRAYS}

    def load_arrays(self, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        """Restore what :meth:`to_arrays` gave, into a buffer built with the same settings
        (``ValueError`` naming the first difference otherwise)."""
        mine, _ = self.to_arrays()
        for key in ("rows", "n_envs", "T", "obs_dim", "goal_dim", "action_dim", "replay", "workers"):
            if meta.get(key) != mine[key]:
                raise ValueError(f"its replay buffer has {key} = {meta.get(key)!r}, this run's has "
                                 f"{mine[key]!r} (buffer size, replay, envs or obs dim differ)")
        filled = int(meta["filled"])
        for key in self._ARRAYS:
            value = arrays.get(key)
            want = (filled, *getattr(self, key).shape[1:])
            if value is None or value.shape != want or value.dtype != np.float32:
                raise ValueError(f"its replay array {key} is {None if value is None else value.shape}, "
                                 f"expected float32 {want}")
        self._allocate()
        for key in self._ARRAYS:
            getattr(self, key)[:filled] = arrays[key]
        self.pos, self.t, self.filled = int(meta["pos"]), int(meta["t"]), filled
        self.full, self.rows_written = bool(meta["full"]), int(meta["rows_written"])
