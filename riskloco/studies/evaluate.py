"""Vectorised evaluation of policies in scenarios: episode returns, mean and CVaR.

Protocols (``--protocol``):

``paper``  the paper's: 1000 parallel worlds, 6000 control steps, state reset and
           re-randomised every 100 steps (episodes of 100 steps, about 60,000 per run)
``local``  128 worlds, 1000 steps, 100-step episodes (about 1,280 episodes): fits 2 cores
``smoke``  32 worlds, 200 steps, 100-step episodes: seconds, for tests and CI
``demo``   64 worlds, 300 steps, 100-step episodes: what ``make demo`` runs

Actions are deterministic (the policy mean). Commands span the full training range (no
curriculum). A world that falls is reset at once and starts a new episode, so a fall costs
the rest of that episode's return. Every policy meets the same worlds: the eval env is
rebuilt from the same seed for each (common random numbers).
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import torch

from riskloco.envs.config import VelocityEnvConfig, evaluation_config
from riskloco.envs.scenarios import check_scenario

__all__ = [
    "EPISODE_COLUMNS",
    "EvalProtocol",
    "PROTOCOLS",
    "get_protocol",
    "eval_env_config",
    "rollout_returns",
    "evaluate",
    "summarize",
    "policy_alpha",
    "policy_seed",
    "policy_label",
]

#: columns of the episode table returned by :func:`evaluate`
EPISODE_COLUMNS = (
    "policy",
    "algo",
    "alpha",
    "seed",
    "scenario",
    "world",
    "return",
    "length",
    "terminated",
    "checkpoint",
)


@dataclass(frozen=True)
class EvalProtocol:
    """``num_envs`` worlds run ``num_steps`` control steps; episodes time out after
    ``episode_steps`` steps."""

    name: str
    num_envs: int
    num_steps: int
    episode_steps: int

    def __post_init__(self) -> None:
        for f in ("num_envs", "num_steps", "episode_steps"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"EvalProtocol.{f} must be an integer >= 1, got {v!r}")
        if self.episode_steps > self.num_steps:
            raise ValueError(
                f"EvalProtocol.episode_steps ({self.episode_steps}) must be <= num_steps "
                f"({self.num_steps}), or no episode would end"
            )

    def describe(self) -> str:
        return (
            f"protocol '{self.name}': {self.num_envs} worlds x {self.num_steps} control steps, "
            f"reset every {self.episode_steps} steps, deterministic actions"
        )


PROTOCOLS: dict[str, EvalProtocol] = {
    "paper": EvalProtocol("paper", 1000, 6000, 100),
    "local": EvalProtocol("local", 128, 1000, 100),
    "smoke": EvalProtocol("smoke", 32, 200, 100),
    "demo": EvalProtocol("demo", 64, 300, 100),
}


def get_protocol(name: str | EvalProtocol) -> EvalProtocol:
    if isinstance(name, EvalProtocol):
        return name
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; valid: {', '.join(PROTOCOLS)}")
    return PROTOCOLS[name]


def eval_env_config(
    scenario: str,
    protocol: str | EvalProtocol,
    variant: str = "fast",
    seed: int = 0,
    base: VelocityEnvConfig | None = None,
) -> VelocityEnvConfig:
    """The evaluation env: the training MDP at full command range, episodes of
    ``protocol.episode_steps`` steps, in ``scenario``."""
    check_scenario(scenario)
    protocol = get_protocol(protocol)
    cfg = base or VelocityEnvConfig()
    return evaluation_config(
        protocol.num_envs,
        seed=seed,
        variant=variant,
        scenario=scenario,
        episode_length_s=protocol.episode_steps * cfg.control_dt,
        base=cfg,
    )


@torch.no_grad()
def rollout_returns(
    policy: Callable[[torch.Tensor], Any],
    env,
    num_steps: int,
) -> pd.DataFrame:
    """Run ``policy`` for ``num_steps`` control steps in a batched ``env``; one row per
    ended episode: ``world``, ``return`` (undiscounted, float64), ``length`` (control steps),
    ``terminated`` (True: a fall; False: a time-out).

    Episodes still running at the end are dropped (they are incomplete).
    """
    obs, _, _ = env.reset()
    n = env.num_envs
    rows_world, rows_ret, rows_len, rows_term = [], [], [], []
    ep_ret = torch.zeros(n, dtype=torch.float64)
    ep_len = torch.zeros(n, dtype=torch.long)
    for _ in range(num_steps):
        act = torch.as_tensor(policy(obs))
        obs, _, rew, term, trunc, _ = env.step(act)
        ep_ret += torch.as_tensor(rew).double().reshape(n)
        ep_len += 1
        term = torch.as_tensor(term).reshape(n)
        done = term | torch.as_tensor(trunc).reshape(n)
        if done.any():
            ids = torch.nonzero(done).squeeze(1)
            rows_world.append(ids.numpy().copy())
            rows_ret.append(ep_ret[ids].numpy().copy())
            rows_len.append(ep_len[ids].numpy().copy())
            rows_term.append(term[ids].numpy().copy())
            ep_ret[ids] = 0.0
            ep_len[ids] = 0
    if not rows_world:
        return pd.DataFrame(
            {
                "world": pd.Series(dtype=np.int64),
                "return": pd.Series(dtype=np.float64),
                "length": pd.Series(dtype=np.int64),
                "terminated": pd.Series(dtype=bool),
            }
        )
    return pd.DataFrame(
        {
            "world": np.concatenate(rows_world).astype(np.int64),
            "return": np.concatenate(rows_ret),
            "length": np.concatenate(rows_len).astype(np.int64),
            "terminated": np.concatenate(rows_term).astype(bool),
        }
    )


def _load(item) -> tuple[Any, str]:
    """A checkpoint path -> (policy, path); an already-built policy passes through (its
    ``name`` stands in for the path)."""
    if isinstance(item, str | os.PathLike):
        from riskloco.rl.checkpoint import load_policy

        return load_policy(item), str(item)
    if not callable(item):
        raise TypeError(
            f"expected a checkpoint path or a policy callable, got {type(item).__name__}"
        )
    return item, str(getattr(item, "name", "") or type(item).__name__)


def evaluate(
    checkpoints: Sequence[Any],
    scenarios: Sequence[str],
    protocol: str | EvalProtocol = "local",
    variant: str = "fast",
    seed: int = 0,
    progress: bool = True,
) -> pd.DataFrame:
    """Evaluate every checkpoint in every scenario; a tidy frame of episode returns with
    columns :data:`EPISODE_COLUMNS` (policy, algo, alpha, seed, scenario, world, return,
    length, terminated, checkpoint).

    ``checkpoints`` are checkpoint files or policy objects (callables ``obs -> actions``
    with optional ``algo``, ``alpha``, ``config``, ``name`` attributes, as
    :func:`riskloco.rl.checkpoint.load_policy` returns). ``seed`` seeds the eval env (the
    same worlds for every policy); the ``seed`` column is the policy's training seed.
    """
    from riskloco.envs.velocity import VelocityEnv

    proto = get_protocol(protocol)
    scenarios = list(scenarios)
    if not checkpoints or not scenarios:
        raise ValueError("need at least one checkpoint and one scenario")
    for scen in scenarios:
        check_scenario(scen)
    frames = []
    seen: dict[tuple[str, int], str] = {}
    for item in checkpoints:
        pol, source = _load(item)
        label, pseed = policy_label(pol), policy_seed(pol)
        if (label, pseed) in seen:
            warnings.warn(
                f"{source} and {seen[label, pseed]} are both {label!r} seed {pseed}: their "
                "episodes are pooled as one seed in summaries",
                stacklevel=2,
            )
        seen[label, pseed] = source
        for scen in scenarios:
            t0 = time.perf_counter()
            env = VelocityEnv(eval_env_config(scen, proto, variant, seed))
            try:
                df = rollout_returns(pol, env, proto.num_steps)
            finally:
                env.close()
            dt = time.perf_counter() - t0
            df.insert(0, "scenario", scen)
            df.insert(0, "seed", pseed)
            df.insert(0, "alpha", policy_alpha(pol))
            df.insert(0, "algo", str(getattr(pol, "algo", "ppo")))
            df.insert(0, "policy", label)
            df["checkpoint"] = source
            frames.append(df)
            if progress:
                sps = proto.num_envs * proto.num_steps / max(dt, 1e-9)
                mean = df["return"].mean() if len(df) else float("nan")
                falls = df["terminated"].mean() if len(df) else float("nan")
                print(
                    f"  {label:>14s} seed {pseed} | {scen:>9s}: "
                    f"{len(df)} episodes, mean {mean:.3f}, "
                    f"falls {falls:.1%} ({dt:.1f}s, {sps:,.0f} steps/s)",
                    flush=True,
                )
    return pd.concat(frames, ignore_index=True).loc[:, list(EPISODE_COLUMNS)]


def policy_alpha(pol) -> float:
    a = getattr(pol, "alpha", None)
    return float(a) if a is not None else 1.0


def policy_seed(pol) -> int:
    """The policy's training seed (from its config; 0 when unknown)."""
    cfg = getattr(pol, "config", None)
    if isinstance(cfg, dict):
        return int(cfg.get("seed", 0) or 0)
    return int(getattr(cfg, "seed", getattr(pol, "seed", 0)) or 0)


def policy_label(pol) -> str:
    """The family member's name: ``'PPO'``, ``'alpha=0.25'`` (CVaR-PPO), ``'cppo
    alpha=0.25'`` (other risk-aware algorithms), or the algorithm's name at alpha = 1."""
    algo = str(getattr(pol, "algo", "ppo"))
    alpha = policy_alpha(pol)
    if algo == "ppo":
        return "PPO"
    if alpha >= 1.0:
        return algo
    if algo == "cvar-ppo":
        return f"alpha={alpha:g}"
    return f"{algo} alpha={alpha:g}"


def summarize(episodes: pd.DataFrame, alphas: Sequence[float] = (0.1, 0.25)) -> pd.DataFrame:
    """Per (policy, seed, scenario): mean return, CVaR_a for each a, fall rate, episodes;
    then per (policy, scenario): mean over seeds with a 95% confidence interval (Student t
    over seeds when there are >= 2 seeds, else a bootstrap over episodes).

    Returns one row per (policy, scenario): ``policy``, ``scenario``, ``seeds``,
    ``episodes``, then for each metric ``m`` in (mean, cvar_<a>..., fall_rate) the columns
    ``m`` and ``m_ci`` (the interval's half width).
    """
    from riskloco.rl.risk import check_alpha, cvar

    alphas = [check_alpha(a) for a in alphas]
    metrics = ["mean", *[f"cvar_{a:g}" for a in alphas], "fall_rate"]
    eps = episodes[episodes["return"].notna()]
    rows = []
    for (pol, seed, scen), g in eps.groupby(["policy", "seed", "scenario"], sort=False):
        r = torch.tensor(g["return"].to_numpy(dtype=np.float64))
        row = {
            "policy": pol,
            "seed": seed,
            "scenario": scen,
            "episodes": len(g),
            "mean": float(r.mean()),
            "fall_rate": float(g["terminated"].astype(float).mean()),
        }
        for a in alphas:
            row[f"cvar_{a:g}"] = float(cvar(r, a))
        rows.append(row)
    per_seed = pd.DataFrame(rows)
    out = []
    for (pol, scen), g in per_seed.groupby(["policy", "scenario"], sort=False):
        row = {
            "policy": pol,
            "scenario": scen,
            "seeds": len(g),
            "episodes": int(g["episodes"].sum()),
        }
        boot = None if len(g) >= 2 else _bootstrap_half_widths(eps, pol, scen, alphas)
        for m in metrics:
            vals = g[m].to_numpy(dtype=np.float64)
            row[m] = float(vals.mean())
            if boot is None:
                row[f"{m}_ci"] = float(t95(len(vals) - 1) * vals.std(ddof=1) / math.sqrt(len(vals)))
            else:
                row[f"{m}_ci"] = boot[m]
        out.append(row)
    cols = ["policy", "scenario", "seeds", "episodes"]
    for m in metrics:
        cols += [m, f"{m}_ci"]
    return pd.DataFrame(out, columns=cols)


def _batched_cvar(samples: torch.Tensor, alpha: float) -> torch.Tensor:
    """riskloco.rl.risk.cvar on each row of samples[B, n] -> [B]."""
    from riskloco.rl.risk import cvar

    try:
        return torch.vmap(lambda s: cvar(s, alpha))(samples)
    except Exception:  # noqa: BLE001  (an implementation vmap cannot trace)
        return torch.stack([cvar(s, alpha) for s in samples])


def _bootstrap_half_widths(
    episodes: pd.DataFrame, pol, scen, alphas: Sequence[float], n_boot: int = 200
) -> dict[str, float]:
    """Half widths of percentile-bootstrap 95% intervals over the episodes of one
    (policy, scenario), for every metric; NaN with fewer than 2 episodes."""
    g = episodes[(episodes["policy"] == pol) & (episodes["scenario"] == scen)]
    keys = ["mean", *[f"cvar_{a:g}" for a in alphas], "fall_rate"]
    n = len(g)
    if n < 2:
        return dict.fromkeys(keys, float("nan"))
    rng = np.random.default_rng(0)
    idx = rng.integers(0, n, size=(n_boot, n))
    ret = torch.tensor(g["return"].to_numpy(dtype=np.float64)[idx])
    falls = g["terminated"].to_numpy(dtype=np.float64)[idx]
    stats = {"mean": ret.mean(dim=1).numpy(), "fall_rate": falls.mean(axis=1)}
    for a in alphas:
        stats[f"cvar_{a:g}"] = _batched_cvar(ret, a).numpy()
    out = {}
    for k in keys:
        lo, hi = np.percentile(stats[k], [2.5, 97.5])
        out[k] = float((hi - lo) / 2)
    return out


_T975 = (
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
)  # fmt: skip


def t95(dof: int) -> float:
    """Two-sided 95% Student t quantile (t_0.975) for ``dof`` degrees of freedom: a table
    to 30, the Cornish-Fisher expansion beyond (error < 1e-4); NaN for dof < 1."""
    if dof < 1:
        return float("nan")
    if dof <= len(_T975):
        return _T975[dof - 1]
    z = 1.959963984540054
    return z + (z**3 + z) / (4 * dof) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * dof**2)
