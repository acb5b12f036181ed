"""The training comparison (the paper's figure "Training performance at alpha = 0.25").

Trains PPO, CVaR-PPO, CPPO, return-capped PPO and DPPO under one setup for several seeds,
then draws mean undiscounted episode return against env steps (mean line, +-1 std band over
seeds) and writes one tidy CSV (algo, seed, env_steps, mean_return, cvar_return) and a
Markdown summary. Returns are those of the training episodes (the training env), smoothed
over a window of iterations. Finished runs (a ``DONE`` marker) are skipped when the study is
run again; runs go in parallel over ``workers`` processes when asked.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from riskloco.io import check_output_dir, output_lock  # noqa: E402
from riskloco.studies.core.common import (  # noqa: E402
    atomic_write_csv,
    atomic_write_text,
    markdown_table,
    save_figure,
)
from riskloco.studies.core.configs import TrainingStudy  # noqa: E402

ALGO_LABELS = {
    "ppo": "PPO",
    "cvar-ppo": "CVaR-PPO (ours)",
    "cppo": "CPPO",
    "capped-ppo": "Return-capped PPO",
    "dppo": "DPPO",
}


def study_trials(algos, alpha, seeds):
    from riskloco.sweep import make_grid

    return make_grid(algos, [alpha], range(seeds))


def base_config(num_envs: int, steps: int):
    from riskloco.rl.config import Go2EnvConfig, RunnerConfig, TrainConfig

    return TrainConfig(
        env=Go2EnvConfig(num_envs=num_envs),
        total_steps=steps,
        runner=RunnerConfig(save_interval=100),
    )


def run(cfg: TrainingStudy) -> dict[str, Path]:
    """The training comparison at one alpha: PPO, CVaR-PPO, CPPO, capped PPO, DPPO."""
    check_output_dir(cfg.out)
    check_output_dir(cfg.runs, "--runs")
    with output_lock(cfg.out, label="riskloco study training"):
        return run_training_study(cfg)


def run_training_study(study: TrainingStudy, base_cfg=None) -> dict[str, Path]:
    """``study``: a :class:`riskloco.studies.core.configs.TrainingStudy`; ``base_cfg`` overrides the
    TrainConfig every run starts from (its algo, alpha, seed and run folder are set per run;
    default: ``study.base``)."""
    from riskloco.rl.config import ALGORITHMS
    from riskloco.sweep import run_sweep

    algos = [a.strip() for a in study.algos.split(",") if a.strip()]
    for a in algos:
        if a not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {a!r}; valid: {', '.join(ALGORITHMS)}")
    if study.seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {study.seeds}")
    trials = study_trials(algos, study.alpha, study.seeds)
    base = base_cfg or study.base or base_config(study.num_envs, study.steps)
    root = Path(study.runs)
    run_sweep(base, trials, root, backend="ray" if study.workers > 1 else "local")
    curves = collect_curves(root, trials)
    out = Path(study.out)
    paths = {"curves": atomic_write_csv(curves, out / "training_curves.csv")}
    paths["figure"] = plot_curves(curves, out / "training_performance", study.alpha)[0]
    paths["report"] = atomic_write_text(out / "training.md", report(curves, study, base))
    return paths


def collect_curves(root: Path, trials) -> pd.DataFrame:
    frames = []
    for t in trials:
        f = Path(root) / t.name / "metrics.csv"
        if not f.is_file():
            continue
        m = pd.read_csv(f)
        m = m.assign(algo=t.algo, seed=t.seed, alpha=t.alpha)
        frames.append(m)
    if not frames:
        raise RuntimeError(f"no metrics.csv under {root}: did the runs finish?")
    df = pd.concat(frames, ignore_index=True)
    cols = [
        "algo",
        "alpha",
        "seed",
        "iteration",
        "env_steps",
        "mean_return",
        "cvar_return",
        "episodes",
    ]
    return df[[c for c in cols if c in df.columns]]


def _smooth(y: np.ndarray, w: int) -> np.ndarray:
    s = pd.Series(y).rolling(w, min_periods=1).mean()
    return s.to_numpy()


def aggregate(curves: pd.DataFrame, window: int = 10, points: int = 60) -> pd.DataFrame:
    """Mean and std over seeds of the smoothed return on a common env-step grid."""
    rows = []
    for algo, g in curves.groupby("algo", sort=False):
        hi = g.groupby("seed")["env_steps"].max().min()
        grid = np.linspace(0, hi, points)
        ys, cs = [], []
        for _, s in g.groupby("seed"):
            s = s.sort_values("env_steps").dropna(subset=["mean_return"])
            if len(s) < 2:
                continue
            ys.append(np.interp(grid, s["env_steps"], _smooth(s["mean_return"].to_numpy(), window)))
            if "cvar_return" in s and s["cvar_return"].notna().sum() > 1:
                c = s.dropna(subset=["cvar_return"])
                cs.append(
                    np.interp(grid, c["env_steps"], _smooth(c["cvar_return"].to_numpy(), window))
                )
        if not ys:
            continue
        Y = np.stack(ys)
        C = np.stack(cs) if cs else np.full_like(Y, np.nan)
        for i, x in enumerate(grid):
            rows.append(
                {
                    "algo": algo,
                    "env_steps": x,
                    "mean": Y[:, i].mean(),
                    "std": Y[:, i].std(ddof=0),
                    "cvar_mean": np.nanmean(C[:, i]) if cs else np.nan,
                    "seeds": len(Y),
                }
            )
    return pd.DataFrame(rows)


def plot_curves(curves: pd.DataFrame, stem: Path, alpha: float) -> list[Path]:
    agg = aggregate(curves)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    if agg.empty:
        ax.text(
            0.5,
            0.5,
            "no episode ended yet in any run",
            ha="center",
            va="center",
            transform=ax.transAxes,
        )
        agg = pd.DataFrame(columns=["algo", "env_steps", "mean", "std", "seeds"])
    for algo, g in agg.groupby("algo", sort=False):
        ax.plot(g["env_steps"], g["mean"], label=ALGO_LABELS.get(algo, algo))
        ax.fill_between(g["env_steps"], g["mean"] - g["std"], g["mean"] + g["std"], alpha=0.2)
    ax.set_xlabel("env steps")
    ax.set_ylabel("mean undiscounted episode return")
    n = int(agg["seeds"].max()) if len(agg) else 0
    ax.set_title(f"Training performance at alpha = {alpha:g} (mean ± 1 std over {n} seeds)")
    if len(agg):  # a legend of no lines warns
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    paths = save_figure(fig, stem)
    plt.close(fig)
    return paths


def final_table(curves: pd.DataFrame, last_frac: float = 0.1) -> pd.DataFrame:
    """Per algorithm: final return (mean over the last ``last_frac`` of iterations, then over
    seeds), its std over seeds, the difference from PPO with a Welch 95% interval over seeds
    (training runs share no worlds, so there is nothing to pair; n/a with fewer than two
    seeds on either side), the final CVaR, the mean over training and the step-to-step
    change."""
    from riskloco.studies.core.stats import fmt_ci, welch_interval

    finals: dict[str, list[float]] = {}
    for algo, g in curves.groupby("algo", sort=False):
        vals = []
        for _, s in g.groupby("seed"):
            s = s.sort_values("env_steps").dropna(subset=["mean_return"])
            if len(s):
                vals.append(float(s["mean_return"].iloc[-max(1, int(len(s) * last_frac)) :].mean()))
        finals[algo] = vals
    rows = []
    for algo, g in curves.groupby("algo", sort=False):
        per_seed, per_seed_cvar, auc = [], [], []
        for _, s in g.groupby("seed"):
            s = s.sort_values("env_steps").dropna(subset=["mean_return"])
            k = max(1, int(len(s) * last_frac))
            per_seed.append(s["mean_return"].iloc[-k:].mean())
            if "cvar_return" in s:
                per_seed_cvar.append(s["cvar_return"].iloc[-k:].mean())
            auc.append(s["mean_return"].mean())
        rows.append(
            {
                "algo": ALGO_LABELS.get(algo, algo),
                "seeds": len(per_seed),
                "env_steps": float(g.groupby("seed")["env_steps"].max().mean()),
                "final_return": float(np.mean(per_seed)),
                "final_return_std": float(np.std(per_seed)),
                "final_minus_ppo": (
                    "—"
                    if algo == "ppo" or "ppo" not in finals
                    else fmt_ci(*welch_interval(finals[algo], finals["ppo"])[:3])
                ),
                "final_cvar": (  # NaN, without a warning, when no seed has a CVaR yet
                    float(np.nanmean(per_seed_cvar))
                    if np.isfinite(per_seed_cvar).any()
                    else float("nan")
                ),
                "mean_over_training": float(np.mean(auc)),
                "seed_std_of_curve": float(
                    np.mean(
                        [
                            s.sort_values("env_steps")["mean_return"].diff().abs().mean()
                            for _, s in g.groupby("seed")
                        ]
                    )
                ),
            }
        )
    return pd.DataFrame(rows)


def report(curves: pd.DataFrame, study, base=None) -> str:
    """training.md; ``base`` (the runs' TrainConfig) adds lambda's warm-up to the setup line."""
    from dataclasses import replace

    from riskloco.rl.config import warmup_iters

    t = final_table(curves)
    meta_d = {
        "algos": study.algos,
        "alpha": study.alpha,
        "seeds": study.seeds,
        "steps": study.steps,
        "num_envs": study.num_envs,
    }
    if base is not None:
        meta_d["lambda_warmup_iters"] = warmup_iters(replace(base, algo="cvar-ppo"))
    meta = json.dumps(meta_d)
    return "\n".join(
        [
            "# Training comparison",
            "",
            f"Setup: {meta}. Returns are undiscounted returns of the training episodes (nominal",
            "training env), averaged per iteration; 'final' is the mean over the last 10% of",
            "iterations; 'mean over training' is the area under the curve divided by its length;",
            "'step-to-step change' is the mean absolute change of the curve between iterations",
            "(a rough stability figure); 'final_minus_ppo' is the final return minus PPO's with a",
            "Welch 95% interval over seeds (n/a with one seed; training runs share no worlds).",
            "",
            markdown_table(t.rename(columns={"seed_std_of_curve": "step-to-step change"})),
            "",
            "![training performance](training_performance.png)",
            "",
        ]
    )
