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
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from riskloco.domains import check_count, comma_list
from riskloco.envs.config import VelocityEnvConfig, evaluation_config
from riskloco.envs.scenarios import check_scenario
from riskloco.io import check_output_dir, output_lock
from riskloco.paper import (
    PAPER_ARMS,
    PAPER_BANDIT_STEPS,
    PAPER_BANDIT_TRIALS,
    PAPER_BLOCK_STEPS,
    PAPER_STEPS,
)
from riskloco.progress import Progress
from riskloco.rl.checkpoint import feed_rewards, reset_rewards
from riskloco.studies.core.common import (
    atomic_write_csv,
    atomic_write_text,
    check_out_dir,
    family_order,
    markdown_table,
    unique_labels,
)
from riskloco.studies.core.configs import BanditStudy
from riskloco.studies.core.stats import fmt_ci, replicate, t_interval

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
    """The paper's bandit arms (:data:`riskloco.paper.PAPER_ARMS`) among ``checkpoints``: CVaR-PPO at alpha = 0.05 and 0.25 and
    PPO (the first checkpoint of each, e.g. seed 0 in family order) when at least two of them
    are there; else every checkpoint."""
    from riskloco.rl.checkpoint import load_policy
    from riskloco.studies.core.evaluate import policy_label

    picked: dict[str, str] = {}
    for c in checkpoints:
        lab = policy_label(load_policy(c))
        if lab in PAPER_ARMS and lab not in picked:
            picked[lab] = c
    return [picked[w] for w in PAPER_ARMS if w in picked] if len(picked) >= 2 else list(checkpoints)


#: how R is set when not given (printed in every report)
RANGE_RULE = "q95 - q05 of the block returns of every arm run alone in the scene"
#: quantiles of the rule
RANGE_QUANTILES = (0.05, 0.95)


def _forward(
    cfg: VelocityEnvConfig, vx: tuple[float, float], episode_s: float
) -> VelocityEnvConfig:
    return replace(
        cfg,
        episode_length_s=episode_s,
        commands=replace(
            cfg.commands,
            lin_vel_x=vx,
            lin_vel_y=(0.0, 0.0),
            ang_vel_z=(0.0, 0.0),
            standing_fraction=0.0,
        ),
        randomization=replace(cfg.randomization, yaw_range=(-0.05, 0.05), xy_range=0.2),
    )


BANDIT_SCENES: dict[str, Callable[[VelocityEnvConfig], VelocityEnvConfig]] = {
    "flat": lambda c: replace(c, scenario="flat"),
    "ramp": lambda c: _forward(replace(c, scenario="ramp"), (0.7, 0.7), 6.0),
    "grass": lambda c: _forward(replace(c, scenario="grass"), (0.3, 0.7), 12.0),
}


def bandit_env_config(
    scene: str, num_envs: int, variant: str = "fast", seed: int = 0
) -> VelocityEnvConfig:
    """The env of one bandit scene (see the module docstring), ``num_envs`` worlds."""
    base = evaluation_config(num_envs, seed=seed, variant=variant)
    if scene in BANDIT_SCENES:
        return BANDIT_SCENES[scene](base)
    check_scenario(scene)
    return replace(base, scenario=scene)


@torch.no_grad()
def arm_block_returns(
    policies: Sequence[Callable],
    scene: str,
    block_steps: int,
    n_blocks: int,
    worlds: int,
    variant: str,
    seed: int,
    progress: Progress | None = None,
) -> np.ndarray:
    """Each arm run alone for ``n_blocks`` blocks of ``block_steps`` steps in
    ``bandit_env_config(scene, worlds, variant, seed)`` (the same worlds for every arm):
    ``[K, n_blocks, worlds]`` float64 block returns (sums of the T rewards; episodes
    auto-reset inside a block, as in the selector)."""
    from riskloco.envs.velocity import VelocityEnv

    out = np.zeros((len(policies), n_blocks, worlds))
    for k, pol in enumerate(policies):
        env = VelocityEnv(bandit_env_config(scene, worlds, variant, seed))
        try:
            obs, _, _ = env.reset()
            reset_rewards(pol)
            for b in range(n_blocks):
                acc = torch.zeros(worlds, dtype=torch.float64)
                for _ in range(block_steps):
                    obs, _, rew, term, trunc, _info = env.step(pol(obs))
                    feed_rewards(pol, rew, term | trunc)
                    acc += rew.double()
                out[k, b] = acc.numpy()
                if progress is not None:
                    progress.advance(worlds * block_steps, f"{scene}: arm {k} alone")
        finally:
            env.close()
    return out


def reward_range_rule(block_returns: np.ndarray, floor: float = 1e-6) -> float:
    """:data:`RANGE_RULE`: ``q95 - q05`` of all the block returns given (any shape), floored
    at ``floor``."""
    x = np.asarray(block_returns, dtype=np.float64).ravel()
    if x.size == 0 or not np.isfinite(x).all():
        raise ValueError("the reward-range rule needs finite block returns")
    lo, hi = np.quantile(x, RANGE_QUANTILES)
    return float(max(hi - lo, floor))


def resolve_reward_range(spec: float | str | None) -> float | str:
    """``--reward-range``: a positive number, ``"auto"`` (the rule, default) or ``"online"``
    (the bandit's running ``max - min``). Raises ``ValueError`` naming the value."""
    if spec is None:
        return "auto"
    if isinstance(spec, str):
        s = spec.strip().lower()
        if s in ("auto", "online"):
            return s
        try:
            spec = float(s)
        except ValueError:
            raise ValueError(
                f"--reward-range {spec!r}: give a positive number, 'auto' ({RANGE_RULE}) or "
                "'online' (the bandit's running max - min)"
            ) from None
    v = float(spec)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"--reward-range must be a positive finite number, got {spec!r}")
    return v


def bandit_kwargs(
    bandit: str,
    confidence: float,
    reward_range: float | None,
    seed: int,
    extra: dict | None = None,
    warmup: str = "random",
) -> dict[str, Any]:
    """The parameters a study gives ``make_batched(bandit, ...)``: the confidence where the
    algorithm has one, R, a random warm-up order seeded from ``seed`` and, for Thompson
    sampling, ``seed``; ``extra`` overrides. Raises ``ValueError`` for a confidence outside
    (0, 1) (even for an algorithm without one, so a typo is not ignored)."""
    from riskloco.bandit.batched import BATCHED, accepted_params

    if not (isinstance(confidence, int | float) and 0.0 < float(confidence) < 1.0):
        raise ValueError(f"--confidence must lie in (0, 1), got {confidence!r}")
    if bandit not in BATCHED:
        from riskloco.bandit import NAMES

        raise ValueError(f"unknown bandit {bandit!r}; valid: {', '.join(NAMES)}")
    takes = accepted_params(BATCHED[bandit])
    kw: dict[str, Any] = {"reward_range": reward_range, "warmup": warmup, "warmup_seed": seed}
    if "confidence" in takes:
        kw["confidence"] = float(confidence)
    if "seed" in takes:
        kw["seed"] = seed
    kw.update(extra or {})
    return kw


def window_shares(
    history: pd.DataFrame, steps: Sequence[int], window: int, policies: Sequence[str]
) -> pd.DataFrame:
    """Selection shares in the blocks ending in ``(s - window, s]``: per step and policy the
    mean over trials of each trial's share, with a Student t 95% interval over trials.
    Columns ``step``, ``policy``, ``share``, ``lo``, ``hi``, ``trials``, ``blocks``."""
    rows = []
    for s in steps:
        h = history[(history["step"] > s - window) & (history["step"] <= s)]
        per_trial = (
            pd.crosstab(h["world"], h["policy"], normalize="index")
            .reindex(columns=list(policies), fill_value=0.0)
            .fillna(0.0)
        )
        for p in policies:
            m, lo, hi = t_interval(per_trial[p].to_numpy()) if len(h) else (np.nan,) * 3
            rows.append(
                {
                    "step": int(s),
                    "policy": p,
                    "share": m,
                    "lo": max(lo, 0.0) if np.isfinite(lo) else lo,
                    "hi": min(hi, 1.0) if np.isfinite(hi) else hi,
                    "trials": int(len(per_trial)),
                    "blocks": int(h["block"].nunique()),
                }
            )
    return pd.DataFrame(rows)


def _atomic_figure(plot: Callable[[Path], list[Path]], stem: Path) -> list[Path]:
    """Run ``plot(stem)`` (a function that writes ``<stem>.png`` and ``.svg`` and returns their
    paths; riskloco.bandit.analysis writes each atomically through riskloco.io)."""
    return [Path(p) for p in plot(stem)]


def _reference_table(
    ref: np.ndarray, names: list[str], scene: str, n_boot: int, seed: int
) -> tuple[pd.DataFrame, list[str]]:
    """Arm means in the bandit's worlds with paired (by world) intervals; the best set."""
    k, n_blocks, worlds = ref.shape
    ep = pd.DataFrame(
        {
            "policy": np.repeat(np.asarray(names, dtype=object), n_blocks * worlds),
            "seed": 0,
            "world": np.tile(np.tile(np.arange(worlds), n_blocks), k),
            "return": ref.reshape(-1),
            "terminated": False,
        }
    )
    reps = replicate(ep, ["mean"], n_boot=n_boot, seed=seed)
    best_set = reps.best_set("mean")
    rows = []
    for i, name in enumerate(names):
        x = ref[i].reshape(-1)
        lo, hi = reps.interval("mean", name)
        rows.append(
            {
                "scene": scene,
                "policy": name,
                "arm": i,
                "mean": float(x.mean()),
                "lo": lo,
                "hi": hi,
                "std": float(x.std(ddof=1)) if x.size > 1 else float("nan"),
                "blocks": int(x.size),
                "in_best_set": name in best_set,
            }
        )
    return pd.DataFrame(rows), best_set


def _sensitivity(
    ref: np.ndarray,
    names: list[str],
    bandit: str,
    confidence: float,
    r_used: float | None,
    n_blocks: int,
    seed: int,
) -> pd.DataFrame:
    """Offline replay of the reference block returns (each arm's pool) under several R:
    how much the choice of R changes where the bandit ends up."""
    from riskloco.bandit.offline import replay

    pooled = ref.reshape(-1)
    full = float(pooled.max() - pooled.min())
    rule = reward_range_rule(ref)
    cands: list[tuple[str, float | None]] = [
        ("rule: q95 - q05", rule),
        ("max - min of the reference", max(full, 1e-6)),
        ("online max - min (the bandit's own)", None),
        ("rule / 4", rule / 4),
    ]
    if r_used is not None and all(
        v is None or not math.isclose(v, r_used, rel_tol=1e-9) for _, v in cands
    ):
        cands.insert(0, ("given (--reward-range)", r_used))
    logged = pd.DataFrame(
        {"policy": np.repeat(np.asarray(names, dtype=object), ref[0].size), "return": pooled}
    )
    rows = []
    for label, r in cands:
        kw = bandit_kwargs(bandit, confidence, r, seed + 1)
        res = replay(
            logged, bandit, n_trials=200, n_blocks=n_blocks, seed=seed, policies=names, **kw
        )
        h = res.history
        best = res.arm_means.idxmax()
        tail = h[h["block"] >= int(0.8 * n_blocks)]
        last = h[h["block"] == n_blocks - 1]
        rows.append(
            {
                "R rule": label,
                "R": np.nan if r is None else r,
                "share on best arm, last 20%": float((tail["policy"] == best).mean()),
                "selection-only regret at H": float(last["pseudo_regret"].mean()),
            }
        )
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class _Plan:
    """The checked inputs of one bandit study and the sizes derived from them."""

    scenes: list[str]
    trials: int
    block_steps: int
    n_blocks: int
    ref_blocks: int
    steps: list[int]
    bandit: str
    variant: str
    seed: int
    bandit_params: dict | None
    confidence: float
    r_spec: float | str
    prob_window: int
    n_boot: int


def check_study_inputs(
    scenes: Sequence[str],
    trials: int,
    block_steps: int,
    total_steps: int,
    bandit: str,
    variant: str,
    seed: int,
    bandit_params: dict | None,
    reference_steps: int | None,
    confidence: float,
    reward_range: float | str | None,
    prob_window: int,
    n_boot: int,
) -> _Plan:
    """Every input of :func:`run_bandit_study` but the checkpoints, checked before any
    simulation (the one check: ``riskloco study bandit`` relies on it). Raises ``ValueError``
    naming the flag and the value."""
    _check_bandit_name(bandit)
    reference_steps = total_steps if reference_steps is None else reference_steps
    _check_counts(
        trials=trials,
        block_steps=block_steps,
        total_steps=total_steps,
        reference_steps=reference_steps,
        prob_window=prob_window,
        n_boot=n_boot,
    )
    _check_at_least_a_block(block_steps, total_steps=total_steps, reference_steps=reference_steps)
    if prob_window < block_steps:
        raise ValueError(
            f"--prob-window ({prob_window}) must be >= --block-steps ({block_steps}): a window "
            "holds whole blocks"
        )
    r_spec = resolve_reward_range(reward_range)
    bandit_kwargs(bandit, confidence, None, seed, bandit_params)  # checks --confidence
    scenes = list(scenes)
    if not scenes:
        raise ValueError("--scenes: need at least one scene")
    for scene in scenes:
        if scene not in BANDIT_SCENES:
            check_scenario(scene)
    n_blocks = total_steps // block_steps
    last_step = n_blocks * block_steps
    return _Plan(
        scenes=scenes,
        trials=trials,
        block_steps=block_steps,
        n_blocks=n_blocks,
        ref_blocks=reference_steps // block_steps,
        steps=[s for s in PAPER_STEPS if s <= last_step] or [last_step],
        bandit=bandit,
        variant=variant,
        seed=seed,
        bandit_params=bandit_params,
        confidence=confidence,
        r_spec=r_spec,
        prob_window=prob_window,
        n_boot=n_boot,
    )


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
    plan: _Plan, si: int, scene: str, policies: list, names: list[str], bar: Progress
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
    ref_df, best_set = _reference_table(ref, names, scene, plan.n_boot, seed)
    rule = reward_range_rule(ref)
    if plan.r_spec == "auto":
        r_used, r_text = rule, f"{rule:.4g} (rule: {RANGE_RULE})"
    elif plan.r_spec == "online":
        r_used, r_text = None, "online (each bandit's running max - min of its returns)"
    else:
        r_used, r_text = float(plan.r_spec), f"{float(plan.r_spec):.4g} (given)"
    warm_seed = int(np.random.SeedSequence([seed, si]).generate_state(1)[0])
    kw = bandit_kwargs(plan.bandit, plan.confidence, r_used, warm_seed, plan.bandit_params)
    env = VelocityEnv(bandit_env_config(scene, trials, plan.variant, seed))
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


def _selection_table(plan: _Plan, hist: pd.DataFrame, names: list[str], scene: str):
    """Selection probabilities of one scene over the window, with intervals over trials: one
    row per policy, per step ``<s>``, ``<s>_lo``, ``<s>_hi``."""
    sh = window_shares(hist, plan.steps, plan.prob_window, names)
    wide = sh.pivot(index="policy", columns="step", values="share").reindex(names)
    p = pd.DataFrame({"scene": scene, "policy": names})
    for s in plan.steps:
        p[str(s)] = wide[s].to_numpy()
        p[f"{s}_lo"] = sh[sh["step"] == s].set_index("policy").reindex(names)["lo"].to_numpy()
        p[f"{s}_hi"] = sh[sh["step"] == s].set_index("policy").reindex(names)["hi"].to_numpy()
    return p


def _regret_table(
    plan: _Plan, hist: pd.DataFrame, arm_mu: pd.Series, names: list[str], scene: str
) -> pd.DataFrame:
    """The realised and the selection-only regret of one scene per step, with t intervals
    over trials, and the uniform-choice selection-only regret."""
    from riskloco.bandit.analysis import regret_curves, selection_regret_curves

    trials, n_blocks = plan.trials, plan.n_blocks
    best_mean = float(arm_mu.max())
    rc = regret_curves(hist, best_mean)
    gaps = (best_mean - arm_mu.reindex(names)).to_numpy()
    sc = selection_regret_curves(hist, dict(arm_mu))
    pseudo = sc["selection_regret"].to_numpy().reshape(trials, n_blocks)
    real = rc["regret"].to_numpy().reshape(trials, n_blocks)  # both sorted by trial, block
    uniform_gap = float(np.mean(gaps))
    rows = []
    for b in range(n_blocks):
        m, lo, hi = t_interval(real[:, b])
        pm, plo, phi = t_interval(pseudo[:, b])
        rows.append(
            {
                "scene": scene,
                "step": (b + 1) * plan.block_steps,
                "mean": m,
                "std": float(real[:, b].std(ddof=1)) if trials > 1 else 0.0,
                "lo": lo,
                "hi": hi,
                "n": trials,
                "selection_mean": pm,
                "selection_lo": plo,
                "selection_hi": phi,
                "uniform_selection": (b + 1) * uniform_gap,
            }
        )
    return pd.DataFrame(rows)


#: the columns of bandit_range.csv
_RANGE_COLUMNS = [
    "scene",
    "R rule",
    "R",
    "share on best arm, last 20%",
    "selection-only regret at H",
    "used",
]


def _study_scene(
    plan: _Plan,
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
    prob = _selection_table(plan, hist, names, scene)
    reg = _regret_table(plan, hist, arm_mu, names, scene)
    # how much R matters: replay the reference blocks offline under other choices
    sens = _sensitivity(
        sim["ref"], names, plan.bandit, plan.confidence, sim["r_used"], plan.n_blocks, plan.seed
    )
    rng = sens.assign(scene=scene, used=r_text).loc[:, _RANGE_COLUMNS]
    cum_title = f"Cumulative selection, one {scene} trial ({plan.bandit}, T={plan.block_steps})"
    paths[f"cumulative_{scene}"] = _atomic_figure(
        partial(plot_cumulative_selection, hist, trial=0, policies=names, title=cum_title),
        out / f"cumulative_selection_{scene}",
    )[0]
    reg_title = f"Regret over {plan.trials} {scene} trials (mean ± std)"
    paths[f"regret_{scene}"] = _atomic_figure(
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
    plan: _Plan,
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
        _report(reference, prob, regret, rng_df, reports, setup, names, plan.steps),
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


def _report(reference, prob, regret, ranges, reports, setup, names, steps) -> str:
    """``bandit.md``: the setup, then one section per scene (:func:`_report_scene`)."""
    conf = "n/a (this bandit has none)" if setup["confidence"] is None else setup["confidence"]
    lines = [
        "# Bandit study: online policy selection",
        "",
        f"Bandit `{setup['bandit']}`, confidence (delta) {conf}, block length T = "
        f"{setup['block_steps']} control steps (50 Hz), {setup['trials']} trials per scene, "
        "each trial its own bandit seeing only block returns, its arms warmed up in a random "
        "order of its own."
        + (f" Extra bandit parameters: {setup['params']}." if setup["params"] else ""),
        "",
        "The best arm is the one with the highest mean block return when every arm is run",
        f"alone for {setup['reference_blocks']} blocks in the bandit's own worlds (same env,",
        "same seed); arms whose paired difference from it is a tie form the best set.",
        "Regret is the paper's `H E[X_k*] - sum X` on the realised returns; the selection-only",
        "regret `sum_e (mu* - mu_k_e)` counts only the gaps of the arms chosen; the",
        "uniform-choice line is what picking arms at random would cost. Selection",
        f"probabilities: share of selections in the blocks ending in (s - {setup['window']}, s],",
        "mean over trials, with a Student t 95% interval over trials. R, the reward range of",
        "the bandit's bonus, is given per scene below.",
        "",
    ]
    order = family_order(names)
    for rep in reports:
        lines += _report_scene(rep, reference, prob, regret, ranges, order, steps)
    return "\n".join(lines)


def _report_scene(rep, reference, prob, regret, ranges, order, steps) -> list[str]:
    """The lines of one scene's section of ``bandit.md``."""
    scene = rep["scene"]
    ref = reference[reference["scene"] == scene].set_index("policy").reindex(order)
    ref_t = pd.DataFrame(
        {
            "policy": order,
            "mean block return [95% CI]": [
                fmt_ci(m, lo, hi) for m, lo, hi in zip(ref["mean"], ref["lo"], ref["hi"])
            ],
            "std": ref["std"].to_numpy(),
            "blocks": ref["blocks"].to_numpy(),
            "in best set": ref["in_best_set"].to_numpy(),
        }
    )
    p = prob[prob["scene"] == scene].set_index("policy").reindex(order)
    p_t = pd.DataFrame({"policy": order})
    for s in steps:
        p_t[str(s)] = [
            fmt_ci(v, lo, hi, ".2f") for v, lo, hi in zip(p[str(s)], p[f"{s}_lo"], p[f"{s}_hi"])
        ]
    reg = regret[regret["scene"] == scene]
    last = reg.iloc[-1]
    rng = ranges[ranges["scene"] == scene]
    conv = rep["conv"]
    tied = [x for x in rep["best_set"] if x != rep["best"]]
    return [
        f"## {scene}",
        "",
        f"R = {rep['r_text']}.",
        "",
        "Arm means (each arm alone in the bandit's worlds):",
        "",
        markdown_table(ref_t),
        "",
        f"Best arm: **{rep['best']}**"
        + (f" (tied with {', '.join(tied)})" if tied else " (ahead of every other arm)")
        + ".",
        "",
        "Selection probability by control step:",
        "",
        markdown_table(p_t),
        "",
        f"After {int(last['step'])} steps: regret {fmt_ci(last['mean'], last['lo'], last['hi'], '.2f')}, "
        f"selection-only regret {fmt_ci(last['selection_mean'], last['selection_lo'], last['selection_hi'], '.2f')}, "
        f"uniform choice {last['uniform_selection']:.2f}; "
        + (
            "the trials never settled with 90% on the best arm."
            if np.isnan(conv)
            else f"90% of trials on the best arm from step {int(conv)} on."
        ),
        "",
        "How the choice of R changes the outcome (offline replay of the arms' reference",
        "blocks, 200 trials; a check that the rule matters, not a result):",
        "",
        markdown_table(rng.drop(columns=["scene", "used"])),
        "",
        f"![cumulative selection](cumulative_selection_{scene}.png) ![regret](regret_{scene}.png)",
        "",
    ]


def _check_bandit_name(bandit: str) -> None:
    from riskloco.bandit import NAMES

    if bandit not in NAMES:
        raise ValueError(f"--bandit: unknown bandit {bandit!r}; valid: {', '.join(NAMES)}")


def _check_counts(**counts: Any) -> None:
    """Each value an integer >= 1 (:func:`riskloco.domains.check_count`, its name printed as
    the flag)."""
    for name, v in counts.items():
        check_count(f"--{name.replace('_', '-')}", v)


def _check_at_least_a_block(block_steps: int, **steps: int) -> None:
    """Each of ``steps`` (control steps) at least one block of ``block_steps``."""
    for name, v in steps.items():
        if v < block_steps:
            flag = f"--{name.replace('_', '-')}"
            raise ValueError(f"{flag} ({v}) must be >= --block-steps ({block_steps})")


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

    _check_bandit_name(bandit)
    _check_counts(block_steps=block_steps, worlds=worlds, calibration_steps=calibration_steps)
    _check_at_least_a_block(block_steps, total_steps=total_steps)
    if scenario not in BANDIT_SCENES:
        check_scenario(scenario)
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
    env = VelocityEnv(bandit_env_config(scenario, worlds, variant, seed))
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


def run_blocks(sel: Any, n_blocks: int, bar: Any, steps_per_block: int, label: str) -> Any:
    """Run ``n_blocks`` blocks of the online selector in about 20 chunks, advancing the
    progress bar by ``steps_per_block`` env steps per block; returns the last history."""
    chunk = max(1, n_blocks // 20)
    done = 0
    hist = None
    while done < n_blocks:
        b = min(chunk, n_blocks - done)
        hist = sel.run(b)
        done += b
        bar.advance(b * steps_per_block, f"{label} {done}/{n_blocks}")
    return hist
