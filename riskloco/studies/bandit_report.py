"""The bandit study's tables, figures and report: selection shares over a window, the
regret curves, the arms' reference means, the convergence step and ``bandit.md``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from riskloco.studies.bandit_setup import BanditPlan
from riskloco.studies.core.common import family_order, markdown_table
from riskloco.studies.core.stats import fmt_ci, replicate, t_interval

__all__ = [
    "RANGE_COLUMNS",
    "window_shares",
    "atomic_figure",
    "reference_table",
    "selection_table",
    "regret_table",
    "convergence_step",
    "report_markdown",
]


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


def atomic_figure(plot: Callable[[Path], list[Path]], stem: Path) -> list[Path]:
    """Run ``plot(stem)`` (a function that writes ``<stem>.png`` and ``.svg`` and returns their
    paths; riskloco.bandit.analysis writes each atomically through riskloco.io)."""
    return [Path(p) for p in plot(stem)]


def reference_table(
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


def selection_table(plan: BanditPlan, hist: pd.DataFrame, names: list[str], scene: str):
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


def regret_table(
    plan: BanditPlan, hist: pd.DataFrame, arm_mu: pd.Series, names: list[str], scene: str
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
RANGE_COLUMNS = [
    "scene",
    "R rule",
    "R",
    "share on best arm, last 20%",
    "selection-only regret at H",
    "used",
]


def convergence_step(history: pd.DataFrame, best_policy: str, share: float = 0.9) -> float:
    """First control step after which, in every later block, at least ``share`` of trials
    run ``best_policy`` (NaN if never)."""
    g = history.groupby("step")["policy"].apply(lambda s: float((s == best_policy).mean()))
    ok = (g >= share).to_numpy()[::-1]
    tail = np.cumprod(ok)[::-1]  # 1 where all later steps are ok
    idx = np.flatnonzero(tail)
    return float(g.index[idx[0]]) if idx.size else float("nan")


def report_markdown(reference, prob, regret, ranges, reports, setup, names, steps) -> str:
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
