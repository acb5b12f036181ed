"""Analysis of bandit selection histories: probabilities, cumulative selections, regret, figures.

Every function takes the tidy history of :mod:`riskloco.bandit.selector` (trial column
``world``) or :mod:`riskloco.bandit.offline` (``trial``): one row per (trial, block) with
``block``, ``step`` (control steps at the block's end), ``policy`` and ``return``.

Regret follows the paper's Eq. (problem2): ``R(H) = H * E[X_k*] - sum_{e<=H} X_{k_e,e}`` with
``E[X_k*]``, the best arm's mean block return, measured separately and passed in.
Figures are drawn with matplotlib's Agg canvas (no pyplot, no global backend change) and
saved as PNG and SVG.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from riskloco.io import atomic_savefig
from riskloco.paper import PAPER_STEPS

__all__ = [
    "cumulative_selections",
    "mean_cumulative_fraction",
    "plot_cumulative_selection",
    "plot_regret",
    "regret_curves",
    "regret_summary",
    "selection_regret_curves",
    "selection_probability",
]


def _trial_col(history: pd.DataFrame, trial_col: str | None) -> str:
    if trial_col is not None:
        if trial_col not in history.columns:
            raise ValueError(f"no column {trial_col!r} in the history")
        return trial_col
    for c in ("trial", "world"):
        if c in history.columns:
            return c
    raise ValueError("history needs a 'trial' or 'world' column")


def _policies(history: pd.DataFrame, policies: Sequence[str] | None) -> list[str]:
    if policies is not None:
        return [str(p) for p in policies]
    if "arm" in history.columns:
        order = history.drop_duplicates("policy").sort_values("arm")["policy"]
        return [str(p) for p in order]
    return [str(p) for p in pd.unique(history["policy"])]


def selection_probability(
    history: pd.DataFrame,
    steps: Sequence[int] = PAPER_STEPS,
    *,
    window: int | None = None,
    policies: Sequence[str] | None = None,
    trial_col: str | None = None,
) -> pd.DataFrame:
    """Probability, across trials, that each policy is selected at given control steps.

    With ``window=None`` the policy "selected at step s" is the one running the block that
    contains step s (the first block with ``step >= s``). With ``window=w`` it is the share
    of selections among the blocks ending in ``(s - w, s]`` of all trials.

    Returns:
        DataFrame, index policy, one column per step (NaN where s is past the history).
    """
    tc = _trial_col(history, trial_col)
    names = _policies(history, policies)
    out = {}
    for s in steps:
        if window is None:
            h = history[history["step"] >= s]
            if h.empty:
                out[s] = pd.Series(np.nan, index=names)
                continue
            first = h.loc[h.groupby(tc)["step"].idxmin()]
            chosen = first["policy"]
        else:
            chosen = history.loc[(history["step"] > s - window) & (history["step"] <= s), "policy"]
            if chosen.empty:
                out[s] = pd.Series(np.nan, index=names)
                continue
        out[s] = chosen.astype(str).value_counts(normalize=True).reindex(names, fill_value=0.0)
    df = pd.DataFrame(out)
    df.index.name = "policy"
    return df


def cumulative_selections(
    history: pd.DataFrame, *, policies: Sequence[str] | None = None, trial_col: str | None = None
) -> pd.DataFrame:
    """Cumulative selections of each policy over time, per trial.

    Returns:
        long DataFrame: ``<trial col>``, ``block``, ``step``, ``policy``, ``count`` (pulls of
        the policy in blocks ``0..block``), ``fraction`` (``count / (block + 1)``).
    """
    tc = _trial_col(history, trial_col)
    names = _policies(history, policies)
    h = history.sort_values([tc, "block"]).reset_index(drop=True)
    onehot = pd.DataFrame(
        (h["policy"].astype(str).to_numpy()[:, None] == np.asarray(names)[None, :]).astype(
            np.int64
        ),
        columns=names,
    )
    counts = onehot.groupby(h[tc].to_numpy()).cumsum()
    counts[tc] = h[tc].to_numpy()
    counts["block"] = h["block"].to_numpy()
    counts["step"] = h["step"].to_numpy()
    long = counts.melt(id_vars=[tc, "block", "step"], var_name="policy", value_name="count")
    long["fraction"] = long["count"] / (long["block"] + 1)
    return long.sort_values([tc, "block", "policy"]).reset_index(drop=True)


def mean_cumulative_fraction(
    history: pd.DataFrame,
    *,
    policies: Sequence[str] | None = None,
    trial_col: str | None = None,
) -> pd.DataFrame:
    """Mean over trials of each policy's cumulative selection fraction; index step,
    one column per policy."""
    names = _policies(history, policies)
    long = cumulative_selections(history, policies=names, trial_col=trial_col)
    wide = long.pivot_table(index="step", columns="policy", values="fraction", aggfunc="mean")
    return wide.reindex(columns=names)


def regret_curves(
    history: pd.DataFrame, best_mean: float, *, trial_col: str | None = None
) -> pd.DataFrame:
    """Cumulative regret per trial, Eq. (problem2): ``R(H) = H * best_mean - sum X``.

    ``H`` counts blocks (episodes) including warm-up. Returns ``<trial col>``, ``block``,
    ``step``, ``regret``.
    """
    if not np.isfinite(best_mean):
        raise ValueError(f"best_mean must be finite, got {best_mean}")
    tc = _trial_col(history, trial_col)
    h = history.sort_values([tc, "block"]).reset_index(drop=True)
    cum = h.groupby(tc)["return"].cumsum()
    n = h.groupby(tc).cumcount() + 1
    return pd.DataFrame(
        {
            tc: h[tc].to_numpy(),
            "block": h["block"].to_numpy(),
            "step": h["step"].to_numpy(),
            "regret": n.to_numpy() * float(best_mean) - cum.to_numpy(),
        }
    )


def selection_regret_curves(
    history: pd.DataFrame, arm_means: Mapping[str, float], *, trial_col: str | None = None
) -> pd.DataFrame:
    """Selection-only (pseudo) regret per trial: ``sum_{e<=H} (mu* - mu_{k_e})`` with
    ``mu`` the arms' mean block returns (``arm_means[policy]``) and ``mu*`` their maximum.
    It counts only the gaps of the arms chosen, not the noise of the realised returns.
    Returns ``<trial col>``, ``block``, ``step``, ``selection_regret``."""
    mu = {str(k): float(v) for k, v in arm_means.items()}
    if not mu or not all(np.isfinite(v) for v in mu.values()):
        raise ValueError(f"arm_means must be finite, got {mu}")
    missing = set(history["policy"].astype(str)) - set(mu)
    if missing:
        raise ValueError(f"no arm mean for {', '.join(sorted(missing))}")
    best = max(mu.values())
    tc = _trial_col(history, trial_col)
    h = history.sort_values([tc, "block"]).reset_index(drop=True)
    gap = best - h["policy"].astype(str).map(mu)
    return pd.DataFrame(
        {
            tc: h[tc].to_numpy(),
            "block": h["block"].to_numpy(),
            "step": h["step"].to_numpy(),
            "selection_regret": gap.groupby(h[tc].to_numpy()).cumsum().to_numpy(),
        }
    )


def regret_summary(
    history: pd.DataFrame, best_mean: float, *, trial_col: str | None = None
) -> pd.DataFrame:
    """Mean and standard deviation (ddof = 1; 0 for one trial) of the cumulative regret
    across trials, per step. Returns index ``step``, columns ``mean``, ``std``, ``n``."""
    tc = _trial_col(history, trial_col)
    r = regret_curves(history, best_mean, trial_col=tc)
    g = r.groupby("step")["regret"]
    out = pd.DataFrame({"mean": g.mean(), "std": g.std(ddof=1).fillna(0.0), "n": g.size()})
    return out


# --------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------


def _save(fig, path: str | Path) -> list[Path]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    base = Path(path)
    if base.suffix.lower() in (".png", ".svg", ".pdf"):
        base = base.with_suffix("")
    paths = [base.with_suffix(".png"), base.with_suffix(".svg")]
    atomic_savefig(fig, paths[0], dpi=150, bbox_inches="tight")  # riskloco.io: atomic
    atomic_savefig(fig, paths[1], bbox_inches="tight")
    return paths


def plot_cumulative_selection(
    history: pd.DataFrame,
    path: str | Path,
    *,
    trial: int | None = None,
    policies: Sequence[str] | None = None,
    title: str | None = None,
    trial_col: str | None = None,
) -> list[Path]:
    """Cumulative selection fraction of each policy against control steps (the paper's
    cumulative-selection figure). ``trial`` picks one trial; default: mean over trials.
    Saves ``path`` as PNG and SVG; returns both paths."""
    from matplotlib.figure import Figure

    tc = _trial_col(history, trial_col)
    names = _policies(history, policies)
    h = history if trial is None else history[history[tc] == trial]
    if h.empty:
        raise ValueError(f"no rows for {tc} = {trial}")
    wide = mean_cumulative_fraction(h, policies=names, trial_col=tc)
    fig = Figure(figsize=(6.0, 3.6))
    ax = fig.add_subplot()
    for name in names:
        ax.plot(wide.index, wide[name], label=name, lw=1.8)
    ax.set_xlabel("control steps")
    ax.set_ylabel("cumulative selection fraction")
    ax.set_ylim(0.0, 1.0)
    ax.grid(alpha=0.3)
    ax.legend(frameon=False)
    if title is None:
        title = f"{tc} {trial}" if trial is not None else f"mean over {h[tc].nunique()} {tc}s"
    ax.set_title(title)
    return _save(fig, path)


def plot_regret(
    history: pd.DataFrame | dict[str, pd.DataFrame],
    best_mean: float,
    path: str | Path,
    *,
    title: str | None = None,
    trial_col: str | None = None,
    arm_means: Mapping[str, float] | None = None,
) -> list[Path]:
    """Mean cumulative regret +- 1 std across trials against control steps (the paper's
    regret figure). Pass a dict ``{label: history}`` to overlay several bandits. With
    ``arm_means`` the selection-only regret (:func:`selection_regret_curves`) is drawn too,
    dashed. Saves ``path`` as PNG and SVG; returns both paths."""
    from matplotlib.figure import Figure

    histories = history if isinstance(history, dict) else {"": history}
    fig = Figure(figsize=(6.0, 3.6))
    ax = fig.add_subplot()
    for label, h in histories.items():
        s = regret_summary(h, best_mean, trial_col=trial_col)
        name = f"{label}: regret" if label else "regret"
        line = ax.plot(s.index, s["mean"], lw=1.8, label=name if arm_means else label or None)[0]
        ax.fill_between(
            s.index, s["mean"] - s["std"], s["mean"] + s["std"], color=line.get_color(), alpha=0.2
        )
        if arm_means is not None:
            sel = selection_regret_curves(h, arm_means, trial_col=trial_col)
            g = sel.groupby("step")["selection_regret"].mean()
            ax.plot(
                g.index,
                g.to_numpy(),
                lw=1.5,
                ls="--",
                color=line.get_color(),
                label=f"{label}: selection only" if label else "selection only",
            )
    ax.set_xlabel("control steps")
    ax.set_ylabel("regret")
    ax.grid(alpha=0.3)
    if len(histories) > 1 or arm_means is not None:
        ax.legend(frameon=False)
    if title:
        ax.set_title(title)
    return _save(fig, path)
