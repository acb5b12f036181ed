"""Summaries of an episode table: per policy and scenario, the mean return, CVaR and fall
rate over seeds with 95% intervals."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
import torch

from riskloco.studies.core.stats import SPAWN_SPLIT, t95

__all__ = ["summarize"]


def summarize(
    episodes: pd.DataFrame, alphas: Sequence[float] = (0.1, 0.25), n_boot: int = 1000
) -> pd.DataFrame:
    """Per (policy, seed, scenario): mean return, CVaR_a for each a, fall rate, episodes;
    then per (policy, scenario): mean over seeds with a 95% confidence interval: Student t
    over seeds when there are >= 2 seeds, else a cluster bootstrap over worlds (the episodes
    of one world are resampled together: they share its terrain, gains and commands; over
    episodes when the frame has no ``world`` column).

    Returns one row per (policy, scenario): ``policy``, ``scenario``, ``seeds``,
    ``episodes``, then for each metric ``m`` in (mean, cvar_<a>..., fall_rate and, when the
    episodes have a ``length``, the falls split by the time since the spawn:
    spawn_fall_rate, walk_fall_rate, :mod:`riskloco.studies.core.stats`) the columns ``m`` and
    ``m_ci`` (the interval's half width).

    Raises:
        ValueError: an episode return is NaN (named by policy and scenario; it is not
            dropped silently).
    """
    from riskloco.rl.risk import check_alpha
    from riskloco.studies.core.stats import replicate

    alphas = [check_alpha(a) for a in alphas]
    split = list(SPAWN_SPLIT) if "length" in episodes.columns else []
    metrics = ["mean", *[f"cvar_{a:g}" for a in alphas], "fall_rate", *split]
    nan = episodes["return"].isna()
    if nan.any():
        bad = episodes.loc[nan].groupby(["policy", "scenario"]).size()
        raise ValueError(
            "NaN episode returns (not dropped silently): "
            + ", ".join(f"{p} in {s}: {n}" for (p, s), n in bad.items())
        )
    eps = episodes
    per_seed = _per_seed_metrics(eps, alphas, split)
    out = []
    for (pol, scen), g in per_seed.groupby(["policy", "scenario"], sort=False):
        row = {
            "policy": pol,
            "scenario": scen,
            "seeds": len(g),
            "episodes": int(g["episodes"].sum()),
        }
        boot = None
        if len(g) < 2:
            sub = eps[(eps["policy"] == pol) & (eps["scenario"] == scen)]
            if len(sub) >= 2:
                reps = replicate(sub, metrics, n_boot=n_boot, seed=0)
                boot = {}
                for m in metrics:
                    lo, hi = reps.interval(m, str(pol))
                    boot[m] = float((hi - lo) / 2)
            else:
                boot = dict.fromkeys(metrics, float("nan"))
        for m in metrics:
            vals = g[m].to_numpy(dtype=np.float64)
            row[m] = float(vals.mean())
            if boot is None:
                row[f"{m}_ci"] = float(t95(len(vals) - 1) * vals.std(ddof=1) / math.sqrt(len(vals)))
            else:
                row[f"{m}_ci"] = boot[m]
        out.append(row)
    cols = ["policy", "scenario", "seeds", "episodes"]
    for m in metrics:
        cols += [m, f"{m}_ci"]
    return pd.DataFrame(out, columns=cols)


def _per_seed_metrics(eps: pd.DataFrame, alphas: Sequence[float], split: list[str]) -> pd.DataFrame:
    """One row per (policy, seed, scenario): episodes, mean, fall rate, CVaR_a per a and the
    spawn-split shares in ``split``."""
    from riskloco.rl.risk import cvar
    from riskloco.studies.core.stats import metric_value

    rows = []
    for (pol, seed, scen), g in eps.groupby(["policy", "seed", "scenario"], sort=False):
        r = torch.tensor(g["return"].to_numpy(dtype=np.float64))
        row = {
            "policy": pol,
            "seed": seed,
            "scenario": scen,
            "episodes": len(g),
            "mean": float(r.mean()),
            "fall_rate": float(g["terminated"].astype(float).mean()),
        }
        for a in alphas:
            row[f"cvar_{a:g}"] = float(cvar(r, a))
        for m in split:
            row[m] = metric_value(
                g["return"].to_numpy(), g["terminated"].to_numpy(), m, g["length"].to_numpy()
            )
        rows.append(row)
    return pd.DataFrame(rows)
