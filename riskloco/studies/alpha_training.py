"""The training curves of alpha-DPPO runs per alpha bin (issue 31 item 3's logs), kept as small
records and drawn for the alpha study's report: does every bin's return stop rising, do the
falls go down, and is the critic calibrated (the share of Monte-Carlo returns below the
predicted VaR_alpha about the bin's alpha)?

alpha-DPPO logs ``alpha/b<i>/<field>`` to TensorBoard once per iteration for every bin in which
an episode ended; :func:`bin_curves` reads them back into one table. A run resumed after an
interrupt repeats the iterations it lost; the last value logged for an iteration is kept.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from riskloco.studies.core.common import save_figure

__all__ = [
    "BIN_FIELDS",
    "CURVES_FILE",
    "bin_curves",
    "run_curves",
    "plot_bin_curves",
    "window_table",
]

#: the per-bin fields alpha-DPPO logs (speed and tracking error from the velocity task's
#: ``info["walk"]``; runs trained before it have no such columns)
BIN_FIELDS = ("episodes", "return", "falls", "below_var", "alpha_mean", "speed", "tracking_error")
#: the file a run's curves are kept in, beside its records
CURVES_FILE = "alpha_bins.csv.gz"
_TAG = re.compile(r"^alpha/b(\d+)/(\w+)$")


def bin_curves(run_dir: str | Path) -> pd.DataFrame | None:
    """One row per (iteration, bin) of a run's TensorBoard logs: ``iteration``, ``env_steps``
    (from the run's metrics.csv), ``bin`` and the :data:`BIN_FIELDS` it logged (NaN where a
    field was not logged that iteration); None when the folder holds no ``alpha/b*`` scalars."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = Path(run_dir)
    rows: dict[tuple[int, int], dict[str, float]] = {}
    if not any(run_dir.glob("events.out.tfevents.*")):
        return None
    # the folder's files read as one stream, oldest first: a resumed run's writer purges what
    # the lost iterations logged (purge_step), which only reading them together applies
    acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    for tag in acc.Tags().get("scalars", []):
        m = _TAG.match(tag)
        if m is None or m.group(2) not in BIN_FIELDS:
            continue
        b, field = int(m.group(1)), m.group(2)
        for ev in acc.Scalars(tag):  # a step logged twice: the later value
            rows.setdefault((int(ev.step), b), {})[field] = float(ev.value)
    if not rows:
        return None
    df = pd.DataFrame(
        [{"iteration": it, "bin": b, **v} for (it, b), v in sorted(rows.items())]
    ).reindex(columns=["iteration", "bin", *BIN_FIELDS])
    steps = pd.read_csv(run_dir / "metrics.csv", usecols=["iteration", "env_steps"])
    steps = steps.drop_duplicates("iteration", keep="last").set_index("iteration")["env_steps"]
    df.insert(1, "env_steps", df["iteration"].map(steps))
    return df


def run_curves(run_dir: str | Path, record_dir: str | Path | None) -> pd.DataFrame | None:
    """A run's curves from its event files, also written to ``record_dir/``
    :data:`CURVES_FILE` (atomically). A run restored on another machine keeps the curves of
    its iterations before the restore in ``run_dir/`` :data:`CURVES_FILE`; they come first.
    Where the run folder has no curves at all (a run restored from its records), the ones
    kept in ``record_dir``; None when nothing has any."""
    from riskloco.io import atomic_write_csv

    df = bin_curves(run_dir)
    earlier = Path(run_dir) / CURVES_FILE
    if earlier.is_file():
        old = pd.read_csv(earlier)
        df = (
            old
            if df is None
            else pd.concat([old[old["iteration"] < df["iteration"].min()], df], ignore_index=True)
        )
    kept = Path(record_dir) / CURVES_FILE if record_dir is not None else None
    if df is not None:
        if kept is not None:
            atomic_write_csv(df, kept)
        return df
    if kept is not None and kept.is_file():
        return pd.read_csv(kept)
    return None


def plot_bin_curves(curves: dict[str, pd.DataFrame], stem: str | Path, smooth: int = 20) -> Path:
    """Return, falls and critic calibration per alpha bin against env steps, one line per
    (run, bin), each a running mean over ``smooth`` logged iterations; the calibration panel
    also draws each bin's mean alpha (where a calibrated critic's share lies). Saved as
    ``<stem>.png`` and ``.svg``; returns the PNG."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13.0, 3.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    bins = sorted({int(b) for df in curves.values() for b in df["bin"].unique()})
    colors = {b: f"C{i}" for i, b in enumerate(bins)}
    for run, df in curves.items():
        for b, g in df.groupby("bin"):
            g = g.sort_values("env_steps")
            x = g["env_steps"] / 1e6
            a = g["alpha_mean"].mean()
            label = f"bin {b} (alpha ~{a:.2g})" if run == next(iter(curves)) else None
            for ax, col, scale in ((axes[0], "return", 1.0), (axes[1], "falls", 100.0)):
                y = g[col].rolling(smooth, min_periods=1).mean() * scale
                ax.plot(x, y, color=colors[int(b)], lw=1.0, label=label)
            cal = g["below_var"].rolling(smooth, min_periods=1).mean()
            axes[2].plot(x, cal, color=colors[int(b)], lw=1.0)
            if not np.isnan(a):
                axes[2].axhline(a, color=colors[int(b)], ls=":", lw=0.8)
    for ax, ylabel in zip(
        axes,
        ("episode return", "falls (% of ended episodes)", "share below predicted VaR_alpha"),
        strict=True,
    ):
        ax.set_xlabel("env steps (M)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(
        f"alpha-DPPO training per alpha bin ({len(curves)} run(s); running mean of {smooth} "
        "iterations; dotted: each bin's mean alpha)"
    )
    fig.tight_layout()
    return save_figure(fig, stem)[0]


def window_table(curves: dict[str, pd.DataFrame], window: float = 5e6) -> pd.DataFrame:
    """Per run and bin, the means over the last ``window`` env steps of each run and over the
    window before it: ``return_last``, ``return_before`` (their difference says whether the
    bin still rises), ``falls_last``, ``below_var_last`` and ``alpha_mean`` (what a calibrated
    critic's share is near). Each logged iteration weighs the same."""
    rows = []
    for run, df in curves.items():
        end = float(df["env_steps"].max())
        last = df[df["env_steps"] > end - window]
        before = df[(df["env_steps"] > end - 2 * window) & (df["env_steps"] <= end - window)]
        for b, g in last.groupby("bin"):
            prev = before[before["bin"] == b]
            rows.append({
                "run": run,
                "bin": int(b),
                "alpha_mean": g["alpha_mean"].mean(),
                "return_last": g["return"].mean(),
                "return_before": prev["return"].mean() if len(prev) else np.nan,
                "falls_last": g["falls"].mean(),
                "below_var_last": g["below_var"].mean(),
            })  # fmt: skip
    return pd.DataFrame(rows)


def training_section(out: Path, runs_dir: Path, records: Path | None,
                      finished: Sequence[str], paths: dict[str, Path]) -> str:  # fmt: skip
    """The alpha-DPPO runs' training per alpha bin (their logs, kept in the records): a
    figure and each bin's last 5M steps against the 5M before; '' without any logs."""
    from riskloco.io import atomic_write_csv
    from riskloco.studies.core.common import markdown_table

    curves = {}
    for name in finished:
        if name.startswith("alpha-dppo"):
            c = run_curves(runs_dir / name, records / name if records is not None else None)
            if c is not None:
                curves[name] = c
    if not curves:
        return ""
    paths["training"] = plot_bin_curves(curves, out / "alpha_training")
    table = window_table(curves)
    paths["training_table"] = atomic_write_csv(table, out / "alpha_training.csv")
    return "\n".join([
        "", "## Training per alpha bin", "",
        "Each alpha-DPPO run's training episodes by the bin of their alpha: the mean return over",
        "the last 5M env steps against the 5M before (a bin still rising says so), the falls",
        "(share of the ended episodes) and the critic's calibration (share of Monte-Carlo",
        "returns below the predicted VaR_alpha, about the bin's mean alpha when calibrated).",
        "", markdown_table(table), "", "![training](alpha_training.png)", "",
    ])  # fmt: skip
