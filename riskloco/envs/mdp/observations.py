"""Observation terms: ``func(env) -> Tensor[N, k]`` with the noise half-width from config.

The actor's 48-dim observation is the concatenation, in this order, of the terms in
:data:`OBSERVATION_TERMS`; the critic sees the same terms without noise.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from riskloco.envs.config import ObservationNoiseConfig
    from riskloco.envs.velocity import VelocityEnv


def base_lin_vel(env: VelocityEnv) -> torch.Tensor:
    return env.frame.base_lin_vel_b


def base_ang_vel(env: VelocityEnv) -> torch.Tensor:
    return env.frame.base_ang_vel_b


def projected_gravity(env: VelocityEnv) -> torch.Tensor:
    return env.frame.projected_gravity_b


def velocity_command(env: VelocityEnv) -> torch.Tensor:
    return env.commands


def joint_pos_rel(env: VelocityEnv) -> torch.Tensor:
    return env.frame.joint_pos - env.default_joint_pos


def joint_vel(env: VelocityEnv) -> torch.Tensor:
    return env.frame.joint_vel


def last_action(env: VelocityEnv) -> torch.Tensor:
    return env.actions


# (name, function, size, name of the noise field in ObservationNoiseConfig or None)
OBSERVATION_TERMS: tuple[
    tuple[str, Callable[[VelocityEnv], torch.Tensor], int, str | None], ...
] = (
    ("base_lin_vel", base_lin_vel, 3, "base_lin_vel"),
    ("base_ang_vel", base_ang_vel, 3, "base_ang_vel"),
    ("projected_gravity", projected_gravity, 3, "projected_gravity"),
    ("velocity_command", velocity_command, 3, None),
    ("joint_pos", joint_pos_rel, 12, "joint_pos"),
    ("joint_vel", joint_vel, 12, "joint_vel"),
    ("last_action", last_action, 12, None),
)

OBS_DIM = sum(size for _, _, size, _ in OBSERVATION_TERMS)


def obs_slices() -> dict[str, slice]:
    """Where each term sits in the observation vector."""
    out, start = {}, 0
    for name, _, size, _ in OBSERVATION_TERMS:
        out[name] = slice(start, start + size)
        start += size
    return out


def noise_scale_vector(cfg: ObservationNoiseConfig) -> torch.Tensor:
    """Per-dimension uniform-noise half-width, Tensor[OBS_DIM] (zeros if noise is off)."""
    parts = []
    for _, _, size, noise_name in OBSERVATION_TERMS:
        w = getattr(cfg, noise_name) if (noise_name and cfg.enabled) else 0.0
        parts.append(torch.full((size,), float(w)))
    return torch.cat(parts)


def compute(env: VelocityEnv) -> torch.Tensor:
    """The noise-free observation, Tensor[N, OBS_DIM]."""
    return torch.cat([func(env) for _, func, _, _ in OBSERVATION_TERMS], dim=1)
