"""The alpha study's report (``alpha.md``): the pre-registered tests, the decision they give
(item 8 of issue 31, docs/risk.md amendments 5 and 7), and every seed's values.

Pure functions of the tables :func:`riskloco.studies.alpha_study.run` computes: ``tests``
(:func:`~riskloco.studies.alpha_stats.primary_tests`), ``metrics``
(:func:`~riskloco.studies.alpha_stats.per_policy_metrics`), ``cvar``
(:func:`~riskloco.studies.alpha_stats.pooled_cvar`) and ``walk`` (the walking figures per
policy and seed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from riskloco.studies.alpha_stats import (
    SHIFTED_WORLDS,
    contrasts,
    detectable_effect,
    per_seed_table,
    per_world_contrasts,
    shifted_fall_rate,
)
from riskloco.studies.core.configs import AlphaStudy
from riskloco.studies.core.stats import t_interval

__all__ = ["contrast_lines", "decision", "per_world_lines", "report"]


def _fmt(r: pd.Series, scale: float = 1.0, unit: str = "") -> str:
    if not np.isfinite(r["lo"]):
        return f"{r['mean'] * scale:+.2f}{unit} (n = {int(r['n'])}: no interval)"
    return (
        f"{r['mean'] * scale:+.2f}{unit} [{r['lo'] * scale:+.2f}, {r['hi'] * scale:+.2f}], "
        f"p = {r['p']:.3g}, n = {int(r['n'])}"
    )


def _row(tests: pd.DataFrame, prefix: str) -> pd.Series | None:
    rows = tests[tests["test"].str.startswith(prefix)]
    return rows.iloc[0] if len(rows) else None


def _power(r: pd.Series) -> str:
    """The smallest fall-rate difference the test detects with 80% power at its observed
    per-seed spread (:func:`~riskloco.studies.alpha_stats.detectable_effect`)."""
    n = int(r["n"])
    if n < 2 or not np.isfinite(r["sd"]):
        return "no power figure with fewer than 2 seeds"
    d = detectable_effect(float(r["sd"]), n)
    return (
        f"with {n} seeds and the observed per-seed sd of {100 * r['sd']:.2f} pts, the smallest "
        f"difference it detects with 80% power is {100 * d:.2f} pts"
    )


def _holds(r: pd.Series) -> bool:
    """A primary holds only when Holm rejects 0 and ``a`` falls less often than ``b``."""
    return bool(r["holm_reject"]) and r["mean"] < 0


def _primary(r: pd.Series, name: str, a: str, b: str, then: str) -> str:
    """The verdict of one primary (:func:`_holds`), or the power its test had."""
    if _holds(r):
        return (
            f"**{name} holds**: {a} falls {100 * abs(r['mean']):.2f} points less often than "
            f"{b} over the ten shifted worlds ({_fmt(r, 100.0, ' pts')}; Holm at 5%){then}"
        )
    if bool(r["holm_reject"]):
        return (
            f"**{name} is rejected the other way**: {a} falls {100 * r['mean']:.2f} points more "
            f"often than {b} ({_fmt(r, 100.0, ' pts')}; Holm at 5%)."
        )
    return f"**{name} does not hold** ({_fmt(r, 100.0, ' pts')}); {_power(r)}."


def decision(tests: pd.DataFrame, finished: int, planned: int) -> list[str]:
    """Markdown lines: what the tests decide. Primary 1 holds only in the risk-averse
    direction (Holm rejects 0 and alpha 0.05 falls less than alpha 1); then the conditioned
    network ships (amendment 5), and otherwise nothing ships. Primary 2 is read the same way
    (alpha 0.25 falls less than PPO), and the non-inferiority row by its one-sided bound.
    Each primary that does not hold says the power its test had."""
    p1, p2, ni = (_row(tests, k) for k in ("primary 1", "primary 2", "non-inferiority"))
    out = ["## Decision (item 8)", ""]
    if finished < planned:
        out += [f"*Provisional: {finished} of {planned} runs finished.*", ""]
    if p1 is None or not np.isfinite(p1["mean"]):
        return [*out, "Primary 1 has no estimate yet: nothing is decided.", ""]
    ships = _holds(p1)
    out.append(
        _primary(
            p1, "Primary 1", "at alpha 0.05 the network", "at alpha 1", ": the knob is visible."
        )  # fmt: skip
        + (" Amendment 5's family ships." if ships else " Nothing ships.")
    )
    if p2 is not None and np.isfinite(p2["mean"]):
        out.append(_primary(p2, "Primary 2", "alpha-DPPO at 0.25", "PPO", "."))
    if ni is not None and np.isfinite(ni.get("lo_one", math.nan)):
        verdict = "non-inferior" if bool(ni["noninferior"]) else "not shown non-inferior"
        out.append(
            f"Nominal return of alpha-DPPO at 0.25 against PPO: {ni['mean']:+.2f}, one-sided 95% "
            f"lower bound {ni['lo_one']:+.2f} against the margin {ni['margin']:+.2f}: {verdict}."
        )
    return [*out, ""]


#: how each contrast figure is shown: (column header, scale)
_CONTRAST_UNITS = {
    "shifted_falls": ("shifted falls (pts)", 100.0),
    "shifted_rmst_s": ("shifted RMST (s)", 1.0),
    "nominal_mean": ("nominal return", 1.0),
    "nominal_falls": ("nominal falls (pts)", 100.0),
    "speed": ("speed (m/s)", 1.0),
    "tracking_error": ("tracking error (m/s)", 1.0),
}


def contrast_lines(metrics: pd.DataFrame, walk: pd.DataFrame | None) -> list[str]:
    """Markdown: which alphas differ in what. One row per contrast (every level against
    alpha 1 and against PPO), one column per secondary figure, each cell the paired
    difference over seeds with its 95% interval
    (:func:`~riskloco.studies.alpha_stats.contrasts`); no multiplicity correction."""
    c = contrasts(per_seed_table(metrics, walk))
    if c.empty:
        return []
    figs = [f for f in _CONTRAST_UNITS if f in set(c["metric"])]
    lines = [
        "## Which alphas differ in what (secondary)",
        "",
        "a - b paired over seeds, the mean difference [95% t interval] ('-': not evaluated for "
        "both); seeds: how many were paired (a range when figures differ); no multiplicity "
        "correction.",
        "",
        "| a - b | seeds | " + " | ".join(_CONTRAST_UNITS[f][0] for f in figs) + " |",
        "|---|---|" + "---|" * len(figs),
    ]
    for (a, b), g in c.groupby(["a", "b"], sort=False):
        g = g.set_index("metric")
        cells = [_diff_cell(g.loc[f], _CONTRAST_UNITS[f][1], 2) for f in figs]
        n = g.loc[g["n"] > 0, "n"].astype(int)  # the seeds paired, over the figures it has
        seeds = "0" if n.empty else f"{n.min()}" if n.min() == n.max() else f"{n.min()}-{n.max()}"
        lines.append(f"| {a} - {b} | {seeds} | " + " | ".join(cells) + " |")
    return lines


def _diff_cell(r: pd.Series, scale: float, digits: int) -> str:
    """A paired difference as ``+m [lo, hi]`` (scaled), without the interval where it has
    none, and '-' where no seed was paired."""
    if r["n"] == 0:
        return "-"
    f = f"{{:+.{digits}f}}"
    ci = (
        f" [{f.format(scale * r['lo'])}, {f.format(scale * r['hi'])}]"
        if np.isfinite(r["lo"])
        else ""
    )
    return f.format(scale * r["mean"]) + ci


def per_world_lines(metrics: pd.DataFrame) -> list[str]:
    """Markdown, exploratory: the fall rate in each world (nominal and the ten shifted), the
    mean over seeds per policy, and the primaries' two contrasts per world
    (:func:`~riskloco.studies.alpha_stats.per_world_contrasts`). Not pre-registered and with
    no multiplicity correction: it says where a difference the primaries average over comes
    from."""
    parts = [p for p in ("nominal", *SHIFTED_WORLDS) if p in set(metrics["part"])]
    if not parts:
        return []
    pols = list(dict.fromkeys(metrics["policy"]))
    c = per_world_contrasts(metrics)
    pairs = list(dict.fromkeys(zip(c["a"], c["b"], strict=True))) if len(c) else []
    c = c.set_index(["part", "a", "b"]) if len(c) else c
    lines = [
        "## Falls in each world (exploratory, not pre-registered)",
        "",
        "Fall rate in %, the mean over seeds; a - b paired over seeds [95% t interval], no "
        "multiplicity correction.",
        "",
        "| world | " + " | ".join(pols) + "".join(f" | {a} - {b}" for a, b in pairs) + " |",
        "|---|" + "---|" * (len(pols) + len(pairs)),
    ]
    mean = metrics.groupby(["part", "policy"])["fall_rate"].mean()
    for part in parts:
        cells = [f"{100 * mean[(part, p)]:.1f}" if (part, p) in mean.index else "-" for p in pols]
        cells += [_diff_cell(c.loc[(part, a, b)], 100.0, 1) for a, b in pairs]
        lines.append(f"| {part} | " + " | ".join(cells) + " |")
    return lines


def _spawn_table(metrics: pd.DataFrame, shifted: Sequence[str]) -> list[str]:
    """Spawn falls (a fall in the first second) per policy, in the nominal worlds and averaged
    over the shifted ones: the mean over seeds with a 95% t interval over seeds."""
    nom = metrics[metrics["part"] == "nominal"]
    sh = metrics[metrics["part"].isin(shifted)].groupby(["policy", "seed"], sort=False)
    sh = sh["spawn_fall_rate"].mean().reset_index()
    lines = [
        "## Spawn falls (a fall within the first second), % of episodes",
        "",
        "Mean over seeds [95% t interval over seeds].",
        "",
        "| policy | seeds | nominal | shifted (mean of the ten) |",
        "|---|---|---|---|",
    ]

    def cell(x: pd.Series) -> str:
        m, lo, hi = t_interval(100 * x.to_numpy())
        return f"{m:.2f}" + (f" [{lo:.2f}, {hi:.2f}]" if np.isfinite(lo) else "")

    for pol in dict.fromkeys(metrics["policy"]):
        a = nom.loc[nom["policy"] == pol, "spawn_fall_rate"]
        b = sh.loc[sh["policy"] == pol, "spawn_fall_rate"]
        lines.append(f"| {pol} | {max(len(a), len(b))} | {cell(a)} | {cell(b)} |")
    return lines


def _walk_table(walk: pd.DataFrame) -> list[str]:
    """Every seed's walking figures, then the mean over seeds of each policy."""
    cols = [c for c in ("speed", "tracking_error", "survival", "mean_return") if c in walk]
    lines = [
        "## Walking on the nominal task (64 worlds, 20 s, commands over the training range)",
        "",
        "Speed and tracking error in m/s over the steps on its feet; survival: share of "
        "episodes without a fall.",
        "",
        "| policy | seed | " + " | ".join(cols) + " |",
        "|---|---|" + "---|" * len(cols),
    ]
    for pol in dict.fromkeys(walk["policy"]):
        g = walk[walk["policy"] == pol].sort_values("seed")
        for r in g.itertuples():
            vals = " | ".join(f"{getattr(r, c):.3g}" for c in cols)
            lines.append(f"| {pol} | {r.seed} | {vals} |")
        lines.append(f"| {pol} | mean | " + " | ".join(f"{g[c].mean():.3g}" for c in cols) + " |")
    return lines


def report(cfg: AlphaStudy, tests: pd.DataFrame, metrics: pd.DataFrame, cvar: pd.DataFrame,
           walk: pd.DataFrame | None, finished: Sequence[str], planned: int) -> str:  # fmt: skip
    """The Markdown report: the tests, the decision, every seed's values; ``finished`` of the
    ``planned`` runs."""
    lines = [
        "# The alpha study (issue 31)",
        "",
        f"Runs finished: {len(finished)} of {planned} ({', '.join(finished) or '-'});"
        f" budget {cfg.steps:,} env steps each; protocol long, {cfg.nominal_worlds} nominal "
        f"worlds and {cfg.shifted_worlds} per shifted world (the same initial worlds for every "
        "policy). Rebuilt by "
        f"`riskloco study alpha --out {cfg.out} --seeds {cfg.seeds} --steps {cfg.steps}"
        + (f" --records {cfg.records}" if cfg.records else "")
        + "`.",
        "",
        "## Pre-registered tests",
        "",
        "| test | a - b | metric | estimate [95%] | Holm / non-inferior |",
        "|---|---|---|---|---|",
    ]
    for r in tests.itertuples():
        s = pd.Series(r._asdict())
        last = (
            ("rejects 0" if r.holm_reject else "does not reject")
            if r.test.startswith("primary")
            else (
                f"{'yes' if r.noninferior else 'no'}: one-sided 95% lower bound "
                f"{r.lo_one:+.2f} against the margin {r.margin:+.2f}"
            )
        )
        scale, unit = (100.0, " pts") if "fall" in r.metric else (1.0, "")
        lines.append(f"| {r.test} | {r.a} - {r.b} | {r.metric} | {_fmt(s, scale, unit)} | {last} |")
    lines += ["", *decision(tests, len(finished), planned)]
    lines += ["## Every seed: fall rate over the ten shifted worlds, nominal return", ""]
    fall = shifted_fall_rate(metrics)
    order = {p: i for i, p in enumerate(dict.fromkeys(metrics["policy"]))}
    fall = fall.sort_values(
        ["policy", "seed"], key=lambda c: c.map(order) if c.name == "policy" else c
    )
    nom = metrics[metrics["part"] == "nominal"].set_index(["policy", "seed"])
    lines += ["| policy | seed | shifted falls % | worlds | nominal mean | nominal falls % | "
              "nominal spawn falls % | RMST s (shifted) |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in fall.itertuples():
        n = nom.loc[(r.policy, r.seed)] if (r.policy, r.seed) in nom.index else None
        lines.append(
            f"| {r.policy} | {r.seed} | {100 * r.fall_rate:.1f} | {r.worlds} | "
            + (
                f"{n['mean']:.2f} | {100 * n['fall_rate']:.1f} | {100 * n['spawn_fall_rate']:.2f}"
                if n is not None
                else "- | - | -"
            )  # fmt: skip
            + f" | {r.rmst_s:.2f} |"
        )
    lines += ["", *_spawn_table(metrics, SHIFTED_WORLDS)]
    lines += ["", *per_world_lines(metrics)]
    if frontier := contrast_lines(metrics, walk):
        lines += ["", *frontier]
    if not cvar.empty:
        ep = cvar["episodes"]
        count = f"{ep.min()}" if ep.min() == ep.max() else f"{ep.min()}-{ep.max()}"
        lines += ["", "## CVaR_0.1 of Monte-Carlo return, pooled over seeds, per world", "",
                  f"{count} episodes per cell.", "",
                  "| world | " + " | ".join(sorted(cvar["policy"].unique())) + " |",
                  "|---|" + "---|" * cvar["policy"].nunique()]  # fmt: skip
        wide = cvar.pivot(index="part", columns="policy", values="cvar_0.1")
        for part, row in wide.iterrows():
            lines.append(f"| {part} | " + " | ".join(f"{v:.2f}" for v in row.to_numpy()) + " |")
    if walk is not None and not walk.empty:
        lines += ["", *_walk_table(walk)]
    return "\n".join(lines) + "\n"
