"""Shared helpers for the rl tests: small configs on the tiny envs."""

from __future__ import annotations

import signal

import pytest
import torch

from riskloco.envs import make_batched
from riskloco.rl.config import (
    PolicyConfig,
    PPOConfig,
    RiskConfig,
    RunnerConfig,
    TrainConfig,
    env_config,
)


@pytest.fixture(autouse=True, scope="session")
def _one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def small_cfg(
    algo: str = "ppo",
    env_id: str = "riskloco/Tiny-v0",
    num_envs: int = 16,
    iters: int = 3,
    seed: int = 0,
    num_steps: int = 8,
    alpha: float = 0.25,
    ppo: dict | None = None,
    risk: dict | None = None,
    runner: dict | None = None,
    **kw,
) -> TrainConfig:
    return TrainConfig(
        algo=algo,
        seed=seed,
        total_steps=iters * num_steps * num_envs,
        env=env_config(env_id, num_envs=num_envs),
        policy=PolicyConfig(hidden_dims=(16, 16)),
        ppo=PPOConfig(num_steps=num_steps, **(ppo or {})),
        risk=RiskConfig(alpha=alpha, **(risk or {})),
        runner=RunnerConfig(**{"progress": False, "tensorboard": False, **(runner or {})}),
        **kw,
    )


def tiny_env(cfg: TrainConfig, **kwargs):
    return make_batched(cfg.env.id, cfg.env.num_envs, cfg.seed, **kwargs)


def params_vector(model: torch.nn.Module) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for p in model.parameters()])


class SignalAt:
    """An env that raises ``sig`` at its k-th step (a Ctrl-C or SIGTERM inside an iteration)."""

    def __init__(self, env, k, sig=signal.SIGINT):
        self.env, self.k, self.n, self.sig = env, k, 0, sig

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, a):
        self.n += 1
        if self.n == self.k:
            signal.raise_signal(self.sig)
        return self.env.step(a)


def assert_learns_tiny_reach(cfg: TrainConfig) -> None:
    """Train ``cfg`` on its tiny env: the random policy's first returns are low (~ -38) and
    the last three iterations' mean return is above -12."""
    from riskloco.rl.runner import make_runner

    r = make_runner(tiny_env(cfg), cfg, None)
    r.learn()
    rets = [h["train/mean_episode_return"] for h in r.history if "train/mean_episode_return" in h]
    first, last = rets[0], sum(rets[-3:]) / 3
    assert first < -25.0  # the random policy wanders (~ -38)
    assert last > -12.0, rets
