"""The shared state of the batched bandits (:mod:`riskloco.bandit.batched`): the base class
:class:`BatchedBandit` (counts, means, variances, the reward range, warm-up, ``select`` /
``update``, ``state_dict``), the warm-up orders and the parameter checks of the rules.
"""

from __future__ import annotations

import copy
import math
from numbers import Integral, Real
from typing import Any, ClassVar

import numpy as np

from riskloco.domains import check_count

__all__ = ["WARMUP_ORDERS", "BatchedBandit", "check_open_unit", "check_positive"]


#: the warm-up orders a bandit takes (``warmup=``)
WARMUP_ORDERS: tuple[str, ...] = ("in-order", "random")


# --------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------


def check_open_unit(name: str, value: Any, *, include_one: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    ok = 0.0 < v <= 1.0 if include_one else 0.0 < v < 1.0
    if not ok:
        interval = "(0, 1]" if include_one else "(0, 1)"
        raise ValueError(f"{name} must lie in {interval}, got {value}")
    return v


def check_positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return v


# --------------------------------------------------------------------------------------
# base class
# --------------------------------------------------------------------------------------


class BatchedBandit:
    """M independent K-armed bandits over episodic returns.

    Subclasses implement ``_index() -> [M, K]`` (larger is better) and may extend
    ``_update_extra(rows, arms, x)``, which runs *before* the shared statistics change, and
    list the extra arrays that make up their state in ``_extra_arrays``.

    Args:
        n_arms: K >= 1.
        n_worlds: M >= 1 independent bandits.
        reward_range: R > 0 if known; ``None`` estimates it per world as
            ``max(max_seen - min_seen, range_floor)`` over all returns seen so far.
        range_floor: smallest estimated R (> 0).
        warmup: ``"in-order"`` pulls the unpulled arms in arm order; ``"random"`` in an order
            drawn independently per world (a random permutation of the K arms each).
        warmup_seed: seed of the ``"random"`` warm-up permutations (``None``: fresh entropy).
    """

    name: ClassVar[str] = ""
    _extra_arrays: ClassVar[tuple[str, ...]] = ()

    def __init__(
        self,
        n_arms: int,
        n_worlds: int = 1,
        *,
        reward_range: float | None = None,
        range_floor: float = 1e-6,
        warmup: str = "in-order",
        warmup_seed: int | None = None,
    ) -> None:
        self._k = check_count("n_arms (K)", n_arms)
        self._m = check_count("n_worlds (M)", n_worlds)
        self.reward_range = (
            None if reward_range is None else check_positive("reward_range", reward_range)
        )
        self.range_floor = check_positive("range_floor", range_floor)
        if warmup not in WARMUP_ORDERS:
            raise ValueError(f"warmup must be one of {', '.join(WARMUP_ORDERS)}, got {warmup!r}")
        self.warmup = str(warmup)
        if warmup_seed is not None and (
            isinstance(warmup_seed, bool) or not isinstance(warmup_seed, Integral)
        ):
            raise ValueError(f"warmup_seed must be an int or None, got {warmup_seed!r}")
        self.warmup_seed = None if warmup_seed is None else int(warmup_seed)
        m, k = self._m, self._k
        if self.warmup == "random":
            rng = np.random.default_rng(self.warmup_seed)
            self._warm_rank = np.argsort(rng.random((m, k)), axis=1).astype(np.int64)
        else:
            self._warm_rank = np.tile(np.arange(k, dtype=np.int64), (m, 1))
        self._n = np.zeros((m, k), dtype=np.int64)
        self._mean = np.zeros((m, k), dtype=np.float64)
        self._m2 = np.zeros((m, k), dtype=np.float64)
        self._lo = np.full(m, np.inf)
        self._hi = np.full(m, -np.inf)
        self._total = np.zeros(m, dtype=np.int64)
        self._all_rows = np.arange(m)

    # ---- read-only views -------------------------------------------------------------
    @property
    def n_arms(self) -> int:
        return self._k

    @property
    def n_worlds(self) -> int:
        return self._m

    @property
    def counts(self) -> np.ndarray:
        """``[M, K]`` int64 pulls per arm (warm-up included)."""
        return self._n.copy()

    @property
    def means(self) -> np.ndarray:
        """``[M, K]`` sample mean of each arm's returns (NaN for an arm never pulled)."""
        return np.where(self._n > 0, self._mean, np.nan)

    @property
    def variances(self) -> np.ndarray:
        """``[M, K]`` unbiased sample variance (NaN where ``N_k < 2``)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self._n >= 2, self._m2 / np.maximum(self._n - 1, 1), np.nan)

    @property
    def total_pulls(self) -> np.ndarray:
        """``[M]`` int64 pulls so far in each world."""
        return self._total.copy()

    @property
    def reward_range_estimate(self) -> np.ndarray:
        """``[M]`` the R in use: given, or ``max(max - min, range_floor)`` of returns seen."""
        if self.reward_range is not None:
            return np.full(self._m, self.reward_range)
        with np.errstate(invalid="ignore"):
            spread = self._hi - self._lo
        spread = np.where(np.isfinite(spread), spread, 0.0)
        return np.maximum(spread, self.range_floor)

    def _variance_rule(self, r: np.ndarray) -> np.ndarray:
        """``[M, K]`` unbiased variance where ``N_k >= 2``, ``R**2 / 4`` elsewhere."""
        with np.errstate(divide="ignore", invalid="ignore"):
            var = self._m2 / np.maximum(self._n - 1, 1)
        return np.where(self._n >= 2, var, (r * r / 4.0)[:, None])

    # ---- the interface ---------------------------------------------------------------
    def index(self) -> np.ndarray:
        """``[M, K]`` the score each arm is ranked by now (``inf`` for unpulled arms).

        For Thompson sampling this draws a posterior sample (advances the RNG).
        """
        return self._index()

    @property
    def warmup_order(self) -> np.ndarray:
        """``[M, K]``: row m lists the arms in the order world m warms them up."""
        return np.argsort(self._warm_rank, axis=1)

    def select(self) -> np.ndarray:
        """``[M]`` int64: the arm each world should pull next: argmax of ``index()``; while a
        world has unpulled arms and ``warmup="random"``, the first unpulled one in its order."""
        arms = np.argmax(self._index(), axis=1)
        if self.warmup == "random":
            cold = self._n == 0
            rows = cold.any(axis=1)
            if rows.any():
                first = np.argmin(np.where(cold, self._warm_rank, self._k), axis=1)
                arms = np.where(rows, first, arms)
        return arms

    def update(self, arms: Any, x: Any, mask: Any | None = None) -> None:
        """Record one return per world.

        Args:
            arms: ``[M]`` integer arm pulled in each world.
            x: ``[M]`` finite returns.
            mask: optional ``[M]`` bool, only worlds where True are updated.
        Raises:
            ValueError: wrong shape, non-integer or out-of-range arm, NaN/inf return.
        """
        arms = np.asarray(arms)
        x = np.asarray(x, dtype=np.float64)
        if arms.shape != (self._m,) or x.shape != (self._m,):
            raise ValueError(
                f"arms and x must have shape ({self._m},), got {arms.shape} and {x.shape}"
            )
        if not np.issubdtype(arms.dtype, np.integer):
            raise ValueError(f"arms must be integers, got dtype {arms.dtype}")
        rows = self._all_rows
        if mask is not None:
            mask = np.asarray(mask)
            if mask.shape != (self._m,) or mask.dtype != np.bool_:
                raise ValueError(f"mask must be a bool array of shape ({self._m},)")
            rows = rows[mask]
            arms = arms[mask]
            x = x[mask]
        if rows.size == 0:
            return
        if arms.min() < 0 or arms.max() >= self._k:
            bad = arms[(arms < 0) | (arms >= self._k)][0]
            raise ValueError(f"arm {bad} out of range [0, {self._k})")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"returns must be finite, got {x[~np.isfinite(x)][0]}")
        self._update(rows, arms.astype(np.int64), x)

    def _update(self, rows: np.ndarray, arms: np.ndarray, x: np.ndarray) -> None:
        """Unchecked update of ``rows`` (unique world ids) with ``arms``, ``x`` (same length)."""
        self._update_extra(rows, arms, x)
        n = self._n[rows, arms] + 1
        mean = self._mean[rows, arms]
        d = x - mean
        mean_new = mean + d / n
        self._m2[rows, arms] += d * (x - mean_new)
        self._mean[rows, arms] = mean_new
        self._n[rows, arms] = n
        self._lo[rows] = np.minimum(self._lo[rows], x)
        self._hi[rows] = np.maximum(self._hi[rows], x)
        self._total[rows] += 1

    def _update_extra(self, rows: np.ndarray, arms: np.ndarray, x: np.ndarray) -> None:
        pass

    def _index(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    # ---- state -----------------------------------------------------------------------
    def params(self) -> dict[str, Any]:
        """The hyper-parameters (the keyword arguments of :func:`make_batched`), a copy."""
        return copy.deepcopy(self._params())

    def _params(self) -> dict[str, Any]:
        return {
            "reward_range": self.reward_range,
            "range_floor": self.range_floor,
            "warmup": self.warmup,
            "warmup_seed": self.warmup_seed,
        }

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly: hyper-parameters, statistics, RNG state.

        Values are Python scalars, dicts and numpy arrays (picklable, ``np.savez``-able).
        """
        arrays = {
            k: getattr(self, k).copy()
            for k in (
                "_n",
                "_mean",
                "_m2",
                "_lo",
                "_hi",
                "_total",
                "_warm_rank",
                *self._extra_arrays,
            )
        }
        return {
            "name": self.name,
            "n_arms": self._k,
            "n_worlds": self._m,
            "params": copy.deepcopy(self._params()),
            "arrays": arrays,
            "rng": self._rng_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a ``state_dict()`` (same algorithm, K and M; hyper-parameters restored)."""
        if state.get("name") != self.name:
            raise ValueError(f"state is for bandit {state.get('name')!r}, not {self.name!r}")
        if state["n_arms"] != self._k or state["n_worlds"] != self._m:
            raise ValueError(
                f"state has K={state['n_arms']}, M={state['n_worlds']}; "
                f"this bandit has K={self._k}, M={self._m}"
            )
        fresh = type(self)(self._k, self._m, **state["params"])  # validates the params
        for key in fresh._params():
            setattr(self, key, getattr(fresh, key))
        self._warm_rank = fresh._warm_rank  # states written before warm-up orders existed
        for key, value in state["arrays"].items():
            setattr(self, key, np.array(value, copy=True))
        self._set_rng_state(state.get("rng"))

    def _rng_state(self) -> Any:
        return None

    def _set_rng_state(self, state: Any) -> None:
        pass

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self._params().items())
        return f"{type(self).__name__}(K={self._k}, M={self._m}, {params})"
