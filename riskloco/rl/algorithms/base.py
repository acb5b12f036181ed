"""Plain PPO, the algorithm every variant extends (rsl_rl's shape).

The algorithm owns the actor-critic, its optimiser, the normalisers and the rollout storage,
and exposes the four calls the runner makes:

    actions = algo.act(obs, critic_obs)                      # every env step
    algo.process_env_step(reward, terminated, truncated, info)
    algo.compute_returns(last_critic_obs)                    # after the T-th step
    logs = algo.update(iteration)                            # the PPO update

With ``ppo.overlap`` the runner instead hands the filled rollout over (``job =
algo.take_rollout()``), runs ``algo.update(iteration, job)`` in a thread of its own while the
next rollout is collected by ``algo.behaviour`` (a snapshot of the model taken before that
update), and calls ``algo.sync_behaviour()`` once the update is done.

Variants override a few explicit hooks, each a function of its arguments and of the
algorithm's own declared state (risk state, per-env running statistics):

* ``transform_reward(reward, terminated, truncated)``: the reward the algorithm optimises
  (capped PPO), per-env running statistics (CPPO);
* ``augment_obs(obs, critic_obs)`` with ``obs_extra``: extra observation dims (capped PPO's
  remaining budget);
* ``process_rollout(ro, adv, ret) -> Processed``: what the batch and the loss get beyond PPO's
  advantages and returns (the Lagrangian penalty and its coefficient, quantile targets);
* ``after_update(iteration, processed) -> logs``: risk-state updates after the policy update.

The loss itself is :func:`riskloco.rl.losses.ppo_loss` over a typed
:class:`riskloco.rl.losses.Minibatch`.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from riskloco.rl.losses import (
    LagrangianTerm,
    LossSpec,
    Minibatch,
    gaussian_kl,
    grad_norm_ratio,
    ppo_loss,
)
from riskloco.rl.networks import ActorCritic, RunningNorm
from riskloco.rl.risk import cvar, monitor_logs, var
from riskloco.rl.storage import (
    NonFiniteError,
    Rollout,
    RolloutStorage,
    adapt_lr,
    compute_gae,
    segment_returns,
    spread_from_segment_start,
)

if TYPE_CHECKING:  # pragma: no cover
    from riskloco.envs.mdp.symmetry import Mirror
    from riskloco.rl.config import TrainConfig

__all__ = ["PPO", "Processed", "RolloutJob"]

#: added to the run's seed for the update's own generator (ppo.overlap)
_UPDATE_SEED_OFFSET = 0x5EED


@dataclass
class RolloutJob:
    """A filled rollout handed to :meth:`PPO.update`: its storage and the GAE advantages and
    return targets [T, N] computed when it was filled."""

    storage: RolloutStorage
    advantages: Tensor
    returns: Tensor


@dataclass
class Processed:
    """What an algorithm adds to one rollout before the update ([T, N] tensors).

    advantages, returns: raw-unit GAE advantages and return targets (a variant may change
    them); penalty: the Lagrangian P per step in the loss's units (or None); value_targets:
    [T, N, M] quantile targets in return units (DPPO); value_norm_samples: what the value
    normaliser is fitted on (default: returns); lagrangian: the loss's Lagrangian scalars;
    samples: the constraint's return samples [M] for ``after_update``; logs: scalars to log."""

    advantages: Tensor
    returns: Tensor
    penalty: Tensor | None = None
    value_targets: Tensor | None = None
    value_norm_samples: Tensor | None = None
    lagrangian: LagrangianTerm | None = None
    samples: Tensor | None = None
    logs: dict[str, float] = field(default_factory=dict)


class PPO:
    """Plain PPO; every hook is the identity.

    Args:
        cfg: the TrainConfig (never mutated).
        num_obs, num_critic_obs, num_actions: the env's sizes (before ``obs_extra``).
        num_envs: N.
    """

    name = "ppo"
    #: observation dims the algorithm appends to obs and critic obs (augment_obs)
    obs_extra: int = 0
    #: the nets read the last appended dim as a condition (FiLM, alpha-DPPO)
    conditioned: bool = False

    def __init__(
        self, cfg: TrainConfig, num_obs: int, num_critic_obs: int, num_actions: int, num_envs: int
    ):
        self.cfg = cfg
        self.num_envs = int(num_envs)
        self._log_alpha = float(cfg.risk.alpha)  # in (0, 1]: the config's domain
        self.init_algorithm_state()
        p, pol = cfg.ppo, cfg.policy
        n_obs, n_cobs = num_obs + self.obs_extra, num_critic_obs + self.obs_extra
        self.model = ActorCritic(
            n_obs,
            n_cobs,
            num_actions,
            pol.hidden_dims,
            pol.critic_dims,
            pol.activation,
            pol.init_std,
            self.critic_outputs,
            self.conditioned,
        )
        if p.num_minibatches < 1 or (p.num_steps * self.num_envs) // p.num_minibatches < 1:
            raise ValueError("num_minibatches must be >= 1 and at most num_steps * num_envs")
        self.obs_norm = RunningNorm(n_obs) if p.normalize_obs else None
        self.critic_obs_norm = RunningNorm(n_cobs) if p.normalize_obs else None
        self.value_norm = RunningNorm(1) if p.normalize_value else None
        self.lr = p.learning_rate
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=self.lr, foreach=True)
        self._actor_params = [*self.model.actor.parameters(), self.model.log_std]
        self.storage = RolloutStorage(
            p.num_steps, self.num_envs, n_obs, n_cobs, num_actions, self.critic_outputs
        )
        #: the policy and value normaliser that collect the rollouts: the model's own, or
        #: with ppo.overlap a snapshot taken before the update that runs meanwhile
        self.behaviour: ActorCritic = self.model
        self.behaviour_value_norm: RunningNorm | None = self.value_norm
        #: the update's own random stream (minibatch order, DPPO's SR(lambda) mixing) with
        #: ppo.overlap, so the two threads never share a generator; None: torch's global one
        self.update_rng: torch.Generator | None = None
        self._spare: RolloutStorage | None = None
        self._t = 0
        self._adv: Tensor | None = None
        self._ret: Tensor | None = None
        #: (obs, critic obs, action) mirrors when ppo.symmetry = "augment" (set_mirrors)
        self.mirrors: tuple[Mirror, Mirror, Mirror] | None = None
        #: the loss each minibatch calls, ``(model, minibatch, spec) -> (loss, terms)``; a
        #: benchmark may swap in a compiled copy (``riskloco bench update --compile``)
        self.loss_fn = ppo_loss

    def init_algorithm_state(self) -> None:
        """Set up the variant's own state (called before the networks are built)."""

    # -- properties -------------------------------------------------------------------
    @property
    def alpha(self) -> float:
        return 1.0

    @property
    def critic_outputs(self) -> int:
        return 1

    def value_from_output(self, out: Tensor) -> Tensor:
        """Critic outputs [..., K] -> the scalar value [...] used by the advantage."""
        return out[..., 0]

    # -- normalisation helpers ----------------------------------------------------------
    def normalize_obs(self, obs: Tensor, critic_obs: Tensor, update: bool) -> tuple[Tensor, Tensor]:
        m = self.mirrors
        if self.obs_norm is not None:
            if update:  # with mirrors: fitted on both copies, so norm(mirror x) = mirror(norm x)
                self.obs_norm.update(obs if m is None else torch.cat([obs, m[0](obs)]))
            obs = self.obs_norm(obs)
        if self.critic_obs_norm is not None:
            if update:
                c = critic_obs if m is None else torch.cat([critic_obs, m[1](critic_obs)])
                self.critic_obs_norm.update(c)
            critic_obs = self.critic_obs_norm(critic_obs)
        return obs, critic_obs

    def set_mirrors(self, obs: Mirror, critic_obs: Mirror, actions: Mirror) -> None:
        """Learn from every sample twice, as collected and mirrored (``ppo.symmetry =
        "augment"``): the env's mirrors of obs[O], critic_obs[C] and actions[A]; the
        algorithm's ``obs_extra`` dims keep their place.

        Raises:
            ValueError: a mirror whose size is not the env's."""
        sizes = (self.model.num_obs, self.model.num_critic_obs, self.model.num_actions)
        extra = (self.obs_extra, self.obs_extra, 0)
        got = tuple(m.dim + e for m, e in zip((obs, critic_obs, actions), extra))
        if got != sizes:
            raise ValueError(f"mirrors of sizes {got} (obs, critic obs, actions) for {sizes}")
        self.mirrors = (obs.extended(self.obs_extra), critic_obs.extended(self.obs_extra), actions)

    def critic_units(self, critic_obs: Tensor) -> Tensor:
        """The behaviour critic's outputs [B, K] in return units for raw (augmented) critic
        obs [B, C] (the rollout's bootstraps; the model's own critic unless ppo.overlap)."""
        c = critic_obs if self.critic_obs_norm is None else self.critic_obs_norm(critic_obs)
        out = self.behaviour.critic_out(c)
        vn = self.behaviour_value_norm
        return out if vn is None else vn.denormalize(out)

    def to_critic_units(self, x: Tensor) -> Tensor:
        """Return units -> the critic's (normalised) units."""
        return x if self.value_norm is None else self.value_norm.normalize(x)

    # -- the four calls of the runner -----------------------------------------------------
    @torch.no_grad()
    def act(self, obs: Tensor, critic_obs: Tensor) -> Tensor:
        """Sample actions[N, A] for obs[N, O], critic_obs[N, C]; stores the step's inputs."""
        t, ro = self._t, self.storage.data
        if t == 0:
            self.begin_rollout()
        obs, critic_obs = self.augment_obs(obs.float(), critic_obs.float())
        o, c = self.normalize_obs(obs, critic_obs, update=True)
        actions, logp, mean = self.behaviour.sample(o)
        vout = self.behaviour.critic_out(c)
        vn = self.behaviour_value_norm
        vout = vout if vn is None else vn.denormalize(vout)
        ro.obs[t].copy_(o)
        ro.critic_obs[t].copy_(c)
        ro.actions[t].copy_(actions)
        ro.log_probs[t].copy_(logp)
        ro.means[t].copy_(mean)
        ro.value_out[t].copy_(vout)
        ro.values[t].copy_(self.value_from_output(vout))
        return actions

    @torch.no_grad()
    def process_env_step(
        self, reward: Tensor, terminated: Tensor, truncated: Tensor, info: dict[str, Any]
    ) -> None:
        """Store the step's outcome. A time-out (truncated and not terminated) gets the critic
        at the state it ended in, ``info["final_critic_obs"]``, for its bootstrap."""
        t, ro = self._t, self.storage.data
        rew = reward.float().reshape(-1)
        term = terminated.bool().reshape(-1)
        trunc = truncated.bool().reshape(-1) & ~term
        ro.rewards[t].copy_(self.transform_reward(t, rew, term, trunc))
        fvo = ro.final_value_out[t]
        fvo.zero_()
        if bool(trunc.any()):
            fc = info.get("final_critic_obs")
            if fc is None:
                raise KeyError("env info lacks 'final_critic_obs' needed to bootstrap time-outs")
            idx = trunc.nonzero().squeeze(-1)
            fco = fc[idx].float()
            fco = torch.cat([fco, self.final_obs_extra(idx)], -1) if self.obs_extra else fco
            fvo[idx] = self.critic_units(fco)
        ro.final_values[t] = self.value_from_output(fvo)
        ro.raw_rewards[t].copy_(rew)
        ro.terminated[t].copy_(term)
        ro.truncated[t].copy_(trunc)
        self._t = t + 1

    @torch.no_grad()
    def compute_returns(self, last_critic_obs: Tensor) -> None:
        """Bootstrap values at the state after the last step, then GAE (advantages, returns)."""
        ro = self.storage.data
        if self._t != ro.num_steps:
            raise RuntimeError(f"compute_returns after {self._t} of {ro.num_steps} steps")
        _, cobs = self.augment_obs(None, last_critic_obs.float())
        lvo = self.critic_units(cobs)
        ro.last_value_out.copy_(lvo)
        ro.last_values.copy_(self.value_from_output(lvo))
        ro.log_std.copy_(self.behaviour.log_std)
        self.compute_advantages()
        self._t = 0

    # -- overlap (ppo.overlap) ------------------------------------------------------------
    @property
    def overlapped(self) -> bool:
        """Whether the rollouts are collected by a snapshot (:meth:`enable_overlap`)."""
        return self.behaviour is not self.model

    def enable_overlap(self, seed: int) -> None:
        """Collect with a snapshot of the model and value normaliser (:attr:`behaviour`),
        into a second buffer, so that :meth:`update` of one rollout can run in another thread
        while the next is collected; the update draws from a generator of its own, seeded
        from ``seed``. The observation normalisers stay shared: only the rollout fits and
        reads them (the update learns from the normalised observations it stored)."""
        if self.overlapped:
            return
        self.behaviour = copy.deepcopy(self.model).requires_grad_(False)
        self.behaviour_value_norm = copy.deepcopy(self.value_norm)
        self.update_rng = torch.Generator().manual_seed(int(seed) + _UPDATE_SEED_OFFSET)
        self._spare = copy.deepcopy(self.storage)

    @torch.no_grad()
    def sync_behaviour(self) -> None:
        """The snapshot := the model and value normaliser as they are now (after an update,
        and after a checkpoint is loaded); nothing without ppo.overlap."""
        if not self.overlapped:
            return
        self.behaviour.load_state_dict(self.model.state_dict())
        if self.value_norm is not None:
            assert self.behaviour_value_norm is not None
            self.behaviour_value_norm.load_state_dict(self.value_norm.state_dict())

    def take_rollout(self) -> RolloutJob:
        """The filled rollout, with its advantages and returns, for :meth:`update`; with
        ppo.overlap the next rollout goes into the spare buffer, which the update of the
        previous one returned (so it must have finished)."""
        if self._adv is None or self._ret is None:
            raise RuntimeError("update() before compute_returns()")
        job = RolloutJob(self.storage, self._adv, self._ret)
        self._adv = self._ret = None
        if self.overlapped:
            if self._spare is None:
                raise RuntimeError("take_rollout() while the last update is still running")
            self.storage, self._spare = self._spare, None
        return job

    @torch.no_grad()
    def compute_advantages(self) -> None:
        """GAE over the filled storage (advantages and return targets for the next update)."""
        ro, cfg = self.storage.data, self.cfg.ppo
        self._adv, self._ret = compute_gae(
            ro.rewards,
            ro.values,
            ro.terminated,
            ro.truncated,
            ro.last_values,
            ro.final_values,
            cfg.gamma,
            cfg.gae_lambda,
        )

    def update(self, iteration: int, job: RolloutJob | None = None) -> dict[str, float]:
        """Algorithm hooks -> epochs x minibatches of :func:`ppo_loss` -> risk-state updates,
        on ``job`` (default: :meth:`take_rollout`, the rollout just filled)."""
        job = self.take_rollout() if job is None else job
        cfg, ro = self.cfg.ppo, job.storage.data
        monitor = monitor_logs(self.monitor_dtilde(ro))
        mirrored = None if self.mirrors is None else self.mirrored_samples(ro)
        pr = self.process_rollout(ro, job.advantages, job.returns)
        batch = self.flat_batch(ro, pr)
        if mirrored is not None:
            batch = self.with_mirrored(batch, mirrored)
        log_std_old = ro.log_std.clone()
        if self.overlapped:  # the KL of the lr schedule: from where this update starts
            with torch.no_grad():
                batch = replace(batch, kl_means=self.model.actor(batch.obs))
                log_std_old = self.model.log_std.detach().clone()
        spec = LossSpec(
            clip=cfg.clip_param,
            value_clip=cfg.value_clip,
            value_coef=cfg.value_loss_coef,
            entropy_coef=cfg.entropy_coef,
            lagrangian=pr.lagrangian,
            **self.value_loss_spec(),
        )
        logs = self.run_epochs(batch, spec, log_std_old, iteration)
        logs["value/mean_return_target"] = pr.returns.mean().item()
        logs["value/mean_advantage_raw"] = pr.advantages.mean().item()
        logs.update(monitor)
        logs.update(pr.logs)
        logs.update(self.after_update(iteration, pr))
        if self.overlapped:
            self._spare = job.storage  # free for the rollout after next
        return logs

    # -- pieces of the update -----------------------------------------------------------
    def flat_batch(self, ro: Rollout, pr: Processed) -> Minibatch:
        """Fit the value normaliser, normalise the advantages and flatten to [B = T N]."""
        if self.value_norm is not None:
            samples = pr.returns if pr.value_norm_samples is None else pr.value_norm_samples
            self.value_norm.update(samples.reshape(-1))
        adv = pr.advantages
        if self.cfg.ppo.normalize_advantage:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        B = ro.num_steps * ro.num_envs
        vt = pr.value_targets
        return Minibatch(
            obs=ro.obs.reshape(B, -1),
            critic_obs=ro.critic_obs.reshape(B, -1),
            actions=ro.actions.reshape(B, -1),
            old_log_probs=ro.log_probs.reshape(B),
            old_means=ro.means.reshape(B, -1),
            advantages=adv.reshape(B),
            returns=self.to_critic_units(pr.returns).reshape(B),
            old_value_out=self.to_critic_units(ro.value_out).reshape(B, -1),
            penalty=None if pr.penalty is None else pr.penalty.reshape(B),
            value_targets=None if vt is None else self.to_critic_units(vt).reshape(B, -1),
        )

    @torch.no_grad()
    def mirrored_samples(self, ro: Rollout) -> Minibatch:
        """The rollout mirrored left-right, flattened to [B = T N]: normalised obs and
        critic obs (the normalisers are symmetric, :meth:`normalize_obs`), actions, and the
        critic's outputs (return units) at the mirrored states, which it gives before the
        update changes it. Call before the value normaliser is refitted.

        Each mirrored sample counts as collected by the mirror image of the behaviour
        policy: its old mean is the mirrored old mean and its old log-probability the
        original's (a signed permutation keeps a diagonal Gaussian's density). Scoring the
        mirrored action under the behaviour policy itself instead is exact importance
        sampling but off-policy wherever that policy is not yet symmetric: with a small std
        the ratio overflows (a Go2 run hit a non-finite gradient at iteration 83). Advantages,
        returns and the rest are filled by :meth:`with_mirrored` (the task is symmetric, so
        a mirrored sample keeps its reward)."""
        assert self.mirrors is not None
        mo, mc, ma = self.mirrors
        B = ro.num_steps * ro.num_envs
        cobs = mc(ro.critic_obs.reshape(B, -1))
        vout = self.model.critic_out(cobs)
        vout = vout if self.value_norm is None else self.value_norm.denormalize(vout)
        empty = torch.empty(0)
        return Minibatch(
            obs=mo(ro.obs.reshape(B, -1)),
            critic_obs=cobs,
            actions=ma(ro.actions.reshape(B, -1)),
            old_log_probs=ro.log_probs.reshape(B),
            old_means=ma(ro.means.reshape(B, -1)),
            advantages=empty,
            returns=empty,
            old_value_out=vout,
        )

    def with_mirrored(self, batch: Minibatch, m: Minibatch) -> Minibatch:
        """``batch`` [B] followed by its mirror [B] (from :meth:`mirrored_samples`), with the
        same advantages, return targets, penalties and quantile targets: [2B]."""

        def both(x: Tensor | None) -> Tensor | None:
            return None if x is None else torch.cat([x, x])

        return Minibatch(
            obs=torch.cat([batch.obs, m.obs]),
            critic_obs=torch.cat([batch.critic_obs, m.critic_obs]),
            actions=torch.cat([batch.actions, m.actions]),
            old_log_probs=torch.cat([batch.old_log_probs, m.old_log_probs]),
            old_means=torch.cat([batch.old_means, m.old_means]),
            advantages=torch.cat([batch.advantages, batch.advantages]),
            returns=torch.cat([batch.returns, batch.returns]),
            old_value_out=torch.cat([batch.old_value_out, self.to_critic_units(m.old_value_out)]),
            penalty=both(batch.penalty),
            value_targets=both(batch.value_targets),
            collected=torch.cat(
                [
                    torch.ones(batch.size, dtype=torch.bool),
                    torch.zeros(m.obs.shape[0], dtype=torch.bool),
                ]
            ),
        )

    def value_loss_spec(self) -> dict[str, Any]:
        """The value-loss fields of the LossSpec (DPPO: the quantile loss)."""
        return {}

    def run_epochs(
        self, batch: Minibatch, spec: LossSpec, log_std_old: Tensor, iteration: int
    ) -> dict[str, float]:
        """num_epochs x num_minibatches Adam steps on ppo_loss, KL-adaptive lr, NaN guards."""
        cfg = self.cfg.ppo
        B = batch.size
        mb_size = B // cfg.num_minibatches
        sums: dict[str, float] = {}
        kl_epochs: list[float] = []
        clip_frac = 0.0
        n_updates = 0
        grad_ratio: float | None = None
        params = list(self.model.parameters())
        t_fwd = t_bwd = t_opt = 0.0
        clock = time.perf_counter
        for _epoch in range(cfg.num_epochs):
            perm = torch.randperm(B, generator=self.update_rng)
            kl_sum = 0.0
            for i in range(cfg.num_minibatches):
                t0 = clock()
                mb = batch.select(perm[i * mb_size : (i + 1) * mb_size])
                loss, terms = self.loss_fn(self.model, mb, spec)
                t1 = clock()
                if not torch.isfinite(loss):
                    lag = None if terms.lagrangian is None else terms.lagrangian.item()
                    raise NonFiniteError(
                        f"non-finite loss at iteration {iteration}: surrogate="
                        f"{terms.surrogate.item()}, value={terms.value.item()}, extra={lag}"
                    )
                if n_updates == 0 and spec.lagrangian is not None:
                    # first minibatch (ratio = 1): how hard the constraint pushes vs the return
                    # (0 when the term is declared but lam = 0, so every iteration logs it)
                    grad_ratio = (
                        0.0
                        if terms.lagrangian is None
                        else grad_norm_ratio(terms.lagrangian, terms.surrogate, self._actor_params)
                    )
                self.optimizer.zero_grad(set_to_none=True)
                t2 = clock()
                loss.backward()
                t3 = clock()
                gnorm = torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                if not torch.isfinite(gnorm):
                    raise NonFiniteError(f"non-finite gradient norm at iteration {iteration}")
                self.optimizer.step()
                t4 = clock()
                t_fwd += t1 - t0
                t_bwd += t3 - t2
                t_opt += (t2 - t1) + (t4 - t3)
                with torch.no_grad():
                    kl = gaussian_kl_mean(mb, log_std_old, terms.mean, terms.log_std)
                    kl_sum += kl
                    clip_frac += ((terms.ratio - 1.0).abs() > cfg.clip_param).float().mean().item()
                for k, v in terms.scalars().items():
                    sums[k] = sums.get(k, 0.0) + v
                n_updates += 1
            kl_epoch = kl_sum / cfg.num_minibatches
            kl_epochs.append(kl_epoch)
            if cfg.schedule == "adaptive":
                self.lr = adapt_lr(
                    self.lr, kl_epoch, cfg.desired_kl, cfg.lr_factor, cfg.lr_min, cfg.lr_max
                )
                for g in self.optimizer.param_groups:
                    g["lr"] = self.lr
        with torch.no_grad():
            finite = torch.stack([torch.isfinite(p).all() for p in params]).all()
        if not bool(finite):
            raise NonFiniteError(f"non-finite parameters after the update of iteration {iteration}")
        logs = {k: v / n_updates for k, v in sums.items()}
        logs["policy/kl"] = sum(kl_epochs) / len(kl_epochs)
        logs["policy/learning_rate"] = self.lr
        logs["policy/clip_fraction"] = clip_frac / n_updates
        logs["policy/std"] = torch.exp(self.model.log_std).mean().item()
        if grad_ratio is not None:
            logs["risk/grad_norm_ratio"] = grad_ratio
        # the update's profile: minibatch gather + loss forward, backward, clip + Adam step
        logs["perf/update_forward_s"] = t_fwd
        logs["perf/update_backward_s"] = t_bwd
        logs["perf/update_optimizer_s"] = t_opt
        return logs

    # -- hooks ------------------------------------------------------------------------
    def begin_rollout(self) -> None:
        """Called by act() at the first step of every rollout."""

    def augment_obs(self, obs: Tensor | None, critic_obs: Tensor) -> tuple[Tensor | None, Tensor]:
        """Append ``obs_extra`` dims to obs[N, O] and critic_obs[N, C] (identity for PPO)."""
        return obs, critic_obs

    def final_obs_extra(self, idx: Tensor) -> Tensor:
        """The ``obs_extra`` dims [n, E] of the states envs idx ended in (time-outs)."""
        return torch.zeros(idx.numel(), self.obs_extra)

    def transform_reward(
        self, t: int, reward: Tensor, terminated: Tensor, truncated: Tensor
    ) -> Tensor:
        """The reward[N] the algorithm optimises at step t (identity for PPO)."""
        return reward

    def process_rollout(self, ro: Rollout, adv: Tensor, ret: Tensor) -> Processed:
        """Per-rollout additions to the batch (none for PPO); logs D~ at the logging alpha."""
        return Processed(adv, ret, logs=self.dtilde_logs(self.monitor_dtilde(ro)))

    def after_update(self, iteration: int, pr: Processed) -> dict[str, float]:
        """State updates after the policy update; returns logs (none for PPO)."""
        return {}

    # -- state ------------------------------------------------------------------------
    def algo_state(self) -> dict[str, Any]:
        """The checkpoint's ``algo_state`` (risk state as plain floats)."""
        return {}

    def load_algo_state(self, state: dict[str, Any]) -> None:
        pass

    def runtime_state(self) -> dict[str, Tensor]:
        """Per-env running tensors needed only for an exact resume."""
        return {}

    def load_runtime_state(self, state: dict[str, Tensor]) -> None:
        pass

    def reset_runtime(self) -> None:
        """Forget per-env running statistics (episodes restarted, e.g. an inexact resume)."""

    # -- shared helpers ---------------------------------------------------------------
    @staticmethod
    def segment_dtilde(ro: Rollout, gamma: float) -> tuple[Tensor, Tensor]:
        """D~ of Eq. (bootstrap) per env per episode piece of the rollout (algorithm rewards,
        algorithm values). Returns (samples[M] one per piece, per_step[T, N])."""
        G = segment_returns(
            ro.rewards, ro.terminated, ro.truncated, ro.last_values, ro.final_values, gamma
        )
        per_step, is_start = spread_from_segment_start(G, ro.terminated | ro.truncated)
        return G[is_start], per_step

    def mean_values(self, ro: Rollout) -> tuple[Tensor, Tensor, Tensor]:
        """(values[T, N], final_values[T, N], last_values[N]) of a *mean* critic, for the
        monitoring D~ that every algorithm logs (DPPO overrides: the mean of its quantiles)."""
        return ro.values, ro.final_values, ro.last_values

    def monitor_dtilde(self, ro: Rollout) -> Tensor:
        """The monitoring D~ samples [M]: Eq. (bootstrap) per episode piece of the rollout on
        the env's raw rewards, bootstrapped with a mean critic (:meth:`mean_values`), so PPO
        and the risk-aware algorithms are compared on the same statistic."""
        v, fv, lv = self.mean_values(ro)
        G = segment_returns(ro.raw_rewards, ro.terminated, ro.truncated, lv, fv, self.cfg.ppo.gamma)
        _, is_start = spread_from_segment_start(G, ro.terminated | ro.truncated)
        return G[is_start]

    def dtilde_logs(self, samples: Tensor | None) -> dict[str, float]:
        """risk/dtilde_{mean,var,cvar} at the algorithm's alpha of the given samples."""
        if samples is None or samples.numel() == 0:
            return {}
        a = self._log_alpha
        return {
            "risk/dtilde_mean": samples.mean().item(),
            "risk/dtilde_var": var(samples, a).item(),
            "risk/dtilde_cvar": cvar(samples, a).item(),
        }


def gaussian_kl_mean(mb: Minibatch, log_std_old: Tensor, mean: Tensor, log_std: Tensor) -> float:
    """Mean KL(old || new) over the minibatch's collected samples (detached): how far the
    update moved the policy from the behaviour policy (from ``mb.kl_means`` where set: the
    policy the update started at, ppo.overlap). Mirrored copies are left out: their
    old policy is the behaviour policy's mirror image, whose distance to the current policy
    is the policy's asymmetry, not the step; counted, it keeps the KL above the schedule's
    target at any learning rate and drives the rate to its floor (a Go2 run: 1e-5 by
    iteration 140, and no walking at 4.9M steps)."""
    ref = mb.old_means if mb.kl_means is None else mb.kl_means
    kl = gaussian_kl(ref, log_std_old, mean.detach(), log_std.detach())
    if mb.collected is not None:
        kl = kl[mb.collected]
    return kl.mean().item() if kl.numel() else 0.0
