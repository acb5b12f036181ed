"""Algorithm variants over PPO, selected by name (``--algo NAME``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from riskloco.rl.algorithms.alpha_dppo import AlphaDPPO
from riskloco.rl.algorithms.base import PPO, Processed
from riskloco.rl.algorithms.capped_ppo import CappedPPO
from riskloco.rl.algorithms.cppo import CPPO
from riskloco.rl.algorithms.cvar_ppo import CVaRPPO
from riskloco.rl.algorithms.dppo import DPPO

if TYPE_CHECKING:  # pragma: no cover
    from riskloco.rl.config import TrainConfig

REGISTRY: dict[str, type[PPO]] = {
    "ppo": PPO,
    "cvar-ppo": CVaRPPO,
    "cppo": CPPO,
    "capped-ppo": CappedPPO,
    "dppo": DPPO,
    "alpha-dppo": AlphaDPPO,
}


def make_algorithm(
    cfg: TrainConfig, num_obs: int, num_critic_obs: int, num_actions: int, num_envs: int
) -> PPO:
    """The algorithm named by cfg.algo, with its networks sized for the env."""
    try:
        cls = REGISTRY[cfg.algo]
    except KeyError:
        raise ValueError(f"unknown algo {cfg.algo!r}; choose one of {sorted(REGISTRY)}") from None
    return cls(cfg, num_obs, num_critic_obs, num_actions, num_envs)


__all__ = [
    "PPO",
    "Processed",
    "CVaRPPO",
    "CPPO",
    "CappedPPO",
    "DPPO",
    "AlphaDPPO",
    "REGISTRY",
    "make_algorithm",
]
