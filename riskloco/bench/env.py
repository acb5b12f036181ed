"""Env throughput beside raw physics: ``riskloco bench env``.

For each N it runs the full VelocityEnv (noisy observations, the nine rewards, randomisation,
commands, terminations and resets) under random actions and times the MuJoCo batch rollout
calls inside it, so that the raw physics and the full env are measured on the same
trajectories in the same run:

* ``full env``: env steps/s of ``env.step`` (everything)
* ``physics``: env steps/s the rollout calls alone would give on those trajectories
* ``ratio``: full / physics, the share of time spent in physics (target >= 90%)

It also prints the standalone rate of the engine's ``step`` with robots holding the home pose
(fewer contacts than walking or falling robots, so usually higher) for reference.

``--backend warp --device cuda`` measures the MuJoCo Warp engine on a GPU (the env's tensors
on it too); the header names where it ran (the GPU's name, the versions of mujoco,
mujoco-warp and warp-lang). On a machine without a CUDA GPU it says that GPU figures were
not measured: a Warp figure there is Warp's CPU device, labelled as such.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Literal

import torch

from riskloco.envs.config import VelocityEnvConfig
from riskloco.envs.velocity import VelocityEnv
from riskloco.limits import Seconds, WorldSizes
from riskloco.sim.engine import make_engine

__all__ = ["bench_env", "env_alone_rate", "where_line"]


def where_line(backend: str, device: str) -> str:
    """Where a benchmark ran: the engine, its device (a GPU's name), the versions; and, on a
    machine without a CUDA GPU, that GPU figures were not measured."""
    from riskloco.doctor import versions_line

    if device.startswith("cuda") and torch.cuda.is_available():
        index = torch.device(device).index or 0
        where = f"GPU {torch.cuda.get_device_name(index)} ({device})"
    else:
        where = "CPU" if backend == "mujoco" else "Warp's CPU device (single-threaded)"
    line = f"engine {backend} on {where}; {versions_line()}"
    if backend == "warp":
        from riskloco.sim.warp import versions

        v = versions()
        line += f", mujoco-warp {v['mujoco-warp']}, warp-lang {v['warp-lang']}"
    if not torch.cuda.is_available():
        line += "\nGPU figures: not measured (no CUDA GPU on this machine)"
    return line


def bench_env(
    sizes: WorldSizes = (256, 1024, 4096),
    seconds: Seconds = 3.0,
    variant: Literal["fast", "accurate"] = "fast",
    backend: Literal["mujoco", "warp"] = "mujoco",
    device: str = "cpu",
) -> list[tuple[int, float, float, float, float]]:
    """Env throughput beside the raw physics inside it, on the same trajectories.

    Args:
        sizes: numbers of worlds N to measure.
        seconds: about this long per N (fewer steps at larger N).
        variant: contact model.
        backend: the engine: mujoco (mujoco.batch, CPU) or warp (MuJoCo Warp).
        device: the engine's device: cpu, cuda or cuda:N (cuda with warp only).

    Returns:
        One row per N: (N, full env steps/s, physics steps/s, ratio, standing sim steps/s).
    """
    if not sizes or any(n < 1 for n in sizes):
        raise ValueError(f"--sizes must be integers >= 1, got {sizes}")
    if not seconds > 0:
        raise ValueError(f"--seconds must be > 0, got {seconds}")
    from riskloco.sim.engine import BACKENDS, resolve_device

    if backend not in BACKENDS:
        raise ValueError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    resolve_device(device, "--device")
    torch.set_num_threads(1)
    rows = []
    nthread = None
    compile_s = None
    for n in sizes:
        base = VelocityEnvConfig(num_envs=n)
        sim_cfg = replace(base.sim, variant=variant, backend=backend, device=device)
        cfg = replace(base, sim=sim_cfg)
        env = VelocityEnv(cfg)
        env.reset()
        nthread = getattr(env.sim, "nthread", None)
        acts = [a.to(env.device) for a in _warmed_random_actions(env, n, seed=0)]
        if compile_s is None:
            compile_s = getattr(env.sim, "first_step_seconds", None)
        steps = max(20, int(seconds * 14000 / n))
        env.sim.physics_seconds = 0.0
        t0 = time.perf_counter()
        i = 0
        while _more(i, steps, backend, time.perf_counter() - t0, seconds):
            env.step(acts[i % 8])
            i += 1
        total = time.perf_counter() - t0
        full_sps = n * i / total
        phys_sps = n * i / env.sim.physics_seconds
        sim = make_engine(cfg.sim, num_worlds=n, seed=0)
        targets = env.default_joint_pos.expand(n, 12).contiguous()
        for _ in range(5):
            sim.step(targets)
        t0 = time.perf_counter()
        for _ in range(i):
            sim.step(targets)
        stand_sps = n * i / (time.perf_counter() - t0)
        rows.append((n, full_sps, phys_sps, full_sps / phys_sps, stand_sps))

    threads = f"rollout threads = {nthread}" if nthread is not None else "Warp kernels"
    print(f"env throughput, variant '{variant}', {threads}, torch threads = 1")
    print(where_line(backend, device))
    if compile_s is not None:
        print(f"first control step (Warp's kernel compile or cache load): {compile_s:.1f} s")
    print(
        f"{'N':>6} | {'full env steps/s':>16} | {'physics steps/s':>15} | {'ratio':>6} | {'standing, sim only':>18}"
    )
    for n, f, p, q, s in rows:
        print(f"{n:>6} | {f:>16,.0f} | {p:>15,.0f} | {q:>6.1%} | {s:>18,.0f}")
    return rows


def _more(i: int, steps: int, backend: str, elapsed: float, seconds: float) -> bool:
    """Another step? mujoco: ``steps`` of them; warp (its rate is not known beforehand): at
    least 20, for ``seconds``."""
    if backend == "mujoco":
        return i < steps
    return i < 20 or elapsed < seconds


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
