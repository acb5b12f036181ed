"""Vectorised evaluation of policies in scenarios: episode returns, mean and CVaR.

Protocols (``--protocol``):

``paper``  the paper's: 1000 parallel worlds, 6000 control steps, state reset and
           re-randomised every 100 steps (episodes of 100 steps, about 60,000 per run)
``local``  256 worlds, 1000 steps, 100-step episodes (about 2,560 episodes): fits 2 cores
``smoke``  32 worlds, 200 steps, 100-step episodes: seconds, for tests and CI

Actions are deterministic (the policy mean). Commands span the full training range (no
curriculum). A world that falls is reset at once and starts a new episode, so a fall costs
the rest of that episode's return.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
import torch

from riskloco.envs.config import VelocityEnvConfig
from riskloco.envs.scenarios import check_scenario


@dataclass(frozen=True)
class EvalProtocol:
    name: str
    num_envs: int
    num_steps: int
    episode_steps: int

    def describe(self) -> str:
        return (
            f"protocol '{self.name}': {self.num_envs} worlds x {self.num_steps} control steps, "
            f"reset every {self.episode_steps} steps, deterministic actions"
        )


PROTOCOLS: dict[str, EvalProtocol] = {
    "paper": EvalProtocol("paper", 1000, 6000, 100),
    "local": EvalProtocol("local", 256, 1000, 100),
    "smoke": EvalProtocol("smoke", 32, 200, 100),
}


def get_protocol(name: str | EvalProtocol) -> EvalProtocol:
    if isinstance(name, EvalProtocol):
        return name
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; valid: {', '.join(PROTOCOLS)}")
    return PROTOCOLS[name]


def eval_env_config(
    scenario: str,
    protocol: EvalProtocol,
    variant: str = "fast",
    seed: int = 0,
    base: VelocityEnvConfig | None = None,
) -> VelocityEnvConfig:
    """The evaluation env: the training MDP at full command range, episodes of
    ``protocol.episode_steps`` steps, in ``scenario``."""
    check_scenario(scenario)
    cfg = base or VelocityEnvConfig()
    dt = cfg.sim.dt * cfg.sim.decimation
    return replace(
        cfg,
        num_envs=protocol.num_envs,
        seed=seed,
        scenario=scenario,
        episode_length_s=protocol.episode_steps * dt,
        sim=replace(cfg.sim, variant=variant),
        commands=replace(cfg.commands, curriculum=False),
    )


@torch.no_grad()
def rollout_returns(
    policy: Callable[[torch.Tensor], torch.Tensor],
    env,
    num_steps: int,
) -> pd.DataFrame:
    """Run ``policy`` for ``num_steps`` control steps in a batched ``env``; one row per
    ended episode: ``world``, ``return``, ``length``, ``terminated``.

    Episodes still running at the end are dropped (they are incomplete).
    """
    obs, _, _ = env.reset()
    rows_world, rows_ret, rows_len, rows_term = [], [], [], []
    ep_ret = torch.zeros(env.num_envs, dtype=torch.float64)
    ep_len = torch.zeros(env.num_envs, dtype=torch.long)
    for _ in range(num_steps):
        act = policy(obs)
        obs, _, rew, term, trunc, _ = env.step(act)
        ep_ret += rew.double()
        ep_len += 1
        done = term | trunc
        if done.any():
            ids = torch.nonzero(done).squeeze(1)
            rows_world.append(ids.numpy())
            rows_ret.append(ep_ret[ids].numpy().copy())
            rows_len.append(ep_len[ids].numpy().copy())
            rows_term.append(term[ids].numpy())
            ep_ret[ids] = 0.0
            ep_len[ids] = 0
    if not rows_world:
        return pd.DataFrame(columns=["world", "return", "length", "terminated"])
    return pd.DataFrame(
        {
            "world": np.concatenate(rows_world),
            "return": np.concatenate(rows_ret),
            "length": np.concatenate(rows_len),
            "terminated": np.concatenate(rows_term),
        }
    )


def evaluate(
    checkpoints: Sequence[str],
    scenarios: Sequence[str],
    protocol: str | EvalProtocol = "local",
    variant: str = "fast",
    seed: int = 0,
    progress: bool = True,
) -> pd.DataFrame:
    """Evaluate every checkpoint in every scenario; a tidy frame of episode returns with
    columns policy, algo, alpha, seed, scenario, world, return, length, terminated."""
    from riskloco.rl.checkpoint import load_policy

    proto = get_protocol(protocol)
    frames = []
    for ckpt in checkpoints:
        pol = load_policy(ckpt)
        for scen in scenarios:
            t0 = time.perf_counter()
            from riskloco.envs.velocity import VelocityEnv

            env = VelocityEnv(eval_env_config(scen, proto, variant, seed))
            df = rollout_returns(pol, env, proto.num_steps)
            dt = time.perf_counter() - t0
            df.insert(0, "scenario", scen)
            df.insert(0, "seed", policy_seed(pol))
            df.insert(0, "alpha", policy_alpha(pol))
            df.insert(0, "algo", pol.algo)
            df.insert(0, "policy", policy_label(pol))
            df["checkpoint"] = str(ckpt)
            frames.append(df)
            if progress:
                sps = proto.num_envs * proto.num_steps / dt
                print(
                    f"  {policy_label(pol):>14s} seed {policy_seed(pol)} | {scen:>9s}: "
                    f"{len(df)} episodes, mean {df['return'].mean():.3f}, "
                    f"falls {df['terminated'].mean():.1%} ({dt:.1f}s, {sps:,.0f} steps/s)",
                    flush=True,
                )
    return pd.concat(frames, ignore_index=True)


def policy_alpha(pol) -> float:
    a = getattr(pol, "alpha", None)
    return float(a) if a is not None else 1.0


def policy_seed(pol) -> int:
    cfg = getattr(pol, "config", None)
    if isinstance(cfg, dict):
        return int(cfg.get("seed", 0) or 0)
    return int(getattr(cfg, "seed", getattr(pol, "seed", 0)) or 0)


def policy_label(pol) -> str:
    """'PPO' or 'alpha=0.25' (CVaR-PPO) or 'cppo a=0.25' etc: the family member's name."""
    algo = getattr(pol, "algo", "ppo")
    alpha = policy_alpha(pol)
    if algo == "ppo" or alpha >= 1.0:
        return "PPO" if algo == "ppo" else f"{algo}"
    if algo == "cvar-ppo":
        return f"alpha={alpha:g}"
    return f"{algo} alpha={alpha:g}"


def summarize(episodes: pd.DataFrame, alphas: Sequence[float] = (0.1, 0.25)) -> pd.DataFrame:
    """Per (policy, seed, scenario): mean return, CVaR_a for each a, fall rate, episodes;
    then per (policy, scenario): mean over seeds with a 95% confidence interval (Student t
    over seeds when there are >= 2 seeds, else a bootstrap over episodes)."""
    from riskloco.rl.risk import cvar

    rows = []
    for (pol, seed, scen), g in episodes.groupby(["policy", "seed", "scenario"], sort=False):
        r = torch.as_tensor(g["return"].to_numpy(), dtype=torch.float64)
        row = {
            "policy": pol,
            "seed": seed,
            "scenario": scen,
            "episodes": len(g),
            "mean": float(r.mean()),
            "fall_rate": float(g["terminated"].mean()),
        }
        for a in alphas:
            row[f"cvar_{a:g}"] = float(cvar(r, a))
        rows.append(row)
    per_seed = pd.DataFrame(rows)
    metrics = ["mean", *[f"cvar_{a:g}" for a in alphas], "fall_rate"]
    out = []
    for (pol, scen), g in per_seed.groupby(["policy", "scenario"], sort=False):
        row = {"policy": pol, "scenario": scen, "seeds": len(g), "episodes": int(g["episodes"].sum())}
        for m in metrics:
            vals = g[m].to_numpy()
            row[m] = float(vals.mean())
            if len(vals) >= 2:
                half = _t95(len(vals) - 1) * vals.std(ddof=1) / math.sqrt(len(vals))
            else:
                half = _bootstrap_half_width(episodes, pol, scen, m, alphas)
            row[f"{m}_ci"] = float(half)
        out.append(row)
    return pd.DataFrame(out)


def _bootstrap_half_width(episodes, pol, scen, metric, alphas, n_boot: int = 200) -> float:
    from riskloco.rl.risk import cvar

    g = episodes[(episodes["policy"] == pol) & (episodes["scenario"] == scen)]
    x = g["return"].to_numpy() if metric != "fall_rate" else g["terminated"].to_numpy().astype(float)
    if len(x) < 2:
        return float("nan")
    rng = np.random.default_rng(0)
    idx = rng.integers(0, len(x), size=(n_boot, len(x)))
    samples = torch.as_tensor(x[idx], dtype=torch.float64)
    if metric.startswith("cvar_"):
        a = float(metric.split("_", 1)[1])
        stats = np.array([float(cvar(s, a)) for s in samples])
    else:
        stats = samples.mean(dim=1).numpy()
    lo, hi = np.percentile(stats, [2.5, 97.5])
    return float((hi - lo) / 2)


def _t95(dof: int) -> float:
    table = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}
    return table.get(dof, 1.96 + 2.4 / max(dof, 1))
