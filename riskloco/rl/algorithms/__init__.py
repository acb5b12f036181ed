"""Algorithm variants over the shared PPO core, selected by name (``--algo NAME``)."""

from __future__ import annotations

from riskloco.rl.algorithms.base import Algorithm
from riskloco.rl.algorithms.capped_ppo import CappedPPO
from riskloco.rl.algorithms.cppo import CPPO
from riskloco.rl.algorithms.cvar_ppo import CVaRPPO
from riskloco.rl.algorithms.dppo import DPPO

REGISTRY: dict[str, type[Algorithm]] = {
    "ppo": Algorithm,
    "cvar-ppo": CVaRPPO,
    "cppo": CPPO,
    "capped-ppo": CappedPPO,
    "dppo": DPPO,
}


def make_algorithm(cfg, num_envs: int) -> Algorithm:
    """The algorithm named by cfg.algo."""
    try:
        cls = REGISTRY[cfg.algo]
    except KeyError:
        raise ValueError(f"unknown algo {cfg.algo!r}; choose one of {sorted(REGISTRY)}") from None
    return cls(cfg, num_envs)


__all__ = ["Algorithm", "CVaRPPO", "CPPO", "CappedPPO", "DPPO", "REGISTRY", "make_algorithm"]
