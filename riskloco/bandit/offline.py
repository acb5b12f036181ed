"""Offline replay: run bandits on logged returns instead of a live env.

Each arm is a policy with a pool of logged returns (e.g. the per-episode returns of a
robustness study for one scenario). A pull of arm k draws one of arm k's logged returns
uniformly at random (a bootstrap, seeded). Trials are independent bandits run side by side
as the worlds of one batched bandit, so thousands of trials cost one vectorised loop.

Because the arms' return distributions are the empirical ones, their means are known
exactly (the pool means), which gives the regret of Eq. (problem2) without a separate
measurement.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from riskloco.bandit.batched import NAMES, make_batched
from riskloco.domains import check_count

__all__ = ["OfflineResult", "arm_pools", "replay"]


@dataclass
class OfflineResult:
    """What ``replay`` returns.

    Attributes:
        history: one row per (trial, block): ``trial``, ``block`` (0-based), ``step``
            (``(block + 1) * block_steps``), ``arm``, ``policy``, ``return``, ``regret``
            (cumulative, Eq. (problem2) on realised returns) and ``pseudo_regret``
            (cumulative ``sum_e (mu* - mu_{k_e})``).
        policies: arm order (arm k is ``policies[k]``).
        arm_means: mean logged return per policy (the arms' true means in the replay).
        best_mean: ``max(arm_means)``, the ``E[X_k*]`` of the regret.
        bandit: the bandit's name; ``params`` its parameters.
    """

    history: pd.DataFrame
    policies: list[str]
    arm_means: pd.Series
    best_mean: float
    bandit: str
    params: dict[str, Any]

    def final_selection_share(self, last: int) -> pd.Series:
        """Share of each policy among the last ``last`` blocks of every trial."""
        h = self.history
        n_blocks = int(h["block"].max()) + 1
        tail = h[h["block"] >= n_blocks - last]
        share = tail["policy"].value_counts(normalize=True)
        return share.reindex(self.policies, fill_value=0.0)


def arm_pools(
    logged: pd.DataFrame,
    *,
    policy_col: str = "policy",
    return_col: str = "return",
    policies: Sequence[str] | None = None,
) -> tuple[list[str], list[np.ndarray]]:
    """Group logged returns by policy: ``(names, [returns of each policy])``.

    Raises ``ValueError`` for missing columns, an unknown or empty policy, or non-finite
    returns.
    """
    for col in (policy_col, return_col):
        if col not in logged.columns:
            raise ValueError(f"logged returns need a {col!r} column; got {list(logged.columns)}")
    if policies is None:
        policies = list(pd.unique(logged[policy_col]))
    names = [str(p) for p in policies]
    if not names:
        raise ValueError("no policies in the logged returns")
    pools = []
    keys = logged[policy_col].astype(str)
    for name in names:
        x = logged.loc[keys == name, return_col].to_numpy(dtype=np.float64)
        if x.size == 0:
            raise ValueError(f"no logged returns for policy {name!r}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"non-finite logged return for policy {name!r}")
        pools.append(x)
    return names, pools


def replay(
    logged: pd.DataFrame,
    bandit: str = "eb-ucb",
    *,
    n_trials: int = 100,
    n_blocks: int = 500,
    block_steps: int = 1,
    seed: int = 0,
    policies: Sequence[str] | None = None,
    policy_col: str = "policy",
    return_col: str = "return",
    **bandit_params: Any,
) -> OfflineResult:
    """Replay a bandit on logged returns over many trials.

    Args:
        logged: DataFrame with a policy column and a return column (one row per logged
            episode / block). Filter it to one scenario first.
        bandit: one of ``riskloco.bandit.NAMES``.
        n_trials: independent trials (run as worlds of one batched bandit).
        n_blocks: pulls per trial (the horizon H).
        block_steps: control steps a pull stands for (only for the ``step`` column).
        seed: seeds the bootstrap draws (and Thompson sampling, if not given).
        policies: arm order (default: order of first appearance).
        **bandit_params: the bandit's parameters.
    """
    for label, v in (("n_trials", n_trials), ("n_blocks", n_blocks), ("block_steps", block_steps)):
        check_count(label, v)
    if bandit not in NAMES:
        raise ValueError(f"unknown bandit {bandit!r}; valid names: {', '.join(NAMES)}")
    names, pools = arm_pools(
        logged, policy_col=policy_col, return_col=return_col, policies=policies
    )
    sizes, table, means = _pool_table(pools)
    best = float(means.max())

    rng = np.random.default_rng(seed)
    params = dict(bandit_params)
    if bandit == "thompson" and "seed" not in params:
        params["seed"] = int(rng.integers(2**63 - 1))
    b = make_batched(bandit, len(names), n_trials, **params)
    arms_log, x_log = _pull(b, rng, table, sizes, n_blocks, n_trials)
    return OfflineResult(
        history=_history(arms_log, x_log, names, means, best, block_steps),
        policies=names,
        arm_means=pd.Series(means, index=names, name="mean_return"),
        best_mean=best,
        bandit=bandit,
        params=params,
    )


def _pool_table(pools: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pools as arrays: ``(sizes, table, means)``, ``table[k, :sizes[k]]`` arm k's logged
    returns (zero-padded to the largest pool) and ``means[k]`` their mean."""
    sizes = np.array([p.size for p in pools])
    table = np.zeros((len(pools), sizes.max()))
    for i, p in enumerate(pools):
        table[i, : p.size] = p
    means = np.array([p.mean() for p in pools])
    return sizes, table, means


def _pull(
    b: Any,
    rng: np.random.Generator,
    table: np.ndarray,
    sizes: np.ndarray,
    n_blocks: int,
    n_trials: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Run the batched bandit ``b`` for ``n_blocks`` pulls, each world's pull of arm k paid
    one of arm k's logged returns drawn uniformly by ``rng``; returns the arms and the
    returns, ``(n_blocks, n_trials)`` each."""
    arms_log = np.empty((n_blocks, n_trials), dtype=np.int64)
    x_log = np.empty((n_blocks, n_trials))
    for t in range(n_blocks):
        arms = b.select()
        j = (rng.random(n_trials) * sizes[arms]).astype(np.int64)
        x = table[arms, j]
        b.update(arms, x)
        arms_log[t] = arms
        x_log[t] = x
    return arms_log, x_log


def _history(
    arms_log: np.ndarray,
    x_log: np.ndarray,
    names: list[str],
    means: np.ndarray,
    best: float,
    block_steps: int,
) -> pd.DataFrame:
    """``OfflineResult.history`` from the pulls (``(n_blocks, n_trials)`` arms and returns):
    long format, trial-major, rows (trial 0 blocks 0..H-1), (trial 1 ...), ..., with the
    cumulative regret on realised returns and the cumulative pseudo-regret."""
    n_blocks, n_trials = arms_log.shape
    arms_tm = arms_log.T
    x_tm = x_log.T
    blocks = np.arange(n_blocks)
    regret = (blocks + 1)[None, :] * best - np.cumsum(x_tm, axis=1)
    pseudo = np.cumsum(best - means[arms_tm], axis=1)
    return pd.DataFrame(
        {
            "trial": np.repeat(np.arange(n_trials), n_blocks),
            "block": np.tile(blocks, n_trials),
            "step": np.tile((blocks + 1) * block_steps, n_trials),
            "arm": arms_tm.ravel(),
            "policy": np.asarray(names, dtype=object)[arms_tm.ravel()],
            "return": x_tm.ravel(),
            "regret": regret.ravel(),
            "pseudo_regret": pseudo.ravel(),
        }
    )
