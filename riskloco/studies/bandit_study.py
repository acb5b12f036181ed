"""The bandit study (the paper's "Online Policy Selection and Regret").

For each scene, ``trials`` worlds run at once, each with its own bandit choosing among the K
policies every ``block_steps`` control steps from block returns alone (Algorithm 2).

Reference (the regret's ``E[X_k*]``): every arm is first run *alone* in the bandit's own
worlds (the same env config and seed, the same number of worlds), so the arms' mean block
returns are measured where the bandit plays; the best arm is the one with the highest mean,
and the arms tied with it (paired by world, :mod:`riskloco.studies.core.stats`) are listed.
Reported beside the paper's regret ``R(H) = H E[X_k*] - sum X`` (realised returns) is the
selection-only regret ``sum_e (mu* - mu_{k_e})`` (the sum of the gaps of the arms chosen,
which does not carry the block-to-block noise of the realised returns), and the
selection-only regret of choosing uniformly at random (``H (mu* - mean_k mu_k)``).

Reward range R (EB-UCB's ``3 R ln(3/d_e) / N`` term, UCB1's scale, ...), the rule: measured
once per scene from the reference block returns of every arm pooled, ``R = q95 - q05`` (the
central 90% range). The full ``max - min`` is set by the few low blocks right after a
reset (a fall or a return to the ramp's start) and measures about 7x the per-block spread,
which makes the bonus swamp every gap (the bandit then explores like round robin). Override with
``reward_range=<number>``, or ``"online"`` for the bandit's own running ``max - min``.
The report prints R and the confidence used, and an offline replay of the reference block
returns shows how the choice of R changes the result (the check that the choice matters).

Warm-up: each trial warms the arms up in its own random order (``warmup="random"``), so the
low block after the first reset does not always go to arm 0. Selection probabilities are the
share of selections in the blocks ending in ``(s - window, s]``, averaged over trials (with
7 trials a single block could only give multiples of 1/7), with a Student t interval over
trials.

Scenes (``BANDIT_SCENES``) are the hardware study's, set up for long runs: on ``flat`` the
robot follows random commands; on ``ramp`` it is sent across the ramp at 0.7 m/s and put
back at the start every 6 s; on ``grass`` it walks forward at 0.3-0.7 m/s across the hidden
obstacles and is put back every 12 s. Any scenario name of ``riskloco scenarios`` also works
(random commands in that scenario).

The study's run and its trials live here; the scenes, the reward range and the input checks
in :mod:`riskloco.studies.bandit_setup`, the tables, figures and report in
:mod:`riskloco.studies.bandit_report`, ``riskloco select`` in
:mod:`riskloco.studies.bandit_select` (all re-exported here).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from riskloco.domains import comma_list
from riskloco.io import check_output_dir, output_lock
from riskloco.paper import (
    PAPER_ARMS,
    PAPER_BANDIT_STEPS,
    PAPER_BANDIT_TRIALS,
    PAPER_BLOCK_STEPS,
)
from riskloco.paper import PAPER_STEPS as PAPER_STEPS
from riskloco.progress import Progress
from riskloco.studies.bandit_report import (
    RANGE_COLUMNS,
    atomic_figure,
    convergence_step,
    reference_table,
    regret_table,
    report_markdown,
    selection_table,
    window_shares,
)
from riskloco.studies.bandit_select import run_select
from riskloco.studies.bandit_setup import (
    BANDIT_SCENES,
    RANGE_RULE,
    BanditPlan,
    arm_block_returns,
    bandit_env_config,
    bandit_kwargs,
    check_study_inputs,
    range_sensitivity,
    resolve_reward_range,
    reward_range_rule,
    run_blocks,
)
from riskloco.studies.bandit_setup import RANGE_QUANTILES as RANGE_QUANTILES
from riskloco.studies.core.common import (
    atomic_write_csv,
    atomic_write_text,
    check_out_dir,
    unique_labels,
)
from riskloco.studies.core.configs import BanditStudy
from riskloco.studies.core.policies import shared_env_config

__all__ = [
    "BANDIT_SCENES",
    "RANGE_RULE",
    "bandit_env_config",
    "arm_block_returns",
    "reward_range_rule",
    "resolve_reward_range",
    "bandit_kwargs",
    "check_study_inputs",
    "run",
    "run_bandit_study",
    "run_select",
    "paper_arms",
    "convergence_step",
    "window_shares",
]


def paper_arms(checkpoints: Sequence[str]) -> list[str]:
    """The paper's bandit arms among ``checkpoints``.

    When some of them are levels (``FILE@ALPHA``) of one alpha-conditioned network
    (:func:`riskloco.rl.checkpoint.levels_by_file`), the arms are its levels at the paper's
    arms' alphas, 0.05, 0.25 and 1 (alpha 1 in PPO's place), those of them that are there,
    or all its levels when fewer than two are: the bandit turns
    the network's knob. Otherwise they are :data:`riskloco.paper.PAPER_ARMS`, CVaR-PPO at
    alpha = 0.05 and 0.25 and PPO (the first checkpoint of each, e.g. seed 0 in family
    order), when at least two of them are there; else every checkpoint."""
    from riskloco.rl.checkpoint import levels_by_file, load_policy
    from riskloco.studies.core.evaluate import policy_label

    levels = levels_by_file(checkpoints)
    if len(levels) == 1 and len(knob := next(iter(levels.values()))) >= 2:
        at = [knob[a] for a in (0.05, 0.25, 1.0) if a in knob]
        return at if len(at) >= 2 else [knob[a] for a in sorted(knob)]
    picked: dict[str, str] = {}
    for c in checkpoints:
        lab = policy_label(load_policy(c))
        if lab in PAPER_ARMS and lab not in picked:
            picked[lab] = c
    return [picked[w] for w in PAPER_ARMS if w in picked] if len(picked) >= 2 else list(checkpoints)


def run(cfg: BanditStudy) -> dict[str, Path]:
    """The bandit study: online selection among the family, several trials per scene."""
    from riskloco.studies.core.evaluate import checked_family

    # the flags are checked by the study itself, before any simulation (check_study_inputs)
    check_output_dir(cfg.out)
    ckpts = checked_family(cfg.checkpoints)
    if not cfg.checkpoints:  # the shipped family: the paper's three arms of it
        ckpts = paper_arms(ckpts)
    with output_lock(cfg.out, label="riskloco study bandit"):
        return run_bandit_study(
            ckpts,
            cfg.out,
            scenes=comma_list(cfg.scenes),
            trials=cfg.trials,
            block_steps=cfg.block_steps,
            total_steps=cfg.total_steps,
            bandit=cfg.bandit,
            variant=cfg.variant,
            confidence=cfg.confidence,
            reward_range=cfg.reward_range,
            prob_window=cfg.prob_window,
            reference_steps=cfg.reference_steps,
        )


def run_bandit_study(
    checkpoints: Sequence[Any],
    out_dir: str | Path,
    scenes: Sequence[str] = ("flat", "ramp", "grass"),
    trials: int = PAPER_BANDIT_TRIALS,
    block_steps: int = PAPER_BLOCK_STEPS,
    total_steps: int = PAPER_BANDIT_STEPS,
    bandit: str = "eb-ucb",
    variant: str = "fast",
    seed: int = 0,
    bandit_params: dict | None = None,
    reference_steps: int | None = None,
    progress: bool = True,
    confidence: float = 0.05,
    reward_range: float | str | None = "auto",
    prob_window: int = 500,
    n_boot: int = 2000,
) -> dict[str, Path]:
    """Run the bandit study (module docstring) and write, under ``out_dir``:
    ``bandit_history.csv`` (one row per scene, trial and block), ``bandit_arm_means.csv``
    (each arm alone in the bandit's worlds: mean block return with a paired 95% interval,
    ``in_best_set``), ``bandit_selection_probability.csv`` (scene, policy, and per step of
    :data:`riskloco.paper.PAPER_STEPS` reached (else the last step) the window share and its
    ``_lo`` / ``_hi`` bounds), ``bandit_regret.csv`` (per scene and step: the paper's regret
    and the selection-only regret, mean, std and 95% interval over trials, and the
    uniform-choice selection-only regret), ``bandit_range.csv`` (the R used per scene and the
    replay of other choices), per scene ``cumulative_selection_<scene>`` and
    ``regret_<scene>`` figures (PNG and SVG), and ``bandit.md``.

    ``checkpoints`` are files or policy objects; policies with the same label get their seed
    appended. ``reference_steps``: how long each arm runs alone (default ``total_steps``).
    Every input is checked before the first simulation (:func:`check_study_inputs`).
    Returns the paths by kind.
    """
    from riskloco.studies.core.evaluate import load_policies, policy_label, policy_seed

    plan = check_study_inputs(
        scenes, trials, block_steps, total_steps, bandit, variant, seed, bandit_params,
        reference_steps, confidence, reward_range, prob_window, n_boot,
    )  # fmt: skip
    if len(checkpoints) < 1:
        raise ValueError("need at least one policy (arm)")
    out = check_out_dir(out_dir)
    policies = [p for p, _ in load_policies(checkpoints)]
    names = unique_labels([policy_label(p) for p in policies], [policy_seed(p) for p in policies])
    bar = Progress(
        len(plan.scenes) * trials * (len(policies) * plan.ref_blocks + plan.n_blocks) * block_steps,
        "bandit study",
        enabled=progress,
    )
    paths: dict[str, Path] = {}
    scenes_done = [
        _study_scene(plan, si, scene, policies, names, out, bar, paths)
        for si, scene in enumerate(plan.scenes)
    ]
    return _write_study(plan, scenes_done, names, out, paths)


def _simulate_scene(
    plan: BanditPlan, si: int, scene: str, policies: list, names: list[str], bar: Progress
) -> dict[str, Any]:
    """One scene simulated: every arm alone (the reference), then the bandits. Returns the
    reference block returns ``ref``, its table ``ref_df`` and ``best_set``, the R used
    (``r_used``, ``r_text``) and the bandits' history ``hist``."""
    from riskloco.bandit.batched import make_batched
    from riskloco.bandit.selector import OnlineSelector
    from riskloco.envs.velocity import VelocityEnv

    trials, block_steps, seed = plan.trials, plan.block_steps, plan.seed
    bar.finished(
        f"scene {scene}: each of K={len(policies)} arms alone, then {trials} trials x "
        f"{plan.n_blocks} blocks of T={block_steps}"
    )
    ref = arm_block_returns(
        policies, scene, block_steps, plan.ref_blocks, trials, plan.variant, seed, bar
    )
    ref_df, best_set = reference_table(ref, names, scene, plan.n_boot, seed)
    rule = reward_range_rule(ref)
    if plan.r_spec == "auto":
        r_used, r_text = rule, f"{rule:.4g} (rule: {RANGE_RULE})"
    elif plan.r_spec == "online":
        r_used, r_text = None, "online (each bandit's running max - min of its returns)"
    else:
        r_used, r_text = float(plan.r_spec), f"{float(plan.r_spec):.4g} (given)"
    warm_seed = int(np.random.SeedSequence([seed, si]).generate_state(1)[0])
    kw = bandit_kwargs(plan.bandit, plan.confidence, r_used, warm_seed, plan.bandit_params)
    task = shared_env_config(policies)
    env = VelocityEnv(bandit_env_config(scene, trials, plan.variant, seed, task))
    try:
        sel = OnlineSelector(
            env,
            policies,
            make_batched(plan.bandit, len(policies), trials, **kw),
            block_steps=block_steps,
            policy_names=names,
            seed=seed,
        )
        hist = run_blocks(sel, plan.n_blocks, bar, trials * block_steps, f"{scene}: bandit block")
    finally:
        env.close()
    return {
        "ref": ref,
        "ref_df": ref_df,
        "best_set": best_set,
        "r_used": r_used,
        "r_text": r_text,
        "hist": hist,
    }


def _study_scene(
    plan: BanditPlan,
    si: int,
    scene: str,
    policies: list,
    names: list[str],
    out: Path,
    bar: Progress,
    paths: dict[str, Path],
) -> dict[str, Any]:
    """One scene of the study: simulated, summarised and its two figures drawn (their paths
    added to ``paths``). Returns its tables (``ref_df``, ``prob``, ``regret``, ``range``,
    ``hist``) and its report entry (``report``)."""
    from riskloco.bandit.analysis import plot_cumulative_selection, plot_regret

    sim = _simulate_scene(plan, si, scene, policies, names, bar)
    hist, ref_df, r_text = sim["hist"], sim["ref_df"], sim["r_text"]
    arm_mu = ref_df.set_index("policy")["mean"]
    best = str(arm_mu.idxmax())
    best_mean = float(arm_mu.max())
    prob = selection_table(plan, hist, names, scene)
    reg = regret_table(plan, hist, arm_mu, names, scene)
    # how much R matters: replay the reference blocks offline under other choices
    sens = range_sensitivity(
        sim["ref"], names, plan.bandit, plan.confidence, sim["r_used"], plan.n_blocks, plan.seed
    )
    rng = sens.assign(scene=scene, used=r_text).loc[:, RANGE_COLUMNS]
    cum_title = f"Cumulative selection, one {scene} trial ({plan.bandit}, T={plan.block_steps})"
    paths[f"cumulative_{scene}"] = atomic_figure(
        partial(plot_cumulative_selection, hist, trial=0, policies=names, title=cum_title),
        out / f"cumulative_selection_{scene}",
    )[0]
    reg_title = f"Regret over {plan.trials} {scene} trials (mean ± std)"
    paths[f"regret_{scene}"] = atomic_figure(
        partial(plot_regret, hist, best_mean, title=reg_title, arm_means=dict(arm_mu)),
        out / f"regret_{scene}",
    )[0]
    hist = hist.copy()
    hist.insert(0, "scene", scene)
    final = reg.iloc[-1]
    report = {
        "scene": scene,
        "best": best,
        "best_set": sim["best_set"],
        "r_text": r_text,
        "conv": convergence_step(hist, best),
    }
    bar.finished(
        f"{scene}: best arm {best} (mean block return {best_mean:.3f}); regret "
        f"{final['mean']:.2f} [{final['lo']:.2f}, {final['hi']:.2f}], selection-only "
        f"{final['selection_mean']:.2f}; R = {r_text}"
    )
    return {
        "ref_df": ref_df,
        "prob": prob,
        "regret": reg,
        "range": rng,
        "hist": hist,
        "report": report,
    }


def _write_study(
    plan: BanditPlan,
    scenes_done: list[dict[str, Any]],
    names: list[str],
    out: Path,
    paths: dict[str, Path],
) -> dict[str, Path]:
    """The study's CSVs and ``bandit.md`` from every scene's tables; returns ``paths`` with
    them added."""

    def cat(key: str) -> pd.DataFrame:
        return pd.concat([s[key] for s in scenes_done], ignore_index=True)

    history, reference, prob = cat("hist"), cat("ref_df"), cat("prob")
    regret, rng_df = cat("regret"), cat("range")
    paths["history"] = atomic_write_csv(history, out / "bandit_history.csv")
    paths["arm_means"] = atomic_write_csv(reference, out / "bandit_arm_means.csv")
    paths["selection_probability"] = atomic_write_csv(
        prob, out / "bandit_selection_probability.csv"
    )
    paths["regret"] = atomic_write_csv(regret, out / "bandit_regret.csv")
    paths["range"] = atomic_write_csv(rng_df, out / "bandit_range.csv")
    kw = bandit_kwargs(plan.bandit, plan.confidence, None, plan.seed, plan.bandit_params)
    setup = {
        "bandit": plan.bandit,
        "confidence": plan.confidence if "confidence" in kw else None,
        "block_steps": plan.block_steps,
        "trials": plan.trials,
        "window": plan.prob_window,
        "reference_blocks": plan.ref_blocks,
        "params": {k_: v for k_, v in (plan.bandit_params or {}).items()},
    }
    reports = [s["report"] for s in scenes_done]
    paths["report"] = atomic_write_text(
        out / "bandit.md",
        report_markdown(reference, prob, regret, rng_df, reports, setup, names, plan.steps),
    )
    return paths
