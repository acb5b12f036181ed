"""Batched arm-selection policies: M independent bandits over the same K arms.

Every statistic is an array with a leading world axis, ``[M, K]`` (or ``[M]``), and every
``select`` / ``update`` is one vectorised numpy call for all M worlds. World ``m``'s choices
depend only on world ``m``'s data, so a batch of M worlds behaves exactly like M separate
bandits (the scalar classes in :mod:`riskloco.bandit.scalar` are this code with M = 1).

Rules shared by every algorithm here (see ``docs/bandits.md``):

* warm-up: an arm with no pull has index ``+inf``, so each arm is pulled once first, in arm
  order (``argmax`` returns the first maximum), or, with ``warmup="random"``, in an order
  drawn per world from ``warmup_seed`` (so the block after a reset does not always go to the
  same arm); warm-up pulls count in ``N_k`` and in the episode index ``e``;
* ties are broken towards the lowest arm index (deterministic, reproducible);
* the episode index of the pull being chosen is ``e = (pulls so far) + 1``;
* reward range ``R``: the ``reward_range`` given, else the range of every return observed so
  far in that world, ``max - min``, floored at ``range_floor``;
* while ``N_k = 1`` the sample variance is undefined and ``R**2 / 4`` is used (Popoviciu: the
  largest variance a variable with range ``R`` can have).

The index formulas are pure functions (``eb_ucb_index``, ``ucb1_index``, ``dkw_epsilon``,
``optimistic_cvar``) so they can be read and tested on their own.
"""

from __future__ import annotations

import copy
import inspect
import math
from numbers import Integral, Real
from typing import Any, ClassVar

import numpy as np

from riskloco.domains import check_count

__all__ = [
    "BATCHED",
    "WARMUP_ORDERS",
    "BatchedBandit",
    "BatchedCVaRUCB",
    "BatchedEBUCB",
    "BatchedSlidingWindowEBUCB",
    "BatchedThompson",
    "BatchedUCB1",
    "NAMES",
    "dkw_epsilon",
    "eb_ucb_index",
    "make_batched",
    "optimistic_cvar",
    "ucb1_index",
]


# --------------------------------------------------------------------------------------
# pure index functions
# --------------------------------------------------------------------------------------


def eb_ucb_index(
    mean: np.ndarray,
    var: np.ndarray,
    n: np.ndarray,
    reward_range: np.ndarray | float,
    delta_e: np.ndarray | float,
) -> np.ndarray:
    """Empirical-Bernstein upper confidence bound (the paper's Eq. (ucb), signs restored).

    ``UCB = mean + sqrt(2 var ln(3/delta_e) / n) + 3 R ln(3/delta_e) / n``

    Args (all broadcastable to one shape ``[...]``):
        mean: sample mean of the arm's returns.
        var: sample variance (unbiased; the caller substitutes its rule where ``n < 2``).
        n: number of pulls, ``n >= 1`` (``n = 0`` gives ``inf``).
        reward_range: ``R``, the range of the returns.
        delta_e: confidence at this episode, ``delta / (K e**2)`` in Algorithm 2.
    Returns:
        ``[...]`` float64 index.
    """
    n = np.asarray(n, dtype=np.float64)
    log_term = np.log(3.0 / np.asarray(delta_e, dtype=np.float64))
    with np.errstate(divide="ignore", invalid="ignore"):
        idx = (
            mean
            + np.sqrt(2.0 * var * log_term / n)
            + 3.0 * np.asarray(reward_range, dtype=np.float64) * log_term / n
        )
    return np.where(n > 0, idx, np.inf)


def ucb1_index(
    mean: np.ndarray, n: np.ndarray, total: np.ndarray, reward_range: np.ndarray | float
) -> np.ndarray:
    """UCB1 (Auer, Cesa-Bianchi & Fischer 2002) on returns rescaled by ``R``.

    ``index = mean / R + sqrt(2 ln(total) / n)``; ``total`` is the number of pulls so far
    (all arms), ``n`` this arm's. Shapes broadcast to ``[...]``; ``n = 0`` gives ``inf``.
    """
    n = np.asarray(n, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        idx = mean / reward_range + np.sqrt(
            2.0 * np.log(np.maximum(np.asarray(total, dtype=np.float64), 1.0)) / n
        )
    return np.where(n > 0, idx, np.inf)


def dkw_epsilon(n: np.ndarray, delta: np.ndarray | float) -> np.ndarray:
    """Dvoretzky-Kiefer-Wolfowitz (Massart) radius: ``sqrt(ln(2/delta) / (2 n))``.

    With probability at least ``1 - delta`` the empirical CDF of ``n`` i.i.d. samples is
    within this sup-distance of the true CDF. ``n = 0`` gives ``inf``.
    """
    n = np.asarray(n, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.sqrt(np.log(2.0 / np.asarray(delta, dtype=np.float64)) / (2.0 * n))


def optimistic_cvar(
    sorted_x: np.ndarray,
    prefix: np.ndarray,
    n: np.ndarray,
    alpha: float,
    eps: np.ndarray,
    upper: np.ndarray,
) -> np.ndarray:
    """Lower-tail CVaR_alpha of the DKW-optimistic distribution (Tamkin et al. 2019).

    The optimistic distribution takes mass ``eps`` off the lowest samples of the empirical
    distribution and puts it on ``upper`` (an upper bound of the support). Its quantile
    function is ``F_n^{-1}(u + eps)`` for ``u < 1 - eps`` and ``upper`` above, so

    ``CVaR = (1/alpha) [ int_{min(eps,1)}^{min(alpha+eps,1)} F_n^{-1}(v) dv
                         + min(max(alpha + eps - 1, 0), alpha) * upper ]``.

    With ``eps = 0`` this is the empirical CVaR (mean of the lowest alpha fraction, the
    boundary sample weighted fractionally).

    Args:
        sorted_x: ``[..., C]`` each arm's returns sorted ascending (entries past ``n``
            ignored).
        prefix: ``[..., C + 1]`` prefix sums of ``sorted_x``, ``prefix[..., 0] = 0``.
        n: ``[...]`` number of samples, ``1 <= n <= C`` (``n = 0`` gives ``inf``).
        alpha: tail fraction in (0, 1].
        eps: ``[...]`` optimism radius (e.g. ``dkw_epsilon``).
        upper: ``[...]`` upper bound of the support.
    Returns:
        ``[...]`` float64.
    """
    n_i = np.asarray(n, dtype=np.int64)
    nf = np.maximum(n_i, 1).astype(np.float64)
    eps = np.asarray(eps, dtype=np.float64)

    def integral_to(v: np.ndarray) -> np.ndarray:
        # int_0^v F_n^{-1}(u) du for the step quantile function of the sorted samples
        vn = v * nf
        f = np.clip(np.floor(vn).astype(np.int64), 0, np.maximum(n_i - 1, 0))
        x_f = np.take_along_axis(sorted_x, f[..., None], axis=-1)[..., 0]
        p_f = np.take_along_axis(prefix, f[..., None], axis=-1)[..., 0]
        return (p_f + (vn - f) * x_f) / nf

    lo = np.minimum(eps, 1.0)
    hi = np.minimum(alpha + eps, 1.0)
    with np.errstate(invalid="ignore", over="ignore"):
        spill = np.clip(alpha + eps - 1.0, 0.0, alpha)  # mass of [0, alpha] moved to U
        extra = np.where(spill > 0, spill * upper, 0.0)
        value = (integral_to(hi) - integral_to(lo) + extra) / alpha
    return np.where(n_i > 0, value, np.inf)


#: the warm-up orders a bandit takes (``warmup=``)
WARMUP_ORDERS: tuple[str, ...] = ("in-order", "random")


# --------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------


def _check_open_unit(name: str, value: Any, *, include_one: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    ok = 0.0 < v <= 1.0 if include_one else 0.0 < v < 1.0
    if not ok:
        interval = "(0, 1]" if include_one else "(0, 1)"
        raise ValueError(f"{name} must lie in {interval}, got {value}")
    return v


def _check_positive(name: str, value: Any) -> float:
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
            None if reward_range is None else _check_positive("reward_range", reward_range)
        )
        self.range_floor = _check_positive("range_floor", range_floor)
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


# --------------------------------------------------------------------------------------
# algorithms
# --------------------------------------------------------------------------------------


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
        self.confidence = _check_open_unit("confidence (delta)", confidence)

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
        self.confidence = _check_open_unit("confidence (delta)", confidence)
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
        self.alpha = _check_open_unit("alpha", alpha, include_one=True)
        self.confidence = _check_open_unit("confidence (delta)", confidence)
        self.bonus_scale = _check_positive("bonus_scale", bonus_scale)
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

BATCHED: dict[str, type[BatchedBandit]] = {
    cls.name: cls
    for cls in (
        BatchedEBUCB,
        BatchedUCB1,
        BatchedThompson,
        BatchedSlidingWindowEBUCB,
        BatchedCVaRUCB,
    )
}
NAMES: tuple[str, ...] = tuple(BATCHED)


def accepted_params(cls: type[BatchedBandit]) -> list[str]:
    """The keyword parameters ``cls`` takes: its own, then the shared ones of
    :class:`BatchedBandit` (``reward_range``, ``range_floor``, ``warmup``, ``warmup_seed``)."""
    out: list[str] = []
    for c in (cls, BatchedBandit):
        for p in inspect.signature(c.__init__).parameters.values():
            if p.kind is inspect.Parameter.KEYWORD_ONLY and p.name not in out:
                out.append(p.name)
    return out


def _resolve(name: str, params: dict[str, Any]) -> tuple[type[BatchedBandit], dict[str, Any]]:
    if name not in BATCHED:
        raise ValueError(f"unknown bandit {name!r}; valid names: {', '.join(NAMES)}")
    params = dict(params)
    if "delta" in params:  # the paper's name for the bandit confidence
        if "confidence" in params:
            raise ValueError("give either confidence or delta, not both")
        params["confidence"] = params.pop("delta")
    cls = BATCHED[name]
    accepted = accepted_params(cls)
    unknown = sorted(set(params) - set(accepted))
    if unknown:
        raise TypeError(
            f"{name} takes no parameter(s) {', '.join(unknown)}; it takes: {', '.join(accepted)}"
        )
    return cls, params


def make_batched(name: str, n_arms: int, n_worlds: int = 1, **params: Any) -> BatchedBandit:
    """Build a batched bandit by name (one of ``NAMES``); ``delta`` is an alias of
    ``confidence``. Unknown names or parameters raise ``ValueError``/``TypeError``."""
    cls, params = _resolve(name, params)
    return cls(n_arms, n_worlds, **params)
