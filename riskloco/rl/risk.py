"""Tail-risk estimators and the CVaR Lagrangian state (pure functions).

Conventions: returns are rewards (higher is better), so the *lower* tail is the risky one.

* ``var(x, alpha)``  = inf{eta : P(X <= eta) >= alpha}, the lower alpha-quantile.
* ``cvar(x, alpha)`` = mean of the worst alpha-fraction of the empirical distribution, with the
  boundary sample carrying the fractional weight, so it equals the Rockafellar-Uryasev form
  ``sup_eta eta - E[(eta - X)^+] / alpha`` (``cvar_ru``) exactly on any sample.

The Lagrangian of Eq. (cvarunconstraint) keeps three scalars, eta (a learned VaR estimate),
lambda (the multiplier) and beta (the constraint level). Their updates follow Algorithm 1:

    grad_eta = -lam + lam / alpha * mean(1{D <= eta})                 Eq. (eta)
    grad_lam = beta - eta + mean((eta - D)^+) / alpha                 Eq. (lambda)
    eta  <- eta - lr_eta * grad_eta        (plain SGD, or Adam on eta as the authors do)
    lam  <- clamp(lam + lr_lam * grad_lam, 0, lam_max)   (grad_lam taken at the new eta:
                                                          Algorithm 1 updates eta first)
    beta <- w * VaR_alpha(D) + (1 - w) * beta            Eq. (beta), w = 0.3
                                  (beta_mode='fixed': a fixed target instead, docs/risk.md)

Note that Eq. (eta) scales eta's gradient by lambda, so eta does not move while lambda = 0
(e.g. during the warm-up); ``eta_grad="unscaled"`` drops that factor (eta then always tracks
VaR_alpha) and is offered as an option only.

Scale (``LagrangianConfig.scale``, docs/risk.md): with ``"dtilde_std"`` (default) eta's step and
lambda's gradient are taken in units of s = std(D) of the batch, so the updates do not depend
on the reward scale: eta moves by about lr_eta * s per iteration (Adam's step is unit-free) and
grad_lam is divided by s. ``"none"`` keeps them in raw return units (an ablation: the
updates then depend on the reward scale).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Annotated, Literal

import torch
from torch import Tensor

from riskloco.domains import Checked, Each, Int, Maybe, Real, check_value

__all__ = [
    "check_alpha",
    "var",
    "cvar",
    "cvar_ru",
    "tail_count",
    "MONITOR_ALPHAS",
    "monitor_logs",
    "LagrangianConfig",
    "LagrangianState",
    "lagrangian_grads",
    "update_eta",
    "update_lambda",
    "update_beta",
    "init_from_batch",
    "initial_beta",
    "dtilde_spread",
    "update_spread",
    "lagrangian_step",
]


#: the domain of a risk level (a config field's or a flag's): (0, 1]
ALPHA = Real(0.0, 1.0, lo_open=True)


def check_alpha(alpha: float, label: str = "alpha") -> float:
    """``alpha`` as a float, or :class:`~riskloco.domains.DomainError` (a ``ValueError``)
    naming ``label`` unless it is in :data:`ALPHA`, the one rule of a risk level. Called where
    a level enters without a config that declared its domain (the pure estimators below, a
    library caller's list); code fed from a checked config does not call it again."""
    check_value(label, ALPHA, alpha)
    return float(alpha)


def tail_count(n: int, alpha: float) -> int:
    """k = ceil(alpha * n), at least 1, robust to float noise (0.3 * 10 -> 3, not 4)."""
    return max(1, min(n, math.ceil(round(alpha * n, 9))))


def var(samples: Tensor, alpha: float) -> Tensor:
    """Lower-tail Value-at-Risk of an empirical sample.

    Args:
        samples: [N] returns.
        alpha: risk level in (0, 1].
    Returns:
        [] tensor, inf{eta : (1/N) #{x_i <= eta} >= alpha} = x_(ceil(alpha N)) (1-based order
        statistic).
    """
    alpha = check_alpha(alpha)
    x = samples.reshape(-1)
    if x.numel() == 0:
        raise ValueError("var() of an empty sample")
    k = tail_count(x.numel(), alpha)
    return torch.kthvalue(x, k).values


def cvar(samples: Tensor, alpha: float) -> Tensor:
    """Lower-tail Conditional Value-at-Risk (sorted-tail form).

    CVaR_alpha = (1 / alpha) * [ sum_{i < k} x_(i) / N + (alpha - (k - 1) / N) * x_(k) ],
    k = ceil(alpha N): the worst floor-ish part at weight 1/N, the boundary sample at the
    remaining fractional weight. Equals ``cvar_ru`` exactly; alpha = 1 gives the mean.

    Args:
        samples: [N] returns.
        alpha: risk level in (0, 1].
    Returns:
        [] tensor.
    """
    alpha = check_alpha(alpha)
    x = samples.reshape(-1)
    n = x.numel()
    if n == 0:
        raise ValueError("cvar() of an empty sample")
    k = tail_count(n, alpha)
    xs = torch.sort(x).values[:k]
    head = xs[: k - 1].sum() / n
    frac = alpha - (k - 1) / n
    return (head + frac * xs[k - 1]) / alpha


def cvar_ru(samples: Tensor, alpha: float, eta: Tensor | float | None = None) -> Tensor:
    """Rockafellar-Uryasev form: eta - mean((eta - x)^+) / alpha.

    With ``eta=None`` the supremum over eta is taken (attained at eta = VaR_alpha), giving
    CVaR_alpha; with a given eta it is the RU objective at that eta (a lower bound on CVaR).

    Args:
        samples: [N] returns.
        alpha: risk level in (0, 1].
        eta: optional [] threshold.
    Returns:
        [] tensor.
    """
    alpha = check_alpha(alpha)
    x = samples.reshape(-1)
    e = var(x, alpha) if eta is None else torch.as_tensor(eta, dtype=x.dtype)
    return e - torch.clamp(e - x, min=0.0).mean() / alpha


#: fixed CVaR levels of the monitoring D~ logged by every algorithm (risk/dtilde_cvar_<a>)
MONITOR_ALPHAS: tuple[float, ...] = (0.05, 0.25)


def monitor_logs(samples: Tensor) -> dict[str, float]:
    """CVaR of the monitoring D~ at the fixed levels MONITOR_ALPHAS. samples[M] -> logs."""
    if samples.numel() == 0:
        return {}
    d = samples.detach().reshape(-1).double()
    return {f"risk/dtilde_cvar_{a:g}": cvar(d, a).item() for a in MONITOR_ALPHAS}


# --------------------------------------------------------------------------- Lagrangian


@dataclass(frozen=True)
class LagrangianConfig(Checked):
    """Hyper-parameters of the eta / lambda / beta updates (Algorithm 1)."""

    lr_eta: Annotated[float, Real(0.0, math.inf, lo_open=True)] = 0.3
    """step size on eta (Adam's lr or the SGD step); with scale='dtilde_std' in units of the
    spread std(D~) of the batch (eta moves up to about lr_eta * std(D~) per iteration; 0.3
    keeps the share of D~ <= eta within about 0.03 of alpha on Go2 while returns rise, 0.15
    lags, docs/risk.md). With scale='none' a raw step in return units."""
    eta_optimizer: Literal["adam", "sgd"] = "adam"
    """the authors use Adam on eta."""
    eta_grad: Literal["paper", "unscaled"] = "paper"
    """'paper': Eq. (eta), scaled by lambda; 'unscaled': -1 + mean(1{D<=eta})/alpha."""
    lr_lam: Annotated[float, Real(0.0, math.inf)] = 0.02
    """ascent step on lambda; with scale='dtilde_std' it multiplies grad_lam / std(D~), so
    lambda ramps to lam_max in about lam_max / (lr_lam (VaR - CVaR) / std) iterations
    (docs/risk.md)."""
    lam_max: Annotated[float, Real(0.0, math.inf)] = 0.25
    """upper clamp of lambda (the authors' public default 0.25). With the paper's beta schedule
    lambda ends at lam_max (docs/risk.md), so lam_max is the weight of CVaR_alpha in the
    objective mean + lam_max * CVaR_alpha: the knob of the constraint's strength."""
    lam_warmup_iters: Annotated[int | None, Maybe(Int(0, 10**9))] = None
    """lambda is held at 0 for this many iterations (no Lagrangian term in them, whatever
    lam_init: the update is PPO's), while eta and beta are set to VaR_alpha of each batch so the
    constraint starts from a current threshold; lambda then ascends from 0. None: the task's
    default, 150 iterations on the Go2 (3.7M env steps at 1024 envs, about when PPO first walks
    here; without a warm-up the constraint, active from the first iteration, had not let
    CVaR-PPO walk by 4.9M steps: docs/risk.md) and 0 on the synthetic envs. The authors'
    public code also holds lambda at 0 during a warm-up."""
    scale: Literal["dtilde_std", "none"] = "dtilde_std"
    """'dtilde_std': eta's step and lambda's gradient in units of s, a running std(D~)
    (independent of the reward scale; default); 'none': raw return units (an ablation)."""
    spread_ema: Annotated[float, Real(0.0, 1.0, lo_open=True)] = 0.3
    """weight of the batch's std(D~) in the running spread s <- w std + (1 - w) s. A running
    value, not the batch's own std: when a batch degenerates (e.g. every episode takes the same
    safe branch, std ~ 0) s decays instead of collapsing or jumping, so eta does not leap."""
    beta_ema: Annotated[float, Real(0.0, 1.0, lo_open=True)] = 0.3
    """weight of the new VaR in beta <- w VaR + (1 - w) beta (Eq. beta)."""
    init_from_first_batch: bool = True
    """set eta and beta to VaR_alpha of the first batch (the paper leaves the start open)."""
    eta_init: Annotated[float, Real()] = 0.0
    """starting eta (VaR estimate) when init_from_first_batch is off."""
    beta_init: Annotated[float, Real()] = 0.0
    """starting beta (constraint level) when init_from_first_batch is off."""
    lam_init: Annotated[float, Real(0.0, math.inf)] = 0.0
    """starting lambda (the multiplier)."""
    adam_betas: Annotated[tuple[float, float], Each(Real(0.0, 1.0, hi_open=True), n=2)] = (
        0.9,
        0.999,
    )
    """Adam's moment decays for eta."""
    adam_eps: Annotated[float, Real(0.0, 1.0, lo_open=True)] = 1e-8
    """Adam's epsilon for eta."""
    beta_mode: Literal["var_ema", "fixed"] = "var_ema"
    """the constraint level beta. 'var_ema' (the paper, default): beta <- w VaR + (1 - w) beta
    (Eq. beta); since VaR >= CVaR, grad_lam > 0 whenever D~ is stationary and lambda ends at
    lam_max. 'fixed': a fixed target CVaR_alpha(D~) >= beta, set once when the constraint
    starts (init_from_first_batch: CVaR_alpha of that batch + target_margin * std; otherwise
    beta_init) and never moved, so lambda rises only while the tail is below the target and
    falls back to 0 once it is above (docs/risk.md, 'The multiplier')."""
    target_margin: Annotated[float, Real(-100.0, 100.0)] = 0.0
    """beta_mode='fixed' with init_from_first_batch: the target is CVaR_alpha(D~) of the first
    constrained batch plus this many std(D~) of that batch (0: the tail must not get worse than
    where the constraint found it; > 0: it must improve by that much)."""


@dataclass(frozen=True)
class LagrangianState:
    """eta (VaR estimate), lam (multiplier), beta (constraint level) and eta's Adam moments."""

    eta: float = 0.0
    lam: float = 0.0
    beta: float = 0.0
    eta_m: float = 0.0
    eta_v: float = 0.0
    eta_t: int = 0
    initialized: bool = False
    spread: float = 0.0
    """running std(D~), the unit of the scaled updates (0: not yet set)."""

    def to_dict(self) -> dict[str, float | int | bool]:
        return {
            "eta": self.eta,
            "lam": self.lam,
            "beta": self.beta,
            "eta_m": self.eta_m,
            "eta_v": self.eta_v,
            "eta_t": self.eta_t,
            "initialized": self.initialized,
            "spread": self.spread,
        }

    @staticmethod
    def from_dict(d: dict) -> LagrangianState:
        return LagrangianState(
            eta=float(d["eta"]),
            lam=float(d["lam"]),
            beta=float(d["beta"]),
            eta_m=float(d.get("eta_m", 0.0)),
            eta_v=float(d.get("eta_v", 0.0)),
            eta_t=int(d.get("eta_t", 0)),
            initialized=bool(d.get("initialized", True)),
            spread=float(d.get("spread", 0.0)),
        )

    @staticmethod
    def initial(cfg: LagrangianConfig) -> LagrangianState:
        """The start: eta_init, beta_init and lam_init (0 while a warm-up holds lambda)."""
        lam = 0.0 if (cfg.lam_warmup_iters or 0) > 0 else cfg.lam_init
        return LagrangianState(eta=cfg.eta_init, lam=lam, beta=cfg.beta_init)


def lagrangian_grads(
    returns: Tensor, eta: float, lam: float, beta: float, alpha: float
) -> tuple[float, float]:
    """Gradients of L w.r.t. eta and lambda, Eqs. (eta) and (lambda).

    Args:
        returns: [N] samples of D (D~ in CVaR-PPO).
        eta, lam, beta: current scalars; alpha: risk level in (0, 1] (the config's ALPHA).
    Returns:
        (grad_eta, grad_lam) as floats:
        grad_eta = -lam + lam/alpha * mean(1{D <= eta});
        grad_lam = beta - eta + mean((eta - D)^+) / alpha.
    """
    d = returns.reshape(-1)
    below = (d <= eta).float().mean().item()
    shortfall = torch.clamp(eta - d, min=0.0).mean().item()
    g_eta = -lam + lam / alpha * below
    g_lam = beta - eta + shortfall / alpha
    return g_eta, g_lam


def update_eta(state: LagrangianState, grad_eta: float, cfg: LagrangianConfig) -> LagrangianState:
    """One descent step on eta (SGD or Adam). Pure: returns a new state."""
    if cfg.eta_optimizer == "sgd":
        return replace(state, eta=state.eta - cfg.lr_eta * grad_eta)
    if cfg.eta_optimizer != "adam":
        raise ValueError(f"eta_optimizer must be 'adam' or 'sgd', got {cfg.eta_optimizer!r}")
    b1, b2 = cfg.adam_betas
    t = state.eta_t + 1
    m = b1 * state.eta_m + (1 - b1) * grad_eta
    v = b2 * state.eta_v + (1 - b2) * grad_eta * grad_eta
    m_hat = m / (1 - b1**t)
    v_hat = v / (1 - b2**t)
    step = cfg.lr_eta * m_hat / (math.sqrt(v_hat) + cfg.adam_eps)
    return replace(state, eta=state.eta - step, eta_m=m, eta_v=v, eta_t=t)


def update_lambda(
    state: LagrangianState, grad_lam: float, cfg: LagrangianConfig, iteration: int
) -> LagrangianState:
    """Projected ascent on lambda: clamp(lam + lr_lam * grad, 0, lam_max); 0 during warm-up."""
    if iteration < (cfg.lam_warmup_iters or 0):
        return replace(state, lam=0.0)
    lam = min(max(state.lam + cfg.lr_lam * grad_lam, 0.0), cfg.lam_max)
    return replace(state, lam=lam)


def update_beta(state: LagrangianState, var_alpha: float, cfg: LagrangianConfig) -> LagrangianState:
    """Eq. (beta): beta <- w VaR_alpha + (1 - w) beta; beta_mode='fixed' leaves beta alone."""
    if cfg.beta_mode == "fixed":
        return state
    if cfg.beta_mode != "var_ema":
        raise ValueError(f"beta_mode must be 'var_ema' or 'fixed', got {cfg.beta_mode!r}")
    return replace(state, beta=cfg.beta_ema * var_alpha + (1 - cfg.beta_ema) * state.beta)


def initial_beta(returns: Tensor, alpha: float, cfg: LagrangianConfig) -> float:
    """The constraint level a batch sets when the constraint starts (init_from_first_batch):
    'var_ema': VaR_alpha(D); 'fixed': CVaR_alpha(D) + target_margin * std(D).

    Args: returns[N] the batch's samples; alpha; cfg. Returns a float.
    """
    d = returns.detach().reshape(-1).float()
    if cfg.beta_mode == "var_ema":
        return var(d, alpha).item()
    if cfg.beta_mode != "fixed":
        raise ValueError(f"beta_mode must be 'var_ema' or 'fixed', got {cfg.beta_mode!r}")
    return cvar(d, alpha).item() + cfg.target_margin * dtilde_spread(d)


def init_from_batch(
    state: LagrangianState, returns: Tensor, alpha: float, cfg: LagrangianConfig
) -> LagrangianState:
    """Mark the state initialised; with cfg.init_from_first_batch set eta = beta = VaR_alpha."""
    if state.initialized:
        return state
    state = replace(state, initialized=True)
    if cfg.init_from_first_batch:
        v = var(returns.detach().reshape(-1).float(), alpha).item()
        b = v if cfg.beta_mode == "var_ema" else initial_beta(returns, alpha, cfg)
        state = replace(state, eta=v, beta=b)
    return state


def dtilde_spread(returns: Tensor) -> float:
    """std(D) of a batch of returns (unbiased); 0.0 when undefined (N < 2) or not finite.

    Args: returns[N]. Returns a float >= 0.
    """
    d = returns.detach().reshape(-1).double()
    if d.numel() < 2:
        return 0.0
    s = d.std().item()
    return s if math.isfinite(s) else 0.0


def update_spread(spread: float, batch_std: float, w: float) -> float:
    """Running spread s <- w batch_std + (1 - w) s; the first positive batch_std sets it
    (0.0 stays 0.0, "not set", while every batch is degenerate)."""
    if not (math.isfinite(spread) and spread > 0.0):
        return batch_std if batch_std > 1e-12 else 0.0
    return w * batch_std + (1.0 - w) * spread


def lagrangian_step(
    state: LagrangianState,
    returns: Tensor,
    alpha: float,
    cfg: LagrangianConfig,
    iteration: int,
) -> tuple[LagrangianState, dict[str, float]]:
    """The per-iteration update of Algorithm 1 (lines 5, 7, 8, 9) on a batch of returns.

    Order: (first batch only: eta, beta <- VaR if cfg.init_from_first_batch); eta step with
    grad_eta at (eta, lam); lambda step with grad_lam at the *new* eta; clamp; beta EMA.
    With cfg.scale = 'dtilde_std' eta's step is multiplied by s and grad_lam divided by s, s
    the running std(D) (:func:`update_spread`, updated with this batch first); 'none' leaves
    both in return units.

    Args:
        state: current state.
        returns: [N] return samples of this iteration.
        alpha: risk level; cfg: hyper-parameters; iteration: 0-based iteration (warm-up).
    Returns:
        (new_state, logs): logs hold grad_eta, grad_lambda (as applied, i.e. divided by s under
        'dtilde_std'), grad_lambda_raw (return units), var, cvar, mean, spread (s) and
        share_below_eta = mean(1{D <= eta}) at the eta the batch was evaluated at (the one
        the penalty used; it tracks alpha when eta tracks VaR_alpha).
    """
    d = returns.detach().reshape(-1).float()
    v = var(d, alpha).item()
    state = init_from_batch(state, d, alpha, cfg)
    if cfg.scale == "dtilde_std":
        state = replace(state, spread=update_spread(state.spread, dtilde_spread(d), cfg.spread_ema))
        s = state.spread if state.spread > 0.0 else 1.0  # raw units until a batch has spread
    elif cfg.scale == "none":
        s = 1.0
    else:
        raise ValueError(f"scale must be 'dtilde_std' or 'none', got {cfg.scale!r}")
    share = (d <= state.eta).float().mean().item()
    if iteration < (cfg.lam_warmup_iters or 0):
        # warm-up: no constraint yet; eta and beta are this batch's VaR (eta's Adam restarts
        # afterwards), so the first constrained update starts from a current threshold, as a
        # run whose first batch came at the end of the warm-up (init_from_first_batch)
        b = v if cfg.beta_mode == "var_ema" else _warmup_beta(state, d, alpha, cfg)
        state = replace(state, eta=v, beta=b, lam=0.0, eta_m=0.0, eta_v=0.0, eta_t=0)
        g_lam_raw = lagrangian_grads(d, v, 0.0, b, alpha)[1]
        return state, _step_logs(d, alpha, 0.0, 0.0, g_lam_raw, v, s, share)
    g_eta, _ = lagrangian_grads(d, state.eta, state.lam, state.beta, alpha)
    if cfg.eta_grad == "unscaled":
        g_eta = -1.0 + share / alpha
    elif cfg.eta_grad != "paper":
        raise ValueError(f"eta_grad must be 'paper' or 'unscaled', got {cfg.eta_grad!r}")
    state = update_eta(state, g_eta, replace(cfg, lr_eta=cfg.lr_eta * s))
    _, g_lam_raw = lagrangian_grads(d, state.eta, state.lam, state.beta, alpha)
    g_lam = g_lam_raw / s
    state = update_lambda(state, g_lam, cfg, iteration)
    state = update_beta(state, v, cfg)
    return state, _step_logs(d, alpha, g_eta, g_lam, g_lam_raw, v, s, share)


def _warmup_beta(state: LagrangianState, d: Tensor, alpha: float, cfg: LagrangianConfig) -> float:
    """beta during the warm-up under beta_mode='fixed': the target the batch would set
    (init_from_first_batch), else the configured one (beta_init, kept)."""
    return initial_beta(d, alpha, cfg) if cfg.init_from_first_batch else state.beta


def _step_logs(
    d: Tensor,
    alpha: float,
    g_eta: float,
    g_lam: float,
    g_lam_raw: float,
    v: float,
    s: float,
    share: float,
) -> dict[str, float]:
    """The logs of :func:`lagrangian_step` for a batch d[N]."""
    return {
        "grad_eta": g_eta,
        "grad_lambda": g_lam,
        "grad_lambda_raw": g_lam_raw,
        "var": v,
        "cvar": cvar(d, alpha).item(),
        "mean": d.mean().item(),
        "spread": s,
        "share_below_eta": share,
    }
