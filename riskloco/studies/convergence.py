"""Where a run's nominal return stops rising: the budget check of the alpha study (docs/risk.md,
amendments 2 and 4) and of any run, ``riskloco study convergence --run RUN [--alpha A]``.

Every ``every``-th numbered checkpoint of a run is evaluated on nominal worlds (protocol long,
deterministic actions, the same worlds for each checkpoint; an alpha-conditioned run at the
level given); its episodes are cached by the checkpoint's bytes, so a rerun evaluates only
what is new, and the rows of checkpoints gone from a resumed run's folder are kept.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from riskloco.studies.core.configs import ConvergenceStudy

__all__ = ["convergence", "plateau_step"]


def plateau_step(steps: Sequence[float], values: Sequence[float], window: float,
                 threshold: float) -> float:  # fmt: skip
    """The first env step s at which the least-squares slope of ``values`` over the window
    [s - window, s] is below ``threshold`` x |value| per million steps (relative), judged on
    windows of at least 3 points spanning at least 80% of it (checkpoints need not fall on its
    ends); NaN when it never is. steps[n], values[n], sorted by step."""
    x = np.asarray(steps, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    for i in range(len(x)):
        m = (x >= x[i] - window) & (x <= x[i])
        if m.sum() < 3 or x[i] - x[m].min() < 0.8 * window:
            continue
        slope = np.polyfit(x[m] / 1e6, y[m], 1)[0]  # per million steps
        if slope < threshold * abs(y[m].mean()):
            return float(x[i])
    return math.nan


def convergence(cfg: ConvergenceStudy) -> dict[str, Path]:
    """Where a run's nominal return stops rising (the alpha study's budget).

    Every ``every``-th numbered checkpoint of a run on the nominal worlds (protocol long):
    mean return and fall rate against env steps, the slope of the last window, and the plateau
    step (:func:`plateau_step`); CSV, PNG and Markdown in ``out``. Checkpoints already
    evaluated (same bytes) are reused from ``out/parts``; the rows of ``out/convergence.csv``
    for this run, level, worlds and seed whose checkpoints are no longer in the run folder (a
    run resumed on another machine from its last checkpoint) are kept."""
    from riskloco.io import atomic_write_csv, atomic_write_text

    run_dir, out = Path(cfg.run), Path(cfg.out)
    numbered = sorted((run_dir / "checkpoints").glob("ckpt_*.pt"))
    ckpts = numbered[:: cfg.every]
    if not ckpts:
        raise ValueError(f"--run {run_dir}: no numbered checkpoints in {run_dir}/checkpoints")
    ident = {"run": run_dir.name, "alpha": cfg.alpha if cfg.alpha is not None else math.nan,
             "worlds": cfg.worlds, "eval_seed": cfg.eval_seed}  # fmt: skip
    table = pd.DataFrame([_checkpoint_row(cfg, ck, out / "parts") for ck in ckpts]).assign(**ident)
    gone = _gone_rows(out / "convergence.csv", ident, {c.name for c in numbered})
    table = (pd.concat([gone, table]) if len(gone) else table).sort_values("env_steps")
    plat = plateau_step(table["env_steps"], table["mean"], cfg.window, cfg.threshold)
    paths = {"csv": atomic_write_csv(table, out / "convergence.csv")}
    name = run_dir.name + (f" at alpha {cfg.alpha:g}" if cfg.alpha is not None else "")
    paths["png"] = _plot_convergence(table, plat, out / "convergence.png", name, cfg.worlds)
    paths["report"] = atomic_write_text(
        out / "convergence.md", _convergence_md(table, plat, cfg, name)
    )
    return paths


def _gone_rows(csv: Path, ident: dict[str, Any], here: set[str]) -> pd.DataFrame:
    """The rows of an earlier ``convergence.csv`` with the same ``ident`` (run, alpha, worlds,
    eval_seed) whose checkpoint is not ``here``; none when the file lacks those columns."""
    prev = pd.read_csv(csv) if csv.is_file() else pd.DataFrame()
    if prev.empty or not set(ident) <= set(prev.columns):
        return pd.DataFrame()
    same = ~prev["checkpoint"].isin(here) & (prev["run"].astype(str) == ident["run"])
    for k in ("worlds", "eval_seed"):
        same &= prev[k] == ident[k]
    a = ident["alpha"]
    return prev[same & (prev["alpha"].isna() if math.isnan(a) else np.isclose(prev["alpha"], a))]


def _checkpoint_row(cfg: ConvergenceStudy, ck: Path, parts: Path) -> dict[str, Any]:
    """One checkpoint on ``cfg.worlds`` nominal worlds (its episodes cached under ``parts``)."""
    import hashlib

    from riskloco.envs.velocity import VelocityEnv
    from riskloco.rl.checkpoint import load_checkpoint, load_policy
    from riskloco.studies.core.common import load_part, store_part
    from riskloco.studies.core.evaluate import PROTOCOLS, eval_env_config, rollout_returns

    proto = PROTOCOLS["long"].per_part(cfg.worlds)
    key = {"sha256": hashlib.sha256(ck.read_bytes()).hexdigest(), "worlds": cfg.worlds,
           "alpha": cfg.alpha, "eval_seed": cfg.eval_seed}  # fmt: skip
    part = parts / ck.stem
    df = load_part(part.with_suffix(".csv"), part.with_suffix(".json"), key)
    if df is None:
        pol = load_policy(ck, cfg.alpha)
        env = VelocityEnv(eval_env_config("nominal", proto, "fast", cfg.eval_seed))
        try:
            df = rollout_returns(pol, env, proto.num_steps, first_only=True)
        finally:
            env.close()
        store_part(part.with_suffix(".csv"), part.with_suffix(".json"), key, df)
    steps = int(load_checkpoint(ck)["env_steps"])
    row = {"env_steps": steps, "mean": float(df["return"].mean()),
           "fall_rate": float(df["terminated"].mean()), "checkpoint": ck.name}  # fmt: skip
    print(f"convergence: {ck.name} at {steps:,} steps: nominal mean {row['mean']:.2f}")
    return row


def _plot_convergence(table: pd.DataFrame, plat: float, png: Path, name: str, worlds: int) -> Path:
    """Nominal mean and falls against env steps, the plateau dashed; written atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from riskloco.studies.core.common import save_figure

    fig = Figure(figsize=(9, 3.4))
    FigureCanvasAgg(fig)
    ax = fig.subplots(1, 2)
    ax[0].plot(table["env_steps"] / 1e6, table["mean"], "o-")
    ax[0].set(xlabel="env steps (M)", ylabel="nominal mean return (20 s)")
    ax[1].plot(table["env_steps"] / 1e6, 100 * table["fall_rate"], "o-", color="C3")
    ax[1].set(xlabel="env steps (M)", ylabel="nominal falls (%)")
    if np.isfinite(plat):
        for a in ax:
            a.axvline(plat / 1e6, color="k", ls="--", lw=0.8)
    fig.suptitle(f"{name}: {worlds} nominal worlds per checkpoint")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    (path,) = save_figure(fig, png, dpi=110, exts=("png",))
    return path


def _convergence_md(table: pd.DataFrame, plat: float, cfg: ConvergenceStudy, name: str) -> str:
    step = max(1.0, float(table["env_steps"].diff().median())) if len(table) > 1 else 1.0
    last = table.tail(max(3, int(cfg.window // step)))
    slope = np.polyfit(last["env_steps"] / 1e6, last["mean"], 1)[0] if len(last) >= 2 else math.nan
    md = [
        f"# Convergence of {name}",
        "",
        f"{len(table)} checkpoints, {cfg.worlds} nominal worlds each (protocol long). Plateau "
        f"(slope over {cfg.window / 1e6:g}M steps below {100 * cfg.threshold:g}% of the return "
        f"per million steps): "
        + (f"**{plat / 1e6:.1f}M steps**" if np.isfinite(plat) else "**not reached**")
        + f". Slope over the last window: {slope:+.3f} per million steps"
        + (
            f" ({100 * slope / abs(last['mean'].mean()):.2f}% of its mean return)."
            if np.isfinite(slope) and last["mean"].mean() != 0
            else "."
        ),
        "",
        *_after_plateau(table, plat),
        "| env steps | nominal mean | falls % |",
        "|---|---|---|",
        *(
            f"| {r.env_steps:,} | {r.mean:.2f} | {100 * r.fall_rate:.1f} |"
            for r in table.itertuples()
        ),  # fmt: skip
    ]
    return "\n".join(md) + "\n"


def _after_plateau(table: pd.DataFrame, plat: float) -> list[str]:
    """A line on how far the mean rose after the plateau (a stall the rule took for one shows
    here as a large later rise); nothing without a plateau."""
    if not np.isfinite(plat):
        return []
    at = float(table.loc[table["env_steps"] <= plat, "mean"].iloc[-1])
    later = table.loc[table["env_steps"] > plat, "mean"]
    if later.empty:
        return []
    top = float(later.max())
    return [
        f"After the plateau the mean went from {at:.2f} to at most {top:.2f} "
        f"({100 * (top - at) / abs(at):+.1f}%)."
        if at
        else "",
        "",
    ]
