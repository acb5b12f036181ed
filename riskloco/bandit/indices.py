"""The pure index formulas of the batched bandits (:mod:`riskloco.bandit.batched`).

Each takes the per-arm statistics as ``[M, K]`` arrays (``M`` worlds, ``K`` arms) and returns
the ``[M, K]`` index (``+inf`` for an arm with no pull), so they can be read and tested on
their own.
"""

from __future__ import annotations

import numpy as np

__all__ = ["dkw_epsilon", "eb_ucb_index", "optimistic_cvar", "ucb1_index"]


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
