"""The one checkpoint format (``riskloco-ckpt-v1``, docs/CONTRACTS.md) and ``load_policy``.

Keys: ``format``, ``model``, ``optimizer``, ``obs_normalizer``, ``value_normalizer``, ``algo``,
``algo_state``, ``iteration``, ``env_steps``, ``rng`` (torch, numpy, python), ``config``,
``env_spec``; and, beyond the contract's list, ``critic_obs_normalizer``, ``learning_rate``,
``env_state`` (``env.state_dict()`` when the env has one), ``runner_state`` (last observations,
per-env running statistics: used for an exact resume) and ``name``.
"""

from __future__ import annotations

import os
import random
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from riskloco.rl.config import TrainConfig, config_from_dict
from riskloco.rl.networks import RunningNorm, mlp

FORMAT = "riskloco-ckpt-v1"

__all__ = [
    "FORMAT",
    "save_checkpoint",
    "load_checkpoint",
    "rng_state",
    "set_rng_state",
    "Policy",
    "load_policy",
    "policy_from_checkpoint",
]


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """torch.save to a temporary file in the same folder, then os.replace (atomic)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        torch.save(payload, tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint dict and check its format tag."""
    ckpt = torch.load(Path(path), map_location="cpu", weights_only=False)
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ValueError(f"{path} is not a {FORMAT} checkpoint")
    return ckpt


def rng_state() -> dict[str, Any]:
    return {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


class Policy(nn.Module):
    """Deterministic deployable policy: ``policy(obs[N, O]) -> actions[N, A]`` (the Gaussian's
    mean), the observation normaliser applied inside.

    Attributes: ``alpha`` (1.0 for plain PPO), ``algo``, ``name``, ``env_spec``, ``config``.
    """

    def __init__(
        self,
        actor: nn.Module,
        obs_norm: RunningNorm | None,
        alpha: float,
        algo: str,
        name: str,
        env_spec: dict,
        config: TrainConfig | None = None,
    ):
        super().__init__()
        self.actor = actor
        self.obs_norm = obs_norm if obs_norm is not None else nn.Identity()
        self.alpha, self.algo, self.name, self.env_spec, self.config = (
            alpha,
            algo,
            name,
            env_spec,
            config,
        )
        self.eval()

    def forward(self, obs: Tensor) -> Tensor:
        with torch.no_grad():
            return self.actor(self.obs_norm(obs.to(torch.float32)))

    def __repr__(self) -> str:
        return f"Policy(name={self.name!r}, algo={self.algo!r}, alpha={self.alpha})"


def policy_from_checkpoint(ckpt: dict[str, Any]) -> Policy:
    cfg = config_from_dict(ckpt["config"])
    spec = ckpt["env_spec"]
    actor = mlp(spec["num_obs"], cfg.policy.hidden_dims, spec["num_actions"], cfg.policy.activation)
    actor_sd = {k[len("actor.") :]: v for k, v in ckpt["model"].items() if k.startswith("actor.")}
    actor.load_state_dict(actor_sd)
    norm = None
    if ckpt.get("obs_normalizer") is not None:
        norm = RunningNorm(spec["num_obs"])
        norm.load_state_dict(ckpt["obs_normalizer"])
    alpha = 1.0 if ckpt["algo"] == "ppo" else float(cfg.risk.alpha)
    return Policy(actor, norm, alpha, ckpt["algo"], ckpt.get("name", ""), spec, cfg)


def load_policy(path: str | Path) -> Policy:
    """Deployable deterministic policy from a checkpoint file (see :class:`Policy`)."""
    return policy_from_checkpoint(load_checkpoint(path))
