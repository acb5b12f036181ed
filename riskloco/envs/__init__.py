"""Environments: the Go2 velocity-tracking MDP, its scenarios, and small synthetic envs.

``make_env(id, num_envs, seed, **kwargs)`` builds any batched env the trainer can drive:
the riskloco ids below, or any gymnasium id with Box spaces (wrapped as a vector env).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from riskloco.domains import check_count

GO2_ENV_ID = "riskloco/Go2Velocity-v0"

_BATCHED: dict[str, Callable[..., Any]] = {}


def register_batched(env_id: str, ctor: Callable[..., Any]) -> None:
    """Register a batched-env constructor ``ctor(num_envs=..., seed=..., **kwargs)``."""
    _BATCHED[env_id] = ctor


def _make_go2(num_envs: int, seed: int = 0, variant: str = "fast", **kwargs):
    """The Go2 env; ``variant`` picks the contact model, other keywords are
    :class:`~riskloco.envs.config.VelocityEnvConfig` fields (``scenario="push"``, ...)."""
    from dataclasses import replace

    from riskloco.envs.config import VelocityEnvConfig
    from riskloco.envs.velocity import VelocityEnv

    cfg = kwargs.pop("cfg", None) or VelocityEnvConfig()
    cfg = replace(cfg, sim=replace(cfg.sim, variant=variant))
    return VelocityEnv(cfg, num_envs=num_envs, seed=seed, **kwargs)


def _make_tiny_reach(**kwargs):
    """riskloco/Tiny-v0 (:class:`~riskloco.envs.tiny.TinyReachEnv`)."""
    from riskloco.envs.tiny import TinyReachEnv

    return TinyReachEnv(**kwargs)


def _make_risk_choice(**kwargs):
    """riskloco/RiskChoice-v0 (:class:`~riskloco.envs.tiny.RiskChoiceEnv`)."""
    from riskloco.envs.tiny import RiskChoiceEnv

    return RiskChoiceEnv(**kwargs)


# the registry is filled here, not by the env modules (which then need not import this
# package: no import cycle); each constructor imports its module when first used
register_batched(GO2_ENV_ID, _make_go2)
register_batched("riskloco/Tiny-v0", _make_tiny_reach)
register_batched("riskloco/RiskChoice-v0", _make_risk_choice)


def batched_ids() -> list[str]:
    return sorted(_BATCHED)


def is_registered(env_id: str) -> bool:
    """Whether ``env_id`` is in the batched-env registry."""
    return env_id in _BATCHED


def registered_ids() -> list[str]:
    return batched_ids()


def make_batched(env_id: str, num_envs: int, seed: int = 0, **kwargs: Any) -> Any:
    """Build a registered batched env (:func:`make_env` restricted to the registry: an
    unknown id is a KeyError, never a gymnasium lookup)."""
    if not is_registered(env_id):
        raise KeyError(f"no batched env {env_id!r}; registered: {registered_ids()}")
    return make_env(env_id, num_envs=num_envs, seed=seed, **kwargs)


def make_env(env_id: str = GO2_ENV_ID, num_envs: int = 1, seed: int = 0, **kwargs):
    """Make a batched env (see docs/CONTRACTS.md) by id."""
    check_count("num_envs", num_envs)
    if env_id in _BATCHED:
        return _BATCHED[env_id](num_envs=num_envs, seed=seed, **kwargs)
    if env_id.startswith("riskloco/"):
        raise ValueError(f"unknown riskloco env {env_id!r}; known: {', '.join(sorted(_BATCHED))}")
    from riskloco.envs.gym_compat import make_gym_batched

    return make_gym_batched(env_id, num_envs=num_envs, seed=seed, **kwargs)


def register_gymnasium() -> None:
    """Register ``riskloco/Go2Velocity-v0`` with gymnasium's vector API (``make_vec``)."""
    import gymnasium

    if GO2_ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=GO2_ENV_ID,
        vector_entry_point="riskloco.envs.gym_vec:Go2VectorEnv",
        max_episode_steps=None,
    )
