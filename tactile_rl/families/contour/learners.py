"""The two learners of the contour study: tabular Q-learning and the CLUP contextual bandit.

Both work on 3 states (the classifier's partitions high / center / low, §2.4) × 5 arms
(0.75 cm moves at 135°, 155°, 180°, 225°, 270°) and share one interface:

- ``select(state) -> action`` — the arm to pull in this context (an index into the actions);
- ``update(state, action, reward, next_state)`` — learn from one transition; ``next_state``
  is None when the trial ended with this action (closure or loss of grasp);
- ``expected_reward() -> [3, 5]`` — the learner's value of every state-action pair
  (Fig. 7's pie-slice colours);
- ``counts() -> [3, 5]`` — how often each pair was taken (Fig. 7's numbers by each slice);
- ``arrivals() -> [3]`` — context arrivals per state (the sum of ``counts`` over arms);
- ``policy() -> [3]`` — the best action per state; ties are drawn uniformly from the
  learner's generator, as in ``select`` (so call it once and keep the result).

Pure numpy; every random choice draws from the ``np.random.Generator`` passed in.
"""

from __future__ import annotations

import math

import numpy as np

from tactile_rl.families.contour.paper import CONTROL_Z

N_STATES = 3
N_ACTIONS = 5


def control_function(t: float | np.ndarray, z: float = CONTROL_Z) -> float | np.ndarray:
    """CLUP's control function D(t) = t^z · ln t (paper Eq. 1, Fig. 2), for t ≥ 1.

    ``t`` is the number of context arrivals so far (the time step, counting from 1). The
    paper writes ``log``; the natural logarithm is used, as in CLUP's source [27].
    """
    if isinstance(t, np.ndarray):
        tt = t.astype(float)
        return np.power(tt, z) * np.log(tt)
    return float(t) ** z * math.log(float(t))


def _argmax_random(values: np.ndarray, rng: np.random.Generator) -> int:
    """An index of the largest value, uniformly among ties."""
    best = np.flatnonzero(values == values.max())
    return int(best[0]) if best.size == 1 else int(rng.choice(best))


class _Tabular:
    """The reads both learners share, over their [states, arms] table of values
    (:meth:`values`) and visit counts ``n``."""

    rng: np.random.Generator
    n: np.ndarray

    def values(self) -> np.ndarray:
        raise NotImplementedError

    def expected_reward(self) -> np.ndarray:
        return self.values().copy()

    def counts(self) -> np.ndarray:
        return self.n.copy()

    def arrivals(self) -> np.ndarray:
        return self.n.sum(axis=1)

    def policy(self) -> np.ndarray:
        return np.array([_argmax_random(row, self.rng) for row in self.values()], dtype=np.int64)


class QLearner(_Tabular):
    """ε-greedy tabular Q-learning (§2.3.1): Q ← Q + α (r + γ max Q(s′) − Q).

    With probability ε the action is uniform over all arms, otherwise the greedy arm
    (uniform among ties). ε decays toward ``epsilon_min`` as
    ε_min + (ε − ε_min)·exp(−epsilon_decay·t) with t the number of updates so far;
    ``epsilon_decay=0`` keeps it constant, as in the paper (ε 0.8).
    A transition that ends a trial (``next_state`` None) does not bootstrap.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        alpha: float = 0.25,
        gamma: float = 1.0,
        epsilon: float = 0.8,
        epsilon_decay: float = 0.0,
        epsilon_min: float = 0.0,
        n_states: int = N_STATES,
        n_actions: int = N_ACTIONS,
    ) -> None:
        self.rng = rng
        self.alpha = alpha
        self.gamma = gamma
        self.epsilon0 = epsilon
        self.epsilon_decay = epsilon_decay
        self.epsilon_min = epsilon_min
        self.q = np.zeros((n_states, n_actions))
        self.n = np.zeros((n_states, n_actions), dtype=np.int64)
        self.t = 0
        self.explored = 0
        """How many selections so far were random (exploration)."""

    @property
    def epsilon(self) -> float:
        """The exploration rate for the next selection."""
        floor = self.epsilon_min
        return floor + (self.epsilon0 - floor) * math.exp(-self.epsilon_decay * self.t)

    def select(self, state: int) -> int:
        if self.rng.random() < self.epsilon:
            self.explored += 1
            return int(self.rng.integers(self.q.shape[1]))
        return _argmax_random(self.q[state], self.rng)

    def update(self, state: int, action: int, reward: float, next_state: int | None) -> None:
        target = reward if next_state is None else reward + self.gamma * self.q[next_state].max()
        self.q[state, action] += self.alpha * (target - self.q[state, action])
        self.n[state, action] += 1
        self.t += 1

    def values(self) -> np.ndarray:
        return self.q


class CLUPLearner(_Tabular):
    """Contextual Learning with Uniform Partition for a single learner (§2.3.2, Fig. 3).

    The partitions are the classifier's three states. At time t (1, 2, …: every call of
    ``select`` is one context arrival) the under-explored arms of partition p are
    F_ue = {f : N_{f,p} ≤ D(t)} (Eq. 2). If F_ue is non-empty an arm is drawn uniformly
    from it (explore); otherwise an arm of highest mean reward r̄_{f,p} (Eq. 3), uniformly
    among ties (exploit). ``update`` applies the incremental mean of Eq. 4,
    r̄ ← (r̄·N + r)/(N + 1), and N ← N + 1. ``next_state`` is unused: a bandit.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        z: float = CONTROL_Z,
        n_states: int = N_STATES,
        n_actions: int = N_ACTIONS,
    ) -> None:
        self.rng = rng
        self.z = z
        self.mean = np.zeros((n_states, n_actions))
        self.n = np.zeros((n_states, n_actions), dtype=np.int64)
        self.t = 0
        self.explored = 0
        """How many selections so far were exploration (F_ue non-empty)."""
        self.last_explored = False
        """Whether the latest selection explored."""

    def under_explored(self, state: int, t: int) -> np.ndarray:
        """Indices of the arms of ``state`` with N ≤ D(t) (Eq. 2)."""
        return np.flatnonzero(self.n[state] <= control_function(t, self.z))

    def select(self, state: int) -> int:
        self.t += 1
        ue = self.under_explored(state, self.t)
        self.last_explored = ue.size > 0
        if self.last_explored:
            self.explored += 1
            return int(ue[0]) if ue.size == 1 else int(self.rng.choice(ue))
        return _argmax_random(self.mean[state], self.rng)

    def update(self, state: int, action: int, reward: float, next_state: int | None) -> None:
        n = self.n[state, action]
        self.mean[state, action] = (self.mean[state, action] * n + reward) / (n + 1)
        self.n[state, action] = n + 1

    def values(self) -> np.ndarray:
        return self.mean


def clup_explored(
    states: np.ndarray, actions: np.ndarray, z: float = CONTROL_Z, n_actions: int = N_ACTIONS
) -> np.ndarray:
    """Which of a CLUP run's selections explored, replayed from its log: bool [T] for the
    context ``states`` [T] and arm indices ``actions`` [T] it logged. Selection t (1-based)
    explored iff some arm of its partition had N ≤ D(t) (Eq. 2), exactly as
    :meth:`CLUPLearner.select` decides (its ``explored`` count is this array's sum)."""
    n = np.zeros((int(np.max(states, initial=0)) + 1, n_actions), dtype=np.int64)
    out = np.zeros(len(states), dtype=bool)
    for t, (s, a) in enumerate(zip(states, actions, strict=True), start=1):
        out[t - 1] = bool((n[int(s)] <= control_function(t, z)).any())
        n[int(s), int(a)] += 1
    return out


def make_learner(
    name: str,
    rng: np.random.Generator,
    *,
    alpha: float = 0.25,
    gamma: float = 1.0,
    epsilon: float = 0.8,
    epsilon_decay: float = 0.0,
    epsilon_min: float = 0.0,
    z: float = CONTROL_Z,
) -> QLearner | CLUPLearner:
    """The learner called ``name`` (``q`` or ``clup``) with its parameters."""
    if name == "q":
        return QLearner(
            rng,
            alpha=alpha,
            gamma=gamma,
            epsilon=epsilon,
            epsilon_decay=epsilon_decay,
            epsilon_min=epsilon_min,
        )
    if name == "clup":
        return CLUPLearner(rng, z=z)
    raise ValueError(f"unknown learner {name!r}; expected 'q' or 'clup'")
