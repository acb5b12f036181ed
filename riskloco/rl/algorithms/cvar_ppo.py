"""CVaR-constrained PPO (the paper's Algorithm 1).

Added to PPO:

* D~ (Eq. bootstrap) for each env's rollout segment: sum_t gamma^t r_t + gamma^T V_old(s_T).
  **Episode ends inside a segment cut it**: each piece (from the segment start or an episode
  start to the episode end or the segment end) is its own D~, bootstrapped with V_old(final) on
  a time-out, 0 on a termination, V_old(s_T) at the segment end. One D~ sample per piece feeds
  the eta / lambda / beta updates. ``dtilde="gae_return"`` uses the per-step GAE return
  instead (the authors' public code), one sample per step.
* The Lagrangian term with its own clip delta (``lagrangian_clip``). P = (eta - D~)^+ of a piece
  multiplies the ratio of **every step of that piece** (the per-segment penalty is spread over
  the per-step ratios). Default ``pessimistic``: -(lam/alpha) P is a negative advantage clipped
  the PPO way, loss (lam/alpha) mean(P max(r, 1 - delta)); ``literal``: (lam/alpha)
  mean(min(r P, g(delta, P))) = (lam/alpha) mean(P min(r, 1 + delta)) as printed (ablation).
  With ``penalty_scale="advantage_std"`` (default) P is divided by the raw advantages' std, the
  factor advantage normalisation applies to the surrogate (docs/risk.md).
* eta, lambda, beta updated once per iteration after the policy update (Algorithm 1); P uses the
  eta and lambda the batch was evaluated at (line 4 precedes line 5).

alpha = 1 keeps the Lagrangian machinery and behaves like PPO (the constraint then pushes the
mean return too).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import torch
from torch import Tensor

from riskloco.rl.algorithms.base import PPO, Processed
from riskloco.rl.config import GO2_WARMUP_ITERS, warmup_iters
from riskloco.rl.losses import LagrangianTerm
from riskloco.rl.ppo import Rollout
from riskloco.rl.risk import LagrangianState, check_alpha, init_from_batch, lagrangian_step

__all__ = ["GO2_WARMUP_ITERS", "CVaRPPO", "cvar_penalty", "warmup_iters"]


def cvar_penalty(per_step: Tensor, eta: float, adv_std: float | None) -> Tensor:
    """P = (eta - D~)^+ per step, divided by adv_std when given (the advantage's units).

    Args: per_step[T, N] each step's D~ estimate; eta; adv_std (None: raw return units).
    Returns: [T, N] >= 0.
    """
    p = torch.clamp(eta - per_step, min=0.0)
    return p if adv_std is None else p / (adv_std + 1e-8)


class CVaRPPO(PPO):
    name = "cvar-ppo"
    #: the LagrangianTerm form the loss uses (CPPO: 'unclipped' or 'advantage')
    term_form: str | None = None

    def init_algorithm_state(self) -> None:
        cfg = self.cfg
        self._alpha = check_alpha(cfg.risk.alpha)
        self.lcfg = replace(cfg.risk.lagrangian, lam_warmup_iters=warmup_iters(cfg))
        self.state = LagrangianState.initial(self.lcfg)
        form = cfg.risk.lagrangian_form
        if form not in ("pessimistic", "literal"):
            raise ValueError(f"lagrangian_form must be 'pessimistic' or 'literal', got {form!r}")
        if self.term_form is None:
            self.term_form = form
        self.delta = float(cfg.risk.lagrangian_clip)

    @property
    def alpha(self) -> float:
        return self._alpha

    # -- returns ----------------------------------------------------------------------
    def dtilde(self, ro: Rollout, adv: Tensor, ret: Tensor) -> tuple[Tensor, Tensor]:
        """(samples[M], per_step[T, N]) of the return estimate the constraint uses."""
        if self.cfg.risk.dtilde == "gae_return":
            return ret.reshape(-1), ret
        if self.cfg.risk.dtilde != "segment":
            raise ValueError(
                f"risk.dtilde must be 'segment' or 'gae_return', got {self.cfg.risk.dtilde!r}"
            )
        return self.segment_dtilde(ro, self.cfg.ppo.gamma)

    def penalty_units(self, adv: Tensor) -> float | None:
        """adv.std() under penalty_scale='advantage_std' with normalised advantages, else None."""
        if self.cfg.risk.penalty_scale == "advantage_std" and self.cfg.ppo.normalize_advantage:
            return adv.std().item()
        if self.cfg.risk.penalty_scale not in ("advantage_std", "none"):
            raise ValueError(
                "penalty_scale must be 'advantage_std' or 'none', got "
                f"{self.cfg.risk.penalty_scale!r}"
            )
        return None

    def process_rollout(self, ro: Rollout, adv: Tensor, ret: Tensor) -> Processed:
        samples, per_step = self.dtilde(ro, adv, ret)
        if not self.state.initialized and samples.numel():
            # the first batch sets eta and beta to its VaR (cfg.init_from_first_batch), so the
            # penalty of the very first update already uses a meaningful threshold
            self.state = init_from_batch(self.state, samples, self._alpha, self.lcfg)
        return self.penalised(adv, ret, samples, per_step)

    def penalised(self, adv: Tensor, ret: Tensor, samples: Tensor, per_step: Tensor) -> Processed:
        """The Processed batch with P from the current eta and the coefficient lam / alpha."""
        raw = torch.clamp(self.state.eta - per_step, min=0.0)
        if not self.state.initialized:
            raw = torch.zeros_like(raw)
        penalty = cvar_penalty(per_step, self.state.eta, self.penalty_units(adv))
        penalty = torch.where(raw > 0, penalty, torch.zeros_like(penalty))
        term = LagrangianTerm(self.state.lam / self._alpha, self.delta, self.term_form)
        logs = self.dtilde_logs(samples)
        logs["risk/penalty_mean"] = raw.mean().item()
        return Processed(adv, ret, penalty=penalty, lagrangian=term, samples=samples, logs=logs)

    # -- state updates ----------------------------------------------------------------
    def after_update(self, iteration: int, pr: Processed) -> dict[str, float]:
        logs: dict[str, float] = {}
        if pr.samples is not None and pr.samples.numel() > 0:
            self.state, lg = lagrangian_step(
                self.state, pr.samples, self._alpha, self.lcfg, iteration
            )
            logs["risk/grad_eta"] = lg["grad_eta"]
            logs["risk/grad_lambda"] = lg["grad_lambda"]
            logs["risk/grad_lambda_raw"] = lg["grad_lambda_raw"]
            logs["risk/dtilde_spread"] = lg["spread"]
            logs["risk/share_below_eta"] = lg["share_below_eta"]
        logs["risk/eta"] = self.state.eta
        logs["risk/lambda"] = self.state.lam
        logs["risk/beta"] = self.state.beta
        if iteration == self.lcfg.lam_warmup_iters - 1:
            # the warm-up ends: the risk state starts afresh, so the constrained phase begins
            # as a run whose first batch is the next one (eta = beta = its VaR, the spread its
            # std). A run therefore equals PPO for the warm-up continued as CVaR-PPO from a
            # fresh risk state, which lets a sweep train the warm-up once per seed
            self.state = LagrangianState.initial(self.lcfg)
        return logs

    def algo_state(self) -> dict[str, Any]:
        return {"lagrangian": self.state.to_dict()}

    def load_algo_state(self, state: dict[str, Any]) -> None:
        if "lagrangian" in state:
            self.state = LagrangianState.from_dict(state["lagrangian"])
