"""The PPO loss as one pure function over a typed minibatch.

``ppo_loss(model, mb, spec) -> (loss, terms)``: the clipped surrogate, the value loss (clipped
MSE or quantile-Huber), the entropy bonus and the algorithm's extra term, each a pure function
of its inputs. Everything an algorithm adds reaches the loss explicitly: per-sample tensors in
:class:`Minibatch` (``penalty``, ``value_targets``), per-iteration scalars in :class:`LossSpec`
(``lagrangian``: the multiplier coefficient lam / alpha, the clip delta and the form).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Literal

import torch
from torch import Tensor

from riskloco.rl.networks import ActorCritic, gaussian_log_prob

__all__ = [
    "Minibatch",
    "LagrangianTerm",
    "LossSpec",
    "LossTerms",
    "clipped_surrogate",
    "clipped_value_loss",
    "quantile_huber_loss",
    "quantile_l1_loss",
    "lagrangian_loss",
    "fold_penalty",
    "gaussian_kl",
    "ppo_loss",
    "grad_norm_ratio",
    "folded_grad_ratio",
]


# --------------------------------------------------------------------------- batch and spec


@dataclass(frozen=True)
class Minibatch:
    """One minibatch (or the whole flattened batch) of B samples.

    obs[B, O], critic_obs[B, C]: the normalised network inputs seen at collection;
    actions[B, A]; old_log_probs[B], old_means[B, A]: the behaviour policy;
    advantages[B] (already normalised and, for CPPO-as-Ying, penalised); returns[B]: value
    targets in the critic's (normalised) units; old_value_out[B, K]: the critic's outputs at
    collection, critic units; penalty[B] (optional): the Lagrangian P per sample, in the units
    the loss uses; value_targets[B, M] (optional): quantile targets, critic units (DPPO);
    collected[B] (optional, bool): the samples the behaviour policy collected, False for
    the mirrored copies (``ppo.symmetry``), which the KL of the adaptive learning rate leaves
    out (None: all collected); kl_means[B, A] (optional): the means the KL of the adaptive
    learning rate is measured from (``ppo.overlap``: the policy the update starts at;
    None: old_means).
    """

    obs: Tensor
    critic_obs: Tensor
    actions: Tensor
    old_log_probs: Tensor
    old_means: Tensor
    advantages: Tensor
    returns: Tensor
    old_value_out: Tensor
    penalty: Tensor | None = None
    value_targets: Tensor | None = None
    collected: Tensor | None = None
    kl_means: Tensor | None = None

    @property
    def size(self) -> int:
        return int(self.advantages.shape[0])

    def select(self, idx: Tensor) -> Minibatch:
        """The samples at idx[b] (every tensor field indexed along its first axis)."""
        return Minibatch(
            **{
                f.name: None if getattr(self, f.name) is None else getattr(self, f.name)[idx]
                for f in fields(self)
            }
        )


@dataclass(frozen=True)
class LagrangianTerm:
    """The CVaR Lagrangian's per-iteration scalars.

    coef = lam / alpha (lam as it was when the batch was collected); delta: its clip;
    form: 'pessimistic' (PPO-consistent clip, default), 'literal' (Eq. (policy_update_ours)
    as printed), 'unclipped' (the paper's CPPO: (lam/alpha) mean(P r)), 'advantage' (Ying et
    al.'s CPPO: the penalty folded into the advantage, A - coef P, before PPO's clipped
    surrogate; the term is then the surrogate's change)."""

    coef: float
    delta: float = 0.2
    form: Literal["pessimistic", "literal", "unclipped", "advantage"] = "pessimistic"


@dataclass(frozen=True)
class LossSpec:
    """Everything ``ppo_loss`` needs besides the parameters and the batch.

    value_loss: 'mse' (clipped around old_value_out[:, 0] with value_clip) or 'quantile'
    (against value_targets at taus, no clip: quantile-Huber with kappa when quantile_loss is
    'huber', the quantile L1 loss when it is 'l1'). lagrangian: the extra CVaR term, or
    None."""

    clip: float = 0.2
    value_clip: float | None = 0.2
    value_coef: float = 1.0
    entropy_coef: float = 0.01
    value_loss: Literal["mse", "quantile"] = "mse"
    taus: Tensor | None = None
    kappa: float = 1.0
    quantile_loss: Literal["huber", "l1"] = "huber"
    lagrangian: LagrangianTerm | None = None

    def with_lagrangian(self, term: LagrangianTerm | None) -> LossSpec:
        return replace(self, lagrangian=term)


@dataclass(frozen=True)
class LossTerms:
    """The loss's parts (tensors with their graphs, for gradient diagnostics) and the
    quantities the update logs. surrogate, value, entropy, lagrangian (or None): [];
    ratio[B]; mean[B, A] and log_std[A] of the new policy."""

    surrogate: Tensor
    value: Tensor
    entropy: Tensor
    lagrangian: Tensor | None
    ratio: Tensor
    mean: Tensor
    log_std: Tensor

    def scalars(self) -> dict[str, float]:
        out = {
            "loss/surrogate": self.surrogate.item(),
            "loss/value": self.value.item(),
            "loss/entropy": self.entropy.item(),
            "loss/extra": 0.0 if self.lagrangian is None else self.lagrangian.item(),
        }
        if self.lagrangian is not None:
            out["loss/lagrangian"] = self.lagrangian.item()
        return out


# --------------------------------------------------------------------------- pure terms


def clipped_surrogate(ratio: Tensor, advantages: Tensor, clip: float) -> Tensor:
    """PPO clipped surrogate loss (to minimise).

    Args: ratio[B] = pi/pi_old, advantages[B], clip epsilon.
    Returns: [] = -mean(min(r A, clip(r, 1-eps, 1+eps) A)).
    """
    unclipped = ratio * advantages
    clipped = torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * advantages
    return -torch.min(unclipped, clipped).mean()


def clipped_value_loss(pred: Tensor, old: Tensor, target: Tensor, clip: float | None) -> Tensor:
    """Value loss, clipped around the rollout's prediction when ``clip`` is given.

    Args: pred[B], old[B], target[B] (same units); clip or None.
    Returns: [] = mean(max((pred - tgt)^2, (old + clip(pred - old, +-c) - tgt)^2)).
    """
    err = (pred - target).pow(2)
    if clip is None or clip <= 0:
        return err.mean()
    pred_c = old + torch.clamp(pred - old, -clip, clip)
    return torch.max(err, (pred_c - target).pow(2)).mean()


class _QuantileHuber(torch.autograd.Function):
    """Fused forward + analytic gradient (about 3x faster than autograd over the [B, K, M]
    pairwise tensor, and about a third of its memory)."""

    @staticmethod
    def forward(ctx, pred: Tensor, target: Tensor, taus: Tensor, kappa: float) -> Tensor:
        B, M = pred.shape[0], target.shape[1]
        u = target.unsqueeze(1) - pred.unsqueeze(2)  # [B, K, M]
        t = taus.view(1, -1, 1).to(u.dtype)
        w = torch.where(u < 0, 1 - t, t)  # |tau - 1{u < 0}|
        c = u.clamp(-kappa, kappa)  # L_kappa'(u)
        h = u.sub_(c, alpha=0.5).mul_(c)  # L_kappa(u) = c (u - c / 2), in u's storage
        scale = kappa * M * B
        loss = h.mul_(w).sum() / scale
        ctx.save_for_backward(c.mul_(w).sum(2).div_(-scale))  # dloss/dpred [B, K]
        return loss

    @staticmethod
    def backward(ctx, g: Tensor):
        (grad,) = ctx.saved_tensors
        return grad * g, None, None, None


def quantile_huber_loss(pred: Tensor, target: Tensor, taus: Tensor, kappa: float = 1.0) -> Tensor:
    """QR-DQN quantile-Huber loss.

    rho_tau(u) = |tau - 1{u < 0}| * L_kappa(u) / kappa, u = target_j - pred_i,
    L_kappa(u) = u^2 / 2 if |u| <= kappa else kappa (|u| - kappa / 2).

    Args: pred[B, K] at taus[K], target[B, M] target samples (treated as constants), kappa > 0.
    Returns: [] = mean_B sum_i mean_j rho_tau_i(u_ij); differentiable w.r.t. pred only.
    """
    return _QuantileHuber.apply(pred, target.detach(), taus, float(kappa))


class _QuantileL1(torch.autograd.Function):
    """The quantile L1 loss from the sorted targets: O(B (K + M) log M) instead of the
    pairwise O(B K M) (at K = M = 200 and B = 6144 the pairwise tensor is 1 GB)."""

    @staticmethod
    def forward(ctx, pred: Tensor, target: Tensor, taus: Tensor) -> Tensor:
        B, M = pred.shape[0], target.shape[1]
        ordered = bool((target[:, 1:] >= target[:, :-1]).all()) if M > 1 else True
        t_sorted = target if ordered else torch.sort(target, dim=1).values  # [B, M]
        # c[b, i] = #{j : target_j < pred_i} (ties count as not below, as 1{u < 0} does)
        c = torch.searchsorted(t_sorted, pred.contiguous(), right=False)  # [B, K]
        zero = torch.zeros(B, 1, dtype=target.dtype)
        csum = torch.cat([zero, t_sorted.cumsum(1)], 1)  # [B, M + 1] prefix sums
        below = torch.gather(csum, 1, c)  # sum of the targets below pred_i
        total = csum[:, -1:]
        tau = taus.view(1, -1).to(pred.dtype)
        cf = c.to(pred.dtype)
        # sum_j rho_tau(u_j), u_j = t_j - p: tau sum_j u_j - sum_{t_j < p} u_j
        s = tau * (total - M * pred) - (below - cf * pred)
        loss = s.sum() / (M * B)
        ctx.save_for_backward((cf / M - tau) / B)  # dloss/dpred [B, K]
        return loss

    @staticmethod
    def backward(ctx, g: Tensor):
        (grad,) = ctx.saved_tensors
        return grad * g, None, None


def quantile_l1_loss(pred: Tensor, target: Tensor, taus: Tensor) -> Tensor:
    """Quantile regression (L1) loss: rho_tau(u) = u (tau - 1{u < 0}), u = target_j - pred_i.

    Unlike the quantile-Huber loss it has no quadratic zone, so its minimiser is the quantile
    itself at any scale of the returns (the Huber loss learns expectile-like values where the
    targets' spread is below kappa, which pulls a tail toward the mean).

    Args: pred[B, K] at taus[K], target[B, M] target samples (treated as constants).
    Returns: [] = mean_B sum_i mean_j rho_tau_i(u_ij); differentiable w.r.t. pred only.
    """
    return _QuantileL1.apply(pred, target.detach(), taus)


def lagrangian_loss(ratio: Tensor, penalty: Tensor, term: LagrangianTerm) -> Tensor:
    """The CVaR Lagrangian term (to minimise). ratio[B], penalty[B] = P >= 0 -> [].

    pessimistic: A' = -coef P clipped like a PPO advantage with delta:
        -mean(min(r A', clip(r, 1 - delta, 1 + delta) A')) = coef mean(P max(r, 1 - delta));
    literal: coef mean(min(r P, g(delta, P))) = coef mean(P min(r, 1 + delta));
    unclipped: coef mean(P r).
    """
    if term.form == "pessimistic":
        adv = -term.coef * penalty
        clipped = torch.clamp(ratio, 1.0 - term.delta, 1.0 + term.delta)
        return -torch.min(ratio * adv, clipped * adv).mean()
    if term.form == "literal":
        return term.coef * (penalty * torch.clamp(ratio, max=1.0 + term.delta)).mean()
    if term.form == "unclipped":
        return term.coef * (penalty * ratio).mean()
    raise ValueError(
        f"Lagrangian form must be 'pessimistic', 'literal' or 'unclipped' for a separate term, "
        f"got {term.form!r}"
    )


def fold_penalty(advantages: Tensor, penalty: Tensor, coef: float) -> Tensor:
    """Ying et al.'s CPPO advantage: A - coef P. advantages[B], penalty[B] -> [B]."""
    return advantages - coef * penalty


def gaussian_kl(mean_old: Tensor, log_std_old: Tensor, mean: Tensor, log_std: Tensor) -> Tensor:
    """KL(old || new) of diagonal Gaussians, summed over actions.

    Args: mean_old[B, A], log_std_old[A], mean[B, A], log_std[A]. Returns [B].
    """
    var_old = torch.exp(2 * log_std_old)
    var = torch.exp(2 * log_std)
    kl = log_std - log_std_old + (var_old + (mean_old - mean).pow(2)) / (2 * var) - 0.5
    return kl.sum(-1)


# --------------------------------------------------------------------------- the loss


def ppo_loss(model: ActorCritic, mb: Minibatch, spec: LossSpec) -> tuple[Tensor, LossTerms]:
    """The full PPO loss of one minibatch (pure in the model's parameters and the batch).

    loss = surrogate + value_coef * value - entropy_coef * entropy (+ the Lagrangian term when
    spec.lagrangian is set with coef != 0; it needs mb.penalty; with form 'advantage' the term
    is clipped_surrogate(r, A - coef P) - clipped_surrogate(r, A), so the loss is PPO's on the
    penalised advantage).

    Args:
        model: the actor-critic (its parameters are the only state read).
        mb: the typed minibatch; spec: the loss's settings.
    Returns:
        (loss[], terms) with the parts kept differentiable.
    """
    mean = model.act_mean(mb.obs)
    log_std = model.log_std
    ratio = torch.exp(gaussian_log_prob(mb.actions, mean, log_std) - mb.old_log_probs)
    surr = clipped_surrogate(ratio, mb.advantages, spec.clip)
    v_out = model.critic_out(mb.critic_obs)
    if spec.value_loss == "mse":
        v_loss = clipped_value_loss(
            v_out[:, 0], mb.old_value_out[:, 0], mb.returns, spec.value_clip
        )
    elif spec.value_loss == "quantile":
        if mb.value_targets is None or spec.taus is None:
            raise ValueError("value_loss='quantile' needs mb.value_targets and spec.taus")
        if spec.quantile_loss == "l1":
            v_loss = quantile_l1_loss(v_out, mb.value_targets, spec.taus)
        else:
            v_loss = quantile_huber_loss(v_out, mb.value_targets, spec.taus, spec.kappa)
    else:
        raise ValueError(f"value_loss must be 'mse' or 'quantile', got {spec.value_loss!r}")
    ent = model.entropy()
    loss = surr + spec.value_coef * v_loss - spec.entropy_coef * ent
    lag = None
    if spec.lagrangian is not None and spec.lagrangian.coef != 0.0:
        if mb.penalty is None:
            raise ValueError("a Lagrangian term needs mb.penalty")
        if spec.lagrangian.form == "advantage":
            a = fold_penalty(mb.advantages, mb.penalty, spec.lagrangian.coef)
            lag = clipped_surrogate(ratio, a, spec.clip) - surr
        else:
            lag = lagrangian_loss(ratio, mb.penalty, spec.lagrangian)
        loss = loss + lag
    return loss, LossTerms(surr, v_loss, ent, lag, ratio, mean, log_std)


def grad_norm_ratio(term: Tensor, reference: Tensor, params: list[Tensor]) -> float:
    """||d term / d params|| / ||d reference / d params|| (graphs kept for the real backward).

    Used with the Lagrangian term and the clipped surrogate over the actor's parameters: the
    ratio says how strongly the constraint pushes the policy compared with the return.
    Returns nan when the reference gradient is zero.
    """
    g_t = torch.autograd.grad(term, params, retain_graph=True, allow_unused=True)
    g_r = torch.autograd.grad(reference, params, retain_graph=True, allow_unused=True)

    def norm(gs) -> float:
        sq = [g.pow(2).sum() for g in gs if g is not None]
        return torch.stack(sq).sum().sqrt().item() if sq else 0.0

    n_r = norm(g_r)
    return norm(g_t) / n_r if n_r > 0 else float("nan")


def folded_grad_ratio(
    model: ActorCritic,
    obs: Tensor,
    actions: Tensor,
    old_log_probs: Tensor,
    advantages: Tensor,
    signal: Tensor,
    coef: float,
    params: list[Tensor],
) -> float:
    """How hard a CVaR term folded into the advantage pushes the actor against the return:
    ||d mean(r coef S) / d params|| / ||d mean(r A) / d params|| with r = pi / pi_old.

    The folded estimators' counterpart of :func:`grad_norm_ratio` on the separate term:
    measured at the rollout's own policy (r = 1, where PPO's clip is inactive) before the
    advantage normalisation (a factor common to both parts), on the samples given.

    Args: obs[B, O] (normalised, as the actor saw them), actions[B, A], old_log_probs[B],
    advantages[B] the return's part A and signal[B] the CVaR part S of A - coef S (raw units);
    params: the actor's parameters. Returns a float (nan when the advantage's gradient is 0).
    """
    mean = model.act_mean(obs)
    ratio = torch.exp(gaussian_log_prob(actions, mean, model.log_std) - old_log_probs)
    term = (ratio * (coef * signal)).mean()
    reference = (ratio * advantages).mean()
    return grad_norm_ratio(term, reference, params)
