"""The robustness study (the paper's figure "Performance with different alpha-level").

Evaluates a policy family (alphas x seeds, plus PPO) in the out-of-distribution scenarios,
writes the tidy episode CSV, a per-(policy, scenario) summary CSV, the figure (mean and CVaR
per policy per scenario with error bars over seeds) and a Markdown report naming the best
policy per scenario.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from riskloco.io import check_output_dir, output_lock
from riskloco.studies.core.common import (
    STORE_DIR,
    atomic_write_csv,
    atomic_write_text,
    family_order,
    markdown_table,
    pm_cell,
    save_figure,
    store_key,
)
from riskloco.studies.core.configs import RobustnessStudy
from riskloco.studies.core.evaluate import (
    EPISODE_COLUMNS,
    EvalProtocol,
    checked_family,
    evaluate,
    get_protocol,
    summarize,
)
from riskloco.studies.core.knob import knob_levels, knob_table, plot_knob
from riskloco.studies.core.stats import SHARES, SPAWN_SPLIT, SPAWN_STEPS

__all__ = [
    "run",
    "run_robustness",
    "plot_robustness",
    "best_per_scenario",
    "best_sets",
    "report_markdown",
]


def run(cfg: RobustnessStudy) -> dict[str, Path]:
    """The robustness study: a family in the nominal world and the paper's eight scenarios."""
    from riskloco.envs.scenarios import parse_scenarios

    names = parse_scenarios(cfg.scenarios)
    check_output_dir(cfg.out)
    ckpts = checked_family(cfg.checkpoints)
    with output_lock(cfg.out, label="riskloco study robustness"):
        return run_robustness(
            ckpts, names, cfg.out, cfg.protocol, cfg.cvar_alpha, cfg.variant, reuse=cfg.reuse
        )


def run_robustness(
    checkpoints: Sequence[Any],
    scenarios: Sequence[str],
    out_dir: str | Path,
    protocol: str | EvalProtocol = "local",
    cvar_alpha: float = 0.25,
    variant: str = "fast",
    seed: int = 0,
    progress: bool = True,
    reuse: bool = True,
) -> dict[str, Path]:
    """Evaluate ``checkpoints`` in ``scenarios`` and write, under ``out_dir``:
    ``robustness_episodes.csv`` (one row per episode), ``robustness_summary.csv`` (one row
    per policy and scenario), ``robustness.png``/``.svg`` and ``robustness.md``.

    Returns the paths by kind: ``episodes``, ``summary``, ``figure`` (the PNG), ``figure_svg``,
    ``report``; and ``knob``, ``knob_svg`` when the members are levels of one
    alpha-conditioned network (:func:`riskloco.studies.core.knob.knob_levels`).

    Each checkpoint file's episodes are also kept in ``out_dir/per_policy/<key>.csv`` as soon
    as it is done, ``key`` a hash of the file's bytes and the evaluation settings; a later
    run with the same settings reuses them, so an interrupted study resumes where it stopped
    and members added to a family cost only their own evaluation (``reuse=False``: evaluate
    everything again, e.g. to time it).
    """
    from riskloco.rl.risk import check_alpha
    from riskloco.studies.core.common import check_out_dir

    out = check_out_dir(out_dir)  # before any simulation
    check_alpha(cvar_alpha, "cvar_alpha")
    proto = get_protocol(protocol)
    scenarios = list(scenarios)
    if progress:
        print(
            f"robustness study: {len(checkpoints)} policies x {len(scenarios)} scenarios, "
            f"{proto.describe()}"
        )
    cache = out / STORE_DIR
    keys = [store_key(c, [list(scenarios), proto, variant, seed]) for c in checkpoints]
    cached = {k: cache / f"{k}.csv" for k in keys if reuse and k and (cache / f"{k}.csv").is_file()}
    todo = [c for c, k in zip(checkpoints, keys, strict=True) if k not in cached]
    if progress and cached:
        print(f"  {len(cached)} policies evaluated earlier with these settings ({cache}): reused")
    key_of = {str(c): k for c, k in zip(checkpoints, keys, strict=True) if k}

    def keep(part: pd.DataFrame) -> None:
        k = key_of.get(str(part["checkpoint"].iloc[0])) if len(part) else None
        if k:
            atomic_write_csv(part, cache / f"{k}.csv")

    fresh = (
        evaluate(todo, scenarios, proto, variant=variant, seed=seed, progress=progress,
                 on_policy_done=keep)
        if todo
        else None
    )  # fmt: skip
    parts = []
    for c, k in zip(checkpoints, keys, strict=True):
        if k in cached:
            parts.append(_read_cached(cached[k]))
        elif fresh is not None:
            parts.append(fresh[fresh["checkpoint"] == str(c)])
    episodes = pd.concat(parts, ignore_index=True).loc[:, list(EPISODE_COLUMNS)]
    alphas = sorted({0.1, 0.25, float(cvar_alpha)})
    summary = summarize(episodes, alphas)
    paths = {
        "episodes": atomic_write_csv(episodes, out / "robustness_episodes.csv"),
        "summary": atomic_write_csv(summary, out / "robustness_summary.csv"),
    }
    fig_paths = plot_robustness(summary, out / "robustness", cvar_alpha)
    paths["figure"], paths["figure_svg"] = fig_paths
    levels = knob_levels(episodes)
    if levels:  # levels of one alpha-conditioned network: what turning alpha does
        paths["knob"], paths["knob_svg"] = plot_knob(summary, levels, out / "knob")
    paths["report"] = atomic_write_text(
        out / "robustness.md",
        report_markdown(summary, proto.describe(), cvar_alpha, variant, episodes=episodes),
    )
    return paths


def _read_cached(path: Path) -> pd.DataFrame:
    df = pd.read_csv(path)
    df["terminated"] = df["terminated"].astype(bool)
    return df


def _scenarios(summary: pd.DataFrame) -> list[str]:
    return list(dict.fromkeys(summary["scenario"]))


def plot_robustness(summary: pd.DataFrame, stem: str | Path, cvar_alpha: float) -> list[Path]:
    """One panel per scenario: mean and CVaR bars per policy with 95% error bars; saved as
    ``<stem>.png`` and ``<stem>.svg``. Drawn on a bare Agg canvas (no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    scen = _scenarios(summary)
    pols = family_order(summary["policy"])
    ncol = min(3, len(scen))
    nrow = (len(scen) + ncol - 1) // ncol
    fig = Figure(figsize=(4.2 * ncol, 3.0 * nrow))
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrow, ncol, squeeze=False)
    cv = f"cvar_{cvar_alpha:g}"
    x = np.arange(len(pols))
    w = 0.38
    for i, s in enumerate(scen):
        ax = axes[i // ncol][i % ncol]
        g = summary[summary["scenario"] == s].set_index("policy").reindex(pols)
        ax.bar(x - w / 2, g["mean"], w, yerr=g["mean_ci"].fillna(0.0), label="mean", capsize=2)
        ax.bar(
            x + w / 2,
            g[cv],
            w,
            yerr=g[f"{cv}_ci"].fillna(0.0),
            label=f"CVaR$_{{{cvar_alpha:g}}}$",
            capsize=2,
        )
        ax.set_title(s)
        ax.set_xticks(list(x))
        ax.set_xticklabels([p.replace("alpha=", "α=") for p in pols], rotation=30, fontsize=8)
        ax.set_ylabel("episode return")
        ax.grid(axis="y", alpha=0.3)
        if i == 0:
            ax.legend(fontsize=8)
    for j in range(len(scen), nrow * ncol):
        axes[j // ncol][j % ncol].axis("off")
    fig.suptitle("Mean and CVaR of episode return per policy and scenario (95% CI)")
    fig.tight_layout()
    return save_figure(fig, stem)


def best_per_scenario(summary: pd.DataFrame, metric: str) -> pd.DataFrame:
    """The policy with the highest ``metric`` in each scenario: columns scenario, policy,
    metric (ties go to the first in family order; scenarios where it is all NaN drop out)."""
    order = {p: i for i, p in enumerate(family_order(summary["policy"]))}
    s = summary.dropna(subset=[metric]).copy()
    s["_o"] = s["policy"].map(order)
    s = s.sort_values(["_o"], kind="stable")
    idx = s.groupby("scenario", sort=False)[metric].idxmax()
    best = s.loc[idx, ["scenario", "policy", metric]]
    scen = [x for x in _scenarios(summary) if x in set(best["scenario"])]
    return best.set_index("scenario").loc[scen].reset_index()


def _pm_table(
    summary: pd.DataFrame, metric: str, pols: list[str], fmt: str = ".3f"
) -> pd.DataFrame:
    """scenario x policy table of 'value ± ci' strings."""
    cell = summary.assign(
        _txt=[pm_cell(v, c, fmt) for v, c in zip(summary[metric], summary[f"{metric}_ci"])]
    )
    table = cell.pivot(index="scenario", columns="policy", values="_txt")
    table = table.reindex(index=_scenarios(summary), columns=pols).fillna("n/a")
    table.columns.name = None
    return table.reset_index()


def best_sets(episodes: pd.DataFrame, metric: str, n_boot: int = 2000) -> pd.DataFrame:
    """Per scenario, the policies the data cannot tell apart from the best one on
    ``metric`` (paired by world): columns scenario, best (the top point estimate), tied
    (the others in the set, comma-separated)."""
    from riskloco.studies.core.stats import replicate

    rows = []
    for scen, g in episodes.groupby("scenario", sort=False):
        r = replicate(g, [metric], n_boot=n_boot, seed=0)
        s = r.best_set(metric, higher_is_better=metric not in SHARES)
        rows.append({"scenario": scen, "best": s[0] if s else "n/a", "tied": ", ".join(s[1:])})
    return pd.DataFrame(rows)


def report_markdown(
    summary: pd.DataFrame,
    protocol: str,
    cvar_alpha: float,
    variant: str,
    episodes: pd.DataFrame | None = None,
) -> str:
    """The robustness report: tables of mean, CVaR and fall rate with intervals; with the
    episodes, the best set per scenario and each policy's paired difference from PPO."""
    cv = f"cvar_{cvar_alpha:g}"
    pols = family_order(summary["policy"])
    seeds = summary.groupby("policy")["seeds"].max().reindex(pols)
    lines = [
        "# Robustness study",
        "",
        f"Evaluation: {protocol}; contact variant `{variant}`. Return = undiscounted sum of",
        "rewards of an episode; CVaR over the episodes of each policy; intervals are 95% over",
        "seeds (Student t) or, with one seed, a cluster bootstrap over worlds (the episodes of",
        "a world share its terrain, gains and commands). Every policy met the same worlds.",
        "",
        "Policies (seeds): " + ", ".join(f"{p} ({int(n)})" for p, n in seeds.items()) + ".",
        "",
    ]
    for metric, title in (("mean", "Mean return"), (cv, f"CVaR_{cvar_alpha:g} of return")):
        lines += [f"## {title}", "", markdown_table(_pm_table(summary, metric, pols)), ""]
    lines += [
        "## Fall rate (share of episodes ended by a fall)",
        "",
        markdown_table(_pm_table(summary, "fall_rate", pols, ".2f")),
        "",
    ]
    lines += _spawn_section(summary, pols)
    lines += _knob_section(summary, episodes)
    lines += _best_and_paired_section(summary, episodes, cv, cvar_alpha)
    lines += ["![robustness](robustness.png)", ""]
    return "\n".join(lines)


def _knob_section(summary: pd.DataFrame, episodes: pd.DataFrame | None) -> list[str]:
    """The fall rate and mean return of one alpha-conditioned network at each of its
    levels (when the members are such levels)."""
    levels = knob_levels(episodes) if episodes is not None and len(episodes) else {}
    if not levels:
        return []
    return [
        "## The risk knob",
        "",
        "One alpha-conditioned network at each level it was given, on the same worlds: the",
        "fall rate and the mean return against alpha (95% intervals as above).",
        "",
        "Fall rate:",
        "",
        knob_table(summary, levels, "fall_rate"),
        "",
        "Mean return:",
        "",
        knob_table(summary, levels, "mean"),
        "",
        "![knob](knob.png)",
        "",
    ]


def _spawn_section(summary: pd.DataFrame, pols: list[str]) -> list[str]:
    """The falls split by the time since the spawn (when the summary has them)."""
    lines: list[str] = []
    if "spawn_fall_rate" in summary.columns:
        lines += [
            f"## Falls by time since the spawn (first {SPAWN_STEPS} control steps, and after)",
            "",
            f"Spawn: share of episodes that fell within {SPAWN_STEPS} control steps "
            f"({SPAWN_STEPS / 50:g} s) of their start. Walking: share of the episodes that "
            "lived past them that fell later. A robot spawns once per run; an evaluation "
            "with short episodes spawns every episode.",
            "",
            "Spawn:",
            "",
            markdown_table(_pm_table(summary, "spawn_fall_rate", pols, ".3f")),
            "",
            "Walking:",
            "",
            markdown_table(_pm_table(summary, "walk_fall_rate", pols, ".3f")),
            "",
        ]
    return lines


def _best_and_paired_section(
    summary: pd.DataFrame, episodes: pd.DataFrame | None, cv: str, cvar_alpha: float
) -> list[str]:
    """The best set per scenario and, with PPO among several policies, each policy's paired
    difference from PPO (point estimates only without the episodes)."""
    from riskloco.studies.core.stats import paired_markdown, paired_table

    lines: list[str] = []
    if episodes is not None and len(episodes):
        bm = best_sets(episodes, "mean").rename(
            columns={"best": "best by mean", "tied": "tied with it (mean)"}
        )
        bc = best_sets(episodes, cv).rename(
            columns={"best": f"best by CVaR_{cvar_alpha:g}", "tied": "tied with it (CVaR)"}
        )
        lines += [
            "## Best policy per scenario",
            "",
            "The top point estimate and every policy whose paired difference from it (same",
            "worlds resampled jointly) is a tie: the data cannot rank those.",
            "",
            markdown_table(bm.merge(bc, on="scenario", how="outer")),
            "",
        ]
        if "PPO" in set(episodes["policy"]) and episodes["policy"].nunique() > 1:
            split = list(SPAWN_SPLIT) if "length" in episodes.columns else []
            table = paired_table(episodes, "PPO", ["mean", cv, "fall_rate", *split])
            lines += [
                "## Paired differences against PPO",
                "",
                "Each policy minus PPO on the same worlds (worlds resampled jointly; a seed",
                "term where a member has several seeds); 95% intervals; `tie` when the",
                "interval contains 0.",
                "",
                paired_markdown(table, "PPO"),
                "",
            ]
    else:
        lines += ["## Best policy per scenario (point estimates)", ""]
        bm = best_per_scenario(summary, "mean").rename(columns={"policy": "best by mean"})
        bc = best_per_scenario(summary, cv).rename(
            columns={"policy": f"best by CVaR_{cvar_alpha:g}"}
        )
        both = bm.merge(bc, on="scenario", how="outer")
        lines += [markdown_table(both), ""]
    return lines
