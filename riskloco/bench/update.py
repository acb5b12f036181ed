"""Time the PPO update (GAE + epochs x minibatches) per iteration on synthetic rollouts:
``riskloco bench update``.

Go2 sizes: T = 24, obs 48, actions 12; N in {1024, 2048}; [128]^3 vs [256]^3; 5 vs 3 epochs.
Prints seconds per iteration's update (best of the repeats, interleaved so a busy shared core
hurts every point alike) and the implied update cost per 1k env steps.
"""

from __future__ import annotations

import time

import torch

from riskloco.limits import Count, Epochs, Hidden, Threads, WorldSizes
from riskloco.rl.algorithms import make_algorithm
from riskloco.rl.config import ALGORITHMS, PolicyConfig, PPOConfig, TinyEnvConfig, TrainConfig
from riskloco.rl.networks import ActorCritic, gaussian_log_prob

__all__ = ["bench_update"]


def _fake_rollout(alg, T: int, N: int, n_obs: int, A: int, K: int, gen: torch.Generator):
    """Fill the algorithm's rollout storage with a synthetic batch; set its GAE."""
    model: ActorCritic = alg.model
    ro = alg.storage.data
    # the stored observations are the algorithm's (alpha-DPPO appends its alpha feature)
    n_act, n_crit = ro.obs.shape[-1], ro.critic_obs.shape[-1]
    ro.obs.copy_(torch.randn(T, N, n_act, generator=gen))
    ro.critic_obs.copy_(torch.randn(T, N, n_crit, generator=gen))
    with torch.no_grad():
        mean = model.act_mean(ro.obs.reshape(T * N, n_act)).reshape(T, N, A)
        ro.means.copy_(mean)
        ro.actions.copy_(mean + torch.randn(T, N, A, generator=gen))
        ro.log_probs.copy_(gaussian_log_prob(ro.actions, mean, model.log_std))
        ro.value_out.copy_(model.critic_out(ro.critic_obs.reshape(T * N, n_crit)).reshape(T, N, K))
    ro.values.copy_(ro.value_out[..., 0])
    ro.rewards.copy_(torch.rand(T, N, generator=gen))
    ro.terminated.copy_(torch.rand(T, N, generator=gen) < 0.002)
    ro.truncated.copy_(torch.rand(T, N, generator=gen) < 0.001)
    ro.last_values.normal_(generator=gen)
    ro.last_value_out.copy_(ro.last_values.unsqueeze(-1).expand(N, K))
    ro.log_std.copy_(model.log_std.detach())
    ro.raw_rewards.copy_(ro.rewards)
    return ro


def _build(hidden, epochs, N, algo="ppo", T=24, n_obs=48, A=12, warm=True):
    cfg = TrainConfig(
        algo=algo,
        env=TinyEnvConfig(num_envs=N),
        policy=PolicyConfig(hidden_dims=hidden),
        ppo=PPOConfig(num_steps=T, num_epochs=epochs),
    )
    torch.manual_seed(0)
    alg = make_algorithm(cfg, n_obs, n_obs, A, N)
    ro = _fake_rollout(alg, T, N, n_obs, A, alg.critic_outputs, torch.Generator().manual_seed(0))
    if warm:
        alg.compute_advantages()
        alg.update(0)  # warm-up
    return alg, ro


def _compiled(grid, algo: str) -> tuple[list, list[float]]:
    """Each grid point built again with its loss compiled (``torch.compile``, static shapes),
    and the seconds of its first update, which includes the compilation."""
    runs, secs = [], []
    for h, e, n in grid:
        alg, ro = _build(h, e, n, algo, warm=False)
        alg.loss_fn = torch.compile(alg.loss_fn, dynamic=False)
        alg.compute_advantages()
        t0 = time.perf_counter()
        alg.update(0)  # compiles
        secs.append(time.perf_counter() - t0)
        runs.append((alg, ro))
    return runs, secs


def bench_update(
    threads: Threads = 1,
    repeats: Count = 3,
    algo: str = "ppo",
    sizes: WorldSizes = (1024, 2048),
    hidden: Hidden = (128, 256),
    epochs: Epochs = (5, 3),
    compile: bool = False,
) -> list[tuple[tuple[int, ...], int, int, float]]:
    """Seconds per PPO update on synthetic Go2-sized rollouts (T = 24, obs 48, actions 12).

    Args:
        threads: torch intra-op threads.
        repeats: timed updates per point (the best is reported).
        algo: algorithm whose update is timed.
        sizes: env counts N.
        hidden: widths W of the [W, W, W] networks.
        epochs: epoch counts.
        compile: also time each point with the loss (forward and backward) compiled by
            ``torch.compile``, side by side, and print the compile time (the first update).

    Returns:
        (hidden dims, epochs, N, seconds per update) per point.
    """
    if algo not in ALGORITHMS:
        raise ValueError(f"--algo must be one of {', '.join(ALGORITHMS)}, got {algo!r}")
    for flag, vals in (("--sizes", sizes), ("--hidden", hidden), ("--epochs", epochs)):
        if not vals or any(v < 1 for v in vals):
            raise ValueError(f"{flag} must be integers >= 1, got {tuple(vals)}")
    if threads < 1 or repeats < 1:
        raise ValueError(f"--threads and --repeats must be >= 1, got {threads}, {repeats}")
    torch.set_num_threads(threads)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, algo {algo}, T=24, obs 48, act 12"
    )
    grid = [((w, w, w), e, n) for n in sizes for w in hidden for e in epochs]
    built = [_build(h, e, n, algo) for h, e, n in grid]
    compiled, compile_s = ([], []) if not compile else _compiled(grid, algo)
    runs = built + compiled
    best = [float("inf")] * len(runs)
    for rep in range(repeats):  # interleaved, min over repeats: robust to shared cores
        for i, (alg, _ro) in enumerate(runs):
            alg.compute_advantages()
            t0 = time.perf_counter()
            alg.update(rep + 1)
            best[i] = min(best[i], time.perf_counter() - t0)
    head = f"{'hidden':>16} {'epochs':>6} {'N':>5} {'update s/iter':>14} {'ms per 1k steps':>16}"
    print(head + (f" {'compiled s/iter':>15} {'speed-up':>8} {'compile s':>9}" if compile else ""))
    for k, ((h, e, n), t) in enumerate(zip(grid, best)):
        line = f"{str(list(h)):>16} {e:>6} {n:>5} {t:>14.3f} {1000 * t / (24 * n / 1000):>16.1f}"
        if compile:
            tc = best[len(grid) + k]
            line += f" {tc:>15.3f} {t / tc:>7.2f}x {compile_s[k]:>9.1f}"
        print(line)
    return [(h, e, n, t) for (h, e, n), t in zip(grid, best)]
