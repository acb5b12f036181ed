"""The UCB-type batched bandits: empirical-Bernstein UCB (the paper's Algorithm 2) and UCB1.

Registered by name in :data:`riskloco.bandit.batched.BATCHED`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from riskloco.bandit.base import BatchedBandit, check_open_unit
from riskloco.bandit.indices import eb_ucb_index, ucb1_index

__all__ = ["BatchedEBUCB", "BatchedUCB1"]


class BatchedEBUCB(BatchedBandit):
    """Empirical-Bernstein UCB, Algorithm 2 of the paper as settled in PAPER-NOTES.

    ``UCB_k = mu_k + sqrt(2 var_k ln(3/d_e) / N_k) + 3 R ln(3/d_e) / N_k``,
    ``d_e = confidence / (K e**2)``, e the 1-based index of the episode being chosen
    (warm-up pulls counted), ``var_k`` the unbiased sample variance, ``R**2/4`` while
    ``N_k = 1``.

    Args:
        confidence: the bandit's delta, in (0, 1) (not the RL clip parameter).
    """

    name = "eb-ucb"

    def __init__(
        self,
        n_arms: int,
        n_worlds: int = 1,
        *,
        confidence: float = 0.05,
        **common: Any,
    ) -> None:
        super().__init__(n_arms, n_worlds, **common)
        self.confidence = check_open_unit("confidence (delta)", confidence)

    def _params(self) -> dict[str, Any]:
        return {"confidence": self.confidence, **super()._params()}

    def delta_e(self) -> np.ndarray:
        """``[M]`` ``confidence / (K e**2)`` with ``e = pulls so far + 1``."""
        e = (self._total + 1).astype(np.float64)
        return self.confidence / (self._k * e * e)

    def _index(self) -> np.ndarray:
        r = self.reward_range_estimate
        return eb_ucb_index(
            self._mean, self._variance_rule(r), self._n, r[:, None], self.delta_e()[:, None]
        )


class BatchedUCB1(BatchedBandit):
    """UCB1 on returns divided by R: ``mu_k / R + sqrt(2 ln n / N_k)``, n = pulls so far."""

    name = "ucb1"

    def _index(self) -> np.ndarray:
        r = self.reward_range_estimate
        return ucb1_index(self._mean, self._n, self._total[:, None], r[:, None])
