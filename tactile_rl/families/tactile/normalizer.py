"""Running mean/std normaliser of observations and goals, as OpenAI baselines' HER does it.

Paper §2.3 (settings follow Plappert et al. 2018 / baselines ``her/normalizer.py``):
inputs are first clipped to ±``clip_obs`` (200), then normalised with running statistics
and clipped to ±``clip_norm`` (5). Statistics are sums over every value ever added:
``mean = sum / count``, ``std = sqrt(max(eps², sumsq / count − mean²))`` with
``eps = 1e-2``; ``count`` starts at 1 and, until the first update, ``mean = 0`` and
``std = 1`` (baselines' initial values). Statistics are updated only through
:meth:`RunningNormalizer.update`, never by a forward pass, and live in torch buffers so
they travel with the policy's ``state_dict`` (checkpoints, target networks).
"""

from __future__ import annotations

import numpy as np
import torch as th
from torch import nn


class RunningNormalizer(nn.Module):
    """Normalise vectors of ``size`` values: ``clip((clip(x, ±clip_obs) − mean) / std, ±clip_norm)``.

    Sums are kept in float64 (baselines: float32) so that ~10⁸ additions of a paper run lose
    no precision; ``mean`` and ``std`` used by the forward pass are float32.
    """

    sum: th.Tensor
    sumsq: th.Tensor
    count: th.Tensor
    mean: th.Tensor
    std: th.Tensor

    def __init__(
        self, size: int, clip_obs: float = 200.0, clip_norm: float = 5.0, eps: float = 1e-2
    ) -> None:
        super().__init__()
        self.size = int(size)
        self.clip_obs = float(clip_obs)
        self.clip_norm = float(clip_norm)
        self.eps = float(eps)
        self.register_buffer("sum", th.zeros(self.size, dtype=th.float64))
        self.register_buffer("sumsq", th.zeros(self.size, dtype=th.float64))
        self.register_buffer("count", th.ones(1, dtype=th.float64))
        self.register_buffer("mean", th.zeros(self.size, dtype=th.float32))
        self.register_buffer("std", th.ones(self.size, dtype=th.float32))

    @th.no_grad()
    def update(self, values: np.ndarray) -> None:
        """Add a batch ``values`` of shape ``(n, size)`` (raw, unclipped) and recompute mean/std."""
        v = np.clip(np.asarray(values, dtype=np.float64).reshape(-1, self.size), -self.clip_obs, self.clip_obs)
        self.sum += th.from_numpy(v.sum(axis=0))
        self.sumsq += th.from_numpy(np.square(v).sum(axis=0))
        self.count += float(v.shape[0])
        mean = self.sum / self.count
        var = self.sumsq / self.count - mean.square()
        self.mean.copy_(mean.to(th.float32))
        self.std.copy_(th.sqrt(th.clamp(var, min=self.eps**2)).to(th.float32))

    def forward(self, x: th.Tensor) -> th.Tensor:
        # The first clamp makes a new tensor; the rest works on it in place (the same values
        # as out-of-place ops, without three more batch-sized buffers). Nothing here needs a
        # gradient: the inputs are data and mean/std are buffers.
        x = th.clamp(x, -self.clip_obs, self.clip_obs)
        return x.sub_(self.mean).div_(self.std).clamp_(-self.clip_norm, self.clip_norm)
