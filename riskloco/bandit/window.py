"""Sliding-window EB-UCB as a batched bandit, for non-stationary worlds.

Registered by name in :data:`riskloco.bandit.batched.BATCHED`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from riskloco.bandit.base import BatchedBandit, check_open_unit
from riskloco.bandit.indices import eb_ucb_index
from riskloco.domains import check_count

__all__ = ["BatchedSlidingWindowEBUCB"]


class BatchedSlidingWindowEBUCB(BatchedBandit):
    """Sliding-window EB-UCB (Garivier & Moulines 2011 style) for non-stationary worlds.

    The statistics of the index are those of the last ``window`` pulls of the world (all
    arms together): ``N_k(W)``, the window mean and unbiased window variance (``R**2/4``
    while ``N_k(W) = 1``); an arm absent from the window has index ``inf`` and is pulled
    again. The confidence schedule uses ``e_W = min(e, W)``: ``d_e = confidence / (K e_W**2)``.
    ``R`` (when estimated) uses every return seen, not just the window. ``counts`` and
    ``means`` stay the all-time statistics; ``window_counts`` / ``window_means`` are the
    windowed ones.

    Window sums are kept incrementally on returns shifted by the world's first return, and
    recomputed exactly from the ring buffer each time it wraps (no drift).

    Args:
        window: W >= 1, number of most recent pulls kept.
        confidence: delta in (0, 1).
    """

    name = "sw-eb-ucb"
    _extra_arrays = ("_buf_arm", "_buf_x", "_ptr", "_shift", "_wn", "_ws1", "_ws2")

    def __init__(
        self,
        n_arms: int,
        n_worlds: int = 1,
        *,
        window: int = 200,
        confidence: float = 0.05,
        **common: Any,
    ) -> None:
        super().__init__(n_arms, n_worlds, **common)
        self.window = check_count("window", window)
        self.confidence = check_open_unit("confidence (delta)", confidence)
        m, k, w = self._m, self._k, self.window
        self._buf_arm = np.full((m, w), -1, dtype=np.int64)
        self._buf_x = np.zeros((m, w), dtype=np.float64)
        self._ptr = np.zeros(m, dtype=np.int64)
        self._shift = np.full(m, np.nan)
        self._wn = np.zeros((m, k), dtype=np.int64)
        self._ws1 = np.zeros((m, k), dtype=np.float64)
        self._ws2 = np.zeros((m, k), dtype=np.float64)

    def _params(self) -> dict[str, Any]:
        return {"window": self.window, "confidence": self.confidence, **super()._params()}

    @property
    def window_counts(self) -> np.ndarray:
        """``[M, K]`` pulls of each arm among the last W pulls."""
        return self._wn.copy()

    @property
    def window_means(self) -> np.ndarray:
        """``[M, K]`` mean return of each arm over the window (NaN if absent)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            m = self._shift[:, None] + self._ws1 / self._wn
        return np.where(self._wn > 0, m, np.nan)

    def delta_e(self) -> np.ndarray:
        """``[M]`` ``confidence / (K min(e, W)**2)``."""
        e = np.minimum(self._total + 1, self.window).astype(np.float64)
        return self.confidence / (self._k * e * e)

    def _update_extra(self, rows: np.ndarray, arms: np.ndarray, x: np.ndarray) -> None:
        first = np.isnan(self._shift[rows])
        if first.any():
            self._shift[rows[first]] = x[first]
        p = self._ptr[rows]
        old_arm = self._buf_arm[rows, p]
        has = old_arm >= 0
        if has.any():
            r_old = rows[has]
            a_old = old_arm[has]
            y_old = self._buf_x[r_old, p[has]] - self._shift[r_old]
            self._wn[r_old, a_old] -= 1
            self._ws1[r_old, a_old] -= y_old
            self._ws2[r_old, a_old] -= y_old * y_old
        y = x - self._shift[rows]
        self._wn[rows, arms] += 1
        self._ws1[rows, arms] += y
        self._ws2[rows, arms] += y * y
        self._buf_arm[rows, p] = arms
        self._buf_x[rows, p] = x
        p_next = (p + 1) % self.window
        self._ptr[rows] = p_next
        wrapped = rows[p_next == 0]
        if wrapped.size:
            self._recompute(wrapped)

    def _recompute(self, rows: np.ndarray) -> None:
        onehot = self._buf_arm[rows][:, :, None] == np.arange(self._k)  # [m, W, K]
        y = (self._buf_x[rows] - self._shift[rows][:, None])[:, :, None]
        self._wn[rows] = onehot.sum(axis=1)
        self._ws1[rows] = np.where(onehot, y, 0.0).sum(axis=1)
        self._ws2[rows] = np.where(onehot, y * y, 0.0).sum(axis=1)

    def _index(self) -> np.ndarray:
        r = self.reward_range_estimate
        wn = self._wn
        nf = np.maximum(wn, 1).astype(np.float64)
        mean = self._shift[:, None] + self._ws1 / nf
        var_w = np.maximum(self._ws2 - self._ws1 * self._ws1 / nf, 0.0) / np.maximum(wn - 1, 1)
        var = np.where(wn >= 2, var_w, (r * r / 4.0)[:, None])
        idx = eb_ucb_index(
            np.where(wn > 0, mean, 0.0), var, wn, r[:, None], self.delta_e()[:, None]
        )
        return idx
