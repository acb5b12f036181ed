"""CVaR-UCB as a batched bandit: arms ranked by an optimistic lower-tail CVaR of their returns.

Registered by name in :data:`riskloco.bandit.batched.BATCHED`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from riskloco.bandit.base import BatchedBandit, check_open_unit, check_positive
from riskloco.bandit.indices import dkw_epsilon, optimistic_cvar
from riskloco.domains import check_count

__all__ = ["BatchedCVaRUCB"]


class BatchedCVaRUCB(BatchedBandit):
    """CVaR-UCB: rank arms by an optimistic lower-tail CVaR of their returns.

    Index = lower-tail CVaR_alpha of the DKW-optimistic distribution of the arm's returns
    (Tamkin, Keramati, Dann & Brunskill 2019, "Distributionally-aware exploration for CVaR
    bandits"): mass ``eps_k = sqrt(ln(2/d_e) / (2 N_k))`` is moved from the arm's lowest
    returns to the upper end ``U`` of the support, ``d_e = confidence / (K e**2)``. ``U`` is
    ``max(max_seen, min_seen + R)`` when ``R`` is given, else the largest return seen in the
    world. It prefers the arm whose worst alpha-fraction of episodes is best, so a safer
    policy beats one with a higher mean but a heavy lower tail.

    Each arm keeps its returns sorted (``[M, K, C]``, capacity doubling as needed) with their
    prefix sums, so ``select`` is O(M K) and ``update`` O(M C).

    Args:
        alpha: tail fraction in (0, 1] (1 gives an optimistic mean).
        confidence: delta in (0, 1).
        bonus_scale: multiplies ``eps_k`` (1 = the DKW bound; < 1 explores less than the
            bound guarantees, a heuristic for short horizons).
        capacity: initial per-arm storage (grows by doubling).
    """

    name = "cvar-ucb"
    _extra_arrays = ("_sorted", "_prefix")

    def __init__(
        self,
        n_arms: int,
        n_worlds: int = 1,
        *,
        alpha: float = 0.25,
        confidence: float = 0.05,
        bonus_scale: float = 1.0,
        capacity: int = 32,
        **common: Any,
    ) -> None:
        super().__init__(n_arms, n_worlds, **common)
        self.alpha = check_open_unit("alpha", alpha, include_one=True)
        self.confidence = check_open_unit("confidence (delta)", confidence)
        self.bonus_scale = check_positive("bonus_scale", bonus_scale)
        self.capacity = check_count("capacity", capacity)
        self._sorted = np.full((self._m, self._k, self.capacity), np.inf)
        self._prefix = np.full((self._m, self._k, self.capacity + 1), np.inf)
        self._prefix[..., 0] = 0.0

    def _params(self) -> dict[str, Any]:
        return {
            "alpha": self.alpha,
            "confidence": self.confidence,
            "bonus_scale": self.bonus_scale,
            "capacity": self.capacity,
            **super()._params(),
        }

    def delta_e(self) -> np.ndarray:
        e = (self._total + 1).astype(np.float64)
        return self.confidence / (self._k * e * e)

    def upper_support(self) -> np.ndarray:
        """``[M]`` the upper end U of the support that optimism moves mass to."""
        if self.reward_range is not None:
            return np.maximum(self._hi, self._lo + self.reward_range)
        return self._hi.copy()

    def empirical_cvar(self) -> np.ndarray:
        """``[M, K]`` plain empirical lower-tail CVaR_alpha of each arm (NaN if unpulled)."""
        v = optimistic_cvar(
            self._sorted,
            self._prefix,
            self._n,
            self.alpha,
            np.zeros(self._n.shape),
            self._hi[:, None],
        )
        return np.where(self._n > 0, v, np.nan)

    def _grow(self, need: int) -> None:
        cap = self._sorted.shape[-1]
        new_cap = cap
        while new_cap < need:
            new_cap *= 2
        s = np.full((self._m, self._k, new_cap), np.inf)
        s[..., :cap] = self._sorted
        p = np.full((self._m, self._k, new_cap + 1), np.inf)
        p[..., : cap + 1] = self._prefix
        self._sorted, self._prefix = s, p

    def _update_extra(self, rows: np.ndarray, arms: np.ndarray, x: np.ndarray) -> None:
        # Invariant: sorted[..., :n] ascending, +inf after; prefix[..., i] = sum of the i
        # smallest for i <= n, +inf after. Only the first max(n) + 1 columns are touched.
        n_old = self._n[rows, arms]
        need = int(n_old.max()) + 1
        if need > self._sorted.shape[-1]:
            self._grow(need)
        row = self._sorted[rows, arms, :need]  # [m, need] (a copy)
        pos = (row <= x[:, None]).sum(axis=1)
        after = np.arange(1, need)[None, :] > pos[:, None]
        new = row.copy()
        new[:, 1:] = np.where(after, row[:, :-1], row[:, 1:])
        new[np.arange(rows.size), pos] = x
        self._sorted[rows, arms, :need] = new
        self._prefix[rows, arms, 1 : need + 1] = np.cumsum(new, axis=1)

    def _index(self) -> np.ndarray:
        eps = self.bonus_scale * dkw_epsilon(self._n, self.delta_e()[:, None])
        return optimistic_cvar(
            self._sorted, self._prefix, self._n, self.alpha, eps, self.upper_support()[:, None]
        )


# --------------------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------------------
