"""Return-capped PPO (Mead et al. 2025): ordinary PPO on capped-return increments.

Each env keeps its running undiscounted episode return R_0:t; the reward of step t becomes
min(R_0:t, C) - min(R_0:t-1, C), so an episode's transformed rewards sum to min(R, C). The
transformed reward depends on R_0:t-1, so (as Mead et al. do) the remaining budget
(C - R_0:t-1) * obs_scale is appended to the actor's and the critic's observations
(``capped.augment_obs``, default), which makes the capped reward Markov. After each batch the cap
moves toward the empirical alpha-quantile of the returns of the episodes that completed in it:
C += tau (q_alpha - C) (tau 0.2), then C = max(C, cap_min) when ``capped.cap_min`` is set.
The initial cap is ``capped.cap_init``; without one there is no cap (C = +inf, budget feature 0)
until the first completed episodes, whose alpha-quantile then sets C.

A policy trained with the budget feature needs it at deployment too: the checkpoint records
``algo_state["obs_extra"] = 1`` and the cap; the loaded policy keeps each world's running return
from the rewards the evaluation loops feed it (:meth:`riskloco.rl.checkpoint.Policy.observe`),
and without a feed (a robot) sees the budget of an episode's start (C).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from riskloco.rl.algorithms.base import PPO, Processed
from riskloco.rl.risk import var

__all__ = ["CappedPPO", "capped_increments", "update_cap", "budget_feature"]


def capped_increments(prev_return: Tensor, reward: Tensor, cap: float) -> tuple[Tensor, Tensor]:
    """Capped-return increment of one step.

    Args: prev_return[N] = R_0:t-1, reward[N] = r_t, cap C (may be +inf).
    Returns: (new_reward[N] = min(R_0:t, C) - min(R_0:t-1, C), new_return[N] = R_0:t).
    """
    new_return = prev_return + reward
    if math.isinf(cap) and cap > 0:
        return reward, new_return
    c = torch.as_tensor(cap, dtype=reward.dtype)
    return torch.minimum(new_return, c) - torch.minimum(prev_return, c), new_return


def update_cap(
    cap: float | None, returns: Tensor, alpha: float, tau: float, cap_min: float | None = None
) -> float:
    """C <- C + tau (q_alpha(returns) - C) (C = q_alpha when no cap is set yet), then
    C <- max(C, cap_min) when cap_min is given."""
    q = var(returns, alpha).item()
    new = q if cap is None or math.isinf(cap) else cap + tau * (q - cap)
    return new if cap_min is None else max(new, float(cap_min))


def budget_feature(cap: float, returns_so_far: Tensor, scale: float) -> Tensor:
    """The remaining budget (C - R) * scale as an observation column [N, 1] (0 while C = inf)."""
    if not math.isfinite(cap):
        return torch.zeros(returns_so_far.shape[0], 1)
    return ((cap - returns_so_far) * scale).unsqueeze(-1).float()


class CappedPPO(PPO):
    name = "capped-ppo"

    def init_algorithm_state(self) -> None:
        c = self.cfg.capped
        self._alpha = float(self.cfg.risk.alpha)  # in (0, 1]: the config's domain
        self.tau = c.tau
        self.cap_min = c.cap_min
        self.cap = math.inf if c.cap_init is None else float(c.cap_init)
        if self.cap_min is not None and math.isfinite(self.cap):
            self.cap = max(self.cap, float(self.cap_min))
        self.obs_extra = 1 if c.augment_obs else 0
        self.obs_scale = float(c.obs_scale)
        self.run_ret = torch.zeros(self.num_envs)
        self.ended_ret = torch.zeros(self.num_envs)
        self.completed: list[Tensor] = []

    @property
    def alpha(self) -> float:
        return self._alpha

    def begin_rollout(self) -> None:
        self.completed = []

    def augment_obs(self, obs, critic_obs):
        if not self.obs_extra:
            return obs, critic_obs
        f = budget_feature(self.cap, self.run_ret, self.obs_scale)
        o = None if obs is None else torch.cat([obs, f], -1)
        return o, torch.cat([critic_obs, f], -1)

    def final_obs_extra(self, idx: Tensor) -> Tensor:
        """The budget at the state an episode ended in: C - R of the whole episode."""
        return budget_feature(self.cap, self.ended_ret[idx], self.obs_scale)

    def transform_reward(self, t, reward, terminated, truncated):
        new_reward, self.run_ret = capped_increments(self.run_ret, reward, self.cap)
        self.ended_ret = self.run_ret.clone()
        done = terminated | truncated
        if bool(done.any()):
            self.completed.append(self.run_ret[done])
            self.run_ret = torch.where(done, torch.zeros_like(self.run_ret), self.run_ret)
        return new_reward

    def process_rollout(self, ro, adv, ret) -> Processed:
        """The returns of the episodes completed in this rollout travel as ``samples``."""
        pr = super().process_rollout(ro, adv, ret)
        pr.samples = torch.cat(self.completed) if self.completed else None
        return pr

    def after_update(self, iteration: int, pr: Processed) -> dict[str, float]:
        logs: dict[str, float] = {}
        if pr.samples is not None and pr.samples.numel():
            self.cap = update_cap(self.cap, pr.samples, self._alpha, self.tau, self.cap_min)
            logs["risk/return_quantile"] = var(pr.samples, self._alpha).item()
        logs["risk/cap"] = self.cap if math.isfinite(self.cap) else float("nan")
        return logs

    def algo_state(self):
        return {"cap": self.cap, "obs_extra": self.obs_extra, "obs_scale": self.obs_scale}

    def load_algo_state(self, state):
        self.cap = float(state.get("cap", math.inf))

    def runtime_state(self):
        return {"run_ret": self.run_ret.clone()}

    def load_runtime_state(self, state):
        self.run_ret = state["run_ret"].clone()

    def reset_runtime(self):
        self.run_ret.zero_()
