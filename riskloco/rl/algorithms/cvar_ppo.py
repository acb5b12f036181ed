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

Estimators (``--risk.estimator``, docs/risk.md 'Estimators'): the above is ``paper`` (default).
``piece_advantage`` measures each piece's shortfall on its advantage Delta = D~ - V_old(s_start)
(eta, lambda, beta then track Delta) and folds -(lam/alpha) P into the advantage in return
units before PPO's normalisation and clip; ``step_baseline`` subtracts from step t's P the
shortfall expected given what the piece did before t (:func:`expected_shortfall_baseline`), a
baseline that leaves the gradient's expectation unchanged and charges no step for the rewards
before it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import torch
from torch import Tensor

from riskloco.rl.algorithms.base import PPO, Processed
from riskloco.rl.config import GO2_WARMUP_ITERS, warmup_iters
from riskloco.rl.losses import LagrangianTerm, fold_penalty, folded_grad_ratio
from riskloco.rl.risk import (
    LagrangianState,
    cvar,
    init_from_batch,
    lagrangian_step,
    var,
)
from riskloco.rl.storage import Rollout, segment_returns, spread_from_segment_start

__all__ = [
    "ESTIMATORS",
    "GO2_WARMUP_ITERS",
    "CVaRPPO",
    "cvar_penalty",
    "expected_shortfall_baseline",
    "piece_advantages",
    "shortfall_signal",
    "warmup_iters",
]


def cvar_penalty(per_step: Tensor, eta: float, adv_std: float | None) -> Tensor:
    """P = (eta - D~)^+ per step, divided by adv_std when given (the advantage's units).

    Args: per_step[T, N] each step's D~ estimate; eta; adv_std (None: raw return units).
    Returns: [T, N] >= 0.
    """
    p = torch.clamp(eta - per_step, min=0.0)
    return p if adv_std is None else p / (adv_std + 1e-8)


def piece_advantages(
    returns_to_go: Tensor, values: Tensor, done: Tensor
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """The advantage of every episode piece of a rollout, and of every step's remainder.

    Pieces are cut at t = 0 and after every done step (as for D~). With G_t the discounted
    return-to-go inside the piece (:func:`riskloco.rl.storage.segment_returns`: bootstrapped with
    V_old at a time-out or at the segment's end, 0 at a termination) and V_t = V_old(s_t):

        step_t  = G_t - V_t                        what the rest of the piece did beyond the
                                                   critic's expectation at s_t
        piece_t = step at the piece's first step   Delta = D~ - V_old(s_start), on every step
        since_t = t - (the piece's first step)

    so that piece_t = past_t + gamma^since_t step_t, past_t the sum of the discounted TD errors
    of the piece's steps before t (known at t).

    Args: returns_to_go[T, N], values[T, N], done[T, N] bool.
    Returns: (piece[T, N], step[T, N], since[T, N] long, is_start[T, N] bool).
    """
    step = returns_to_go - values
    piece, is_start = spread_from_segment_start(step, done)
    t = torch.arange(step.shape[0]).unsqueeze(-1).expand(step.shape)
    start, _ = spread_from_segment_start(t, done)
    return piece, step, t - start, is_start


def expected_shortfall_baseline(
    eta: float, past: Tensor, disc: Tensor, step: Tensor, max_samples: int = 256
) -> Tensor:
    """The shortfall step t of env i can expect given its piece's history:

        b[t, i] = mean_{j in S_t, j != i} (eta - past[t, i] - disc[t, i] * step[t, j])^+

    i.e. (eta - piece)^+ with the piece's future beyond t (step) replaced by the other envs'
    futures at the same rollout step. b uses only what is known at t (past, disc and other
    envs' outcomes), never env i's own action at t or after, so subtracting it from the
    penalty leaves the policy gradient's expectation unchanged (docs/risk.md). S_t is a strided
    subset of at most ``max_samples`` envs; env i is left out of its own baseline.

    Args:
        eta: the shortfall threshold; past[T, N] (see :func:`piece_advantages`); disc[T, N]
        = gamma^since; step[T, N]; max_samples >= 2.
    Returns: b[T, N] >= 0 (0 where no other env is in S_t, N = 1).
    """
    T, N = step.shape
    stride = max(1, math.ceil(N / max(2, int(max_samples))))
    idx = torch.arange(0, N, stride)
    m = idx.numel()
    out = torch.zeros_like(step)
    if N < 2:
        return out
    in_set = torch.zeros(N, dtype=torch.bool)
    in_set[idx] = True
    cols = torch.arange(m)
    for t in range(T):
        gap = eta - past[t]  # [N]
        short = torch.clamp(gap[:, None] - disc[t][:, None] * step[t, idx][None, :], min=0.0)
        total = short.sum(-1)  # [N]
        own = torch.zeros(N, dtype=step.dtype)
        own[idx] = short[idx, cols]  # env idx[k] against its own outcome
        denom = torch.where(in_set, torch.full_like(total, m - 1.0), torch.full_like(total, m))
        out[t] = torch.where(denom > 0, (total - own) / denom.clamp(min=1.0), 0.0)
    return out


def _piece_signal(p: Tensor, piece: Tensor, step: Tensor, since: Tensor, eta: float,
                  gamma: float, max_samples: int) -> Tensor:  # fmt: skip
    """'piece_advantage': S = (eta - piece)^+ on every step of the piece."""
    return p


def _step_baseline_signal(p: Tensor, piece: Tensor, step: Tensor, since: Tensor, eta: float,
                          gamma: float, max_samples: int) -> Tensor:  # fmt: skip
    """'step_baseline': S = (eta - piece)^+ - b, b from :func:`expected_shortfall_baseline`."""
    disc = gamma ** since.to(step.dtype)
    past = piece - disc * step
    return p - expected_shortfall_baseline(eta, past, disc, step, max_samples)


#: the estimators that fold the CVaR term into the advantage (A' = A - (lam/alpha) S), by
#: their --risk.estimator name: ``signal(P, piece, step, since, eta, gamma, max_samples) ->
#: S[T, N]`` with P = (eta - piece)^+. Add one here (and its name to RiskConfig.estimator's
#: Literal; a test holds the two equal).
FOLDED_ESTIMATORS: dict[str, Callable[..., Tensor]] = {
    "piece_advantage": _piece_signal,
    "step_baseline": _step_baseline_signal,
}
#: the values of --risk.estimator: 'paper' (the separate Lagrangian term) and the folded ones
ESTIMATORS = ("paper", *FOLDED_ESTIMATORS)


def shortfall_signal(
    eta: float,
    piece: Tensor,
    step: Tensor,
    since: Tensor,
    gamma: float,
    estimator: str,
    max_samples: int = 256,
) -> tuple[Tensor, Tensor]:
    """The CVaR term's per-step signal S of a folded estimator (:data:`FOLDED_ESTIMATORS`).

    Args: eta; piece, step[T, N] and since[T, N] from :func:`piece_advantages`; gamma;
    estimator; max_samples (step_baseline).
    Returns: (S[T, N], P[T, N] = (eta - piece)^+), both in return units.
    Raises: KeyError for a name that is not a folded estimator (its config's domain makes
    that impossible from a TrainConfig).
    """
    p = torch.clamp(eta - piece, min=0.0)
    return FOLDED_ESTIMATORS[estimator](p, piece, step, since, eta, gamma, max_samples), p


class CVaRPPO(PPO):
    name = "cvar-ppo"
    #: the LagrangianTerm form the loss uses (CPPO: 'unclipped' or 'advantage')
    term_form: str | None = None

    def init_algorithm_state(self) -> None:
        # the config's domains and TrainConfig.validate() guarantee alpha, the Literal fields
        # and the estimator's rule between fields (a folded one needs cvar-ppo and segment)
        cfg = self.cfg
        self._alpha = float(cfg.risk.alpha)
        self.lcfg = replace(cfg.risk.lagrangian, lam_warmup_iters=warmup_iters(cfg))
        self.state = LagrangianState.initial(self.lcfg)
        if self.term_form is None:
            self.term_form = cfg.risk.lagrangian_form
        self.delta = float(cfg.risk.lagrangian_clip)
        self.estimator = cfg.risk.estimator

    @property
    def alpha(self) -> float:
        return self._alpha

    # -- returns ----------------------------------------------------------------------
    def dtilde(self, ro: Rollout, adv: Tensor, ret: Tensor) -> tuple[Tensor, Tensor]:
        """(samples[M], per_step[T, N]) of the return estimate the constraint uses."""
        if self.cfg.risk.dtilde == "gae_return":
            return ret.reshape(-1), ret
        return self.segment_dtilde(ro, self.cfg.ppo.gamma)

    def penalty_units(self, adv: Tensor) -> float | None:
        """adv.std() under penalty_scale='advantage_std' with normalised advantages, else None."""
        if self.cfg.risk.penalty_scale == "advantage_std" and self.cfg.ppo.normalize_advantage:
            return adv.std().item()
        return None

    def process_rollout(self, ro: Rollout, adv: Tensor, ret: Tensor) -> Processed:
        if self.estimator != "paper":
            return self.folded(ro, adv, ret)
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

    def folded(self, ro: Rollout, adv: Tensor, ret: Tensor) -> Processed:
        """The folded estimators: eta / lambda / beta on the pieces' advantages Delta, the
        advantage A - (lam/alpha) S in return units (normalised with it by the update)."""
        gamma = self.cfg.ppo.gamma
        done = ro.terminated | ro.truncated
        G = segment_returns(
            ro.rewards, ro.terminated, ro.truncated, ro.last_values, ro.final_values, gamma
        )
        piece, step, since, is_start = piece_advantages(G, ro.values, done)
        samples = piece[is_start]
        # centred on the batch's mean: the critic's bias (Delta's mean, which moves as the
        # critic learns) is no tail of the policy's; for the penalty this only moves eta's
        # origin, for a fixed target it makes the target one on the tail's gap below the mean
        center = samples.mean() if samples.numel() else torch.zeros(())
        piece, samples = piece - center, samples - center
        if not self.state.initialized and samples.numel():
            self.state = init_from_batch(self.state, samples, self._alpha, self.lcfg)
        logs = self.dtilde_logs(G[is_start])
        if samples.numel():
            logs["risk/piece_adv_mean"] = center.item()
            logs["risk/piece_adv_var"] = var(samples, self._alpha).item()
            logs["risk/piece_adv_cvar"] = cvar(samples, self._alpha).item()
        coef = self.state.lam / self._alpha
        if not self.state.initialized or coef == 0.0:
            # no constraint yet (or lambda = 0, e.g. the warm-up): exactly PPO's update
            logs["risk/penalty_mean"] = (
                0.0
                if not self.state.initialized
                else (torch.clamp(self.state.eta - piece, min=0.0).mean().item())
            )
            if coef == 0.0:
                logs["risk/grad_norm_ratio"] = 0.0
            return Processed(adv, ret, samples=samples, logs=logs)
        signal, raw = shortfall_signal(
            self.state.eta,
            piece,
            step,
            since,
            gamma,
            self.estimator,
            self.cfg.risk.baseline_samples,
        )
        logs["risk/penalty_mean"] = raw.mean().item()
        logs["risk/signal_mean"] = signal.mean().item()
        logs["risk/grad_norm_ratio"] = self.folded_ratio(ro, adv, signal, coef)
        return Processed(fold_penalty(adv, signal, coef), ret, samples=samples, logs=logs)

    def folded_ratio(self, ro: Rollout, adv: Tensor, signal: Tensor, coef: float) -> float:
        """:func:`riskloco.rl.losses.folded_grad_ratio` on a strided minibatch-sized subset
        of the rollout (no random draw: the update's RNG stream is untouched)."""
        B = adv.numel()
        stride = max(1, self.cfg.ppo.num_minibatches)
        idx = torch.arange(0, B, stride)
        return folded_grad_ratio(
            self.model,
            ro.obs.reshape(B, -1)[idx],
            ro.actions.reshape(B, -1)[idx],
            ro.log_probs.reshape(B)[idx],
            adv.reshape(B)[idx],
            signal.reshape(B)[idx],
            coef,
            self._actor_params,
        )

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
