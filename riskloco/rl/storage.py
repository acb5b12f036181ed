"""Rollout storage, return estimators and the KL-adaptive learning rate (pure functions with
shapes in their docstrings). The loss is :mod:`riskloco.rl.losses`; the update loop is the
algorithm's (:class:`riskloco.rl.algorithms.base.PPO`).

Terminations and time-outs are kept apart everywhere: a termination cuts the return with a
value of 0, a time-out cuts the trace but bootstraps with gamma * V(final state).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

__all__ = [
    "Rollout",
    "RolloutStorage",
    "compute_gae",
    "segment_returns",
    "spread_from_segment_start",
    "spread_from_segment_end",
    "adapt_lr",
    "NonFiniteError",
]


class NonFiniteError(RuntimeError):
    """A loss, gradient or parameter became NaN or infinite."""


# --------------------------------------------------------------------------- storage


@dataclass
class Rollout:
    """One on-policy batch, tensors of shape [T, N, ...].

    ``obs``/``critic_obs`` are the *normalised* inputs the networks saw; ``value_out`` the
    critic outputs in return units ([T, N, K], K = 1 for a scalar critic), ``values`` the
    scalar the advantage uses ([T, N]); ``final_value_out``/``final_values`` the critic at the
    state an episode ended in (meaningful where terminated | truncated; used for time-outs);
    ``last_value_out[N, K]``/``last_values[N]`` the critic at the state after the last step.
    ``rewards`` are the rewards the algorithm optimises (after any transform),
    ``raw_rewards`` the env's.
    """

    obs: Tensor
    critic_obs: Tensor
    actions: Tensor
    log_probs: Tensor
    means: Tensor
    rewards: Tensor
    raw_rewards: Tensor
    terminated: Tensor
    truncated: Tensor
    value_out: Tensor
    values: Tensor
    final_value_out: Tensor
    final_values: Tensor
    last_value_out: Tensor = field(default=None)  # type: ignore[assignment]
    last_values: Tensor = field(default=None)  # type: ignore[assignment]
    log_std: Tensor = field(default=None)  # type: ignore[assignment]

    @property
    def num_steps(self) -> int:
        return self.rewards.shape[0]

    @property
    def num_envs(self) -> int:
        return self.rewards.shape[1]


class RolloutStorage:
    """Pre-allocated [T, N, ...] buffers filled step by step (no per-env Python loops)."""

    def __init__(self, T: int, N: int, num_obs: int, num_critic_obs: int, num_actions: int, K: int):
        z = torch.zeros
        self.T, self.N = T, N
        self.data = Rollout(
            obs=z(T, N, num_obs),
            critic_obs=z(T, N, num_critic_obs),
            actions=z(T, N, num_actions),
            log_probs=z(T, N),
            means=z(T, N, num_actions),
            rewards=z(T, N),
            raw_rewards=z(T, N),
            terminated=z(T, N, dtype=torch.bool),
            truncated=z(T, N, dtype=torch.bool),
            value_out=z(T, N, K),
            values=z(T, N),
            final_value_out=z(T, N, K),
            final_values=z(T, N),
            last_value_out=z(N, K),
            last_values=z(N),
            log_std=z(num_actions),
        )

    def add(self, t: int, **tensors: Tensor) -> None:
        for k, v in tensors.items():
            getattr(self.data, k)[t].copy_(v)


# --------------------------------------------------------------------------- estimators


def compute_gae(
    rewards: Tensor,
    values: Tensor,
    terminated: Tensor,
    truncated: Tensor,
    last_values: Tensor,
    final_values: Tensor,
    gamma: float,
    lam: float,
) -> tuple[Tensor, Tensor]:
    """Generalised advantage estimation with terminations and time-outs kept apart.

    A time-out at step t bootstraps: the reward there becomes r_t + gamma * V(final_t) and the
    trace is cut (as for any episode end); a termination cuts with value 0.

        delta_t = r_t + gamma * V_next_t - V_t,  V_next_t = 0 if terminated_t,
                  V(final_t) if truncated_t, V_{t+1} otherwise (last_values at t = T-1)
        A_t = delta_t + gamma * lam * (1 - done_t) * A_{t+1}

    Args:
        rewards, values: [T, N]. terminated, truncated: [T, N] bool.
        last_values: [N], V of the state after the last step.
        final_values: [T, N], V of the state the episode ended in (read where truncated).
        gamma, lam: discount and GAE lambda.
    Returns:
        (advantages[T, N], returns[T, N] = advantages + values).
    """
    T = rewards.shape[0]
    done = (terminated | truncated).float()
    trunc = truncated.float() * (1.0 - terminated.float())
    next_values = torch.cat([values[1:], last_values.unsqueeze(0)], 0)
    # next-state value: 0 on termination, V(final) on time-out, V_{t+1} otherwise
    v_next = (1.0 - done) * next_values + trunc * final_values
    deltas = rewards + gamma * v_next - values
    adv = torch.zeros_like(rewards)
    carry = torch.zeros_like(last_values)
    not_done = 1.0 - done
    for t in range(T - 1, -1, -1):
        carry = deltas[t] + gamma * lam * not_done[t] * carry
        adv[t] = carry
    return adv, adv + values


def segment_returns(
    rewards: Tensor,
    terminated: Tensor,
    truncated: Tensor,
    last_values: Tensor,
    final_values: Tensor,
    gamma: float,
) -> Tensor:
    """Discounted return-to-go inside the rollout segment, bootstrapped at its end.

        G_t = r_t + gamma * G_next_t,  G_next_t = 0 if terminated_t, V(final_t) if truncated_t,
              G_{t+1} otherwise, and V(s_T) = last_values after the last step.

    At the first step of an episode piece this is Eq. (bootstrap):
    D~ = sum_t gamma^t r_t + gamma^T' V(s_T') over the piece.

    Args: rewards[T, N], terminated/truncated[T, N] bool, last_values[N], final_values[T, N].
    Returns: G[T, N].
    """
    T = rewards.shape[0]
    done = terminated | truncated
    trunc = (truncated & ~terminated).float()
    out = torch.zeros_like(rewards)
    g = last_values.clone()
    for t in range(T - 1, -1, -1):
        g_next = torch.where(done[t], trunc[t] * final_values[t], g)
        g = rewards[t] + gamma * g_next
        out[t] = g
    return out


def spread_from_segment_start(x: Tensor, done: Tensor) -> tuple[Tensor, Tensor]:
    """Give every step the value its episode piece has at the piece's first step.

    Pieces are cut at t = 0 and after every done step. Returns (per_step[T, N],
    is_start[T, N] bool).
    """
    T = x.shape[0]
    is_start = torch.zeros_like(done)
    is_start[0] = True
    is_start[1:] = done[:-1]
    out = torch.empty_like(x)
    cur = x[0]
    for t in range(T):
        cur = torch.where(is_start[t], x[t], cur)
        out[t] = cur
    return out, is_start


def spread_from_segment_end(x: Tensor, done: Tensor) -> tuple[Tensor, Tensor]:
    """Give every step the value its episode piece has at the piece's last step (the done step,
    or t = T - 1). Returns (per_step[T, N], is_end[T, N] bool)."""
    T = x.shape[0]
    is_end = done.clone()
    is_end[-1] = True
    out = torch.empty_like(x)
    cur = x[-1]
    for t in range(T - 1, -1, -1):
        cur = torch.where(is_end[t], x[t], cur)
        out[t] = cur
    return out, is_end


# --------------------------------------------------------------------------- lr


def adapt_lr(
    lr: float,
    kl: float,
    target: float,
    factor: float = 1.5,
    lr_min: float = 1e-5,
    lr_max: float = 1e-2,
) -> float:
    """KL-adaptive step: lr / factor if kl > 2 target, lr * factor if kl < target / 2."""
    if kl > 2.0 * target:
        lr = max(lr / factor, lr_min)
    elif kl < 0.5 * target:
        lr = min(lr * factor, lr_max)
    return lr
