"""Time to walk: ``riskloco bench walk`` (or ``python benchmarks/time_to_walk.py``).

Trains from scratch on flat ground and, every ``eval_every`` env steps, checks the
deterministic policy against the walking criterion of :mod:`riskloco.studies.core.walk` (mean xy
tracking error <= 0.25 m/s over commands up to 1 m/s, >= 95% of 20 s episodes without a
fall). Prints the wall time (training only, and with the checks) and env steps until the
policy first walks, the training throughput (env steps/s, updates included) and the raw
physics throughput measured in the same run, then keeps the checkpoint that walked.
"""

from __future__ import annotations

import time
import typing
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any

import torch

from riskloco.doctor import versions
from riskloco.domains import Int, Maybe
from riskloco.envs.tasks import GO2_ENV_ID, get_task, tasks
from riskloco.io import atomic_write_json, check_output_dir
from riskloco.limits import Minutes, OutFolder, Seconds, Seed, Worlds
from riskloco.rl.checkpoint import load_policy
from riskloco.rl.config import (
    ALGORITHMS,
    RunnerConfig,
    TrainConfig,
    policy_alpha,
)
from riskloco.rl.risk import ALPHA
from riskloco.rl.runner import (
    Runner,
    make_runner,
    make_train_env,
    rollout_threads_label,
    threads_label,
)
from riskloco.studies.core.walk import walk_metrics
from riskloco.sweep import Trial

__all__ = ["time_to_walk", "bench_walk", "trainer_config", "update_threads_label"]


def bench_walk(
    algos: Sequence[str] = ("ppo", "cvar-ppo"),
    alpha: Annotated[float, ALPHA] = 0.25,
    num_envs: Worlds = 1024,
    max_minutes: Minutes = 30.0,
    eval_every: Annotated[int, Int(1, 10**13)] = 500_000,
    seed: Seed = 0,
    out: OutFolder = "runs/time_to_walk",
    check_worlds: Worlds = 64,
    check_seconds: Seconds = 20.0,
    symmetry: str = "none",
    epochs: Annotated[int | None, Maybe(Int(1, 1000))] = None,
    overlap: bool = False,
    task: str = GO2_ENV_ID,
    backend: str = "mujoco",
    device: str = "cpu",
    learner: str = "cpu",
) -> list[dict]:
    """Wall time and env steps until a policy trained from scratch on flat ground walks.

    Args:
        algos: algorithms to time, one run each.
        alpha: CVaR level of the risk-aware algorithms.
        num_envs: parallel worlds.
        max_minutes: training budget per algorithm.
        eval_every: env steps between two checks of the walking criterion.
        seed: the runs' seed.
        out: folder for the runs (checkpoints, time_to_walk.json).
        check_worlds: worlds of each walking check.
        check_seconds: episode length of each walking check (the criterion's 20 s).
        symmetry: the trainer's ``ppo.symmetry`` ('none', or 'augment': every sample also
            mirrored left-right).
        epochs: the trainer's epochs per update (none: its default).
        overlap: the trainer's ``ppo.overlap`` (the next rollout collected while the update
            runs).
        task: the robot task to train on (`riskloco tasks`: riskloco/Go2Velocity-v0, the
            default, or riskloco/Go1Velocity-v0).
        backend: the engine (``--env.sim.backend``): mujoco or warp.
        device: the engine's device (``--env.sim.device``): cpu, cuda or cuda:N.
        learner: the learner's device (``--runner.device``): cpu, cuda or cuda:N.
    """
    robots = [t.id for t in tasks() if t.robot is not None]
    if task not in robots:
        raise ValueError(f"--task {task!r}: a robot task is needed; valid: {', '.join(robots)}")
    cfg = trainer_config(symmetry, epochs, overlap)
    if cfg is not None:
        cfg = replace(cfg, env=get_task(task).config())
    if (backend, device, learner) != ("mujoco", "cpu", "cpu"):
        cfg = on_devices(
            cfg or TrainConfig(runner=RunnerConfig(save_interval=10**9)), backend, device, learner
        )
    for a in algos:
        if a not in ALGORITHMS:
            raise ValueError(f"--algos: unknown algorithm {a!r}; valid: {', '.join(ALGORITHMS)}")
    if not max_minutes > 0:
        raise ValueError(f"--max-minutes must be > 0, got {max_minutes}")
    if eval_every < 1:
        raise ValueError(f"--eval-every must be >= 1, got {eval_every}")
    if check_worlds < 1 or not check_seconds > 0:
        raise ValueError(
            f"--check-worlds must be >= 1 and --check-seconds > 0, got {check_worlds}, {check_seconds}"
        )
    check_output_dir(out)
    return [
        time_to_walk(
            a,
            alpha,
            num_envs,
            max_minutes,
            eval_every,
            seed=seed,
            out=out,
            check_worlds=check_worlds,
            check_seconds=check_seconds,
            cfg=cfg,
            task=task,
        )
        for a in algos
    ]


def on_devices(cfg: TrainConfig, backend: str, device: str, learner: str) -> TrainConfig:
    """``cfg`` with the engine ``backend`` on ``device`` and the learner on ``learner``
    (checked: a bad name or a CUDA device where none exists is an error naming the flag)."""
    from riskloco.sim.engine import BACKENDS, resolve_device

    if backend not in BACKENDS:
        raise ValueError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    resolve_device(device, "--device")
    resolve_device(learner, "--learner")
    env = cfg.env
    sim = replace(env.sim, backend=backend, device=device)
    return replace(cfg, env=replace(env, sim=sim), runner=replace(cfg.runner, device=learner))


def trainer_config(
    symmetry: str = "none", epochs: int | None = None, overlap: bool = False
) -> TrainConfig | None:
    """The default TrainConfig with the benchmark's trainer settings (None: all defaults),
    saving no periodic checkpoints.

    Raises:
        ValueError: an unknown symmetry or epochs < 1, naming the flag."""
    from riskloco.rl.config import PPOConfig

    allowed = typing.get_args(typing.get_type_hints(PPOConfig)["symmetry"])
    if symmetry not in allowed:
        raise ValueError(f"--symmetry {symmetry!r}: valid: {', '.join(allowed)}")
    if epochs is not None and epochs < 1:
        raise ValueError(f"--epochs must be >= 1, got {epochs}")
    if symmetry == "none" and epochs is None and not overlap:
        return None
    base = TrainConfig()
    ppo = replace(
        base.ppo, symmetry=symmetry, num_epochs=epochs or base.ppo.num_epochs, overlap=overlap
    )
    return replace(base, ppo=ppo, runner=RunnerConfig(save_interval=10**9))


def time_to_walk(
    algo: str = "ppo",
    alpha: float = 0.25,
    num_envs: int = 1024,
    max_minutes: float = 30.0,
    eval_every: int = 500_000,
    seed: int = 0,
    out: str = "runs/time_to_walk",
    cfg: TrainConfig | None = None,
    check_worlds: int = 64,
    check_seconds: float = 20.0,
    task: str = GO2_ENV_ID,
) -> dict[str, Any]:
    """Train ``algo`` until its policy walks or ``max_minutes`` pass; returns the figures
    (also written to ``out/<run>/time_to_walk.json``). ``cfg`` replaces the default
    TrainConfig (its algo, alpha, seed, env count and run folder are set here); without it
    the env is ``task``'s."""
    name = Trial(algo, alpha, seed).name
    cfg = _walk_config(algo, alpha, num_envs, seed, out, name, cfg, task)
    run_dir = Path(out) / name
    env = make_train_env(cfg)
    runner = make_runner(env, cfg, run_dir)
    iters_per_eval = max(1, eval_every // cfg.batch_size)
    from riskloco.bench.env import where_line

    sim_cfg = cfg.env.sim
    print(f"{where_line(sim_cfg.backend, sim_cfg.device)}; learner on {cfg.runner.device}")
    start = time.perf_counter()
    print(
        f"time to walk: {name} on {cfg.env.id}, N={num_envs}, {cfg.ppo.num_epochs} epochs x "
        f"{cfg.ppo.num_minibatches} minibatches, symmetry {cfg.ppo.symmetry}, "
        f"{'overlapped update' if cfg.ppo.overlap else 'update'} on {update_threads_label(cfg)} torch "
        f"threads, rollout on {rollout_threads_label(cfg.runner, cfg.ppo.overlap)}, "
        f"budget {max_minutes:.0f} min, check every {iters_per_eval} iterations"
    )
    run = _train_until_walks(
        runner, iters_per_eval, start, max_minutes, check_worlds, check_seconds
    )
    result = _walk_result(algo, alpha, num_envs, cfg, runner, run)
    atomic_write_json(run_dir / "time_to_walk.json", result)
    _print_walk_summary(name, max_minutes, runner.env_steps, run, result)
    return result


def update_threads_label(cfg: TrainConfig) -> str:
    """The update's torch threads as the tables print them: with ppo.overlap the update runs
    beside the rollout on the rollout's threads (``runner.num_threads``)."""
    if cfg.ppo.overlap:
        return rollout_threads_label(cfg.runner, overlap=True)
    return threads_label(cfg.runner)


def _walk_config(
    algo: str,
    alpha: float,
    num_envs: int,
    seed: int,
    out: str,
    name: str,
    cfg: TrainConfig | None,
    task: str = GO2_ENV_ID,
) -> TrainConfig:
    """The run's TrainConfig: ``cfg`` (or the defaults, saving no periodic checkpoints) with
    ``algo``, ``seed``, ``alpha`` and ``num_envs`` set, no step limit and the run folder
    ``out/name`` without a progress bar."""
    base = cfg or TrainConfig()
    return replace(
        base,
        algo=algo,
        seed=seed,
        total_steps=10**12,
        env=replace(base.env, num_envs=num_envs)
        if cfg
        else get_task(task).config(num_envs=num_envs),
        risk=replace(base.risk, alpha=alpha),
        runner=replace(base.runner, log_dir=out, run_name=name, progress=False)
        if cfg
        else RunnerConfig(log_dir=out, run_name=name, progress=False, save_interval=10**9),
    )


@dataclass
class _WalkRun:
    """What :func:`_train_until_walks` measured: seconds of training, of walking checks and
    of env stepping inside training, one row per check, and the first row that walked."""

    t_train: float = 0.0
    t_eval: float = 0.0
    phys: float = 0.0
    history: list[dict[str, Any]] = field(default_factory=list)
    walked: dict[str, Any] | None = None


def _train_until_walks(
    runner: Runner,
    iters_per_eval: int,
    start: float,
    max_minutes: float,
    check_worlds: int,
    check_seconds: float,
) -> _WalkRun:
    """Train ``iters_per_eval`` iterations at a time, save, and check the saved policy
    against the walking criterion, until it walks or ``max_minutes`` have passed since
    ``start``; prints one line per check."""
    run = _WalkRun()
    while (time.perf_counter() - start) / 60 < max_minutes:
        t0 = time.perf_counter()
        runner.learn(num_iterations=iters_per_eval)
        run.t_train += time.perf_counter() - t0
        run.phys += sum(h.get("perf/physics_s", 0.0) for h in runner.history[-iters_per_eval:])
        ckpt = runner.save()
        t0 = time.perf_counter()
        m = walk_metrics(load_policy(ckpt), num_worlds=check_worlds, seconds=check_seconds)
        run.t_eval += time.perf_counter() - t0
        row = {
            "iteration": runner.iteration,
            "env_steps": runner.env_steps,
            "train_minutes": run.t_train / 60,
            "tracking_error": m.tracking_error,
            "survival": m.survival,
            "eval_return": m.mean_return,
            "walks": m.walks,
            "curriculum": runner.history[-1].get("curriculum/level", float("nan")),
        }
        run.history.append(row)
        print(
            f"  {runner.env_steps / 1e6:6.1f}M steps, {run.t_train / 60:5.1f} min: {m.describe()}",
            flush=True,
        )
        if m.walks:
            run.walked = row
            break
    return run


def _walk_result(
    algo: str, alpha: float, num_envs: int, cfg: TrainConfig, runner: Runner, run: _WalkRun
) -> dict[str, Any]:
    """The figures of one time-to-walk run (the record ``time_to_walk.json`` holds)."""
    steps = runner.env_steps
    t_train, walked = run.t_train, run.walked
    return {
        "algo": algo,
        "alpha": policy_alpha(algo, alpha),
        "num_envs": num_envs,
        "task": cfg.env.id,
        "walked": walked is not None,
        "minutes_to_walk": walked["train_minutes"] if walked else None,
        "minutes_with_checks": (t_train + run.t_eval) / 60,
        "env_steps_to_walk": walked["env_steps"] if walked else None,
        "train_steps_per_s": steps / max(t_train, 1e-9),
        "physics_steps_per_s": steps / max(run.phys, 1e-9),
        "physics_fraction": run.phys / max(t_train, 1e-9),
        "checkpoint": str(runner.last_checkpoint),
        "history": run.history,
        "torch_threads": torch.get_num_threads(),
        "update_threads": update_threads_label(cfg),
        "rollout_threads": rollout_threads_label(cfg.runner, cfg.ppo.overlap),
        "update_threads_mean": sum(h.get("perf/update_threads", 0) for h in runner.history)
        / max(len(runner.history), 1),
        "rollout_threads_mean": sum(h.get("perf/rollout_threads", 0) for h in runner.history)
        / max(len(runner.history), 1),
        "epochs": cfg.ppo.num_epochs,
        "minibatches": cfg.ppo.num_minibatches,
        "symmetry": cfg.ppo.symmetry,
        "overlap": cfg.ppo.overlap,
        **where(cfg),
        "versions": versions(),
    }


def where(cfg: TrainConfig) -> dict[str, Any]:
    """Where a run ran: engine, its device, the learner's, the GPU's name (None without a
    GPU), and the warp engine's package versions."""
    sim = cfg.env.sim
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    out: dict[str, Any] = {
        "engine": sim.backend,
        "engine_device": sim.device,
        "learner_device": cfg.runner.device,
        "gpu": gpu,
    }
    if sim.backend == "warp":
        from riskloco.sim.warp import versions as warp_versions

        out["warp_versions"] = warp_versions()
    return out


def _print_walk_summary(
    name: str, max_minutes: float, steps: int, run: _WalkRun, result: dict[str, Any]
) -> None:
    """Print when the run walked (or that it did not) and its training and physics
    throughput."""
    walked = run.walked
    if walked:
        print(
            f"{name} walks after {walked['train_minutes']:.1f} min of training "
            f"({(run.t_train + run.t_eval) / 60:.1f} min with checks), {walked['env_steps'] / 1e6:.1f}M env steps"
        )
    else:
        print(f"{name} did not walk within {max_minutes:.0f} min ({steps / 1e6:.1f}M env steps)")
    print(
        f"training throughput {result['train_steps_per_s']:,.0f} env steps/s (updates included); "
        f"env stepping alone {result['physics_steps_per_s']:,.0f} env steps/s ({result['physics_fraction']:.0%} of the time)"
    )
