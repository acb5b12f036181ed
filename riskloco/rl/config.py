"""Training configuration: one frozen dataclass per component (tyro-friendly).

Defaults follow the authors' public configuration (PAPER-NOTES.md): 24-step rollouts,
5 epochs x 4 minibatches, gamma 0.99, GAE lambda 0.95, lr 1e-3 with a KL-adaptive schedule
(target 0.01), ratio clip 0.2, value clip 0.2, entropy 0.01, grad-norm 1.0, running
standardisation of observations and values, [128, 128, 128] ELU networks
(``--policy.hidden-dims 256 256 256`` gives the paper's size).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Literal

from riskloco.rl.risk import LagrangianConfig

__all__ = [
    "ALGORITHMS",
    "EnvConfig",
    "PolicyConfig",
    "PPOConfig",
    "RiskConfig",
    "CappedConfig",
    "DPPOConfig",
    "RunnerConfig",
    "TrainConfig",
    "config_to_dict",
    "config_from_dict",
]

ALGORITHMS = ("ppo", "cvar-ppo", "cppo", "capped-ppo", "dppo")
AlgoName = Literal["ppo", "cvar-ppo", "cppo", "capped-ppo", "dppo"]


@dataclass(frozen=True)
class EnvConfig:
    """Which batched env to train on."""

    id: str = "riskloco/Go2Velocity-v0"
    """a riskloco id (riskloco/Go2Velocity-v0, riskloco/Tiny-v0, riskloco/RiskChoice-v0) or
    any gymnasium id with Box spaces (wrapped by riskloco.envs.gym_compat)."""
    num_envs: int = 2048
    kwargs: dict[str, Any] = field(default_factory=dict)
    """extra keyword arguments for the env constructor."""


@dataclass(frozen=True)
class PolicyConfig:
    """MLP actor and critic; state-independent learned log-std."""

    hidden_dims: tuple[int, ...] = (128, 128, 128)
    """actor hidden sizes (and the critic's unless critic_hidden_dims is set)."""
    critic_hidden_dims: tuple[int, ...] | None = None
    activation: Literal["elu", "relu", "tanh", "silu"] = "elu"
    init_std: float = 1.0

    @property
    def critic_dims(self) -> tuple[int, ...]:
        return self.hidden_dims if self.critic_hidden_dims is None else self.critic_hidden_dims


@dataclass(frozen=True)
class PPOConfig:
    """The shared PPO core."""

    num_steps: int = 24
    """rollout length T per iteration."""
    num_epochs: int = 5
    num_minibatches: int = 4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    learning_rate: float = 1e-3
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    desired_kl: float = 0.01
    lr_factor: float = 1.5
    lr_min: float = 1e-5
    lr_max: float = 1e-2
    clip_param: float = 0.2
    value_clip: float | None = 0.2
    """clip of the value loss around the rollout's prediction; None disables."""
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.01
    max_grad_norm: float = 1.0
    normalize_obs: bool = True
    normalize_value: bool = True
    normalize_advantage: bool = True


@dataclass(frozen=True)
class RiskConfig:
    """Risk level and the CVaR Lagrangian (cvar-ppo, cppo; alpha also for capped-ppo, dppo)."""

    alpha: float = 0.25
    """CVaR level in (0, 1]; alpha = 1 is risk neutral."""
    lagrangian_clip: float = 0.2
    """clip delta of the Lagrangian term (distinct from the bandit's confidence delta)."""
    lagrangian_form: Literal["pessimistic", "literal"] = "pessimistic"
    """'pessimistic': (lam/alpha) mean(P max(r, 1-delta)) (PPO-consistent, default);
    'literal': (lam/alpha) mean(min(r P, g(delta, P))) = P min(r, 1+delta), Eq.
    (policy_update_ours) as printed, kept for ablation."""
    penalty_scale: Literal["none", "advantage_std"] = "none"
    """'advantage_std' divides P by the std of the raw advantages, the factor advantage
    normalisation applies to the PPO term, so both terms keep the Lagrangian's relative weight;
    'none' leaves P in return units (the paper's Eq. as printed; default). Experimental: on
    riskloco/RiskChoice-v0 at lam_max 0.25 'advantage_std' weakens the term enough that the
    risky branch wins."""
    dtilde: Literal["segment", "gae_return"] = "segment"
    """'segment': Eq. (bootstrap) per env per rollout piece; 'gae_return': the per-step GAE
    return (the authors' public code)."""
    lagrangian: LagrangianConfig = field(default_factory=LagrangianConfig)


@dataclass(frozen=True)
class CappedConfig:
    """Return-capped PPO (Mead et al. 2025)."""

    tau: float = 0.2
    """cap step C += tau (q_alpha - C) after each batch."""
    cap_init: float | None = None
    """initial cap; None: the alpha-quantile of the first completed returns (no cap before)."""


@dataclass(frozen=True)
class DPPOConfig:
    """Distributional PPO with a quantile critic."""

    num_quantiles: int = 32
    sr_lambda: float = 0.95
    """SR(lambda) mixing probability."""
    kappa: float = 1.0
    """quantile-Huber threshold."""


@dataclass(frozen=True)
class RunnerConfig:
    """Loop, logging and checkpoints."""

    max_iterations: int = 1250
    """total PPO iterations (a resumed run continues up to this count)."""
    save_interval: int = 50
    log_dir: str = "runs"
    run_name: str | None = None
    """run folder name under log_dir; default {algo}_a{alpha}_s{seed}_{time}."""
    resume: str | None = None
    """checkpoint to resume from (continues its iteration counter, lr, normalisers, risk state
    and RNG; writes into the checkpoint's run folder unless run_name is given)."""
    num_threads: int = 1
    """torch intra-op threads (0 keeps torch's default). 1 by default: on a 2-core machine
    shared with other processes, 2 OpenMP threads made the update 4-14x slower (measured);
    try 2 only when the machine is otherwise idle."""
    progress: bool = True
    tensorboard: bool = True
    keep_checkpoints: int = 0
    """keep only the newest K numbered checkpoints (0 keeps all)."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs; dumped as config.json beside every run."""

    algo: AlgoName = "cvar-ppo"
    seed: int = 0
    env: EnvConfig = field(default_factory=EnvConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    risk: RiskConfig = field(default_factory=RiskConfig)
    capped: CappedConfig = field(default_factory=CappedConfig)
    dppo: DPPOConfig = field(default_factory=DPPOConfig)
    runner: RunnerConfig = field(default_factory=RunnerConfig)

    @property
    def alpha(self) -> float:
        """The policy's risk level (1.0 for plain PPO)."""
        return 1.0 if self.algo == "ppo" else self.risk.alpha

    @property
    def batch_size(self) -> int:
        return self.ppo.num_steps * self.env.num_envs


def config_to_dict(cfg: Any) -> Any:
    """Dataclass tree -> JSON-friendly dict (tuples become lists)."""
    if dataclasses.is_dataclass(cfg):
        return {f.name: config_to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, tuple | list):
        return [config_to_dict(v) for v in cfg]
    if isinstance(cfg, dict):
        return {k: config_to_dict(v) for k, v in cfg.items()}
    return cfg


def _build(tp: Any, value: Any) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) and isinstance(value, dict):
        hints = typing.get_type_hints(tp)
        kw = {}
        names = {f.name for f in dataclasses.fields(tp)}
        for k, v in value.items():
            if k in names:
                kw[k] = _build(hints[k], v)
        return tp(**kw)
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None
        for arg in typing.get_args(tp):
            if arg is type(None):
                continue
            try:
                return _build(arg, value)
            except Exception:  # noqa: BLE001
                continue
        return value
    if origin is tuple and isinstance(value, list | tuple):
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], v) for v in value)
        return tuple(_build(a, v) for a, v in zip(args, value))
    return value


def config_from_dict(d: dict) -> TrainConfig:
    """Inverse of config_to_dict for TrainConfig (unknown keys are ignored)."""
    return _build(TrainConfig, d)
