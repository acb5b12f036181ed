"""Training configuration: one frozen dataclass per component (tyro-friendly).

Defaults follow the authors' public configuration (PAPER-NOTES.md): 24-step rollouts,
5 epochs x 4 minibatches, gamma 0.99, GAE lambda 0.95, lr 1e-3 with a KL-adaptive schedule
(target 0.01), ratio clip 0.2, value clip 0.2, entropy 0.01, grad-norm 1.0, running
standardisation of observations and values, [128, 128, 128] ELU networks
(``--policy.hidden-dims 256 256 256`` gives the paper's size).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import types
import typing
from dataclasses import dataclass, field, replace
from typing import Annotated, Any, Literal, Union

import tyro

from riskloco.domains import (
    SEED,
    Checked,
    DomainError,
    Each,
    FolderName,
    Int,
    Maybe,
    Pair,
    Real,
    check_tree,
)
from riskloco.envs.config import Go2EnvConfig, RobotEnvConfig
from riskloco.envs.gym_config import GymEnvConfig
from riskloco.envs.tasks import get_task, tasks
from riskloco.envs.tiny import RiskChoiceEnvConfig, TinyEnvConfig
from riskloco.paths import Checkpoint, OutputDir
from riskloco.rl.risk import ALPHA, LagrangianConfig
from riskloco.sim.config import DEVICE

__all__ = [
    "ALGORITHMS",
    "EnvConfig",
    "ENV_CONFIGS",
    "Go2EnvConfig",
    "TinyEnvConfig",
    "RiskChoiceEnvConfig",
    "GymEnvConfig",
    "env_config",
    "policy_alpha",
    "config_hash",
    "shaping_dict",
    "warmup_iters",
    "GO2_WARMUP_ITERS",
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

ALGORITHMS = ("ppo", "cvar-ppo", "cppo", "capped-ppo", "dppo", "alpha-dppo")
AlgoName = Literal["ppo", "cvar-ppo", "cppo", "capped-ppo", "dppo", "alpha-dppo"]
#: the algorithms whose update reads nothing the next rollout writes (--ppo.overlap)
OVERLAP_ALGORITHMS = ("ppo", "cvar-ppo", "dppo")


#: upper bounds that catch typos (1e23 steps) before any work starts
MAX_TOTAL_STEPS = 10**13
MAX_NUM_ENVS = 1 << 16
NUM_ENVS = Int(1, MAX_NUM_ENVS)
POSITIVE = Real(0.0, math.inf, lo_open=True)
NON_NEGATIVE = Real(0.0, math.inf)


def policy_alpha(algo: str, alpha: float) -> float:
    """The risk level a policy trained by ``algo`` at ``alpha`` has: PPO is risk neutral
    (alpha = 1) whatever ``alpha`` says. The one place this rule lives."""
    return 1.0 if algo == "ppo" else float(alpha)


# -- the env to train on: a tagged union, one typed config per task ---------------------------
# The configs live beside their envs (riskloco.envs); the task registry (riskloco.envs.tasks)
# names them, and every table below is derived from it.


def _env_union() -> Any:
    members = [
        Annotated[t.config_class, tyro.conf.subcommand(t.name)]
        for t in tasks()
        if t.config_class is not None
    ]
    members.append(Annotated[GymEnvConfig, tyro.conf.subcommand("gym")])
    return Union[tuple(members)]  # noqa: UP007  (tyro reads the subcommand names from it)


#: the union TrainConfig.env takes; on the command line one subcommand per task
#: (``riskloco train env:tiny --env.num-envs 16``; env:go2 is the default)
EnvConfig = _env_union()

#: task id -> its config class (any other id is a GymEnvConfig)
ENV_CONFIGS: dict[str, type] = {t.id: t.config_class for t in tasks() if t.config_class is not None}
ENV_SUBCOMMANDS: dict[type, str] = {
    **{t.config_class: t.name for t in tasks() if t.config_class is not None},
    GymEnvConfig: "gym",
}
_ENV_TYPES = tuple(ENV_SUBCOMMANDS)


def env_config(env_id: str, **fields: Any) -> Any:
    """The typed env config for ``env_id`` (a task id or a gymnasium id) with ``fields``
    set, e.g. ``env_config("riskloco/Tiny-v0", num_envs=8)``. Unknown fields are an error
    naming the allowed ones."""
    if env_id.startswith("riskloco/") and env_id not in ENV_CONFIGS:
        raise ValueError(f"unknown riskloco env {env_id!r}; known: {', '.join(ENV_CONFIGS)}")
    if env_id in ENV_CONFIGS:
        return get_task(env_id).config(**fields)
    names = {f.name for f in dataclasses.fields(GymEnvConfig)}
    bad = sorted(set(fields) - names)
    if bad:
        raise ValueError(
            f"{env_id}: unknown env setting(s) {', '.join(bad)}; allowed: {', '.join(sorted(names))}"
        )
    return GymEnvConfig(**{"id": env_id, **fields})


_DIMS = Each(Int(1, 1 << 16), min_len=1, max_len=16)


@dataclass(frozen=True)
class PolicyConfig(Checked):
    """MLP actor and critic; state-independent learned log-std."""

    hidden_dims: Annotated[tuple[int, ...], _DIMS] = (128, 128, 128)
    """actor hidden sizes (and the critic's unless critic_hidden_dims is set)."""
    critic_hidden_dims: Annotated[tuple[int, ...] | None, Maybe(_DIMS)] = None
    """critic hidden sizes; None: the actor's."""
    activation: Literal["elu", "relu", "tanh", "silu"] = "elu"
    """activation of every hidden layer."""
    init_std: Annotated[float, Real(0.0, 100.0, lo_open=True)] = 1.0
    """initial std of the Gaussian policy (a learned, state-independent log-std)."""

    @property
    def critic_dims(self) -> tuple[int, ...]:
        return self.hidden_dims if self.critic_hidden_dims is None else self.critic_hidden_dims


@dataclass(frozen=True)
class PPOConfig(Checked):
    """The shared PPO core."""

    num_steps: Annotated[int, Int(1, 100_000)] = 24
    """rollout length T per iteration."""
    num_epochs: Annotated[int, Int(1, 10_000)] = 3
    """passes over each rollout per update."""
    num_minibatches: Annotated[int, Int(1)] = 4
    """minibatches per epoch (the rollout's num_envs * num_steps samples split evenly)."""
    gamma: Annotated[float, Real(0.0, 1.0)] = 0.99
    """discount factor, in [0, 1]."""
    gae_lambda: Annotated[float, Real(0.0, 1.0)] = 0.95
    """GAE lambda, in [0, 1]."""
    learning_rate: Annotated[float, POSITIVE] = 1e-3
    """Adam learning rate (the start value under the adaptive schedule)."""
    schedule: Literal["adaptive", "fixed"] = "adaptive"
    """'adaptive': the learning rate follows the KL divergence of each update (divided by
    lr_factor when KL > 2 desired_kl, multiplied when KL < desired_kl / 2); 'fixed'."""
    desired_kl: Annotated[float, POSITIVE] = 0.01
    """target KL divergence of the adaptive schedule."""
    lr_factor: Annotated[float, Real(1.0, 100.0)] = 1.5
    """step factor of the adaptive schedule (>= 1)."""
    lr_min: Annotated[float, POSITIVE] = 1e-5
    """lower bound of the adaptive learning rate."""
    lr_max: Annotated[float, POSITIVE] = 1e-2
    """upper bound of the adaptive learning rate."""
    clip_param: Annotated[float, POSITIVE] = 0.2
    """PPO ratio clip epsilon (> 0)."""
    value_clip: Annotated[float | None, Maybe(POSITIVE)] = 0.2
    """clip of the value loss around the rollout's prediction; None disables."""
    value_loss_coef: Annotated[float, NON_NEGATIVE] = 1.0
    """weight of the value loss in the total loss."""
    entropy_coef: Annotated[float, NON_NEGATIVE] = 0.01
    """weight of the entropy bonus (>= 0)."""
    max_grad_norm: Annotated[float, POSITIVE] = 1.0
    """gradient-norm clip of each minibatch step."""
    normalize_obs: bool = True
    """running standardisation of actor and critic observations."""
    normalize_value: bool = True
    """running standardisation of the value targets (the critic learns standardised values)."""
    normalize_advantage: bool = True
    """standardise the advantages of each minibatch."""
    symmetry: Literal["none", "augment"] = "none"
    """'augment': every sample is learnt from twice, as collected and mirrored left-right
    (the env's ``mirrors()``: the Go2 task, riskloco.envs.mdp.symmetry), the mirrored copy
    counted as collected by the mirror image of the behaviour policy (its advantage and
    log-probability are the original's), and the observation normaliser fitted on both so
    it stays symmetric; 'none': as collected."""
    overlap: bool = False
    """collect the next rollout while the update of the last one runs (a thread of its
    own; MuJoCo's threads, the rollout and the update share the cores): the rollout is then
    collected by a snapshot of the actor, critic and value normaliser taken before that
    update, one update old, which PPO's ratio and clip correct for; the adaptive learning
    rate's KL is measured from the policy each update starts at. The pipeline drains (the
    update runs in line) at every checkpoint and at the end of a learn() call, so a resume
    is exact. ppo, cvar-ppo and dppo (capped-ppo and cppo keep per-env state that the
    rollout writes and the update reads)."""


@dataclass(frozen=True)
class RiskConfig(Checked):
    """Risk level and the CVaR Lagrangian (cvar-ppo, cppo; alpha also for capped-ppo, dppo)."""

    alpha: Annotated[float, tyro.conf.arg(aliases=("--alpha",)), ALPHA] = 0.25
    """CVaR level in (0, 1]; alpha = 1 is risk neutral (ignored by ppo, which is)."""
    lagrangian_clip: Annotated[float, Real(0.0, 1.0, lo_open=True)] = 0.2
    """clip delta of the Lagrangian term (distinct from the bandit's confidence delta)."""
    lagrangian_form: Literal["pessimistic", "literal"] = "pessimistic"
    """'pessimistic': (lam/alpha) mean(P max(r, 1-delta)) (PPO-consistent, default);
    'literal': (lam/alpha) mean(min(r P, g(delta, P))) = P min(r, 1+delta), Eq.
    (policy_update_ours) as printed, kept for ablation."""
    penalty_scale: Literal["advantage_std", "none"] = "advantage_std"
    """'advantage_std' (default): P is divided by the std of the raw advantages, the factor
    advantage normalisation applies to the PPO term, so the Lagrangian keeps the weight
    lam/alpha relative to the surrogate that Eq. (policy_update) gives it, whatever the reward
    scale; 'none': P in raw return units (the paper's Eq. as printed; its weight then grows with the
    reward scale: about 0.08x the surrogate's
    gradient on Go2, docs/risk.md). Only acts when ppo.normalize_advantage is on."""
    cppo_variant: Literal["paper", "ying"] = "paper"
    """--algo cppo only. 'paper': the paper's CPPO baseline, CVaR-PPO's Lagrangian without the
    clip and with Monte-Carlo episode returns, (lam/alpha) mean(P r) as a separate term;
    'ying': CPPO as Ying et al. (2022) define it, the penalty (lam/alpha) P folded into the
    advantage before PPO's clipped surrogate (A - (lam/alpha) P)."""
    dtilde: Literal["segment", "gae_return"] = "segment"
    """'segment': Eq. (bootstrap) per env per rollout piece; 'gae_return': the per-step GAE
    return (the authors' public code)."""
    estimator: Literal["paper", "piece_advantage", "step_baseline"] = "paper"
    """--algo cvar-ppo only: what the CVaR term measures and where it enters the loss
    (docs/risk.md, 'Estimators'). 'paper' (default): P = (eta - D~)^+ of each piece on every
    step of it, a separate clipped term (lagrangian_form, penalty_scale). 'piece_advantage': the
    shortfall of the piece's advantage D~ - V_old(s_start) (what the start state, spawn and
    command, put into D~ is the critic's, not the actions'), folded into the advantage in
    return units, A - (lam/alpha) P, before PPO's normalisation and clip. 'step_baseline': the
    same objective with a per-step baseline: step t gets P minus the shortfall expected from
    what the piece had done up to t, so it is not charged for rewards before it."""
    baseline_samples: Annotated[int, Int(2, 1 << 16)] = 256
    """estimator='step_baseline': envs per step whose future advantages estimate the expected
    shortfall (a strided subset; more costs T x N x this many operations per iteration)."""
    lagrangian: LagrangianConfig = field(default_factory=LagrangianConfig)


@dataclass(frozen=True)
class CappedConfig(Checked):
    """Return-capped PPO (Mead et al. 2025)."""

    tau: Annotated[float, Real(0.0, 1.0, lo_open=True)] = 0.2
    """cap step C += tau (q_alpha - C) after each batch."""
    cap_init: Annotated[float | None, Maybe(Real())] = None
    """initial cap C_0 (return units); None: the alpha-quantile of the first batch's completed
    episode returns (no cap, and a zero budget feature, before)."""
    cap_min: Annotated[float | None, Maybe(Real())] = None
    """lower bound of the cap (C = max(C, cap_min) after every update); None: no bound."""
    augment_obs: bool = True
    """append the remaining budget (C - R_0:t) * obs_scale to the actor's and the critic's
    observations, so the capped reward is Markov (Mead et al.); False: the observations of the
    env only (an ablation: the capped reward is then not Markov)."""
    obs_scale: Annotated[float, Real(0.0, 1e6, lo_open=True)] = 1.0
    """scale of the budget feature (observation normalisation, on by default, standardises it
    anyway)."""


@dataclass(frozen=True)
class DPPOConfig(Checked):
    """Distributional PPO with a quantile critic."""

    num_quantiles: Annotated[int, Int(2, 4096)] = 32
    """quantiles of the distributional critic (>= 2)."""
    sr_lambda: Annotated[float, Real(0.0, 1.0)] = 0.95
    """SR(lambda) mixing probability."""
    kappa: Annotated[float, POSITIVE] = 1.0
    """quantile-Huber threshold (in the value normaliser's units)."""
    loss: Literal["huber", "l1"] = "huber"
    """the critic's loss: quantile-Huber with kappa, or the quantile L1 loss (no kappa)."""


@dataclass(frozen=True)
class AlphaDPPOConfig(Checked):
    """alpha-DPPO: one policy pi(a | s, alpha) and one quantile critic Z(s, alpha) for every
    risk level (docs/risk.md, 'One policy for every alpha')."""

    sampling: Literal["log_uniform", "fixed"] = "log_uniform"
    """each env's alpha: log_uniform (drawn at each reset, alpha = 1 with probability
    p_neutral, else log-uniform on [alpha_min, 1]) or fixed (every env at --risk.alpha, the
    nets unconditioned: DPPO with this block's critic settings)."""
    alpha_min: Annotated[float, Real(0.001, 1.0, hi_open=True)] = 0.05
    """the lowest risk level drawn (and the floor of the nets' alpha feature)."""
    p_neutral: Annotated[float, Real(0.0, 1.0)] = 0.2
    """probability that a reset draws alpha = 1 (risk neutral)."""
    switch_share: Annotated[float, Real(0.0, 1.0)] = 0.1
    """share of envs that also re-draw alpha mid-episode (a switch cuts the learner's
    episode there: the old alpha's segment bootstraps with Z(s, old alpha))."""
    switch_steps: Annotated[tuple[int, int], Pair(Int(1, 10**6))] = (100, 400)
    """control steps between such re-draws, uniform (2-8 s at the Go2's 50 Hz)."""
    alpha_bins: Annotated[int, Int(1, 64)] = 5
    """log-alpha bins: advantages are normalised within each, and the logs are per bin."""
    num_quantiles: Annotated[int, Int(2, 4096)] = 200
    """quantiles of the critic (CVaR_0.05 then rests on 10 of them)."""
    loss: Literal["huber", "l1"] = "l1"
    """the critic's loss: the quantile L1 loss (default), or quantile-Huber with kappa."""
    kappa: Annotated[float, POSITIVE] = 1.0
    """quantile-Huber threshold (loss huber only)."""
    sr_lambda: Annotated[float, Real(0.0, 1.0)] = 0.95
    """SR(lambda) mixing probability of the quantile targets."""
    advantage: Literal["premium", "cvar_gae"] = "premium"
    """premium: GAE(lambda) on the mean of Z minus the one-step risk premium, A = GAE(mean)
    - [gamma D(s') - D(s)] with D = mean - CVaR_alpha of Z (the premium at full strength);
    cvar_gae: GAE(lambda) on CVaR_alpha of Z as DPPO does, where lambda telescopes the premium
    away (only a (1 - lambda) share of it is left at lambda = 0.95: docs/risk.md)."""


@dataclass(frozen=True)
class RunnerConfig(Checked):
    """Loop, logging and checkpoints."""

    save_interval: Annotated[int, Int(1)] = 50
    """save a numbered checkpoint (and last.pt) every this many iterations, and at the end."""
    log_dir: Annotated[str, OutputDir()] = "runs"
    """folder holding the run folders."""
    run_name: Annotated[str | None, Maybe(FolderName())] = None
    """run folder name under log_dir; default {algo}_a{alpha}_s{seed}_{date-time with
    microseconds}_{random}, unique."""
    resume: Annotated[str | None, tyro.conf.arg(aliases=("--resume",)), Maybe(Checkpoint())] = None
    """checkpoint to resume from: continues the run as it was configured (its config comes from
    the checkpoint; only flags given here override) and writes into the checkpoint's run folder
    unless --runner.run-name is given."""
    num_threads: Annotated[int, Int(0, 1024)] = 0
    """torch intra-op threads of the rollout (policy inference and the env's torch side;
    MuJoCo steps on its own threads); 0 (default) measures: after a warm-up rollout, 3 on 1
    thread alternate with 3 on every core, the lower mean is kept, and every 100th rollout
    the other count is tried again (the rollout's time includes MuJoCo's, which a spinning
    OpenMP thread slows). With ppo.overlap 0 means 1.
    Outside the rollout and the update torch runs on this many threads (0: 1)."""
    update_threads: Annotated[int, Int(0, 1024)] = 0
    """torch intra-op threads of the PPO update; 0 (default) measures: 1 thread against every
    core on the first two updates and again every 100, keeping the faster (the cores are
    idle during the update, but on a machine busy with other processes OpenMP threads wait
    on each other: a 2-thread update measured 4-14x slower there)."""
    progress: bool = True
    """print progress lines with an ETA (at most every 10 s)."""
    tensorboard: bool = True
    """write TensorBoard event files into the run folder."""
    keep_checkpoints: Annotated[int, Int(0)] = 0
    """keep only the newest K numbered checkpoints (0 keeps all)."""
    device: Annotated[str, DEVICE] = "cpu"
    """the learner's device (networks, rollout storage, update): cpu, cuda or cuda:N, apart
    from the engine's (--env.sim.device); checkpoints are saved device-free (on the CPU)."""


@dataclass(frozen=True)
class TrainConfig(Checked):
    """Everything a training run needs; dumped as config.json beside every run and inside
    every checkpoint (``riskloco train --resume CKPT`` reads it back)."""

    algo: AlgoName = "cvar-ppo"
    """training algorithm: ppo (risk neutral); cvar-ppo (the paper's Algorithm 1); cppo (CPPO:
    --risk.cppo-variant paper = the paper's unclipped Lagrangian with Monte-Carlo returns, ying
    = Ying et al.'s penalty folded into the clipped advantage); capped-ppo (Mead et al.'s
    return capping, budget in actor and critic obs); dppo (quantile critic); alpha-dppo (one
    policy and quantile critic for every alpha: bind alpha where it is used, CKPT@0.25)."""
    seed: Annotated[int, SEED] = 0
    """the run's one seed (0 to 2^32 - 1): torch, numpy, python and the env's random stream."""
    total_steps: Annotated[int, tyro.conf.arg(aliases=("--steps",)), Int(1, MAX_TOTAL_STEPS)] = (
        61_440_000
    )
    """env steps to train for, all envs together (the paper: ~61M); the iteration count is
    derived once: ceil(total_steps / (env.num_envs * ppo.num_steps)). A resumed run continues
    up to this count."""
    env: EnvConfig = field(default_factory=Go2EnvConfig)
    """the env to train on (a subcommand: env:go2, the default, env:tiny, env:risk-choice,
    env:gym)."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    risk: RiskConfig = field(default_factory=RiskConfig)
    capped: CappedConfig = field(default_factory=CappedConfig)
    dppo: DPPOConfig = field(default_factory=DPPOConfig)
    alpha_dppo: AlphaDPPOConfig = field(default_factory=AlphaDPPOConfig)
    runner: RunnerConfig = field(default_factory=RunnerConfig)

    def __post_init__(self) -> None:
        super().__post_init__()  # the fields' domains
        # a robot task's config carries a seed of its own (VelocityEnvConfig.seed): keep it
        # equal to the run's seed so config.json never shows two seeds
        if isinstance(self.env, RobotEnvConfig) and self.env.seed != self.seed:
            object.__setattr__(self, "env", replace(self.env, seed=self.seed))

    @property
    def alpha(self) -> float:
        """The policy's risk level (1.0 for plain PPO, see :func:`policy_alpha`)."""
        return policy_alpha(self.algo, self.risk.alpha)

    @property
    def env_id(self) -> str:
        return self.env.id

    @property
    def batch_size(self) -> int:
        """Env steps per iteration: env.num_envs * ppo.num_steps."""
        return self.ppo.num_steps * self.env.num_envs

    @property
    def num_iterations(self) -> int:
        """PPO iterations the run makes in all: ceil(total_steps / batch_size)."""
        return max(1, math.ceil(self.total_steps / max(self.batch_size, 1)))

    def make_env(self) -> Any:
        """Build the configured env, seeded with the run's seed."""
        return self.env.make(self.seed)

    def validate(self) -> None:
        """Check every setting; raise ValueError naming the flag, the value and what is
        allowed. Called before any env is built or file written, by the CLI, by a resume (the
        checkpoint's config) and by the library's entry points.

        Every field is checked against the domain it declares (:mod:`riskloco.domains`: one
        walk over the tree, each field named by its flag); what remains here are the rules
        between fields of different blocks."""
        e = self.env
        if not isinstance(e, _ENV_TYPES):
            raise ValueError(f"env must be one of {', '.join(t.__name__ for t in _ENV_TYPES)}")
        check_tree(self, "--")
        if isinstance(e, GymEnvConfig):
            e.validate()  # the id must be registered in gymnasium
        if not 1 <= self.ppo.num_minibatches <= max(self.batch_size, 1):
            raise DomainError(
                "--ppo.num-minibatches",
                self.ppo.num_minibatches,
                f"an integer in [1, {max(self.batch_size, 1)}] (the rollout's "
                "--env.num-envs x --ppo.num-steps samples)",
            )
        p = self.ppo
        if p.lr_min > p.lr_max:
            raise ValueError(f"--ppo.lr-min ({p.lr_min}) must be <= --ppo.lr-max ({p.lr_max})")
        r = self.risk
        if r.estimator != "paper" and (self.algo != "cvar-ppo" or r.dtilde != "segment"):
            raise ValueError(
                f"--risk.estimator {r.estimator} is an estimator of --algo cvar-ppo with "
                f"--risk.dtilde segment (got --algo {self.algo}, --risk.dtilde {r.dtilde})"
            )
        if p.overlap and self.algo not in OVERLAP_ALGORITHMS:
            raise ValueError(
                f"--ppo.overlap with --algo {self.algo}: the rollout and the update of "
                f"{self.algo} share per-env state; --ppo.overlap works with "
                f"{', '.join(OVERLAP_ALGORITHMS)}"
            )


#: the settings a resumed run cannot change: its identity (the seed: the RNG states come from
#: the checkpoint, so another seed would only be a false record) and what the saved weights,
#: optimiser and normalisers fit. A dotted path into config_to_dict(TrainConfig)
STRUCTURAL_FIELDS: tuple[str, ...] = (
    "seed",
    "algo",
    "env.id",
    "env.num_envs",
    "policy.hidden_dims",
    "policy.critic_hidden_dims",
    "policy.activation",
    "ppo.normalize_obs",
    "ppo.normalize_value",
    "dppo.num_quantiles",
    "alpha_dppo.num_quantiles",
    "alpha_dppo.sampling",
    "capped.augment_obs",
)


def structural_changes(saved: TrainConfig, new: TrainConfig) -> list[str]:
    """The STRUCTURAL_FIELDS where ``new`` differs from ``saved``, as
    ``"--flag: saved -> new"`` strings (empty when a resume can apply ``new``)."""
    a, b = config_to_dict(saved), config_to_dict(new)
    out = []
    for path in STRUCTURAL_FIELDS:
        va, vb = _dig(a, path), _dig(b, path)
        if va != vb:
            flag = "--" + path.replace("_", "-")
            out.append(f"{flag}: {va!r} in the checkpoint, {vb!r} requested")
    return out


def _dig(d: Any, path: str) -> Any:
    for k in path.split("."):
        d = d.get(k) if isinstance(d, dict) else None
    return d


def config_to_dict(cfg: Any) -> Any:
    """Dataclass tree -> JSON-friendly dict (tuples become lists). An env config carries its
    ``id`` (the union's tag)."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        d = {f.name: config_to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
        if isinstance(cfg, _ENV_TYPES) and "id" not in d:
            d = {"id": cfg.id, **d}
        return d
    if isinstance(cfg, tuple | list):
        return [config_to_dict(v) for v in cfg]
    if isinstance(cfg, dict):
        return {k: config_to_dict(v) for k, v in cfg.items()}
    return cfg


#: lambda's warm-up on the Go2 task (iterations) when --risk.lagrangian.lam-warmup-iters is
#: not given: about when PPO first walks there (docs/risk.md)
GO2_WARMUP_ITERS = 150


def warmup_iters(cfg: TrainConfig) -> int:
    """The lambda warm-up in iterations: the configured value, else the task's default
    (:data:`GO2_WARMUP_ITERS` on a robot's velocity task, measured on the Go2; 0 on every
    other env)."""
    w = cfg.risk.lagrangian.lam_warmup_iters
    if w is not None:
        return int(w)
    return GO2_WARMUP_ITERS if isinstance(cfg.env, RobotEnvConfig) else 0


#: fields added after runs were trained, each with the value that reproduces the behaviour
#: before it existed (dotted paths in :func:`config_to_dict`'s tree, e.g. ``"ppo.overlap"``):
#: while a config holds that value the field is left out of :func:`shaping_dict`, so a run
#: trained before the field existed keeps its hash (and a study's strict check still accepts
#: it). A new field that changes nothing at its default goes here with that default.
HASH_NEUTRAL: dict[str, Any] = {
    "ppo.symmetry": "none",
    "ppo.overlap": False,
    "dppo.loss": "huber",
    "env.perturbations.action_delay_max_s": None,
    "env.perturbations.push_interval_max_s": None,
    # the engine (riskloco.sim.engine): the default C engine on the CPU, as before it was a choice
    "env.sim.backend": "mujoco",
    "env.sim.device": "cpu",
    "env.sim.nconmax": None,
    "env.sim.njmax": None,
    "env.sim.graph": True,
}


def _drop_neutral(d: dict[str, Any], neutral: dict[str, Any]) -> None:
    for path, value in neutral.items():
        *parents, leaf = path.split(".")
        node: Any = d
        for key in parents:
            node = node.get(key) if isinstance(node, dict) else None
        if isinstance(node, dict) and leaf in node and node[leaf] == value:
            del node[leaf]


def shaping_dict(cfg: TrainConfig) -> dict[str, Any]:
    """The settings that shape the trained result apart from its length, canonical: the config
    without ``total_steps`` and the runner block (log folder, progress bar, save interval, ...),
    without the blocks the algorithm does not read (``risk`` for PPO, ``capped`` but for capped
    PPO, ``dppo`` but for DPPO), and with lambda's warm-up resolved to its value (a default of
    ``None`` and the task's default written out are the same run); a field of
    :data:`HASH_NEUTRAL` at its neutral value is left out."""
    d = config_to_dict(cfg)
    d.pop("runner", None)
    d.pop("total_steps", None)
    d.get("env", {}).pop("seed", None)  # the robot task's copy of --seed
    if cfg.algo == "ppo":
        d.pop("risk", None)
    else:
        d["risk"]["lagrangian"]["lam_warmup_iters"] = warmup_iters(cfg)
    if cfg.algo != "capped-ppo":
        d.pop("capped", None)
    if cfg.algo != "dppo":
        d.pop("dppo", None)
    if cfg.algo != "alpha-dppo":
        d.pop("alpha_dppo", None)
    _drop_neutral(d, HASH_NEUTRAL)
    return d


def config_hash(cfg: TrainConfig) -> str:
    """SHA-256 (16 hex digits) of :func:`shaping_dict`: two configs with the same hash train
    the same policy (a longer run of the same config extends it)."""
    text = json.dumps(shaping_dict(cfg), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _build(tp: Any, value: Any) -> Any:
    origin = typing.get_origin(tp)
    if tp is EnvConfig or (origin is Union and set(typing.get_args(tp)) == set(_ENV_TYPES)):
        return _build_env(value)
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


def _build_env(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return value
    if not isinstance(value, dict) or not isinstance(value.get("id"), str):
        raise ValueError(f"env config needs an 'id' (one of {', '.join(ENV_CONFIGS)} or a gym id)")
    v = dict(value)
    env_id = v.pop("id")
    # the older stored shape: {"id", "num_envs", "kwargs": {...}} (variant -> sim.variant)
    kw = dict(v.pop("kwargs", None) or {})
    if "variant" in kw:
        sim = dict(v.get("sim") or {})
        sim["variant"] = kw.pop("variant")
        v["sim"] = sim
    v.update(kw)
    cls = ENV_CONFIGS.get(env_id, GymEnvConfig)
    if cls is GymEnvConfig:
        v["id"] = env_id
    return _build(cls, v)


def config_from_dict(d: dict) -> TrainConfig:
    """Inverse of config_to_dict for TrainConfig (unknown keys are ignored). Reads the older
    stored shape too (``env.kwargs``, ``runner.max_iterations``; no ``capped.augment_obs``:
    False, and that shape's network)."""
    d = dict(d)
    runner = dict(d.get("runner") or {})
    iters = runner.pop("max_iterations", None)
    d["runner"] = runner
    capped = dict(d.get("capped") or {})
    if "augment_obs" not in capped:  # written before the budget feature: the network had none
        capped["augment_obs"] = False
    d["capped"] = capped
    cfg = _build(TrainConfig, d)
    if iters is not None and "total_steps" not in d:
        cfg = replace(cfg, total_steps=int(iters) * cfg.batch_size)
    return cfg
