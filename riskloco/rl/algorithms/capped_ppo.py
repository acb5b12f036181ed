"""Return-capped PPO (Mead et al. 2025): ordinary PPO on capped-return increments.

Each env keeps its running undiscounted episode return R_0:t; the reward of step t becomes
min(R_0:t, C) - min(R_0:t-1, C), so an episode's transformed rewards sum to min(R, C). After
each batch the cap moves toward the empirical alpha-quantile of the returns of the episodes that
completed in it: C += tau (q_alpha - C) (tau 0.2). Before the first completed episode there is
no cap (C = +inf) unless ``capped.cap_init`` is given; the first quantile then sets C.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from riskloco.rl.algorithms.base import Algorithm
from riskloco.rl.risk import check_alpha, var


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


def update_cap(cap: float | None, returns: Tensor, alpha: float, tau: float) -> float:
    """C <- C + tau (q_alpha(returns) - C); C = q_alpha when no cap is set yet."""
    q = var(returns, alpha).item()
    if cap is None or math.isinf(cap):
        return q
    return cap + tau * (q - cap)


class CappedPPO(Algorithm):
    name = "capped-ppo"

    def __init__(self, cfg, num_envs):
        super().__init__(cfg, num_envs)
        self._alpha = check_alpha(cfg.risk.alpha)
        self.tau = cfg.capped.tau
        self.cap = math.inf if cfg.capped.cap_init is None else float(cfg.capped.cap_init)
        self.run_ret = torch.zeros(self.num_envs)
        self._completed: list[Tensor] = []

    @property
    def alpha(self) -> float:
        return self._alpha

    def begin_rollout(self, num_steps):
        self._completed = []

    def on_step(self, t, reward, terminated, truncated):
        new_reward, self.run_ret = capped_increments(self.run_ret, reward, self.cap)
        done = terminated | truncated
        if bool(done.any()):
            self._completed.append(self.run_ret[done])
            self.run_ret = torch.where(done, torch.zeros_like(self.run_ret), self.run_ret)
        return new_reward

    def after_update(self, iteration):
        logs = super().after_update(iteration)
        if self._completed:
            rets = torch.cat(self._completed)
            self.cap = update_cap(self.cap, rets, self._alpha, self.tau)
            logs["risk/return_quantile"] = var(rets, self._alpha).item()
        logs["risk/cap"] = self.cap if math.isfinite(self.cap) else float("nan")
        return logs

    def state_dict(self):
        return {"cap": self.cap}

    def load_state_dict(self, state):
        self.cap = float(state.get("cap", math.inf))

    def runtime_state(self):
        return {"run_ret": self.run_ret.clone()}

    def load_runtime_state(self, state):
        self.run_ret = state["run_ret"].clone()

    def reset_runtime(self):
        self.run_ret.zero_()
