"""The fastest a PPO trainer can train on this machine: ``riskloco bench floor``.

Whatever else a trainer does, every iteration it must (a) step the env N x T times and (b) do
the matrix products of its networks: the actor's and the critic's forward pass at every env
step (policy inference), and per minibatch of the update the forward pass, the weight
gradients and the input gradients of every linear layer. This benchmark times (b) alone, as
bare ``addmm``/``mm`` calls on preallocated tensors of the trainer's shapes (no activation, no
loss, no optimiser, no allocation), on 1 thread and on every core (the faster counts, as the
trainer's own thread choice would), and (a) as the env stepped alone under random actions
(:func:`riskloco.bench.env.env_alone_rate`). Apart from them it times the hidden layers'
activation at torch's own kernels (forward, and backward in the update) on the same shapes,
which every eager-PyTorch trainer of these nets adds. Their sum bounds any trainer's
iteration from below, so

    best throughput = N T / (N T / env_alone + floor_s)

is an upper bound on the training throughput of *any* implementation of this update (these
nets, epochs and minibatches) on this machine, and with the activations added, of any eager
PyTorch one; divided by env_alone it bounds the share of the env stepping alone that training
can keep. Given a peer's measured share of its env stepping
alone (``--peer-json``: a ``riskloco bench peer`` record, where both were measured in one
session), it also bounds the throughput ratio to that peer.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import torch

from riskloco.domains import Maybe, Real
from riskloco.limits import Count, Seconds, Worlds
from riskloco.paths import InputFile

if TYPE_CHECKING:  # pragma: no cover
    from riskloco.rl.config import TrainConfig

__all__ = [
    "MatmulFloor",
    "layer_dims",
    "matmul_floor",
    "trainer_floor",
    "best_throughput",
    "bench_floor",
]


@dataclass(frozen=True)
class MatmulFloor:
    """Seconds per training iteration of the networks' matrix products alone.

    update_s / inference_s: the update's (epochs x minibatches forward, weight- and
    input-gradient products) and the rollout's (actor and critic forward at each of the T
    steps, plus the bootstrap's critic pass); *_gflop: their floating-point work;
    *_threads: the torch thread count that was faster for each."""

    update_s: float
    inference_s: float
    update_gflop: float
    inference_gflop: float
    update_threads: int
    inference_threads: int
    #: the hidden layers' activations at torch's own kernels (forward, and backward in the
    #: update), on the same tensors: what a trainer of these nets adds at the least in eager
    #: PyTorch (0 when not timed)
    update_act_s: float = 0.0
    inference_act_s: float = 0.0

    @property
    def total_s(self) -> float:
        return self.update_s + self.inference_s

    @property
    def with_activations_s(self) -> float:
        return self.total_s + self.update_act_s + self.inference_act_s

    def bounds(self, env_alone: float, samples: int) -> tuple[float, float]:
        """:func:`best_throughput` with the matrix products alone and with the activations
        added, env steps/s, for an env stepping ``env_alone`` and ``samples`` = N T."""
        return (
            best_throughput(env_alone, self.total_s, samples),
            best_throughput(env_alone, self.with_activations_s, samples),
        )


def layer_dims(n_in: int, hidden: Sequence[int], n_out: int) -> list[tuple[int, int]]:
    """(in, out) of each linear layer of an MLP n_in -> hidden... -> n_out."""
    d = [int(n_in), *map(int, hidden), int(n_out)]
    return list(zip(d[:-1], d[1:]))


def _time_best(fn, repeats: int) -> float:
    fn()  # warm-up (BLAS packing buffers, thread pool)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _forward_ops(layers: list[tuple[int, int]], batch: int, gen: torch.Generator):
    """Preallocated (bias, x, W^T, out) per layer for out = bias + x W^T."""
    ops = []
    for d_in, d_out in layers:
        w = torch.randn(d_out, d_in, generator=gen)
        ops.append(
            (
                torch.randn(d_out, generator=gen),
                torch.randn(batch, d_in, generator=gen),
                w.t(),
                torch.empty(batch, d_out),
            )
        )
    return ops


def _backward_ops(layers: list[tuple[int, int]], batch: int, gen: torch.Generator):
    """Preallocated products of a layer's backward: grad_W = g^T x, and grad_x = g W for
    every layer but the first (whose input needs no gradient)."""
    ops = []
    for i, (d_in, d_out) in enumerate(layers):
        g = torch.randn(batch, d_out, generator=gen)
        x = torch.randn(batch, d_in, generator=gen)
        w = torch.randn(d_out, d_in, generator=gen)
        ops.append((g.t(), x, torch.empty(d_out, d_in)))
        if i > 0:
            ops.append((g, w, torch.empty(batch, d_in)))
    return ops


def _flop(layers: list[tuple[int, int]], batch: int, backward: bool) -> float:
    fwd = sum(2.0 * batch * a * b for a, b in layers)
    if not backward:
        return fwd
    first = 2.0 * batch * layers[0][0] * layers[0][1]
    return fwd + fwd + (fwd - first)  # forward, weight gradients, input gradients


def matmul_floor(
    num_envs: int = 1024,
    num_steps: int = 24,
    num_obs: int = 48,
    num_critic_obs: int = 48,
    num_actions: int = 12,
    hidden: Sequence[int] = (128, 128, 128),
    critic_hidden: Sequence[int] | None = None,
    critic_outputs: int = 1,
    epochs: int = 3,
    minibatches: int = 4,
    repeats: int = 3,
    threads: Sequence[int] | None = None,
    activation: str = "elu",
) -> MatmulFloor:
    """Time the matrix products of one training iteration (see the module docstring).

    Args:
        num_envs, num_steps: N and T (the rollout holds N T samples).
        num_obs, num_critic_obs, num_actions, critic_outputs: the networks' input and output
            sizes.
        hidden, critic_hidden: hidden widths of the actor and critic (critic: the actor's).
        epochs, minibatches: the update's passes and its minibatches per pass.
        repeats: timed repetitions (the fastest counts).
        threads: torch thread counts to try (default: 1 and every core).
        activation: the hidden layers' activation, timed apart (``update_act_s``,
            ``inference_act_s``).

    Raises:
        ValueError: a size below 1, more minibatches than samples, or an unknown activation.
    """
    sizes = dict(num_envs=num_envs, num_steps=num_steps, num_obs=num_obs,
                 num_critic_obs=num_critic_obs, num_actions=num_actions,
                 critic_outputs=critic_outputs, epochs=epochs, minibatches=minibatches,
                 repeats=repeats)  # fmt: skip
    bad = {k: v for k, v in sizes.items() if int(v) < 1}
    if bad or not hidden or min(hidden) < 1:
        raise ValueError(f"sizes must be >= 1, got {bad or {'hidden': tuple(hidden)}}")
    samples = num_envs * num_steps
    if minibatches > samples:
        raise ValueError(f"minibatches ({minibatches}) exceed the rollout's {samples} samples")
    mb = samples // minibatches
    nets = [
        layer_dims(num_obs, hidden, num_actions),
        layer_dims(num_critic_obs, hidden if critic_hidden is None else critic_hidden,
                   critic_outputs),
    ]  # fmt: skip
    parts = _floor_parts(nets, mb, num_envs, num_steps, epochs * minibatches, activation)
    counts = sorted({1, os.cpu_count() or 1} if threads is None else set(map(int, threads)))
    best = _time_parts(parts, counts, repeats)
    upd_flop = epochs * sum(_flop(net, samples, True) for net in nets)
    inf_flop = sum(_flop(net, samples, False) for net in nets) + _flop(nets[1], num_envs, False)
    return MatmulFloor(
        update_s=best["update"][0],
        inference_s=best["inference"][0],
        update_gflop=upd_flop / 1e9,
        inference_gflop=inf_flop / 1e9,
        update_threads=best["update"][1],
        inference_threads=best["inference"][1],
        update_act_s=best["update_act"][0],
        inference_act_s=best["inference_act"][0],
    )


def _floor_parts(
    nets: list[list[tuple[int, int]]],
    mb: int,
    num_envs: int,
    num_steps: int,
    n_minibatches: int,
    activation: str,
) -> dict[str, Callable[[], None]]:
    """The four timed parts of :func:`matmul_floor` on preallocated tensors: the update's
    and the inference's matrix products, and the hidden activations of each."""
    from riskloco.rl.networks import make_activation

    act = make_activation(activation)
    gen = torch.Generator().manual_seed(0)
    upd_fwd = [op for net in nets for op in _forward_ops(net, mb, gen)]
    upd_bwd = [op for net in nets for op in _backward_ops(net, mb, gen)]
    inf_fwd = [op for net in nets for op in _forward_ops(net, num_envs, gen)]
    boot = _forward_ops(nets[1], num_envs, gen)
    widths = [d_out for net in nets for _, d_out in net[:-1]]  # hidden outputs, both nets
    upd_act = [(torch.randn(mb, w, generator=gen).requires_grad_(), torch.randn(mb, w, generator=gen))
               for w in widths]  # fmt: skip
    inf_act = [torch.randn(num_envs, w, generator=gen) for w in widths]
    boot_act = [torch.randn(num_envs, d_out, generator=gen) for _, d_out in nets[1][:-1]]

    def update() -> None:
        for _ in range(n_minibatches):
            for b, x, wt, out in upd_fwd:
                torch.addmm(b, x, wt, out=out)
            for a, c, out in upd_bwd:
                torch.mm(a, c, out=out)

    def inference() -> None:
        for _ in range(num_steps):
            for b, x, wt, out in inf_fwd:
                torch.addmm(b, x, wt, out=out)
        for b, x, wt, out in boot:
            torch.addmm(b, x, wt, out=out)

    def update_act() -> None:
        for _ in range(n_minibatches):
            for x, g in upd_act:
                torch.autograd.grad(act(x), x, g)

    @torch.no_grad()
    def inference_act() -> None:
        for _ in range(num_steps):
            for x in inf_act:
                act(x)
        for x in boot_act:
            act(x)

    return {"update": update, "inference": inference, "update_act": update_act,
            "inference_act": inference_act}  # fmt: skip


def _time_parts(
    parts: dict[str, Callable[[], None]], counts: Sequence[int], repeats: int
) -> dict[str, tuple[float, int]]:
    """name -> (fastest seconds, its torch thread count) over ``counts``."""
    before = torch.get_num_threads()
    best = {name: (float("inf"), 1) for name in parts}
    try:
        for n in counts:
            torch.set_num_threads(n)
            for name, fn in parts.items():
                t = _time_best(fn, repeats)
                if t < best[name][0]:
                    best[name] = (t, n)
    finally:
        torch.set_num_threads(before)
    return best


def trainer_floor(cfg: TrainConfig, repeats: int = 3) -> tuple[MatmulFloor, tuple[int, int, int]]:
    """:func:`matmul_floor` for a PPO TrainConfig (its env's observation and action sizes, its
    nets, rollout length, epochs and minibatches) and those sizes (obs, critic obs, actions).
    Builds a one-world copy of the env to read the sizes."""
    probe = replace(cfg, env=replace(cfg.env, num_envs=1)).make_env()
    sizes = (int(probe.num_obs), int(probe.num_critic_obs), int(probe.num_actions))
    if hasattr(probe, "close"):
        probe.close()
    p, pol = cfg.ppo, cfg.policy
    fl = matmul_floor(cfg.env.num_envs, p.num_steps, *sizes, pol.hidden_dims, pol.critic_dims,
                      1, p.num_epochs, p.num_minibatches, repeats,
                      activation=pol.activation)  # fmt: skip
    return fl, sizes


def best_throughput(env_alone: float, floor_s: float, samples: int) -> float:
    """The bound N T / (N T / env_alone + floor_s), env steps/s, for an iteration of
    ``samples`` = N T env steps, the env stepping ``env_alone`` env steps/s alone and
    ``floor_s`` seconds of matrix products."""
    if not env_alone > 0 or floor_s < 0 or samples < 1:
        raise ValueError(f"need env_alone > 0, floor_s >= 0, samples >= 1; got "
                         f"{env_alone}, {floor_s}, {samples}")  # fmt: skip
    return samples / (samples / env_alone + floor_s)


def _peer_share(path: str) -> tuple[float, float, str]:
    """(rsl_rl's training / env-alone share, riskloco's, where) from a bench peer record:
    the mean over its seeds of each trainer's training throughput over the env stepping
    alone measured in the same session."""
    rows = json.loads(Path(path).read_text()).get("rows") or []
    if not rows:
        raise ValueError(f"--peer-json {path}: no rows (a `riskloco bench peer` record)")
    missing = [r["seed"] for r in rows if "env_alone_steps_per_s" not in r["rsl_rl"]]
    if missing:
        raise ValueError(
            f"--peer-json {path}: seeds {missing} lack env_alone_steps_per_s (the env stepped "
            "alone, apart from training); rerun `riskloco bench peer` to record it"
        )
    share = {
        k: sum(r[k]["train_steps_per_s"] / r[k]["env_alone_steps_per_s"] for r in rows) / len(rows)
        for k in ("rsl_rl", "riskloco")
    }
    seeds = ", ".join(str(r["seed"]) for r in rows)
    return share["rsl_rl"], share["riskloco"], f"{path}, seeds {seeds}"


def bench_floor(
    num_envs: Worlds = 1024,
    alone_seconds: Seconds = 30.0,
    repeats: Count = 3,
    peer_json: Annotated[str | None, Maybe(InputFile(suffixes=(".json",)))] = None,
    target_share: Annotated[float, Real(0.0, 1.0, lo_open=True)] = 0.75,
    target_ratio: Annotated[float, Real(0.0, 1e3, lo_open=True)] = 1.5,
) -> dict[str, float]:
    """Print the bound on any trainer's throughput for riskloco's default PPO (its nets,
    epochs and minibatches) on this machine, and compare it with the round's targets.

    Args:
        num_envs: parallel worlds N.
        alone_seconds: seconds of stepping the env alone.
        repeats: timed repetitions of the matrix products (the fastest counts).
        peer_json: a ``riskloco bench peer`` record; bounds the ratio to rsl_rl too.
        target_share: the target share of the env stepping alone.
        target_ratio: the target throughput ratio to rsl_rl.
    """
    from riskloco.bench.env import env_alone_rate
    from riskloco.doctor import versions_line
    from riskloco.rl.config import Go2EnvConfig, TrainConfig

    if not 0 < target_share <= 1 or not target_ratio > 0:
        raise ValueError(f"--target-share must be in (0, 1] and --target-ratio > 0, got "
                         f"{target_share}, {target_ratio}")  # fmt: skip
    peer = _peer_share(peer_json) if peer_json is not None else None
    cfg = TrainConfig(env=Go2EnvConfig(num_envs=num_envs))
    p, pol = cfg.ppo, cfg.policy
    alone = env_alone_rate(num_envs, alone_seconds)
    fl, sizes = trainer_floor(cfg, repeats)
    samples = num_envs * p.num_steps
    env_s = samples / alone
    # the trainer's seconds per iteration at the target share: env_s / share - env_s
    budget_share = env_s / target_share - env_s
    print(f"riskloco bench floor: {versions_line()}; N = {num_envs}, T = {p.num_steps}, "
          f"{p.num_epochs} epochs x {p.num_minibatches} minibatches, actor {list(pol.hidden_dims)}, "
          f"critic {list(pol.critic_dims)} ({pol.activation}), obs {sizes[0]}, "
          f"critic obs {sizes[1]}, actions {sizes[2]}")  # fmt: skip
    print(f"env stepped alone: {alone:,.0f} env steps/s = {env_s:.3f} s per iteration of "
          f"{samples:,} steps")  # fmt: skip
    print("per iteration, fastest of the thread counts (threads in brackets):")
    for name, sec, gflop, n in (
        ("update, matrix products", fl.update_s, fl.update_gflop, fl.update_threads),
        ("inference, matrix products", fl.inference_s, fl.inference_gflop, fl.inference_threads),
    ):
        print(f"  {name:<28} {sec:.3f} s  {gflop:6.2f} GFLOP  {gflop / sec:6.1f} GFLOP/s  ({n})")
    print(f"  {'update, ' + pol.activation + ' fwd + bwd':<28} {fl.update_act_s:.3f} s")
    print(f"  {'inference, ' + pol.activation:<28} {fl.inference_act_s:.3f} s")
    out: dict[str, float] = {"env_alone_steps_per_s": alone, "env_s": env_s,
                             "floor_update_s": fl.update_s, "floor_inference_s": fl.inference_s,
                             "floor_update_act_s": fl.update_act_s,
                             "floor_inference_act_s": fl.inference_act_s,
                             "budget_share_s": budget_share}  # fmt: skip
    rsl_share = None
    if peer is not None:
        rsl_share, ours_share, where = peer
        # at target_ratio an iteration takes env_s / (target_ratio * rsl_share) in all
        budget_ratio = env_s / (target_ratio * rsl_share) - env_s
        print(f"measured by bench peer ({where}): rsl_rl trains at {rsl_share:.0%} of the env "
              f"stepping alone, riskloco at {ours_share:.0%}")  # fmt: skip
        out.update(rsl_rl_share=rsl_share, riskloco_share=ours_share, budget_ratio_s=budget_ratio)
    print(f"targets: {target_share:.0%} of the env alone leaves the trainer {budget_share:.3f} s "
          f"per iteration" + ("" if rsl_share is None else
          f"; {target_ratio:g}x rsl_rl leaves it {out['budget_ratio_s']:.3f} s"))  # fmt: skip
    for key, label, floor_s, best in zip(
        ("best", "best_act"),
        ("matrix products alone", f"matrix products + {pol.activation}"),
        (fl.total_s, fl.with_activations_s),
        fl.bounds(alone, samples),
    ):
        out[f"{key}_steps_per_s"], out[f"{key}_share"] = best, best / alone
        line = (f"bound, {label} ({floor_s:.3f} s): {best:,.0f} env steps/s = "
                f"{best / alone:.0%} of the env alone")  # fmt: skip
        if rsl_share is not None:
            out[f"{key}_ratio"] = best / alone / rsl_share
            line += f", {out[f'{key}_ratio']:.2f}x rsl_rl"
        print(line)
    return out
