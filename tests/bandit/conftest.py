"""Shared helpers for the bandit tests: synthetic arms whose answer is known."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest


def simulate(bandit, sampler: Callable, horizon: int, seed: int = 0) -> np.ndarray:
    """Run a batched bandit for ``horizon`` pulls; ``sampler(arms[M], t, rng) -> x[M]``.

    Returns the arms pulled, ``[horizon, M]``.
    """
    rng = np.random.default_rng(seed)
    log = np.empty((horizon, bandit.n_worlds), dtype=np.int64)
    for t in range(horizon):
        arms = bandit.select()
        bandit.update(arms, sampler(arms, t, rng))
        log[t] = arms
    return log


@pytest.fixture
def sim():
    return simulate
