"""Single-bandit interface: ``select() -> int``, ``update(arm, x)``, state round trip.

Each class is its batched counterpart (:mod:`riskloco.bandit.batched`) with one world, so a
scalar bandit and world ``m`` of a batched one make the same choices on the same data.
"""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any, ClassVar

import numpy as np

from riskloco.bandit.batched import (
    BatchedBandit,
    BatchedCVaRUCB,
    BatchedEBUCB,
    BatchedSlidingWindowEBUCB,
    BatchedThompson,
    BatchedUCB1,
    _resolve,
)

__all__ = [
    "SCALAR",
    "Bandit",
    "CVaRUCB",
    "EBUCB",
    "SlidingWindowEBUCB",
    "Thompson",
    "UCB1",
    "from_state_dict",
    "make",
]

_ZERO = np.zeros(1, dtype=np.int64)


class Bandit:
    """One K-armed bandit over episodic returns (a batched bandit with M = 1).

    Attributes:
        n_arms: K.
        counts: ``[K]`` int64 pulls per arm (warm-up included).
        means: ``[K]`` mean return per arm (NaN if never pulled).
        batched: the underlying :class:`~riskloco.bandit.batched.BatchedBandit`.
    """

    name: ClassVar[str] = ""
    batched_cls: ClassVar[type[BatchedBandit]]

    def __init__(self, n_arms: int, **params: Any) -> None:
        self._b = self.batched_cls(n_arms, 1, **params)
        self._arm_buf = np.zeros(1, dtype=np.int64)
        self._x_buf = np.zeros(1, dtype=np.float64)

    @property
    def batched(self) -> BatchedBandit:
        return self._b

    @property
    def n_arms(self) -> int:
        return self._b.n_arms

    @property
    def counts(self) -> np.ndarray:
        return self._b._n[0].copy()

    @property
    def means(self) -> np.ndarray:
        return self._b.means[0]

    @property
    def variances(self) -> np.ndarray:
        return self._b.variances[0]

    @property
    def total_pulls(self) -> int:
        return int(self._b._total[0])

    @property
    def reward_range_estimate(self) -> float:
        return float(self._b.reward_range_estimate[0])

    def index(self) -> np.ndarray:
        """``[K]`` current scores (``inf`` for unpulled arms; a fresh draw for Thompson)."""
        return self._b.index()[0]

    def select(self) -> int:
        """The arm to pull next."""
        return int(np.argmax(self._b._index()[0]))

    def update(self, arm: int, x: float) -> None:
        """Record return ``x`` of one pull of ``arm``.

        Raises:
            ValueError: ``arm`` not an integer in ``[0, K)``, ``x`` not a finite number.
        """
        if isinstance(arm, bool) or not isinstance(arm, Integral):
            raise ValueError(f"arm must be an integer, got {arm!r}")
        if not 0 <= arm < self._b.n_arms:
            raise ValueError(f"arm {arm} out of range [0, {self._b.n_arms})")
        if isinstance(x, bool) or not isinstance(x, Real):
            try:
                x = float(np.asarray(x, dtype=np.float64).reshape(()))
            except (TypeError, ValueError) as err:
                raise ValueError(f"return must be a finite number, got {x!r}") from err
        x = float(x)
        if not math.isfinite(x):
            raise ValueError(f"return must be finite, got {x}")
        self._arm_buf[0] = arm
        self._x_buf[0] = x
        self._b._update(_ZERO, self._arm_buf, self._x_buf)

    def state_dict(self) -> dict[str, Any]:
        return self._b.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._b.load_state_dict(state)

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self._b._params().items())
        return f"{type(self).__name__}(n_arms={self.n_arms}, {params})"


class EBUCB(Bandit):
    """Empirical-Bernstein UCB (Algorithm 2). See :class:`BatchedEBUCB`."""

    name = "eb-ucb"
    batched_cls = BatchedEBUCB

    def __init__(
        self,
        n_arms: int,
        *,
        confidence: float = 0.05,
        reward_range: float | None = None,
        range_floor: float = 1e-6,
    ) -> None:
        super().__init__(
            n_arms, confidence=confidence, reward_range=reward_range, range_floor=range_floor
        )


class UCB1(Bandit):
    """UCB1 on returns rescaled by R. See :class:`BatchedUCB1`."""

    name = "ucb1"
    batched_cls = BatchedUCB1

    def __init__(
        self, n_arms: int, *, reward_range: float | None = None, range_floor: float = 1e-6
    ) -> None:
        super().__init__(n_arms, reward_range=reward_range, range_floor=range_floor)


class Thompson(Bandit):
    """Gaussian Thompson sampling. See :class:`BatchedThompson`."""

    name = "thompson"
    batched_cls = BatchedThompson

    def __init__(
        self,
        n_arms: int,
        *,
        seed: int | None = None,
        reward_range: float | None = None,
        range_floor: float = 1e-6,
    ) -> None:
        super().__init__(n_arms, seed=seed, reward_range=reward_range, range_floor=range_floor)


class SlidingWindowEBUCB(Bandit):
    """Sliding-window EB-UCB. See :class:`BatchedSlidingWindowEBUCB`."""

    name = "sw-eb-ucb"
    batched_cls = BatchedSlidingWindowEBUCB

    def __init__(
        self,
        n_arms: int,
        *,
        window: int = 200,
        confidence: float = 0.05,
        reward_range: float | None = None,
        range_floor: float = 1e-6,
    ) -> None:
        super().__init__(
            n_arms,
            window=window,
            confidence=confidence,
            reward_range=reward_range,
            range_floor=range_floor,
        )


class CVaRUCB(Bandit):
    """Optimistic lower-tail CVaR (DKW). See :class:`BatchedCVaRUCB`."""

    name = "cvar-ucb"
    batched_cls = BatchedCVaRUCB

    def __init__(
        self,
        n_arms: int,
        *,
        alpha: float = 0.25,
        confidence: float = 0.05,
        reward_range: float | None = None,
        range_floor: float = 1e-6,
        bonus_scale: float = 1.0,
        capacity: int = 32,
    ) -> None:
        super().__init__(
            n_arms,
            alpha=alpha,
            confidence=confidence,
            reward_range=reward_range,
            range_floor=range_floor,
            bonus_scale=bonus_scale,
            capacity=capacity,
        )


SCALAR: dict[str, type[Bandit]] = {
    cls.name: cls for cls in (EBUCB, UCB1, Thompson, SlidingWindowEBUCB, CVaRUCB)
}


def make(name: str, n_arms: int, **params: Any) -> Bandit:
    """Build a bandit by name: ``eb-ucb``, ``ucb1``, ``thompson``, ``sw-eb-ucb``, ``cvar-ucb``.

    ``delta`` is accepted as an alias of ``confidence``. Raises ``ValueError`` for an unknown
    name (listing the valid ones) or an invalid parameter value.
    """
    _, params = _resolve(name, params)
    return SCALAR[name](n_arms, **params)


def from_state_dict(state: dict[str, Any]) -> Bandit:
    """Rebuild a scalar bandit from ``state_dict()`` output."""
    if state.get("n_worlds", 1) != 1:
        raise ValueError("state is of a batched bandit with M > 1; use make_batched")
    b = make(state["name"], state["n_arms"], **state["params"])
    b.load_state_dict(state)
    return b
