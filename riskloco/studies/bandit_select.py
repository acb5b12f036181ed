"""``riskloco select``: online selection among policies in the worlds of one scene, R
calibrated on other worlds of it."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from riskloco.envs.scenarios import check_scenario
from riskloco.paper import PAPER_BANDIT_STEPS, PAPER_BANDIT_TRIALS, PAPER_BLOCK_STEPS
from riskloco.progress import Progress
from riskloco.studies.bandit_report import convergence_step
from riskloco.studies.bandit_setup import (
    BANDIT_SCENES,
    RANGE_RULE,
    arm_block_returns,
    bandit_env_config,
    bandit_kwargs,
    check_at_least_a_block,
    check_bandit_name,
    check_counts,
    resolve_reward_range,
    reward_range_rule,
    run_blocks,
)
from riskloco.studies.core.common import atomic_write_csv, check_out_dir, unique_labels

__all__ = ["run_select"]


def run_select(
    checkpoints: Sequence[Any],
    scenario: str = "nominal",
    bandit: str = "eb-ucb",
    block_steps: int = PAPER_BLOCK_STEPS,
    total_steps: int = PAPER_BANDIT_STEPS,
    worlds: int = PAPER_BANDIT_TRIALS,
    variant: str = "fast",
    confidence: float = 0.05,
    reward_range: float | str | None = "auto",
    calibration_steps: int = 1000,
    out: str | Path = "results/select",
    seed: int = 0,
    progress: bool = True,
) -> dict[str, Any]:
    """``riskloco select``: online selection (Algorithm 2) in ``worlds`` worlds of one
    scene, each world its own bandit, arms warmed up in a random order per world.

    R: ``reward_range`` a number, ``"online"`` (running max - min), or ``"auto"``: the rule
    (:data:`RANGE_RULE`) on a calibration run, every arm alone for ``calibration_steps`` in
    other worlds of the scene (seed + 1000), so the selection's own worlds are not used to
    set it. Prints the R and confidence used, which policy the worlds converge to and when;
    writes ``<out>/select_<scenario>.csv`` (the history). Every input is checked before any
    simulation. Returns ``{"history", "reward_range", "path"}``.
    """
    from riskloco.bandit.batched import make_batched
    from riskloco.bandit.selector import OnlineSelector
    from riskloco.envs.velocity import VelocityEnv
    from riskloco.studies.core.evaluate import load_policies, policy_label, policy_seed
    from riskloco.studies.core.policies import shared_env_config

    check_bandit_name(bandit)
    check_counts(block_steps=block_steps, worlds=worlds, calibration_steps=calibration_steps)
    check_at_least_a_block(block_steps, total_steps=total_steps)
    if scenario not in BANDIT_SCENES:
        check_scenario(scenario, "--scenario")
    r_spec = resolve_reward_range(reward_range)
    bandit_kwargs(bandit, confidence, None, seed)
    o = check_out_dir(out)
    loaded = load_policies(checkpoints)
    pols = [p for p, _ in loaded]
    names = unique_labels([policy_label(p) for p in pols], [policy_seed(p) for p in pols])
    n_blocks = total_steps // block_steps
    cal_blocks = max(1, calibration_steps // block_steps) if r_spec == "auto" else 0
    bar = Progress(
        worlds * block_steps * (len(pols) * cal_blocks + n_blocks), "select", enabled=progress
    )
    if r_spec == "auto":
        cal = arm_block_returns(
            pols, scenario, block_steps, cal_blocks, worlds, variant, seed + 1000, bar
        )
        r_used: float | None = reward_range_rule(cal)
        r_text = f"{r_used:.4g} (rule: {RANGE_RULE}, calibrated on {cal_blocks} blocks per arm)"
    elif r_spec == "online":
        r_used, r_text = None, "online (each bandit's running max - min)"
    else:
        r_used, r_text = float(r_spec), f"{float(r_spec):.4g} (given)"
    kw = bandit_kwargs(bandit, confidence, r_used, seed)
    env = VelocityEnv(bandit_env_config(scenario, worlds, variant, seed, shared_env_config(pols)))
    try:
        sel = OnlineSelector(
            env,
            pols,
            make_batched(bandit, len(pols), worlds, **kw),
            block_steps=block_steps,
            policy_names=names,
            seed=seed,
        )
        hist = run_blocks(sel, n_blocks, bar, worlds * block_steps, "block")
    finally:
        env.close()
    path = atomic_write_csv(hist, o / f"select_{scenario}.csv")
    conf = kw.get("confidence", "n/a (none for this bandit)")
    print(f"bandit {bandit}, confidence {conf}, R = {r_text}")
    _print_selection(hist, names, scenario, worlds, path)
    return {"history": hist, "reward_range": r_used, "path": path}


def _print_selection(
    hist: pd.DataFrame, names: list[str], scenario: str, worlds: int, path: Path
) -> None:
    """What ``riskloco select`` prints after the run: each policy's share of the worlds now,
    its pulls, and which policy the worlds converged to and when."""
    last = hist[hist["block"] == hist["block"].max()]
    share = last["policy"].value_counts(normalize=True)
    top = str(share.index[0])
    conv = convergence_step(hist, top)
    print(
        f"selection after {int(hist['step'].max())} control steps in '{scenario}' "
        f"({worlds} worlds):"
    )
    for name in names:
        n = int((hist["policy"] == name).sum())
        print(
            f"  {name:>14s}: now chosen by {share.get(name, 0.0):.0%} of worlds, {n} pulls in all"
        )
    when = (
        "not yet (90% of worlds)"
        if math.isnan(conv)
        else f"from step {int(conv)} on (90% of worlds)"
    )
    print(f"converged to {top}: {when}. History: {path}")
