"""Env throughput beside raw physics: ``riskloco bench env``.

For each N it runs the full VelocityEnv (noisy observations, the nine rewards, randomisation,
commands, terminations and resets) under random actions and times the MuJoCo batch rollout
calls inside it, so that the raw physics and the full env are measured on the same
trajectories in the same run:

* ``full env``: env steps/s of ``env.step`` (everything)
* ``physics``: env steps/s the rollout calls alone would give on those trajectories
* ``ratio``: full / physics, the share of time spent in physics (target >= 90%)

It also prints the standalone rate of ``BatchSim.step`` with robots holding the home pose
(fewer contacts than walking or falling robots, so usually higher) for reference.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Literal

import torch

from riskloco.envs.config import VelocityEnvConfig
from riskloco.envs.velocity import VelocityEnv
from riskloco.limits import Seconds, WorldSizes
from riskloco.sim import BatchSim

__all__ = ["bench_env", "env_alone_rate"]


def bench_env(
    sizes: WorldSizes = (256, 1024, 4096),
    seconds: Seconds = 3.0,
    variant: Literal["fast", "accurate"] = "fast",
) -> list[tuple[int, float, float, float, float]]:
    """Env throughput beside the raw physics inside it, on the same trajectories.

    Args:
        sizes: numbers of worlds N to measure.
        seconds: about this long per N (fewer steps at larger N).
        variant: contact model.

    Returns:
        One row per N: (N, full env steps/s, physics steps/s, ratio, standing sim steps/s).
    """
    if not sizes or any(n < 1 for n in sizes):
        raise ValueError(f"--sizes must be integers >= 1, got {sizes}")
    if not seconds > 0:
        raise ValueError(f"--seconds must be > 0, got {seconds}")
    torch.set_num_threads(1)
    rows = []
    nthread = None
    for n in sizes:
        base = VelocityEnvConfig(num_envs=n)
        cfg = replace(base, sim=replace(base.sim, variant=variant))
        env = VelocityEnv(cfg)
        env.reset()
        nthread = env.sim.nthread
        acts = _warmed_random_actions(env, n, seed=0)
        steps = max(20, int(seconds * 14000 / n))
        env.sim.physics_seconds = 0.0
        t0 = time.perf_counter()
        for i in range(steps):
            env.step(acts[i % 8])
        total = time.perf_counter() - t0
        full_sps = n * steps / total
        phys_sps = n * steps / env.sim.physics_seconds
        sim = BatchSim(cfg.sim, num_worlds=n, seed=0)
        targets = env.default_joint_pos.expand(n, 12).contiguous()
        for _ in range(5):
            sim.step(targets)
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step(targets)
        stand_sps = n * steps / (time.perf_counter() - t0)
        rows.append((n, full_sps, phys_sps, full_sps / phys_sps, stand_sps))
    from riskloco.doctor import versions_line

    print(
        f"env throughput, variant '{variant}', rollout threads = {nthread}, torch threads = 1; "
        f"{versions_line()}"
    )
    print(
        f"{'N':>6} | {'full env steps/s':>16} | {'physics steps/s':>15} | {'ratio':>6} | {'standing, sim only':>18}"
    )
    for n, f, p, q, s in rows:
        print(f"{n:>6} | {f:>16,.0f} | {p:>15,.0f} | {q:>6.1%} | {s:>18,.0f}")
    return rows


def env_alone_rate(num_envs: int = 1024, seconds: float = 30.0, seed: int = 0) -> float:
    """Env steps/s of the Go2 training env (the default TrainConfig's, ``num_envs`` worlds)
    stepped alone under random actions (std 0.3, torch on 1 thread, MuJoCo on its own
    threads): the rate a trainer would reach if its policy and update cost nothing. Steps
    for about ``seconds`` after a warm-up of 10 steps."""
    from riskloco.rl.config import Go2EnvConfig, TrainConfig

    if num_envs < 1 or not seconds > 0:
        raise ValueError(f"num_envs must be >= 1 and seconds > 0, got {num_envs}, {seconds}")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    env = TrainConfig(env=Go2EnvConfig(num_envs=num_envs), seed=seed).make_env()
    try:
        env.reset(seed=seed)
        acts = _warmed_random_actions(env, num_envs, seed)
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            env.step(acts[steps % 8])
            steps += 1
        return num_envs * steps / (time.perf_counter() - t0)
    finally:
        if hasattr(env, "close"):
            env.close()
        torch.set_num_threads(before)


def _warmed_random_actions(env, num_envs: int, seed: int) -> list[torch.Tensor]:
    """The benchmarks' random actions: 8 batches [num_envs, A] (std 0.3, cycled), after 10
    warm-up steps of ``env`` with them."""
    gen = torch.Generator().manual_seed(seed)
    acts = [torch.randn(num_envs, env.num_actions, generator=gen) * 0.3 for _ in range(8)]
    for i in range(10):
        env.step(acts[i % 8])
    return acts
