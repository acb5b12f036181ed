"""CPPO baselines: CVaR-PPO's Lagrangian **with Monte-Carlo episode returns** in place of the
bootstrapped segment return D~, in two variants (``--risk.cppo-variant``):

* ``paper`` (default; the paper's "CPPO: a simplified variant of ours without clipping or
  bootstrapped-return estimation"): the Lagrangian is a separate, **unclipped** term
  (lam/alpha) mean(P r);
* ``ying`` (CPPO as Ying et al. 2022 define it): the penalty is **folded into the advantage**
  before PPO's clipped surrogate, A <- A - (lam/alpha) P (their lambda / (1 - alpha) with their
  alpha the confidence level, i.e. our lam / alpha), so the clip acts on the penalised advantage.

Both share the return estimates and the eta / lambda / beta updates (documented choice; the
paper leaves them open):

* Each env keeps a running discounted return of its current episode from the episode's first
  step, D_so_far = sum_{k<=t} gamma^k r_k.
* **Completed episodes** (terminated or timed out inside this rollout) give the samples that feed
  the eta / lambda / beta updates: their full discounted return (a time-out adds
  gamma^len V_old(final), about 4e-5 of V for a 1000-step Go2 episode; a termination adds 0).
  An iteration in which no episode ends leaves eta, lambda and beta unchanged.
* **Penalty on the steps**: every step of an episode gets P = (eta - D^)^+ with D^ the per-step
  estimate of its episode's return (Ying et al.'s per-step trajectory-return estimate): for an
  episode that ends in this rollout D^ is its Monte-Carlo return; for an episode still running at
  the end of the rollout it is the return so far plus gamma^k V_old(s_T) for the rest, the only
  estimate available without waiting for the episode to end (episodes span many 24-step
  rollouts). Steps of an episode collected in earlier rollouts are not revisited.
"""

from __future__ import annotations

import torch
from torch import Tensor

from riskloco.rl.algorithms.base import Processed
from riskloco.rl.algorithms.cvar_ppo import CVaRPPO
from riskloco.rl.risk import init_from_batch
from riskloco.rl.storage import Rollout, spread_from_segment_end

__all__ = ["CPPO", "episode_return_estimates"]


def episode_return_estimates(
    so_far: Tensor,
    disc_next: Tensor,
    values: Tensor,
    terminated: Tensor,
    truncated: Tensor,
    last_values: Tensor,
    final_values: Tensor,
) -> tuple[Tensor, Tensor, Tensor]:
    """Per-step estimate of each step's episode return (CPPO).

    Args:
        so_far[T, N]: discounted return of the episode from its start through step t.
        disc_next[T, N]: gamma^(k+1), k the step's index in its episode.
        values[T, N], last_values[N], final_values[T, N]: V_old.
        terminated, truncated: [T, N] bool.
    Returns:
        (per_step[T, N] the estimate D^ of the step's episode, at_end[T, N] the estimate at each
        step's own position, done[T, N] bool marking completed episodes (their at_end is the
        Monte-Carlo episode return)).
    """
    next_values = torch.cat([values[1:], last_values.unsqueeze(0)], 0)
    boot = torch.where(
        terminated, torch.zeros_like(values), torch.where(truncated, final_values, next_values)
    )
    at_end = so_far + disc_next * boot
    done = terminated | truncated
    per_step, _ = spread_from_segment_end(at_end, done)
    return per_step, at_end, done


class CPPO(CVaRPPO):
    name = "cppo"

    def init_algorithm_state(self) -> None:
        variant = self.cfg.risk.cppo_variant
        if variant not in ("paper", "ying"):
            raise ValueError(f"risk.cppo_variant must be 'paper' or 'ying', got {variant!r}")
        self.term_form = "unclipped" if variant == "paper" else "advantage"
        super().init_algorithm_state()
        self.gamma = self.cfg.ppo.gamma
        self.run_ret = torch.zeros(self.num_envs)
        self.run_disc = torch.ones(self.num_envs)
        T = self.cfg.ppo.num_steps
        self.so_far = torch.zeros(T, self.num_envs)
        self.disc_next = torch.zeros(T, self.num_envs)

    def transform_reward(self, t, reward, terminated, truncated):
        """Records the running discounted episode return (reward unchanged)."""
        self.run_ret += self.run_disc * reward
        self.so_far[t] = self.run_ret
        self.run_disc *= self.gamma
        self.disc_next[t] = self.run_disc
        done = terminated | truncated
        self.run_ret = torch.where(done, torch.zeros_like(self.run_ret), self.run_ret)
        self.run_disc = torch.where(done, torch.ones_like(self.run_disc), self.run_disc)
        return reward

    def process_rollout(self, ro: Rollout, adv: Tensor, ret: Tensor) -> Processed:
        per_step, at_end, done = episode_return_estimates(
            self.so_far,
            self.disc_next,
            ro.values,
            ro.terminated,
            ro.truncated,
            ro.last_values,
            ro.final_values,
        )
        samples = at_end[done]
        if not self.state.initialized and samples.numel():
            self.state = init_from_batch(self.state, samples, self._alpha, self.lcfg)
        return self.penalised(adv, ret, samples, per_step)

    def runtime_state(self):
        return {"run_ret": self.run_ret.clone(), "run_disc": self.run_disc.clone()}

    def load_runtime_state(self, state):
        self.run_ret = state["run_ret"].clone()
        self.run_disc = state["run_disc"].clone()

    def reset_runtime(self):
        self.run_ret.zero_()
        self.run_disc.fill_(1.0)
