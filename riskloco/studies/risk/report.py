"""The risk study's report: the figures (:func:`plot_tail`, :func:`plot_frontier`) and
``risk.md`` section by section (:func:`report_text`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from riskloco.studies.core.common import family_order, markdown_table, save_figure
from riskloco.studies.core.configs import RiskStudy
from riskloco.studies.core.evaluate import EvalProtocol
from riskloco.studies.core.stats import SHARES, fmt_ci, t_interval
from riskloco.studies.risk.screen import SCREEN_NOMINAL_SHARE, SCREEN_SPAWN_POINTS, screen_decision
from riskloco.studies.risk.summary import DTILDE_LEVELS, MECHANISM_COLUMNS, METRICS, TAIL

__all__ = ["frontier_section", "plot_frontier", "plot_tail", "report_text", "screen_section"]


def screen_section(scores: pd.DataFrame, pw: pd.DataFrame, study: RiskStudy) -> list[str]:
    lines = [
        "## Screen (issue #21): the score stated in advance",
        "",
        f"Score = the mean over the worlds of the paired CVaR_0.1 difference of episode return, "
        f"member - the PPO of its own training distribution (PPO on a perturbed distribution: "
        f"against PPO on the nominal one, the randomisation's share). A member is eligible when "
        f"its nominal mean return is at least {1 - SCREEN_NOMINAL_SHARE:.0%} of the reference's "
        f"and its share of spawn falls (a fall within {study.spawn_steps} control steps of a "
        f"reset) at most {SCREEN_SPAWN_POINTS:.0%} above the reference's. A candidate wins when "
        "its best member is eligible with an interval above 0 and its other alphas are eligible "
        "and not below 0 (docs/risk.md 'Screen'); every member is listed, the losers included.",
        "",
    ]
    if scores.empty:
        return lines + ["_(no member has a reference PPO on its training distribution)_", ""]
    t = scores.assign(
        score=[fmt_ci(v, lo, hi) for v, lo, hi in zip(scores["score"], scores["lo"], scores["hi"])]
    ).drop(columns=["lo", "hi"])
    lines += [markdown_table(t), ""]
    winner, why = screen_decision(scores)
    lines += [f"**Winner: {why}.**" if winner is not None else f"**No winner: {why}.**", ""]
    if len(pw):
        d = pw.assign(
            difference=[
                fmt_ci(v, lo, hi) for v, lo, hi in zip(pw["difference"], pw["lo"], pw["hi"])
            ]
        ).drop(columns=["lo", "hi"])
        lines += ["Per world (`risk_screen_worlds.csv`):", "", markdown_table(d), ""]
    return lines


def frontier_section(front: pd.DataFrame) -> list[str]:
    """The frontier: each member's nominal cost against what it buys in the shifted worlds."""
    lines = [
        "### Frontier: the nominal cost against the tail and the falls",
        "",
        "Member - the PPO of its training distribution, 95% paired intervals: the nominal mean "
        "return; over the ten shifted worlds (eight + ramp + grass) the mean difference of the "
        "fall rate, of the spawn falls (within 1 s of the episode's start) and of the falls "
        "once walking; and in how many of the eight worlds and of the two scenes the member is "
        "better / worse beyond the interval in CVaR_0.1 or fall rate (`risk_screen_frontier.csv`, "
        "per world and metric: `risk_screen_frontier_worlds.csv`; figure "
        "`risk_screen_frontier.png`). Per seed: each training seed's point estimates "
        "(member seed k - its PPO seed k), which show whether the seeds agree in direction "
        "where the pooled interval's seed term is wide.",
        "",
    ]
    if front.empty:
        return lines + ["_(no member has a reference)_", ""]

    def ci(col: str, pct: bool = False) -> list[str]:
        k = 100.0 if pct else 1.0
        v, lo, hi = (front[f"{col}_{x}"] for x in ("diff", "lo", "hi"))
        return [fmt_ci(k * a, k * b, k * c) for a, b, c in zip(v, lo, hi)]

    t = pd.DataFrame(
        {
            "member": front["member"],
            "reference": front["reference"],
            "nominal mean": [
                fmt_ci(v, lo, hi)
                for v, lo, hi in zip(
                    front["nominal_mean_diff"], front["nominal_lo"], front["nominal_hi"]
                )
            ],
            "falls (points)": ci("fall_rate", True),
            "spawn falls (points)": ci("spawn_fall_rate", True),
            "falls once walking (points)": ci("walk_fall_rate", True),
            "nominal mean, per seed": front.get("nominal_mean_diff_by_seed", ""),
            "falls (points), per seed": front.get("fall_points_by_seed", ""),
            "8 worlds better / worse": [
                f"{b} / {w}"
                for b, w in zip(front["paper_worlds_better"], front["paper_worlds_worse"])
            ],
            "scenes better / worse": [
                f"{b} / {w}" for b, w in zip(front["scenes_better"], front["scenes_worse"])
            ],
        }
    )
    return lines + [markdown_table(t), ""]


def plot_frontier(scores: pd.DataFrame, front: pd.DataFrame, stem: Path) -> list[Path]:
    """Each screened member: the nominal mean's difference to its PPO (x) against the score
    (left) and the shifted worlds' fall-rate difference (right), 95% intervals."""
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    f = front.merge(scores[["member", "score", "lo", "hi"]], on="member", how="left")
    fig = Figure(figsize=(11.0, 4.2))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    cmap = colormaps["tab20"]
    x = f["nominal_mean_diff"].to_numpy(float)
    xerr = np.vstack([x - f["nominal_lo"].to_numpy(float), f["nominal_hi"].to_numpy(float) - x])
    for ax, (col, lo, hi, k, title) in zip(
        axes,
        (
            ("score", "lo", "hi", 1.0, "score: mean paired CVaR$_{0.1}$ difference"),
            (
                "fall_rate_diff",
                "fall_rate_lo",
                "fall_rate_hi",
                100.0,
                "fall-rate difference (points)",
            ),
        ),
    ):
        y = k * f[col].to_numpy(float)
        yerr = np.vstack([y - k * f[lo].to_numpy(float), k * f[hi].to_numpy(float) - y])
        for i, m in enumerate(f["member"]):
            ax.errorbar(x[i], y[i], xerr=np.nan_to_num(xerr[:, i : i + 1]),
                        yerr=np.nan_to_num(yerr[:, i : i + 1]), marker="os^Dv<>P"[i % 8],
                        capsize=3, color=cmap(i % 20), label=m.replace("alpha=", "α="))  # fmt: skip
        ax.axhline(0.0, color="k", lw=0.8)
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xlabel("nominal mean return: member - its PPO")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=6, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.suptitle(
        "Screen frontier: what each member costs at nominal and buys when the world shifts"
    )
    fig.tight_layout()
    return save_figure(fig, stem)


def plot_tail(summary: pd.DataFrame, finals: pd.DataFrame, stem: Path) -> list[Path]:
    """The lower tail against alpha: CVaR_0.1 and mean of episode return per condition
    (95% paired intervals) and the final CVaR of D~ over training (t over seeds)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    has_d = not finals.empty and any(
        f"dtilde_cvar_{a:g}" in finals.columns and finals[f"dtilde_cvar_{a:g}"].notna().any()
        for a in DTILDE_LEVELS
    )
    ncol = 3 if has_d else 2
    fig = Figure(figsize=(4.3 * ncol, 3.4))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, ncol, squeeze=False)[0]
    members = family_order(summary["member"])
    xs = {m: i for i, m in enumerate(members)}
    labels = [m.replace("alpha=", "α=") + (" (α=1)" if m == "PPO" else "") for m in members]
    for ax, metric, title in (
        (axes[0], TAIL, "CVaR$_{0.1}$ of episode return"),
        (axes[1], "mean", "mean episode return"),
    ):
        for j, (cond, g) in enumerate(summary.groupby("condition", sort=False)):
            g = g.set_index("member").reindex(members)
            x = np.array([xs[m] for m in members]) + (j - 0.5) * 0.12
            y = g[metric].to_numpy(dtype=float)
            err = np.vstack(
                [y - g[f"{metric}_lo"].to_numpy(float), g[f"{metric}_hi"].to_numpy(float) - y]
            )
            ax.errorbar(x, y, yerr=np.nan_to_num(err), marker="o", capsize=3, label=cond)
        ax.set_xticks(range(len(members)))
        ax.set_xticklabels(labels, fontsize=8)
        ax.set_xlabel("risk level (smaller = more risk-averse)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if has_d:
        ax = axes[2]
        for a in DTILDE_LEVELS:
            key = f"dtilde_cvar_{a:g}"
            if key not in finals.columns:
                continue
            ys, los, his = [], [], []
            for m in members:
                v = finals.loc[finals["member"] == m, key].dropna().to_numpy()
                mv, lo, hi = t_interval(v)
                ys.append(mv)
                los.append(mv - lo if np.isfinite(lo) else 0.0)
                his.append(hi - mv if np.isfinite(hi) else 0.0)
            ax.errorbar(
                range(len(members)),
                ys,
                yerr=[los, his],
                marker="s",
                capsize=3,
                label=f"CVaR$_{{{a:g}}}$ of D~",
            )
        ax.set_xticks(range(len(members)))
        ax.set_xticklabels(labels, fontsize=8)
        ax.set_title("D~ at the end of training (t over seeds)", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Dose response: the lower tail against alpha (95% intervals)")
    fig.tight_layout()
    return save_figure(fig, stem)


def report_text(
    study: RiskStudy,
    runs: pd.DataFrame,
    proto: EvalProtocol,
    summary: pd.DataFrame,
    comps: pd.DataFrame,
    order: pd.DataFrame,
    curves: pd.DataFrame,
    finals: pd.DataFrame,
    dcomp: pd.DataFrame,
    notes: list[str],
    env_id: str,
    screen: list[str] | None = None,
    not_run: Sequence[str] = (),
) -> str:
    """The study's Markdown report, section by section."""
    members = family_order(summary["member"])
    lines = _report_header(study, runs, proto, env_id, members)
    if not_run:
        lines[2:2] = [
            f"**Interim: {len(not_run)} run(s) of the grid were not finished and are left out "
            f"(`--unfinished skip`): {', '.join(not_run)}.** Members with fewer seeds than "
            "the grid's have intervals from the seeds they have.",
            "",
        ]
    lines += _finding_section(order, finals)
    lines += screen or []
    lines += _final_policies_section(summary, members)
    lines += _comparisons_section(comps)
    lines += _dtilde_section(curves, finals, dcomp, notes)
    lines += ["![lower tail against alpha](risk_tail.png)", ""]
    return "\n".join(lines)


def _report_header(
    study: RiskStudy, runs: pd.DataFrame, proto: EvalProtocol, env_id: str, members: list[str]
) -> list[str]:
    """Title, what was trained and evaluated, the interval rule and the runs table."""
    spread = runs["env_steps"].max() - runs["env_steps"].min()
    return [
        "# Dose response: does the CVaR level shape the policy?",
        "",
        f"Members: {', '.join(members)}; {study.seeds} seed(s) each; budget {study.steps:,} env "
        f"steps per run on `{env_id}` (runs at {runs['env_steps'].min():,}"
        + (f" to {runs['env_steps'].max():,}" if spread else "")
        + " env steps). Final policies evaluated with "
        f"{proto.describe()}, contact variant `{study.variant}`, eval seed {study.eval_seed}: "
        "every policy met the same worlds.",
        "",
        "Intervals are 95%: for the final policies paired (worlds resampled jointly for every",
        "policy, with a Student t seed term across seeds); for training curves a t interval",
        "over seeds, and Welch intervals for differences at the end of training (trainings",
        "share no worlds)."
        + (
            " With one seed per member the intervals cover world-to-world variation only,"
            " not seed-to-seed: they say nothing about another training run."
            if study.seeds < 2
            else ""
        ),
        "",
        "## Runs",
        "",
        markdown_table(runs),
        "",
    ]


def _finding_section(order: pd.DataFrame, finals: pd.DataFrame) -> list[str]:
    """Whether the lower tail orders with alpha; where it does not, the mechanism's logs."""
    lines = [
        "## Finding: does the lower tail order with alpha?",
        "",
        "CVaR_0.1 of the episode return; smaller alpha should be at least as good. Verdicts:",
        "`orders` = each smaller alpha ahead of the next larger one beyond the interval,",
        "`orders partly` = some adjacent pairs ordered, the rest tied, `no order detected (all",
        "tied)`, `does not order` = a larger alpha (or PPO) ahead beyond the interval.",
        "",
        markdown_table(order) if len(order) else "_(no comparison possible: one member only)_",
        "",
    ]
    if len(order) and (order["verdict"] != "orders").any():
        lines += [
            "**The lower tail does not order with alpha in every condition: that is the",
            "finding.** The risk mechanism's logs at the end of training (mean over the last",
            "10% of iterations, per run) show what the constraint was doing:",
            "",
        ]
        cols = [c for c in ("run", "member", *MECHANISM_COLUMNS) if c in finals.columns]
        mech = finals.loc[:, cols] if len(cols) > 2 else pd.DataFrame()
        lines += [
            markdown_table(mech) if len(mech) else "_(metrics.csv has no risk-mechanism columns)_",
            "",
        ]
    return lines


def _final_policies_section(summary: pd.DataFrame, members: list[str]) -> list[str]:
    """Each condition's table of the final policies' metrics with their intervals."""
    lines = ["## Final policies", ""]
    for cond, g in summary.groupby("condition", sort=False):
        g = g.set_index("member").reindex(members).reset_index()
        t = pd.DataFrame(
            {
                "member": g["member"],
                "seeds": g["seeds"],
                **{
                    m: [fmt_ci(v, lo, hi) for v, lo, hi in zip(g[m], g[f"{m}_lo"], g[f"{m}_hi"])]
                    for m in METRICS
                },
            }
        )
        lines += [f"### {cond} ({int(g['worlds'].iloc[0])} worlds)", "", markdown_table(t), ""]
    return lines


def _comparisons_section(comps: pd.DataFrame) -> list[str]:
    """Every pair of members, each metric, with its paired interval and verdict."""
    lines = ["## Paired differences between members", ""]
    if len(comps):
        c = comps.assign(
            difference=[
                fmt_ci(d, lo, hi)
                for d, lo, hi in zip(comps["difference"], comps["lo"], comps["hi"])
            ],
            verdict=[
                "tie" if s == 0 else (f"{a} ahead" if (s > 0) != (m in SHARES) else f"{b} ahead")
                for s, a, b, m in zip(comps["sign"], comps["a"], comps["b"], comps["metric"])
            ],
        ).loc[:, ["condition", "a", "b", "metric", "difference", "verdict", "note"]]
        lines += [
            "Difference = a - b (for the fall shares lower is better; spawn_fall_rate: falls "
            "within 1 s of an episode's start, walk_fall_rate: later falls of the episodes "
            "that lived past it).",
            "",
            markdown_table(c),
            "",
        ]
    return lines


def _dtilde_section(
    curves: pd.DataFrame, finals: pd.DataFrame, dcomp: pd.DataFrame, notes: list[str]
) -> list[str]:
    """CVaR of D~ at the end of training, each member against PPO."""
    lines = ["## CVaR of D~ over training", ""]
    if curves.empty:
        return lines + ["_(absent: " + ("; ".join(notes) or "no metrics") + ")_", ""]
    want = ("run", "member", "dtilde_cvar_0.05", "dtilde_cvar_0.25")
    tab = finals.loc[:, [c for c in want if c in finals.columns]]
    lines += [
        "At the end of training (mean over the last 10% of iterations):",
        "",
        markdown_table(tab),
        "",
    ]
    if len(dcomp):
        d = dcomp.assign(
            difference=[
                fmt_ci(x, lo, hi)
                for x, lo, hi in zip(dcomp["difference"], dcomp["lo"], dcomp["hi"])
            ]
        ).loc[:, ["level", "member", "vs", "difference"]]
        lines += ["Member minus PPO (Welch over seeds):", "", markdown_table(d), ""]
    if notes:
        lines += ["Notes: " + "; ".join(notes) + ".", ""]
    lines += [
        "Curves: `risk_dtilde_curves.csv` (mean and t interval over seeds per env step).",
        "",
    ]
    return lines
