"""Gaussian Thompson sampling as a batched bandit.

Registered by name in :data:`riskloco.bandit.batched.BATCHED`.
"""

from __future__ import annotations

import copy
from numbers import Integral
from typing import Any

import numpy as np

from riskloco.bandit.base import BatchedBandit

__all__ = ["BatchedThompson"]


class BatchedThompson(BatchedBandit):
    """Gaussian Thompson sampling with a plug-in (empirical) variance.

    Each arm's mean has the flat-prior known-variance posterior ``N(mu_k, s_k**2 / N_k)``
    with ``s_k**2 = (M2_k + R**2/4) / N_k``: the empirical variance with one extra
    pseudo-observation of the largest variance allowed by the range. It equals ``R**2/4`` at
    ``N_k = 1`` and tends to the sample variance, and never collapses to zero after a few
    equal returns (which would freeze a Bernoulli arm). Each arm is pulled once first.

    Args:
        seed: seed of the numpy ``Generator`` (PCG64) used for the posterior draws.
    """

    name = "thompson"

    def __init__(
        self,
        n_arms: int,
        n_worlds: int = 1,
        *,
        seed: int | None = None,
        **common: Any,
    ) -> None:
        super().__init__(n_arms, n_worlds, **common)
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, Integral)):
            raise ValueError(f"seed must be an int or None, got {seed!r}")
        self.seed = None if seed is None else int(seed)
        self._rng = np.random.default_rng(self.seed)

    def _params(self) -> dict[str, Any]:
        return {"seed": self.seed, **super()._params()}

    def posterior_std(self) -> np.ndarray:
        """``[M, K]`` standard deviation of each arm's mean posterior (inf if unpulled)."""
        r = self.reward_range_estimate
        nf = np.maximum(self._n, 1).astype(np.float64)
        s2 = (self._m2 + (r * r / 4.0)[:, None]) / nf
        return np.where(self._n > 0, np.sqrt(s2 / nf), np.inf)

    def _index(self) -> np.ndarray:
        z = self._rng.standard_normal((self._m, self._k))
        std = self.posterior_std()
        with np.errstate(invalid="ignore"):
            sample = self._mean + std * z
        return np.where(self._n > 0, sample, np.inf)

    def _rng_state(self) -> Any:
        return copy.deepcopy(self._rng.bit_generator.state)

    def _set_rng_state(self, state: Any) -> None:
        if state is not None:
            self._rng.bit_generator.state = copy.deepcopy(state)
