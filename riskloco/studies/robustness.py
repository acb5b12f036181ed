"""The robustness study (the paper's figure "Performance with different alpha-level").

Evaluates a policy family (alphas x seeds, plus PPO) in the out-of-distribution scenarios,
writes the tidy episode CSV, a per-(policy, scenario) summary CSV, the figure (mean and CVaR
per policy per scenario with error bars over seeds) and a Markdown report naming the best
policy per scenario.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from riskloco.studies.common import (  # noqa: E402
    atomic_write_csv,
    atomic_write_text,
    family_order,
    markdown_table,
    save_figure,
)
from riskloco.studies.evaluate import evaluate, get_protocol, summarize  # noqa: E402


def run_robustness(
    checkpoints: Sequence[str],
    scenarios: Sequence[str],
    out_dir: str | Path,
    protocol: str = "local",
    cvar_alpha: float = 0.25,
    variant: str = "fast",
    seed: int = 0,
) -> dict[str, Path]:
    out = Path(out_dir)
    proto = get_protocol(protocol)
    print(f"robustness study: {len(checkpoints)} policies x {len(scenarios)} scenarios, {proto.describe()}")
    episodes = evaluate(checkpoints, scenarios, proto, variant=variant, seed=seed)
    alphas = sorted({0.1, 0.25, cvar_alpha})
    summary = summarize(episodes, alphas)
    paths = {
        "episodes": atomic_write_csv(episodes, out / "robustness_episodes.csv"),
        "summary": atomic_write_csv(summary, out / "robustness_summary.csv"),
    }
    fig_paths = plot_robustness(summary, out / "robustness", cvar_alpha)
    paths["figure"] = fig_paths[0]
    paths["report"] = atomic_write_text(
        out / "robustness.md", report_markdown(summary, proto.describe(), cvar_alpha, variant)
    )
    return paths


def plot_robustness(summary: pd.DataFrame, stem: Path, cvar_alpha: float) -> list[Path]:
    scen = list(dict.fromkeys(summary["scenario"]))
    pols = family_order(summary["policy"])
    ncol = min(3, len(scen))
    nrow = (len(scen) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.0 * nrow), squeeze=False)
    cv = f"cvar_{cvar_alpha:g}"
    x = range(len(pols))
    for i, s in enumerate(scen):
        ax = axes[i // ncol][i % ncol]
        g = summary[summary["scenario"] == s].set_index("policy").reindex(pols)
        w = 0.38
        ax.bar([v - w / 2 for v in x], g["mean"], w, yerr=g["mean_ci"], label="mean", capsize=2)
        ax.bar([v + w / 2 for v in x], g[cv], w, yerr=g[f"{cv}_ci"], label=f"CVaR$_{{{cvar_alpha:g}}}$", capsize=2)
        ax.set_title(s)
        ax.set_xticks(list(x))
        ax.set_xticklabels([p.replace("alpha=", "α=") for p in pols], rotation=30, fontsize=8)
        ax.set_ylabel("episode return")
        if i == 0:
            ax.legend(fontsize=8)
    for j in range(len(scen), nrow * ncol):
        axes[j // ncol][j % ncol].axis("off")
    fig.suptitle("Mean and CVaR of episode return per policy and scenario (95% CI)")
    fig.tight_layout()
    paths = save_figure(fig, stem)
    plt.close(fig)
    return paths


def best_per_scenario(summary: pd.DataFrame, metric: str) -> pd.DataFrame:
    idx = summary.groupby("scenario", sort=False)[metric].idxmax()
    return summary.loc[idx, ["scenario", "policy", metric]].reset_index(drop=True)


def report_markdown(summary: pd.DataFrame, protocol: str, cvar_alpha: float, variant: str) -> str:
    cv = f"cvar_{cvar_alpha:g}"
    pols = family_order(summary["policy"])
    lines = [
        "# Robustness study",
        "",
        f"Evaluation: {protocol}; contact variant `{variant}`. Return = undiscounted sum of",
        "rewards of an episode; CVaR over the episodes of each policy; intervals are 95% over",
        "seeds (Student t) or, with one seed, a bootstrap over episodes.",
        "",
    ]
    for metric, title in (("mean", "Mean return"), (cv, f"CVaR_{cvar_alpha:g} of return")):
        table = summary.pivot(index="scenario", columns="policy", values=metric)
        table = table.reindex(columns=pols).reindex(list(dict.fromkeys(summary["scenario"])))
        t = table.reset_index()
        lines += [f"## {title}", "", markdown_table(t), ""]
    falls = summary.pivot(index="scenario", columns="policy", values="fall_rate").reindex(columns=pols)
    lines += ["## Fall rate (share of episodes ended by a fall)", "", markdown_table(falls.reset_index()), ""]
    lines += ["## Best policy per scenario", ""]
    bm = best_per_scenario(summary, "mean").rename(columns={"policy": "best by mean"})
    bc = best_per_scenario(summary, cv).rename(columns={"policy": f"best by CVaR_{cvar_alpha:g}"})
    both = bm.merge(bc, on="scenario")
    lines += [markdown_table(both), ""]
    return "\n".join(lines)
