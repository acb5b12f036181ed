"""Keep a family sweep's records in results/ and summarise its runs.

Usage: python scripts/family_summary.py SWEEP_ROOT OUT
   e.g. python scripts/family_summary.py results/reproduce_local/runs/family results/family

For every run folder of the sweep (``<name>/checkpoints/last.pt``) it copies ``metrics.csv``,
``config.json``, ``DONE`` and ``WARM_START`` to ``OUT/metrics/<name>/`` (the checkpoints stay
out of git), runs the walking check of ``riskloco bench walk`` on the final policy (64 worlds,
20 s, the fast contacts) and writes one row per run to ``OUT/family_runs.csv``, the training
curves to ``OUT/training_curves.png`` and a table to ``OUT/SUMMARY.md``. Training figures are
the last 10% of iterations of ``metrics.csv`` (episodes that ended in those iterations).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from riskloco.io import atomic_write_csv, atomic_write_text
from riskloco.rl.checkpoint import load_checkpoint, load_policy
from riskloco.studies.core.common import family_order, markdown_table
from riskloco.studies.core.evaluate import policy_label
from riskloco.studies.core.walk import walk_metrics

RECORDS = ("metrics.csv", "config.json", "DONE", "WARM_START")


def summarise_run(run: Path, out: Path) -> tuple[dict, pd.DataFrame]:
    """The run's row of family_runs.csv and its metrics.csv (records copied to ``out``)."""
    dst = out / "metrics" / run.name
    dst.mkdir(parents=True, exist_ok=True)
    for f in RECORDS:
        if (run / f).is_file():
            shutil.copyfile(run / f, dst / f)
    ckpt = run / "checkpoints" / "last.pt"
    raw = load_checkpoint(ckpt)
    pol = load_policy(ckpt)
    m = pd.read_csv(run / "metrics.csv")
    tail = m[m["iteration"] > m["iteration"].max() * 0.9]
    done = json.loads((run / "DONE").read_text()) if (run / "DONE").is_file() else {}
    wm = walk_metrics(pol)
    lag = (raw.get("algo_state") or {}).get("lagrangian") or {}
    train_s = float((m["env_steps"].diff().fillna(m["env_steps"].iloc[0]) / m["steps_per_s"]).sum())
    row = {
        "run": run.name,
        "policy": policy_label(pol),
        "algo": pol.algo,
        "alpha": pol.alpha,
        "seed": int(raw["config"]["seed"]),
        "iterations": int(raw["iteration"]),
        "env_steps": int(raw["env_steps"]),
        "train_minutes": train_s / 60,
        "warm_start": bool((run / "WARM_START").is_file()),
        "sweep_done": bool(done),
        "final_mean_return": float(np.nanmean(tail["mean_return"])),
        "final_cvar_return": float(np.nanmean(tail["cvar_return"])),
        "final_dtilde_cvar_0.05": float(np.nanmean(tail["dtilde_cvar_0.05"])),
        "final_dtilde_cvar_0.25": float(np.nanmean(tail["dtilde_cvar_0.25"])),
        "final_lambda": float(lag["lam"]) if "lam" in lag else float("nan"),
        "final_share_below_eta": float(np.nanmean(tail["share_below_eta"])),
        "final_grad_norm_ratio": float(np.nanmean(tail["grad_norm_ratio"])),
        "walk_tracking_error": wm.tracking_error,
        "walk_survival": wm.survival,
        "walks": bool(wm.walks),
    }
    return row, m


def plot(curves: dict[str, pd.DataFrame], order: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(order)))
    for lab, col in zip(order, colors, strict=True):
        for name, m in sorted(curves.items()):
            if name.split("|")[0] != lab:
                continue
            kw = {"color": col, "lw": 1, "label": lab if name.endswith("|s0") else None}
            axes[0].plot(m["env_steps"] / 1e6, m["mean_return"].rolling(10, 1).mean(), **kw)
            axes[1].plot(m["env_steps"] / 1e6, m["dtilde_cvar_0.25"].rolling(10, 1).mean(), **kw)
    axes[0].set_title("training episodes: mean return (10-iteration mean)")
    axes[1].set_title("D~ CVaR_0.25 per iteration (10-iteration mean)")
    for a in axes:
        a.set_xlabel("env steps (M)")
        a.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(args: list[str]) -> None:
    if len(args) != 2:
        raise SystemExit(__doc__)
    root, out = Path(args[0]), Path(args[1])
    runs = sorted(p for p in root.iterdir() if (p / "checkpoints" / "last.pt").is_file())
    if not runs:
        raise SystemExit(f"{root}: no run folders with checkpoints/last.pt")
    rows, curves = [], {}
    for run in runs:
        r, m = summarise_run(run, out)
        rows.append(r)
        curves[f"{r['policy']}|s{r['seed']}"] = m
        print(
            f"{run.name}: {r['policy']} seed {r['seed']}, {r['env_steps']:,} steps, walks={r['walks']}"
        )
    df = pd.DataFrame(rows)
    order = family_order(list(dict.fromkeys(df["policy"])))
    df["_o"] = df["policy"].map({p: i for i, p in enumerate(order)})
    df = df.sort_values(["_o", "seed"]).drop(columns="_o")
    atomic_write_csv(df, out / "family_runs.csv")
    plot(curves, order, out / "training_curves.png")
    cols = [
        "run",
        "env_steps",
        "warm_start",
        "final_mean_return",
        "final_cvar_return",
        "final_dtilde_cvar_0.25",
        "final_lambda",
        "final_share_below_eta",
        "final_grad_norm_ratio",
        "walk_tracking_error",
        "walk_survival",
    ]
    show = df[cols].copy()
    for c in cols[3:]:
        show[c] = show[c].map(lambda v: "n/a" if pd.isna(v) else f"{v:.3f}")
    text = "\n".join(
        [
            "# The local family: training records",
            "",
            f"{len(df)} runs from `{root}` (`riskloco sweep`); per-run "
            "records in `metrics/`. Figures are the last 10% of iterations (training episodes, "
            "nominal env). The walking check is `riskloco bench walk`'s (64 worlds, 20 s, "
            "fast contacts) on the final checkpoint. `warm_start`: the run's first 150 "
            "iterations are its seed's PPO run (the shared lambda warm-up, docs/risk.md).",
            "",
            markdown_table(show),
            "",
            "![training curves](training_curves.png)",
            "",
        ]
    )
    atomic_write_text(out / "SUMMARY.md", text)
    print(f"wrote {out / 'SUMMARY.md'}")


if __name__ == "__main__":
    main(sys.argv[1:])
