"""alpha-DPPO: one policy pi(a | s, alpha) and one quantile critic Z(s, alpha) for every risk
level alpha (docs/risk.md, 'One policy for every alpha'; after Schneider et al., ICRA 2024,
with the critic conditioned on alpha as well).

* **The condition.** Each env holds a risk level alpha_n. Both nets get the feature
  a = log(alpha / alpha_min) / log(1 / alpha_min) as the last input column and are
  :class:`riskloco.rl.networks.FiLMMLP` (a scale and a shift of every hidden layer are
  functions of a), so neither can ignore it.
* **Drawing alpha.** At each reset: alpha = 1 with probability ``p_neutral``, otherwise
  log-uniform on [alpha_min, 1]; held for the episode. A fixed share of envs
  (``switch_share``) also re-draws every U(switch_steps) control steps, so the policy survives
  a switch (the bandit switches arms mid-episode). For the learner a switch ends the old
  alpha's segment like a time-out: its last step bootstraps with Z(s', old alpha) and GAE and
  the quantile targets do not run across it (the critic of alpha models a policy that keeps
  alpha).
* **The value.** V_n(s) = CVaR_{alpha_n} of the sorted quantiles of Z(s, alpha_n), each env
  with its own alpha (:func:`cvar_weights_batch`); GAE on it, as DPPO does with one alpha.
* **The critic.** K quantiles (default 200) trained on SR(lambda) targets with the quantile L1
  loss (default; or quantile-Huber), so its tail is a quantile, not an expectile.
* **Advantages** are normalised within ``alpha_bins`` log-alpha bins, so the envs of small
  alpha (whose CVaR advantages have their own scale) are not drowned by the rest.
* **Logs, per alpha bin** (``alpha/b<i>/...``, bin edges in ``alpha/edges``): return and fall
  share of the episodes that ended; their mean planar speed and tracking error (m/s, over the
  steps of each episode, where the env reports them in ``info["walk"]``, as the velocity task
  does); the critic's calibration, the share of episodes (without
  a switch) whose discounted Monte-Carlo return fell below the VaR_alpha Z predicted at their
  first state (about alpha when calibrated); and KL(pi(.|s, alpha) || pi(.|s, 1)) on a fixed
  probe batch at alpha 0.05, 0.25 and 0.5.

``sampling = "fixed"`` puts every env at ``--risk.alpha`` with unconditioned nets and no
switches: DPPO with this block's critic settings (the regression test holds it to DPPO).
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from riskloco.rl.algorithms.base import Processed
from riskloco.rl.algorithms.dppo import DPPO
from riskloco.rl.networks import alpha_feature, quantile_taus
from riskloco.rl.storage import Rollout, compute_gae

__all__ = [
    "AlphaDPPO",
    "PROBE_ALPHAS",
    "alpha_bin_edges",
    "binned_normalize",
    "cvar_weights_batch",
    "draw_alphas",
    "quantile_var",
]

#: the risk levels whose KL to alpha = 1 is logged on the probe batch
PROBE_ALPHAS = (0.05, 0.25, 0.5)
_PROBE_ROWS = 512
_ALPHA_SEED_OFFSET = 0xA1FA


def _tail_counts(num_quantiles: int, alpha: Tensor) -> Tensor:
    """k[N] = ceil(alpha K) clamped to [1, K] (:func:`riskloco.rl.risk.tail_count`, per env;
    rounded at 1e-6 first, so a float32 0.2 x 5 is 1, not 2). alpha[N] -> long [N]."""
    K = int(num_quantiles)
    return torch.ceil(torch.round(alpha.double() * K * 1e6) / 1e6).clamp(1, K).long()


def cvar_weights_batch(num_quantiles: int, alpha: Tensor) -> Tensor:
    """Per-row weights w[N, K] over sorted quantiles with sum_k w * q_sorted = CVaR_alpha_n
    (each row sums to 1): 1/K on the ceil(alpha K) - 1 lowest, the boundary quantile at its
    fractional weight. alpha[N] in (0, 1] -> [N, K]. Row n equals
    ``dppo.cvar_weights(K, alpha[n])``."""
    K = int(num_quantiles)
    a = alpha.to(torch.float64)
    k = _tail_counts(K, alpha).to(torch.float64)
    j = torch.arange(K, dtype=torch.float64)
    w = torch.where(j[None] < (k - 1)[:, None], 1.0 / K, 0.0)
    edge = (a - (k - 1) / K)[:, None]
    w = torch.where(j[None] == (k - 1)[:, None], edge, w)
    return (w / a[:, None]).to(torch.float32)


def quantile_var(quantiles: Tensor, alpha: Tensor) -> Tensor:
    """VaR_alpha of equally weighted quantiles: the ceil(alpha K)-th smallest.
    quantiles[N, K], alpha[N] -> [N]."""
    k = _tail_counts(quantiles.shape[-1], alpha) - 1
    q = torch.sort(quantiles, dim=-1).values
    return q.gather(-1, k.unsqueeze(-1)).squeeze(-1)


def draw_alphas(n: int, alpha_min: float, p_neutral: float, gen: torch.Generator) -> Tensor:
    """n risk levels: 1 with probability p_neutral, else log-uniform on [alpha_min, 1]. -> [n]."""
    u = torch.rand(n, generator=gen, device=gen.device)
    v = torch.rand(n, generator=gen, device=gen.device)
    a = torch.exp(math.log(alpha_min) * (1.0 - v))
    return torch.where(u < p_neutral, torch.ones_like(a), a)


def alpha_bin_edges(alpha_min: float, bins: int) -> Tensor:
    """bins + 1 edges, log-spaced on [alpha_min, 1]; alpha = 1 falls in the last bin."""
    return torch.exp(torch.linspace(math.log(alpha_min), 0.0, bins + 1))


def alpha_bins_of(alpha: Tensor, edges: Tensor) -> Tensor:
    """The bin index of each alpha[...] (0 .. len(edges) - 2) -> [...] long."""
    inner = edges[1:-1].contiguous()
    return torch.bucketize(alpha.contiguous(), inner, right=True)


def binned_normalize(adv: Tensor, bins: Tensor, num_bins: int, eps: float = 1e-8) -> Tensor:
    """Advantages standardised within each bin. adv[...], bins[...] long -> [...]; a bin with
    fewer than 2 samples is only centred."""
    a, b = adv.reshape(-1), bins.reshape(-1)
    ones = torch.ones_like(a)
    n = torch.zeros(num_bins).index_add_(0, b, ones)
    s1 = torch.zeros(num_bins).index_add_(0, b, a)
    mean = s1 / n.clamp(min=1)
    d = a - mean[b]
    s2 = torch.zeros(num_bins).index_add_(0, b, d * d)
    std = torch.sqrt(s2 / (n - 1).clamp(min=1))
    std = torch.where(n >= 2, std, torch.ones_like(std))
    return (d / (std[b] + eps)).reshape(adv.shape)


class AlphaDPPO(DPPO):
    name = "alpha-dppo"

    def init_algorithm_state(self) -> None:
        c = self.cfg.alpha_dppo
        self.ac = c
        self.K = int(c.num_quantiles)
        self.taus = quantile_taus(self.K)
        self.conditioned = c.sampling != "fixed"
        self.obs_extra = 1 if self.conditioned else 0
        self._alpha = float(self.cfg.risk.alpha)
        self._log_alpha = 1.0 if self.conditioned else self._alpha
        n = self.num_envs
        # the learner's device (the runner builds the algorithm under its device context)
        dev = torch.get_default_device()
        self.gen = torch.Generator(device=dev).manual_seed(int(self.cfg.seed) + _ALPHA_SEED_OFFSET)
        self.edges = alpha_bin_edges(c.alpha_min, c.alpha_bins)
        if self.conditioned:
            self.env_alpha = draw_alphas(n, c.alpha_min, c.p_neutral, self.gen)
            self.switcher = torch.rand(n, generator=self.gen, device=dev) < c.switch_share
        else:
            self.env_alpha = torch.full((n,), self._alpha)
            self.switcher = torch.zeros(n, dtype=torch.bool)
        self._w: Tensor | None = None
        self.timer = self._draw_timers(n)
        T = self.cfg.ppo.num_steps
        self.step_alpha = torch.zeros(T, n)
        # per-env episode bookkeeping (the calibration and the per-bin logs)
        self.ep_ret = torch.zeros(n)
        self.ep_disc = torch.zeros(n)
        self.ep_pow = torch.ones(n)
        self.ep_var0 = torch.full((n,), float("nan"))
        self.ep_switched = torch.zeros(n, dtype=torch.bool)
        self.ep_alpha = self.env_alpha.clone()
        self.ep_len = torch.zeros(n)
        self.ep_walk = torch.zeros(n, 2)  # summed (speed, tracking error) of the episode
        # rows (alpha, return, fell, below VaR or nan, mean speed, mean tracking error or nan)
        self._ended: list[Tensor] = []
        self.probe: Tensor | None = None  # raw env obs [P, O] for the KL logs

    def _draw_timers(self, n: int) -> Tensor:
        lo, hi = self.ac.switch_steps
        top = int(max(lo, hi)) + 1
        return torch.randint(int(lo), top, (n,), generator=self.gen, device=self.gen.device)

    # -- the value of each env at its own alpha -------------------------------------------
    @property
    def alpha(self) -> float:
        return self._alpha

    def value_from_output(self, out: Tensor) -> Tensor:
        """CVaR_{alpha_n} of row n's sorted quantiles (rows = the envs, in order)."""
        if self._w is None:  # the envs' weights, until an env's alpha changes
            self._w = cvar_weights_batch(self.K, self.env_alpha)
        return (torch.sort(out, dim=-1).values * self._w.to(out.dtype)).sum(-1)

    def value_at(self, out: Tensor, alpha: Tensor) -> Tensor:
        """out[N, K] quantiles, alpha[N] -> CVaR_alpha [N]."""
        w = cvar_weights_batch(self.K, alpha).to(out.dtype)
        return (torch.sort(out, dim=-1).values * w).sum(-1)

    def augment_obs(self, obs: Tensor | None, critic_obs: Tensor) -> tuple[Tensor | None, Tensor]:
        if not self.conditioned:
            return obs, critic_obs
        f = alpha_feature(self.env_alpha, self.ac.alpha_min).unsqueeze(-1)
        obs = None if obs is None else torch.cat([obs, f], -1)
        return obs, torch.cat([critic_obs, f], -1)

    def final_obs_extra(self, idx: Tensor) -> Tensor:
        if not self.conditioned:
            return torch.zeros(idx.numel(), 0)
        return alpha_feature(self.env_alpha[idx], self.ac.alpha_min).unsqueeze(-1)

    @property
    def critic_block(self) -> Any:
        return self.ac

    @torch.no_grad()
    def compute_advantages(self) -> None:
        """``cvar_gae``: DPPO's GAE on V = CVaR. ``premium``: GAE(lambda) on the mean of the
        quantiles minus the one-step premium gamma D(s') - D(s), D = mean - CVaR_alpha (0 after
        a termination, D of the final state at a time-out or a switch), each step at the
        alpha it was taken with."""
        if self.ac.advantage == "cvar_gae":
            super().compute_advantages()
            return
        ro, cfg = self.storage.data, self.cfg.ppo
        mean, fmean, lmean = self.mean_values(ro)
        adv, ret = compute_gae(
            ro.rewards, mean, ro.terminated, ro.truncated, lmean, fmean, cfg.gamma, cfg.gae_lambda
        )
        gap, fgap, lgap = mean - ro.values, fmean - ro.final_values, lmean - ro.last_values
        zeros = torch.zeros_like(gap)
        step, _ = compute_gae(
            zeros, gap, ro.terminated, ro.truncated, lgap, fgap, cfg.gamma, 0.0
        )  # gamma D(s') - D(s)
        self._adv, self._ret = adv - step, ret

    # -- the runner's calls ---------------------------------------------------------------
    @torch.no_grad()
    def act(self, obs: Tensor, critic_obs: Tensor) -> Tensor:
        t = self._t
        if self.conditioned and bool(self.switcher.any()):
            self.timer -= self.switcher.long()
            if t > 0:  # a switch cuts the previous step's segment, which is in this rollout
                self._switch(t - 1, critic_obs)
        if self.conditioned and self.probe is None:
            self.probe = obs[:_PROBE_ROWS].float().clone()
        actions = super().act(obs, critic_obs)
        self.step_alpha[t].copy_(self.env_alpha)
        fresh = torch.isnan(self.ep_var0).nonzero().squeeze(-1)
        if fresh.numel():  # the VaR the critic predicts at each episode's first state
            out = self.storage.data.value_out[t, fresh]
            self.ep_var0[fresh] = quantile_var(out, self.env_alpha[fresh])
        return actions

    def _switch(self, prev: int, critic_obs: Tensor) -> None:
        """Envs whose timer ran out take a new alpha; step ``prev`` of their old alpha becomes
        a segment end that bootstraps with Z(s, old alpha) at the state s they are in now."""
        due = self.switcher & (self.timer <= 0)
        if not bool(due.any()):
            return
        ro = self.storage.data
        idx = due.nonzero().squeeze(-1)
        ended = ro.terminated[prev, idx] | ro.truncated[prev, idx]
        idx = idx[~ended]  # an env that just reset starts a fresh episode anyway
        if idx.numel():
            old = self.env_alpha[idx]
            f = alpha_feature(old, self.ac.alpha_min).unsqueeze(-1)
            out = self.critic_units(torch.cat([critic_obs[idx].float(), f], -1))
            ro.final_value_out[prev, idx] = out
            ro.final_values[prev, idx] = self.value_at(out, old)
            ro.truncated[prev, idx] = True
            self.ep_switched[idx] = True
        n = int(due.sum())
        self.env_alpha[due] = draw_alphas(n, self.ac.alpha_min, self.ac.p_neutral, self.gen)
        self._w = None
        self.timer[due] = self._draw_timers(n)

    @torch.no_grad()
    def process_env_step(
        self, reward: Tensor, terminated: Tensor, truncated: Tensor, info: dict[str, Any]
    ) -> None:
        super().process_env_step(reward, terminated, truncated, info)
        rew = reward.float().reshape(-1)
        term = terminated.bool().reshape(-1)
        done = term | truncated.bool().reshape(-1)
        self.ep_ret += rew
        self.ep_disc += self.ep_pow * rew
        self.ep_pow *= self.cfg.ppo.gamma
        self.ep_len += 1.0
        walk = info.get("walk")
        if walk is not None:
            self.ep_walk += walk.float().reshape(-1, 2)
        else:
            self.ep_walk.fill_(float("nan"))
        if not bool(done.any()):
            return
        idx = done.nonzero().squeeze(-1)
        below = (self.ep_disc[idx] < self.ep_var0[idx]).float()
        below = torch.where(self.ep_switched[idx], torch.full_like(below, float("nan")), below)
        walked = self.ep_walk[idx] / self.ep_len[idx].clamp(min=1.0).unsqueeze(-1)
        head = torch.stack([self.ep_alpha[idx], self.ep_ret[idx], term[idx].float(), below], -1)
        self._ended.append(torch.cat([head, walked], -1))
        if self.conditioned:
            self.env_alpha[idx] = draw_alphas(
                idx.numel(), self.ac.alpha_min, self.ac.p_neutral, self.gen
            )
            self._w = None
            self.timer[idx] = self._draw_timers(idx.numel())
        self._restart_episodes(idx)

    def _restart_episodes(self, idx: Tensor) -> None:
        self.ep_ret[idx] = 0.0
        self.ep_disc[idx] = 0.0
        self.ep_pow[idx] = 1.0
        self.ep_var0[idx] = float("nan")
        self.ep_switched[idx] = False
        self.ep_alpha[idx] = self.env_alpha[idx]
        self.ep_len[idx] = 0.0
        self.ep_walk[idx] = 0.0

    def process_rollout(self, ro: Rollout, adv: Tensor, ret: Tensor) -> Processed:
        c = self.ac
        targets = self.quantile_targets(ro)
        if c.loss == "l1":  # sorted once: the L1 loss reads them in order
            targets = torch.sort(targets, dim=-1).values
        if self.conditioned and self.cfg.ppo.normalize_advantage:
            adv = binned_normalize(adv, alpha_bins_of(self.step_alpha, self.edges), c.alpha_bins)
        logs = self.dtilde_logs(self.monitor_dtilde(ro))
        logs.update(self.alpha_logs())
        return Processed(
            adv, ret, value_targets=targets, value_norm_samples=targets.mean(-1), logs=logs
        )

    # -- logs -----------------------------------------------------------------------------
    @torch.no_grad()
    def alpha_logs(self) -> dict[str, float]:
        """Per alpha bin: episodes ended since the last update (count, return, fall share,
        critic calibration, mean speed and tracking error); KL to alpha = 1 on the probe
        batch."""
        out: dict[str, float] = {}
        if self._ended:
            rows = torch.cat(self._ended)
            self._ended = []
            b = alpha_bins_of(rows[:, 0], self.edges)
            for i in range(self.ac.alpha_bins):
                r = rows[b == i]
                if r.shape[0] == 0:
                    continue
                key = f"alpha/b{i}"
                out[f"{key}/episodes"] = float(r.shape[0])
                out[f"{key}/return"] = r[:, 1].mean().item()
                out[f"{key}/falls"] = r[:, 2].mean().item()
                cal = r[:, 3][~torch.isnan(r[:, 3])]
                if cal.numel():
                    out[f"{key}/below_var"] = cal.mean().item()
                    out[f"{key}/alpha_mean"] = r[:, 0].mean().item()
                if not bool(torch.isnan(r[:, 4:]).any()):
                    out[f"{key}/speed"] = r[:, 4].mean().item()
                    out[f"{key}/tracking_error"] = r[:, 5].mean().item()
        if self.conditioned and self.probe is not None:
            for a in PROBE_ALPHAS:
                out[f"alpha/kl_{a:g}"] = self.probe_kl(a)
        return out

    def probe_kl(self, alpha: float) -> float:
        """Mean KL(pi(.|s, alpha) || pi(.|s, 1)) over the probe batch (shared log-std: the
        squared mean gap over 2 sigma^2, summed over actions)."""
        assert self.probe is not None
        P = self.probe.shape[0]
        means = []
        for a in (alpha, 1.0):
            o, _ = self._with_alpha(self.probe, torch.full((P,), a))
            means.append(self.model.act_mean(o))
        var = torch.exp(2 * self.model.log_std)
        return ((means[0] - means[1]).pow(2) / (2 * var)).sum(-1).mean().item()

    def _with_alpha(self, obs: Tensor, alpha: Tensor) -> tuple[Tensor, Tensor]:
        """Raw env obs[P, O] at risk levels alpha[P] -> (actor input, critic input), normalised."""
        f = alpha_feature(alpha, self.ac.alpha_min).unsqueeze(-1)
        x = torch.cat([obs, f], -1)
        o = x if self.obs_norm is None else self.obs_norm(x)
        return o, o

    # -- state ----------------------------------------------------------------------------
    def algo_state(self) -> dict[str, Any]:
        return {
            "alpha_conditioned": self.conditioned,
            "alpha_min": float(self.ac.alpha_min),
            "obs_extra": self.obs_extra,
        }

    def runtime_state(self) -> dict[str, Tensor]:
        st = {
            k: getattr(self, k).clone()
            for k in (
                "env_alpha",
                "switcher",
                "timer",
                "ep_ret",
                "ep_disc",
                "ep_pow",
                "ep_var0",
                "ep_switched",
                "ep_alpha",
                "ep_len",
                "ep_walk",
            )
        }
        st["alpha_gen"] = self.gen.get_state()
        if self.probe is not None:
            st["probe"] = self.probe.clone()
        return st

    def load_runtime_state(self, state: dict[str, Tensor]) -> None:
        for k, v in state.items():
            if k == "alpha_gen":
                self.gen.set_state(v)
            else:
                setattr(self, k, v.clone())
        self._w = None

    def reset_runtime(self) -> None:
        """Episodes restarted (an inexact resume): fresh alphas and bookkeeping."""
        n = self.num_envs
        self._w = None
        if self.conditioned:
            self.env_alpha = draw_alphas(n, self.ac.alpha_min, self.ac.p_neutral, self.gen)
        self.timer = self._draw_timers(n)
        self._restart_episodes(torch.arange(n))
