"""The bandit study (the paper's "Online Policy Selection and Regret").

For each scene, ``trials`` worlds run at once, each with its own bandit choosing among the K
policies every ``block_steps`` control steps from block returns alone (Algorithm 2). Written:
the selection-probability table at 1250 / 2500 / 3750 / 5000 steps, the cumulative-selection
figure, the regret figure (Eq. problem2 against the best arm's mean, measured separately by
running every arm alone in the same scene) and a Markdown summary.

Scenes (``BANDIT_SCENES``) are the hardware study's, set up for long runs: on ``flat`` the
robot follows random commands; on ``ramp`` it is sent across the ramp at 0.7 m/s and put
back at the start every 6 s; on ``grass`` it walks forward at 0.3-0.7 m/s across the hidden
obstacles and is put back every 12 s. Any scenario name of ``riskloco scenarios`` also works
(random commands in that scenario).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from riskloco.envs.config import VelocityEnvConfig
from riskloco.envs.scenarios import check_scenario
from riskloco.studies.common import atomic_write_csv, atomic_write_text, family_order, markdown_table

PAPER_STEPS = (1250, 2500, 3750, 5000)


def _forward(cfg: VelocityEnvConfig, vx: tuple[float, float], episode_s: float) -> VelocityEnvConfig:
    return replace(
        cfg,
        episode_length_s=episode_s,
        commands=replace(
            cfg.commands, lin_vel_x=vx, lin_vel_y=(0.0, 0.0), ang_vel_z=(0.0, 0.0), standing_fraction=0.0
        ),
        randomization=replace(cfg.randomization, yaw_range=(-0.05, 0.05), xy_range=0.2),
    )


BANDIT_SCENES: dict[str, Callable[[VelocityEnvConfig], VelocityEnvConfig]] = {
    "flat": lambda c: replace(c, scenario="flat"),
    "ramp": lambda c: _forward(replace(c, scenario="ramp"), (0.7, 0.7), 6.0),
    "grass": lambda c: _forward(replace(c, scenario="grass"), (0.3, 0.7), 12.0),
}


def bandit_env_config(scene: str, num_envs: int, variant: str = "fast", seed: int = 0) -> VelocityEnvConfig:
    base = VelocityEnvConfig()
    base = replace(
        base,
        num_envs=num_envs,
        seed=seed,
        sim=replace(base.sim, variant=variant),
        commands=replace(base.commands, curriculum=False),
    )
    if scene in BANDIT_SCENES:
        return BANDIT_SCENES[scene](base)
    check_scenario(scene)
    return replace(base, scenario=scene)


@torch.no_grad()
def arm_means(policies, scene: str, block_steps: int, blocks: int, worlds: int, variant: str, seed: int) -> pd.DataFrame:
    """Each arm run alone: mean and std of its block return (the regret's reference)."""
    from riskloco.envs.velocity import VelocityEnv

    rows = []
    for k, pol in enumerate(policies):
        env = VelocityEnv(bandit_env_config(scene, worlds, variant, seed + 1000))
        obs, _, _ = env.reset()
        rets = []
        for _ in range(blocks):
            r = torch.zeros(worlds, dtype=torch.float64)
            for _ in range(block_steps):
                obs, _, rew, *_ = env.step(pol(obs))
                r += rew.double()
            rets.append(r)
        x = torch.cat(rets).numpy()
        rows.append({"arm": k, "mean": float(x.mean()), "std": float(x.std(ddof=1)), "blocks": len(x)})
    return pd.DataFrame(rows)


def run_bandit_study(
    checkpoints: Sequence[str],
    out_dir: str | Path,
    scenes: Sequence[str] = ("flat", "ramp", "grass"),
    trials: int = 7,
    block_steps: int = 10,
    total_steps: int = 5000,
    bandit: str = "eb-ucb",
    variant: str = "fast",
    seed: int = 0,
    reference_worlds: int = 64,
    bandit_params: dict | None = None,
) -> dict[str, Path]:
    from riskloco.bandit import NAMES
    from riskloco.bandit.analysis import plot_cumulative_selection, plot_regret, regret_summary, selection_probability
    from riskloco.bandit.selector import OnlineSelector
    from riskloco.envs.velocity import VelocityEnv
    from riskloco.rl.checkpoint import load_policy
    from riskloco.studies.evaluate import policy_label

    if bandit not in NAMES:
        raise ValueError(f"unknown bandit {bandit!r}; valid: {', '.join(NAMES)}")
    if total_steps < block_steps:
        raise ValueError(f"total_steps ({total_steps}) must be >= block_steps ({block_steps})")
    out = Path(out_dir)
    policies = [load_policy(c) for c in checkpoints]
    names = [policy_label(p) for p in policies]
    n_blocks = total_steps // block_steps
    steps = [s for s in PAPER_STEPS if s <= n_blocks * block_steps] or [n_blocks * block_steps]
    histories, refs, probs = [], [], []
    paths: dict[str, Path] = {}
    for scene in scenes:
        print(f"bandit study: scene {scene}, {trials} trials, K={len(policies)}, T={block_steps}, {n_blocks} blocks")
        ref = arm_means(policies, scene, block_steps, max(1, 2000 // block_steps), reference_worlds, variant, seed)
        ref.insert(0, "policy", names)
        ref.insert(0, "scene", scene)
        refs.append(ref)
        env = VelocityEnv(bandit_env_config(scene, trials, variant, seed))
        sel = OnlineSelector(env, policies, bandit, block_steps=block_steps, policy_names=names, seed=seed, **(bandit_params or {}))
        hist = sel.run(n_blocks)
        hist.insert(0, "scene", scene)
        histories.append(hist)
        best = float(ref["mean"].max())
        p = selection_probability(hist.drop(columns="scene"), steps, policies=names)
        p = p.reset_index() if "policy" not in p.columns else p
        p.insert(0, "scene", scene)
        probs.append(p)
        paths[f"cumulative_{scene}"] = plot_cumulative_selection(
            hist.drop(columns="scene"), out / f"cumulative_selection_{scene}", trial=0, policies=names,
            title=f"Cumulative selection, one {scene} trial ({bandit}, T={block_steps})",
        )[0]
        paths[f"regret_{scene}"] = plot_regret(
            hist.drop(columns="scene"), best, out / f"regret_{scene}", title=f"Mean regret over {trials} {scene} trials"
        )[0]
        reg = regret_summary(hist.drop(columns="scene"), best)
        final = reg.iloc[-1]
        print(f"  best arm {names[int(ref['mean'].idxmax())]} (mean block return {best:.3f}); final regret {final['mean']:.2f} ± {final['std']:.2f}")
    history = pd.concat(histories, ignore_index=True)
    reference = pd.concat(refs, ignore_index=True)
    prob = pd.concat(probs, ignore_index=True)
    paths["history"] = atomic_write_csv(history, out / "bandit_history.csv")
    paths["arm_means"] = atomic_write_csv(reference, out / "bandit_arm_means.csv")
    paths["selection_probability"] = atomic_write_csv(prob, out / "bandit_selection_probability.csv")
    paths["report"] = atomic_write_text(
        out / "bandit.md", _report(history, reference, prob, bandit, block_steps, trials, names)
    )
    return paths


def convergence_step(history: pd.DataFrame, best_policy: str, share: float = 0.9) -> float:
    """First control step after which, in every later block, at least ``share`` of trials
    run ``best_policy`` (NaN if never)."""
    g = history.groupby("step")["policy"].apply(lambda s: float((s == best_policy).mean()))
    ok = (g >= share).to_numpy()[::-1]
    tail = np.cumprod(ok)[::-1]  # 1 where all later steps are ok
    idx = np.flatnonzero(tail)
    return float(g.index[idx[0]]) if idx.size else float("nan")


def _report(history, reference, prob, bandit, block_steps, trials, names) -> str:
    from riskloco.bandit.analysis import regret_summary

    lines = [
        "# Bandit study: online policy selection",
        "",
        f"Bandit `{bandit}`, block length T = {block_steps} control steps (50 Hz), {trials} trials",
        "per scene, each trial its own bandit seeing only block returns. The best arm is the one",
        "with the highest mean block return when every arm is run alone in the same scene.",
        "",
    ]
    order = family_order(names)
    for scene, h in history.groupby("scene", sort=False):
        ref = reference[reference["scene"] == scene]
        best = ref.loc[ref["mean"].idxmax(), "policy"]
        p = prob[prob["scene"] == scene].drop(columns="scene")
        lines += [f"## {scene}", "", "Arm means (each arm alone):", "", markdown_table(ref.drop(columns="scene")), ""]
        lines += ["Selection probability by control step:", "", markdown_table(p), ""]
        reg = regret_summary(h.drop(columns="scene"), float(ref["mean"].max()))
        last = reg.iloc[-1]
        conv = convergence_step(h, best)
        lines += [
            f"Best arm: **{best}**. Final cumulative regret {last['mean']:.2f} ± {last['std']:.2f} "
            f"after {int(reg.index[-1])} steps; 90% of trials on the best arm from step "
            f"{'never' if np.isnan(conv) else int(conv)} on.",
            "",
            f"![cumulative selection](cumulative_selection_{scene}.png) ![regret](regret_{scene}.png)",
            "",
        ]
    _ = order
    return "\n".join(lines)
