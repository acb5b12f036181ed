"""Where a training iteration's time goes: ``riskloco bench profile``.

Trains PPO on the Go2 env (flat ground) for a few iterations under each of two trainer
settings, "before" (5 epochs, the update and the rollout on 1 torch thread: riskloco's
trainer before issue #20) and "after" (riskloco's defaults), alternating blocks of iterations so a busy machine hurts both alike,
and prints seconds per iteration:

* rollout: MuJoCo's physics (inside ``mujoco.batch``), the env's torch side around it
  (observations, noise, rewards, randomisation, commands, resets), policy inference
  (``algo.act``: normalisers, actor sample, critic value), storage and episode logging;
* update: GAE and batch preparation (normalisers, advantages, the Lagrangian's bookkeeping
  where there is one), loss forward (with the minibatch gather), backward, gradient clip and
  Adam step.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Annotated, Any

import torch

from riskloco.domains import Int
from riskloco.limits import AutoThreads, Seed, Threads, Worlds

__all__ = ["bench_profile"]

ROWS = (
    ("rollout", "physics (MuJoCo)", "mujoco"),
    ("rollout", "obs, rewards, DR, resets (torch)", "env_torch"),
    ("rollout", "policy inference", "inference"),
    ("rollout", "storage, logging, last values", "storage"),
    ("update", "GAE, normalisers, batch", "prepare"),
    ("update", "forward (loss)", "forward"),
    ("update", "backward", "backward"),
    ("update", "clip + Adam step", "optimizer"),
)


def _split(h: dict[str, float]) -> dict[str, float]:
    mj = h.get("perf/mujoco_s", h["perf/physics_s"])
    fwd, bwd, opt = (h[f"perf/update_{k}_s"] for k in ("forward", "backward", "optimizer"))
    return {
        "mujoco": mj,
        "env_torch": h["perf/physics_s"] - mj,
        "inference": h["perf/inference_s"],
        "storage": h["perf/collect_overhead_s"] - h["perf/inference_s"],
        "prepare": h["perf/learn_s"] - fwd - bwd - opt,
        "forward": fwd,
        "backward": bwd,
        "optimizer": opt,
        "total": h["perf/iteration_s"],
        "threads": h.get("perf/update_threads", 1),
        "rollout_threads": h.get("perf/rollout_threads", 1),
    }


def bench_profile(
    num_envs: Worlds = 1024,
    iterations: Annotated[int, Int(1, 10**5)] = 12,
    block: Annotated[int, Int(1, 10**5)] = 3,
    algo: str = "ppo",
    before_epochs: Annotated[int, Int(1, 1000)] = 5,
    before_update_threads: Threads = 1,
    seed: Seed = 0,
    before_rollout_threads: AutoThreads = 1,
) -> dict[str, dict[str, float]]:
    """Seconds per training iteration, part by part, before and after.

    Args:
        num_envs: parallel worlds N.
        iterations: timed iterations per setting (after one untimed warm-up each).
        block: iterations of one setting before switching to the other.
        algo: training algorithm.
        before_epochs: epochs of the "before" setting.
        before_update_threads: torch threads of the "before" setting's update.
        before_rollout_threads: torch threads of the "before" setting's rollout (0: measured,
            the default's choice).
        seed: training seed.
    """
    from riskloco.doctor import versions_line
    from riskloco.rl.runner import rollout_threads_label, threads_label

    if iterations < 1 or block < 1 or num_envs < 1:
        raise ValueError(
            f"--iterations, --block and --num-envs must be >= 1, got {iterations}, {block}, {num_envs}"
        )
    settings = _profile_settings(
        num_envs, algo, before_epochs, before_update_threads, seed, before_rollout_threads
    )
    before, after = settings["before"], settings["after"]
    mean, t0 = _time_settings(settings, iterations, block)
    steps = after.ppo.num_steps * num_envs
    print(
        f"training profile, {algo}, N = {num_envs}, T = {after.ppo.num_steps}, "
        f"[{','.join(map(str, after.policy.hidden_dims))}] nets; {versions_line()}; "
        f"{iterations} iterations each, alternating blocks of {block} "
        f"({time.perf_counter() - t0:.0f} s)"
    )
    b, a = before, after
    print(
        f"| part | | before: {b.ppo.num_epochs} epochs, update on {threads_label(b.runner)} thread(s), "
        f"rollout on {rollout_threads_label(b.runner)} "
        f"| after: {a.ppo.num_epochs} epochs, update on {threads_label(a.runner)} thread(s), "
        f"{mean['after']['threads']:.1f} on average, rollout on {rollout_threads_label(a.runner)}, "
        f"{mean['after']['rollout_threads']:.1f} on average |"
    )
    print("|---|---|---|---|")
    for group, label, key in ROWS:
        print(f"| {group} | {label} | {mean['before'][key]:.3f} s | {mean['after'][key]:.3f} s |")
    _add_totals(mean, steps)
    _print_totals(mean)
    torch.set_num_threads(1)
    return mean


def _profile_settings(
    num_envs: int,
    algo: str,
    before_epochs: int,
    before_update_threads: int,
    seed: int,
    before_rollout_threads: int = 1,
) -> dict[str, Any]:
    """The two TrainConfigs, ``{"before": ..., "after": ...}``: "after" the defaults for
    ``algo`` on ``num_envs`` worlds (no progress bar, no TensorBoard), "before" the same with
    ``before_epochs`` epochs, the update on ``before_update_threads`` threads and the
    rollout on ``before_rollout_threads``."""
    from riskloco.rl.config import Go2EnvConfig, RunnerConfig, TrainConfig

    after = TrainConfig(
        algo=algo,
        seed=seed,
        env=Go2EnvConfig(num_envs=num_envs),
        runner=RunnerConfig(progress=False, tensorboard=False),
    )
    before = replace(
        after,
        ppo=replace(after.ppo, num_epochs=before_epochs),
        runner=replace(
            after.runner,
            update_threads=before_update_threads,
            num_threads=before_rollout_threads,
        ),
    )
    return {"before": before, "after": after}


def _time_settings(
    settings: dict[str, Any], iterations: int, block: int
) -> tuple[dict[str, dict[str, float]], float]:
    """Run one warm-up iteration per setting, then ``iterations`` timed ones each in
    alternating blocks of ``block``; returns the mean seconds per part and setting
    (:func:`_split`) and the ``time.perf_counter()`` at which the timed iterations began."""
    from riskloco.rl.logger import TrainLogger
    from riskloco.rl.runner import make_runner, make_train_env

    runners = {k: make_runner(make_train_env(c), c, None) for k, c in settings.items()}
    log = TrainLogger(None, False, False, 0, 10**9)
    for r in runners.values():
        r.iterate(log)  # warm-up: first resets, allocator, thread pools
    sums: dict[str, dict[str, float]] = {k: {} for k in settings}
    done = dict.fromkeys(settings, 0)
    t0 = time.perf_counter()
    while min(done.values()) < iterations:
        for k, r in runners.items():
            for _ in range(min(block, iterations - done[k])):
                for part, v in _split(r.iterate(log)).items():
                    sums[k][part] = sums[k].get(part, 0.0) + v
                done[k] += 1
    mean = {k: {p: v / iterations for p, v in s.items()} for k, s in sums.items()}
    return mean, t0


def _add_totals(mean: dict[str, dict[str, float]], steps: int) -> None:
    """Add to each setting's means its rollout and update seconds (sums of their ROWS), its
    training throughput and the env stepping's alone, for ``steps`` env steps an iteration."""
    for k in ("before", "after"):
        m = mean[k]
        m["rollout"] = sum(m[key] for g, _, key in ROWS if g == "rollout")
        m["update"] = sum(m[key] for g, _, key in ROWS if g == "update")
        m["steps_per_s"] = steps / m["total"]
        m["env_alone_steps_per_s"] = steps / (m["mujoco"] + m["env_torch"])


def _print_totals(mean: dict[str, dict[str, float]]) -> None:
    """Print the table's iteration row, each setting's rollout + update split and throughput,
    and the after / before throughput ratio."""
    print(
        f"| **iteration** | | {mean['before']['total']:.3f} s ({mean['before']['steps_per_s']:,.0f} env steps/s) "
        f"| {mean['after']['total']:.3f} s ({mean['after']['steps_per_s']:,.0f} env steps/s) |"
    )
    for k in ("before", "after"):
        m = mean[k]
        print(
            f"{k}: rollout {m['rollout']:.3f} s + update {m['update']:.3f} s; training "
            f"{m['steps_per_s']:,.0f} env steps/s = {m['steps_per_s'] / m['env_alone_steps_per_s']:.0%} "
            f"of the env stepping alone ({m['env_alone_steps_per_s']:,.0f})"
        )
    print(
        f"after / before throughput: {mean['after']['steps_per_s'] / mean['before']['steps_per_s']:.2f}x"
    )
