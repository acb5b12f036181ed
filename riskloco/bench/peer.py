"""riskloco's trainer beside rsl_rl's on the same env: ``riskloco bench peer``.

Trains, back to back and from scratch, riskloco's PPO (``riskloco bench walk``'s run) and
rsl_rl's PPO (``rsl-rl-lib``, the extra ``riskloco[peers]``) on riskloco's Go2 env with the same
task settings (N worlds, T = 24 steps per rollout, [128]^3 ELU actor and critic, observation
normalisation, gamma, GAE lambda, clip, entropy, learning rate and its adaptive schedule), and
checks both with the same walking criterion (:mod:`riskloco.studies.core.walk`) every
``eval_every`` env steps. Prints, per trainer, the wall time and env steps until the policy
first walks, the training throughput (updates included) and the env stepping alone measured
in the same run, then the ratios. The env stepping alone is measured twice: inside training
(the seconds in ``env.step``; with ``--overlap`` those share the cores with the update, so
they run slower than alone) and apart, before the trainers, by stepping the same env under
random actions (:func:`riskloco.bench.env.env_alone_rate`); the last column divides by the
second.

rsl_rl runs its own recipe for the update (``peer_epochs`` x ``peer_minibatches``, default its
5 x 4); riskloco runs its defaults. Both print their epochs, minibatches and torch threads in
the table, so a reader sees what each trainer did.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

import torch

from riskloco.domains import Int, Maybe
from riskloco.io import atomic_write_json, check_output_dir
from riskloco.limits import AutoThreads, Minutes, OutFolder, Seconds, Seeds, Worlds

__all__ = ["bench_peer", "train_rsl_rl"]


class _RslEnv:
    """riskloco's VelocityEnv behind rsl_rl's VecEnv interface (TensorDict observations with
    the groups ``policy`` and ``critic``, ``time_outs`` for the bootstrap). Counts the wall
    time inside ``env.step`` (the env stepping alone)."""

    def __init__(self, env: Any, seed: int):
        from tensordict import TensorDict

        self._td = TensorDict
        self.env = env
        self.num_envs = int(env.num_envs)
        self.num_actions = int(env.num_actions)
        self.max_episode_length = int(env.max_episode_steps)
        self.device = "cpu"
        self.cfg: dict = {}
        self.step_seconds = 0.0
        obs, cobs, _ = env.reset(seed=seed)
        self._obs = self._pack(obs, cobs)

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.env.episode_step

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:  # pragma: no cover
        raise AttributeError("riskloco's env draws its own episode starts")

    def _pack(self, obs: torch.Tensor, cobs: torch.Tensor):
        return self._td({"policy": obs.float(), "critic": cobs.float()}, batch_size=[obs.shape[0]])

    def get_observations(self):
        return self._obs

    def step(self, actions: torch.Tensor):
        t0 = time.perf_counter()
        obs, cobs, rew, term, trunc, info = self.env.step(actions)
        self.step_seconds += time.perf_counter() - t0
        self._obs = self._pack(obs, cobs)
        dones = (term | trunc).long()
        extras = {"time_outs": (trunc & ~term).float()}
        return self._obs, rew.float(), dones, extras


def _rsl_cfg(cfg: Any, epochs: int, minibatches: int) -> dict:
    """rsl_rl's train config with riskloco's task settings (TrainConfig ``cfg``)."""
    p, pol = cfg.ppo, cfg.policy
    return {
        "num_steps_per_env": p.num_steps,
        "save_interval": 10**9,
        "check_for_nan": True,
        "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
        "multi_gpu": None,
        "logger": "tensorboard",
        "algorithm": {
            "class_name": "PPO",
            "num_learning_epochs": epochs,
            "num_mini_batches": minibatches,
            "clip_param": p.clip_param,
            "gamma": p.gamma,
            "lam": p.gae_lambda,
            "value_loss_coef": p.value_loss_coef,
            "entropy_coef": p.entropy_coef,
            "learning_rate": p.learning_rate,
            "max_grad_norm": p.max_grad_norm,
            "use_clipped_value_loss": p.value_clip is not None,
            "schedule": p.schedule,
            "desired_kl": p.desired_kl,
        },
        "actor": {
            "class_name": "MLPModel",
            "hidden_dims": list(pol.hidden_dims),
            "activation": pol.activation,
            "obs_normalization": p.normalize_obs,
            "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": pol.init_std},
        },
        "critic": {
            "class_name": "MLPModel",
            "hidden_dims": list(pol.critic_dims),
            "activation": pol.activation,
            "obs_normalization": p.normalize_obs,
        },
    }


def train_rsl_rl(
    num_envs: int = 1024,
    seed: int = 0,
    max_minutes: float = 30.0,
    eval_every: int = 500_000,
    epochs: int = 5,
    minibatches: int = 4,
    threads: int = 1,
    check_worlds: int = 64,
    check_seconds: float = 20.0,
) -> dict[str, Any]:
    """rsl_rl's PPO on riskloco's Go2 env until it walks or ``max_minutes`` of training pass.

    Returns the same figures as :func:`riskloco.bench.walk.time_to_walk` (trainer "rsl_rl").
    """
    try:
        from rsl_rl.runners import OnPolicyRunner
    except ImportError:
        raise ValueError(
            "rsl_rl is not installed: pip install 'riskloco[peers]' (rsl-rl-lib)"
        ) from None
    from importlib.metadata import version

    from riskloco.rl.config import Go2EnvConfig, TrainConfig
    from riskloco.rl.runner import make_train_env, seed_everything

    threads = threads if threads > 0 else max(1, os.cpu_count() or 1)
    torch.set_num_threads(threads)
    cfg = TrainConfig(algo="ppo", seed=seed, env=Go2EnvConfig(num_envs=num_envs))
    seed_everything(seed)
    env = make_train_env(cfg)
    venv = _RslEnv(env, seed)
    runner = OnPolicyRunner(venv, _rsl_cfg(cfg, epochs, minibatches), log_dir=None, device="cpu")
    iters = max(1, eval_every // (cfg.ppo.num_steps * num_envs))
    print(
        f"time to walk: rsl_rl {version('rsl-rl-lib')} PPO ({epochs} epochs x {minibatches} "
        f"minibatches, {threads} torch threads), N={num_envs}, check every {iters} iterations",
        flush=True,
    )
    run = _rsl_until_walks(
        runner,
        venv,
        iters,
        iters * cfg.ppo.num_steps * num_envs,
        max_minutes,
        check_worlds,
        check_seconds,
    )
    return _rsl_result(version("rsl-rl-lib"), epochs, minibatches, threads, venv, run)


def _rsl_until_walks(
    runner: Any,
    venv: _RslEnv,
    iters: int,
    steps_per_check: int,
    max_minutes: float,
    check_worlds: int,
    check_seconds: float,
) -> dict[str, Any]:
    """Train rsl_rl's ``runner`` ``iters`` iterations at a time and check its deterministic
    actor against the walking criterion, until it walks or ``max_minutes`` pass; prints one
    line per check. Returns ``t_train``, ``t_eval`` (seconds), ``steps`` (env steps),
    ``history`` (one row per check) and ``walked`` (the first row that walked, or None)."""
    from riskloco.studies.core.walk import walk_metrics

    actor = runner.alg.actor

    def policy(obs: torch.Tensor) -> torch.Tensor:
        with torch.inference_mode():
            return actor(venv._pack(obs, obs), stochastic_output=False)

    t_train = t_eval = 0.0
    steps = 0
    history, walked = [], None
    start = time.perf_counter()
    while (time.perf_counter() - start) / 60 < max_minutes:
        t0 = time.perf_counter()
        runner.learn(iters)
        t_train += time.perf_counter() - t0
        steps += steps_per_check
        actor.eval()
        t0 = time.perf_counter()
        m = walk_metrics(policy, num_worlds=check_worlds, seconds=check_seconds)
        t_eval += time.perf_counter() - t0
        actor.train()
        row = {
            "env_steps": steps,
            "train_minutes": t_train / 60,
            "tracking_error": m.tracking_error,
            "survival": m.survival,
            "walks": m.walks,
        }
        history.append(row)
        print(f"  {steps / 1e6:6.1f}M steps, {t_train / 60:5.1f} min: {m.describe()}", flush=True)
        if m.walks:
            walked = row
            break
    return {
        "t_train": t_train,
        "t_eval": t_eval,
        "steps": steps,
        "history": history,
        "walked": walked,
    }


def _rsl_result(
    rsl_version: str,
    epochs: int,
    minibatches: int,
    threads: int,
    venv: _RslEnv,
    run: dict[str, Any],
) -> dict[str, Any]:
    """The figures of one rsl_rl run, keyed like :func:`riskloco.bench.walk.time_to_walk`'s."""
    t_train, steps, walked = run["t_train"], run["steps"], run["walked"]
    return {
        "trainer": "rsl_rl",
        "version": rsl_version,
        "epochs": epochs,
        "minibatches": minibatches,
        "torch_threads": threads,
        "walked": walked is not None,
        "minutes_to_walk": walked["train_minutes"] if walked else None,
        "env_steps_to_walk": walked["env_steps"] if walked else None,
        "train_steps_per_s": steps / max(t_train, 1e-9),
        "physics_steps_per_s": steps / max(venv.step_seconds, 1e-9),
        "physics_fraction": venv.step_seconds / max(t_train, 1e-9),
        "minutes_with_checks": (t_train + run["t_eval"]) / 60,
        "history": run["history"],
    }


def _row(r: dict[str, Any]) -> str:
    # riskloco's update threads are measured per run (1 or every core); rsl_rl's are fixed
    threads = (
        f"{r['update_threads_mean']:.1f} on average ({r['update_threads']})"
        if "update_threads_mean" in r
        else str(r["torch_threads"])
    )
    if r.get("overlap"):
        threads = f"{r['update_threads']}, beside the rollout (--overlap)"
    walk = (
        f"{r['minutes_to_walk']:.2f} min, {r['env_steps_to_walk'] / 1e6:.2f}M steps"
        if r["walked"]
        else "did not walk"
    )
    return (
        f"| {r['trainer']} | {r['epochs']} x {r['minibatches']} | {threads} | {walk} | "
        f"{r['train_steps_per_s']:,.0f} | {r['physics_steps_per_s']:,.0f} | "
        f"{r['env_alone_steps_per_s']:,.0f} | "
        f"{r['train_steps_per_s'] / r['env_alone_steps_per_s']:.0%} |"
    )


def bench_peer(
    seeds: Seeds = (0,),
    num_envs: Worlds = 1024,
    max_minutes: Minutes = 30.0,
    eval_every: Annotated[int, Int(1, 10**13)] = 500_000,
    peer_epochs: Annotated[int, Int(1, 1000)] = 5,
    peer_minibatches: Annotated[int, Int(1, 1 << 20)] = 4,
    peer_threads: AutoThreads = 0,
    out: OutFolder = "runs/bench_peer",
    check_worlds: Worlds = 64,
    symmetry: str = "none",
    epochs: Annotated[int | None, Maybe(Int(1, 1000))] = None,
    overlap: bool = False,
    alone_seconds: Seconds = 30.0,
) -> list[dict[str, Any]]:
    """riskloco's PPO and rsl_rl's PPO on the same Go2 env, back to back, per seed.

    Args:
        seeds: training seeds; each trains riskloco then rsl_rl.
        num_envs: parallel worlds of both.
        max_minutes: training budget of each run.
        eval_every: env steps between two walking checks (both trainers).
        peer_epochs: rsl_rl's epochs per update.
        peer_minibatches: rsl_rl's minibatches per epoch.
        peer_threads: rsl_rl's torch threads (0: torch's default, every core).
        out: folder for riskloco's runs and peer.json.
        check_worlds: worlds of each walking check.
        symmetry: riskloco's ``ppo.symmetry`` ('augment': every sample also mirrored).
        epochs: riskloco's epochs per update (none: its default).
        overlap: riskloco's ``ppo.overlap`` (the next rollout collected while the update runs).
        alone_seconds: seconds of stepping the env alone, apart from training.
    """
    from riskloco.bench.env import env_alone_rate
    from riskloco.bench.walk import time_to_walk, trainer_config
    from riskloco.doctor import versions, versions_line
    from riskloco.rl.config import TrainConfig

    _check_peer_flags(seeds, eval_every, max_minutes, alone_seconds)
    cfg = trainer_config(symmetry, epochs, overlap)
    check_output_dir(out)
    alone = env_alone_rate(num_envs, alone_seconds)
    print(f"env stepping alone, apart from training: {alone:,.0f} env steps/s (N = {num_envs})")
    rows = []
    base = cfg or TrainConfig(algo="ppo")
    bound = _floor_bound(base, num_envs, alone)
    for seed in seeds:
        ours = time_to_walk(
            "ppo",
            num_envs=num_envs,
            max_minutes=max_minutes,
            eval_every=eval_every,
            seed=seed,
            out=str(Path(out) / f"seed{seed}"),
            check_worlds=check_worlds,
            cfg=cfg,
        )
        ours = dict(
            ours,
            trainer="riskloco",
            epochs=base.ppo.num_epochs,
            minibatches=base.ppo.num_minibatches,
            env_alone_steps_per_s=alone,
        )
        peer = train_rsl_rl(
            num_envs, seed, max_minutes, eval_every, peer_epochs, peer_minibatches,
            peer_threads, check_worlds,
        )  # fmt: skip
        peer = dict(peer, env_alone_steps_per_s=alone)
        rows.append({"seed": seed, "riskloco": ours, "rsl_rl": peer})
        _print_table(seed, ours, peer, bound)
    record = {"versions": versions(), "floor": bound, "rows": rows}
    atomic_write_json(Path(out) / "peer.json", record)
    print(f"({versions_line()}; N = {num_envs}; records in {Path(out) / 'peer.json'})")
    return rows


def _check_peer_flags(
    seeds: Sequence[int], eval_every: int, max_minutes: float, alone_seconds: float
) -> None:
    if not seeds:
        raise ValueError("--seeds: give at least one seed")
    if eval_every < 1 or not max_minutes > 0:
        raise ValueError(
            f"--eval-every must be >= 1 and --max-minutes > 0, got {eval_every}, {max_minutes}"
        )
    if not alone_seconds > 0:
        raise ValueError(f"--alone-seconds must be > 0, got {alone_seconds}")


def _floor_bound(base: Any, num_envs: int, alone: float) -> dict[str, float]:
    """riskloco's trainer's matrix-product floor (:func:`riskloco.bench.floor.trainer_floor`)
    at N = num_envs, and the bound on its throughput with the env stepping ``alone``."""
    from dataclasses import replace

    from riskloco.bench.floor import trainer_floor

    cfg = replace(base, env=replace(base.env, num_envs=num_envs))
    fl, _ = trainer_floor(cfg)
    best, best_act = fl.bounds(alone, num_envs * cfg.ppo.num_steps)
    print(
        f"riskloco's floor (`riskloco bench floor`): matrix products {fl.total_s:.3f} s per "
        f"iteration, with the activations {fl.with_activations_s:.3f} s; bound on any trainer of "
        f"these nets and this update: {best:,.0f} env steps/s ({best / alone:.0%} of the env "
        f"alone), {best_act:,.0f} ({best_act / alone:.0%}) with the activations"
    )
    return {
        "update_s": fl.update_s,
        "inference_s": fl.inference_s,
        "update_act_s": fl.update_act_s,
        "inference_act_s": fl.inference_act_s,
        "best_steps_per_s": best,
        "best_act_steps_per_s": best_act,
    }


def _print_table(seed: int, ours: dict, peer: dict, bound: dict | None = None) -> None:
    print(f"\nseed {seed}:")
    print(
        "| trainer | epochs x minibatches | torch threads (update) | walks after | training env steps/s | env stepping inside training | env stepping alone, apart | training / env alone |"
    )
    print("|---|---|---|---|---|---|---|---|")
    print(_row(ours))
    print(_row(peer))
    if ours["walked"] and peer["walked"]:
        print(
            f"time to walk riskloco / rsl_rl: {ours['minutes_to_walk'] / peer['minutes_to_walk']:.2f}x; "
            f"env steps {ours['env_steps_to_walk'] / peer['env_steps_to_walk']:.2f}x"
        )
    print(
        f"training throughput riskloco / rsl_rl: {ours['train_steps_per_s'] / peer['train_steps_per_s']:.2f}x"
        + (
            ""
            if bound is None
            else f" (the floor's bound: {bound['best_steps_per_s'] / peer['train_steps_per_s']:.2f}x,"
            f" {bound['best_act_steps_per_s'] / peer['train_steps_per_s']:.2f}x with the activations)"
        )
    )
