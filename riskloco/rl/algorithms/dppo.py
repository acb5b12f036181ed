"""DPPO baseline: PPO with a quantile critic.

* The critic outputs K quantiles (default 32) at tau_i = (2i + 1) / (2K), trained with the
  QR-DQN quantile-Huber loss (kappa = 1) on SR(lambda) targets (no value clipping).
* SR(lambda) targets (after Nam et al. 2021), built backward over the rollout: with q_t[j] the
  stored (rollout-time) critic quantiles at s_t and Z_t[j] the target quantiles,

      next_j = Z_{t+1}[j] with probability lambda (independently per t, env, j),
               q_{t+1}[j] otherwise            (at t = T - 1 both are q_T = critic at s_T)
      next_j = 0 on a termination, q(final state)[j] on a time-out
      Z_t[j] = r_t + gamma * next_j

  lambda = 0 gives the one-step distributional TD target r_t + gamma q_{t+1}; lambda = 1 the
  segment's Monte-Carlo sum bootstrapped with the quantiles at the segment end (or the episode
  end). The Bernoulli draws use torch's global RNG (saved in checkpoints).
* The advantage is GAE with V(s) = CVaR_alpha of the (sorted) quantiles: the mean of the lowest
  alpha fraction, the boundary quantile at its fractional weight.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from riskloco.rl.algorithms.base import PPO, Processed
from riskloco.rl.losses import quantile_huber_loss
from riskloco.rl.networks import quantile_taus
from riskloco.rl.risk import check_alpha, tail_count

__all__ = ["DPPO", "cvar_weights", "quantile_cvar", "quantile_huber_loss", "sr_lambda_targets"]


def cvar_weights(num_quantiles: int, alpha: float) -> Tensor:
    """Weights w[K] over sorted quantiles with sum(w * q_sorted) = CVaR_alpha (sum w = 1)."""
    alpha = check_alpha(alpha)
    k = tail_count(num_quantiles, alpha)
    w = torch.zeros(num_quantiles)
    w[: k - 1] = 1.0 / num_quantiles
    w[k - 1] = alpha - (k - 1) / num_quantiles
    return w / alpha


def quantile_cvar(quantiles: Tensor, alpha: float) -> Tensor:
    """CVaR_alpha of equally weighted quantiles. quantiles[..., K] -> [...]."""
    w = cvar_weights(quantiles.shape[-1], alpha).to(quantiles.dtype)
    return (torch.sort(quantiles, dim=-1).values * w).sum(-1)


def sr_lambda_targets(
    rewards: Tensor,
    terminated: Tensor,
    truncated: Tensor,
    quantiles: Tensor,
    final_quantiles: Tensor,
    last_quantiles: Tensor,
    gamma: float,
    lam: float,
    generator: torch.Generator | None = None,
) -> Tensor:
    """SR(lambda) quantile targets (see the module docstring).

    Args:
        rewards[T, N]; terminated, truncated: [T, N] bool;
        quantiles[T, N, K] stored critic quantiles at s_t; final_quantiles[T, N, K] at the state
        an episode ended in; last_quantiles[N, K] at s_T; gamma; lam in [0, 1].
    Returns: Z[T, N, K].
    """
    T = rewards.shape[0]
    out = torch.empty_like(quantiles)
    z_next = last_quantiles
    for t in range(T - 1, -1, -1):
        stored_next = last_quantiles if t == T - 1 else quantiles[t + 1]
        if lam >= 1.0:
            nxt = z_next
        elif lam <= 0.0:
            nxt = stored_next
        else:
            mix = torch.rand(stored_next.shape, generator=generator) < lam
            nxt = torch.where(mix, z_next, stored_next)
        term = terminated[t].unsqueeze(-1)
        trunc = (truncated[t] & ~terminated[t]).unsqueeze(-1)
        nxt = torch.where(term, torch.zeros_like(nxt), torch.where(trunc, final_quantiles[t], nxt))
        z = rewards[t].unsqueeze(-1) + gamma * nxt
        out[t] = z
        z_next = z
    return out


class DPPO(PPO):
    name = "dppo"

    def init_algorithm_state(self) -> None:
        self._alpha = float(self.cfg.risk.alpha)  # in (0, 1]: the config's domain
        self.K = int(self.cfg.dppo.num_quantiles)
        self.taus = quantile_taus(self.K)
        self._w = cvar_weights(self.K, self._alpha)

    @property
    def alpha(self) -> float:
        return self._alpha

    @property
    def critic_outputs(self) -> int:
        return self.K

    def value_from_output(self, out: Tensor) -> Tensor:
        return (torch.sort(out, dim=-1).values * self._w.to(out.dtype)).sum(-1)

    def mean_values(self, ro):
        """The mean of the quantiles (the critic's expected return) for the monitoring D~."""
        return ro.value_out.mean(-1), ro.final_value_out.mean(-1), ro.last_value_out.mean(-1)

    @property
    def critic_block(self) -> Any:
        """The config block of the quantile critic (num_quantiles, sr_lambda, kappa, loss):
        ``cfg.dppo`` here, alpha-DPPO's own block there."""
        return self.cfg.dppo

    def value_loss_spec(self):
        d = self.critic_block
        return {
            "value_loss": "quantile",
            "taus": self.taus,
            "kappa": d.kappa,
            "quantile_loss": d.loss,
        }

    def quantile_targets(self, ro: Any) -> Tensor:
        """The rollout's SR(lambda) quantile targets [T, N, K] (:func:`sr_lambda_targets`)."""
        return sr_lambda_targets(
            ro.rewards,
            ro.terminated,
            ro.truncated,
            ro.value_out,
            ro.final_value_out,
            ro.last_value_out,
            self.cfg.ppo.gamma,
            self.critic_block.sr_lambda,
            generator=self.update_rng,
        )

    def process_rollout(self, ro, adv, ret):
        targets = self.quantile_targets(ro)
        return Processed(
            adv,
            ret,
            value_targets=targets,
            value_norm_samples=targets.mean(-1),
            logs=self.dtilde_logs(self.monitor_dtilde(ro)),
        )
