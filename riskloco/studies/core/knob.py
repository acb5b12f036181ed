"""The risk knob: one alpha-conditioned network evaluated at several levels, its fall rate and
mean return against alpha per world (what a user turns, and what it does).

The members of a study are *levels of one network* when they were given as ``FILE@ALPHA`` of
one and the same file (the episodes' ``checkpoint`` column); the knob is drawn when there are
at least two levels. Separate files, even of alpha-DPPO trained at fixed alphas, are a
family, not a knob.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from riskloco.studies.core.common import markdown_table, pm_cell, save_figure

__all__ = ["knob_levels", "knob_table", "plot_knob"]


def knob_levels(episodes: pd.DataFrame) -> dict[str, float]:
    """{policy label: alpha} of the members that are levels of one alpha-conditioned network
    (``FILE@ALPHA`` of one file, at two or more levels, by
    :func:`riskloco.rl.checkpoint.levels_by_file`), in ascending alpha; empty otherwise (no
    such file, or levels of several files: a family of networks)."""
    from riskloco.rl.checkpoint import levels_by_file

    label = dict(episodes.groupby("checkpoint", sort=False)["policy"].first())
    files = levels_by_file(label)
    if len(files) != 1 or len(levels := next(iter(files.values()))) < 2:
        return {}
    return {label[spec]: a for a, spec in sorted(levels.items())}


def knob_table(summary: pd.DataFrame, levels: dict[str, float], metric: str,
               fmt: str = ".3f") -> str:  # fmt: skip
    """Markdown: one row per scenario, one column per level (``alpha=...``), cells
    'value ± ci' of ``metric`` from the robustness summary."""
    rows = []
    for scen in dict.fromkeys(summary["scenario"]):
        g = summary[summary["scenario"] == scen].set_index("policy")
        row = {"scenario": scen}
        for pol, a in levels.items():
            v, c = (
                (g.at[pol, metric], g.at[pol, f"{metric}_ci"]) if pol in g.index else (np.nan,) * 2
            )
            row[f"alpha={a:g}"] = pm_cell(v, c, fmt)
        rows.append(row)
    return markdown_table(pd.DataFrame(rows))


def plot_knob(summary: pd.DataFrame, levels: dict[str, float], stem: str | Path) -> list[Path]:
    """Fall rate and mean return against alpha (log axis), one line per scenario with its 95%
    bars; ``<stem>.png`` and ``<stem>.svg``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 3.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    alphas = list(levels.values())
    for scen in dict.fromkeys(summary["scenario"]):
        g = summary[summary["scenario"] == scen].set_index("policy").reindex(list(levels))
        for ax, metric, scale in ((axes[0], "fall_rate", 100.0), (axes[1], "mean", 1.0)):
            ax.errorbar(alphas, g[metric] * scale, yerr=g[f"{metric}_ci"].fillna(0.0) * scale,
                        marker="o", capsize=2, label=scen)  # fmt: skip
    for ax, ylabel in zip(axes, ("falls (% of episodes)", "mean episode return"), strict=True):
        ax.set_xscale("log")
        ax.set_xticks(alphas)
        ax.set_xticklabels([f"{a:g}" for a in alphas])
        ax.set_xlabel("alpha (the policy's risk level)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, ncol=2)
    fig.suptitle("The risk knob: one network at each alpha, per world (95% intervals)")
    fig.tight_layout()
    return save_figure(fig, stem)
