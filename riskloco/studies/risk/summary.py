"""The risk study's scoring of the final policies and the training logs: per member and
condition the metrics with paired intervals (:func:`summarize_conditions`), whether the lower
tail orders with alpha within each family (:func:`tail_order`, :func:`family_tail_order`),
each run's own figures (:func:`per_run_metrics`), and CVaR of D~ over training from the runs'
``metrics.csv`` (:func:`dtilde_curves`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from riskloco.studies.core.common import family_order
from riskloco.studies.core.stats import SHARES, fmt_ci, replicate, t_interval, welch_interval
from riskloco.studies.risk.runs import RunSpec

__all__ = [
    "DTILDE_LEVELS",
    "MECHANISM_COLUMNS",
    "METRICS",
    "TAIL",
    "dtilde_comparisons",
    "dtilde_curves",
    "family_members",
    "family_tail_order",
    "per_run_metrics",
    "summarize_conditions",
    "tail_order",
]

#: metrics of the final policies
METRICS = ("mean", "cvar_0.1", "fall_rate", "spawn_fall_rate", "walk_fall_rate")
#: the tail the finding is about
TAIL = "cvar_0.1"
#: CVaR levels of D~ read from metrics.csv
DTILDE_LEVELS = (0.05, 0.25)
#: the mechanism's per-iteration logs shown when the tail does not order
MECHANISM_COLUMNS = ("lambda", "eta", "share_below_eta", "grad_norm_ratio")


def summarize_conditions(
    eps: pd.DataFrame, n_boot: int, seed: int = 0, spawn_steps: int = 50
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Per member and condition the metrics with paired intervals, and every pair of
    members compared (paired by world, seed term across seeds); ``spawn_steps``: the
    spawn of the spawn-split fall shares."""
    rows, comps = [], []
    for cond, g in eps.groupby("condition", sort=False):
        reps = replicate(
            g.drop(columns=["condition"]),
            METRICS,
            n_boot=n_boot,
            seed=seed,
            spawn_steps=spawn_steps,
        )
        for p in reps.policies:
            row = {"condition": cond, "member": p, "seeds": reps.seeds[p], "worlds": reps.worlds}
            for m in METRICS:
                lo, hi = reps.interval(m, p)
                if m in SHARES:  # a share: the seed term must not leave [0, 1]
                    lo, hi = max(lo, 0.0), min(hi, 1.0)
                row[m], row[f"{m}_lo"], row[f"{m}_hi"] = reps.value(m, p), lo, hi
            rows.append(row)
        order = family_order(reps.policies)
        for i, a in enumerate(order):
            for b in order[i + 1 :]:
                for m in METRICS:
                    c = reps.compare(m, a, b)
                    comps.append(
                        {
                            "condition": cond,
                            "a": a,
                            "b": b,
                            "metric": m,
                            "difference": c.estimate,
                            "lo": c.lo,
                            "hi": c.hi,
                            "sign": c.sign,
                            "note": c.note,
                        }
                    )
    return pd.DataFrame(rows), pd.DataFrame(comps)


def tail_order(comps: pd.DataFrame, members: Sequence[str], metric: str = TAIL) -> pd.DataFrame:
    """Per condition: does ``metric`` order with alpha (smaller alpha better)? ``members``
    in family order (alpha ascending, PPO last). Verdict ``orders`` (every adjacent pair
    strictly, beyond the intervals), ``orders partly`` (some pairs ordered, the others tied),
    ``no order detected (all tied)``, ``does not order`` (some pair reversed: a larger alpha
    or PPO ahead beyond the interval)."""
    rows = []
    cols = ["condition", "verdict", "adjacent differences"]
    if comps.empty:  # one member: nothing to order
        return pd.DataFrame(columns=cols)
    for cond, g in comps[comps["metric"] == metric].groupby("condition", sort=False):
        signs = []
        for a, b in zip(members[:-1], members[1:]):
            r = g[(g["a"] == a) & (g["b"] == b)]
            if len(r):
                signs.append((a, b, int(r.iloc[0]["sign"]), r.iloc[0]))
        if not signs:
            continue
        if all(s == 1 for _, _, s, _ in signs):
            v = "orders"
        elif any(s == -1 for _, _, s, _ in signs):
            v = "does not order"
        elif all(s == 0 for _, _, s, _ in signs):
            v = "no order detected (all tied)"
        else:
            v = "orders partly"
        detail = "; ".join(
            f"{a} - {b} {fmt_ci(r['difference'], r['lo'], r['hi'])}" for a, b, _, r in signs
        )
        rows.append({"condition": cond, "verdict": v, "adjacent differences": detail})
    return pd.DataFrame(rows, columns=cols)


def family_members(specs: Sequence[RunSpec]) -> dict[str, list[str]]:
    """The families the lower tail is ordered within: each non-PPO family (its members by
    alpha ascending) with the PPO of its training distribution last. The default grid is
    one family, ``""``: alpha=0.05, alpha=0.25, PPO."""
    ppo = {s.dist: s.label for s in specs if s.algo == "ppo"}
    fams: dict[str, list[str]] = {}
    for s in specs:
        if s.algo != "ppo":
            fams.setdefault(s.family, [])
            if s.label not in fams[s.family]:
                fams[s.family].append(s.label)
    out = {}
    for fam, members in fams.items():
        dist = next(s.dist for s in specs if s.algo != "ppo" and s.family == fam)
        tail = [ppo[dist]] if dist in ppo else []
        out[fam] = family_order(members) + tail
    return out


def family_tail_order(comps: pd.DataFrame, specs: Sequence[RunSpec]) -> pd.DataFrame:
    """:func:`tail_order` within each family (:func:`family_members`); a ``family`` column
    first when there is more than one."""
    fams = family_members(specs)
    if len(fams) <= 1:
        members = next(iter(fams.values()), [])
        return tail_order(comps, members)
    frames = []
    for fam, members in fams.items():
        t = tail_order(comps, members)
        if len(t):
            t.insert(0, "family", fam)
            frames.append(t)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def _dtilde_col(df: pd.DataFrame, a: float) -> str | None:
    for c in (f"dtilde_cvar_{a:g}", f"risk/dtilde_cvar_{a:g}"):
        if c in df.columns and df[c].notna().any():
            return c
    return None


def dtilde_curves(
    runs: pd.DataFrame, runs_dir: Path, points: int = 40
) -> tuple[pd.DataFrame, pd.DataFrame, list[str]]:
    """CVaR of D~ over training from each run's metrics.csv: the curve per member (mean
    over seeds and a t interval on a common env-step grid), the final value per run (mean
    over the last 10% of iterations), and notes on what was absent."""
    notes: list[str] = []
    finals, series = [], []
    for r in runs.itertuples():
        f = runs_dir / r.run / "metrics.csv"
        if not f.is_file():
            notes.append(f"{r.run}: no metrics.csv")
            continue
        m = pd.read_csv(f)
        row = {"run": r.run, "member": r.member, "seed": r.seed}
        for a in DTILDE_LEVELS:
            col = _dtilde_col(m, a)
            key = f"dtilde_cvar_{a:g}"
            if col is None:
                notes.append(f"{r.run}: metrics.csv has no {key} column (or only NaN)")
                row[key] = float("nan")
                continue
            s = m[["env_steps", col]].dropna()
            k = max(1, int(len(s) * 0.1))
            row[key] = float(s[col].iloc[-k:].mean())
            series.append(
                s.assign(member=r.member, seed=r.seed, level=key).rename(columns={col: "value"})
            )
        for c in MECHANISM_COLUMNS:
            if c in m.columns and m[c].notna().any():
                k = max(1, int(m[c].notna().sum() * 0.1))
                row[c] = float(m[c].dropna().iloc[-k:].mean())
        finals.append(row)
    curves = []
    if series:
        allser = pd.concat(series, ignore_index=True)
        for (member, level), g in allser.groupby(["member", "level"], sort=False):
            hi = g.groupby("seed")["env_steps"].max().min()
            grid = np.linspace(0, hi, points)
            ys = [
                np.interp(grid, s["env_steps"], s["value"].rolling(5, min_periods=1).mean())
                for _, s in g.groupby("seed")
            ]
            y = np.stack(ys)
            for i, x in enumerate(grid):
                mval, lo, hi_ = t_interval(y[:, i])
                curves.append(
                    {
                        "member": member,
                        "level": level,
                        "env_steps": x,
                        "mean": mval,
                        "lo": lo,
                        "hi": hi_,
                        "seeds": len(ys),
                    }
                )
    return pd.DataFrame(curves), pd.DataFrame(finals), notes


def dtilde_comparisons(finals: pd.DataFrame) -> pd.DataFrame:
    rows = []
    if finals.empty:
        return pd.DataFrame()
    members = family_order(finals["member"])
    for level in (f"dtilde_cvar_{a:g}" for a in DTILDE_LEVELS):
        if level not in finals.columns:
            continue
        for m in members:
            if m == "PPO":
                continue
            a = finals.loc[finals["member"] == m, level].dropna().to_numpy()
            b = finals.loc[finals["member"] == "PPO", level].dropna().to_numpy()
            est, lo, hi, _ = welch_interval(a, b)
            rows.append(
                {"level": level, "member": m, "vs": "PPO", "difference": est, "lo": lo, "hi": hi}
            )
    return pd.DataFrame(rows)


def per_run_metrics(eps: pd.DataFrame) -> pd.DataFrame:
    """Per condition and run (one training seed of one member): episodes, mean return,
    CVaR_0.1 and fall rate, rounded to 4 digits (``risk_per_seed.csv``). The study's tables
    pool the seeds with a t term across them; this shows whether the seeds agree in
    direction."""
    import torch

    from riskloco.rl.risk import cvar

    rows = []
    for (cond, run), g in eps.groupby(["condition", "run"], sort=True):
        r = torch.tensor(g["return"].to_numpy(), dtype=torch.float64)
        rows.append(
            {
                "condition": cond,
                "run": run,
                "episodes": len(g),
                "mean": round(float(r.mean()), 4),
                "cvar_0.1": round(float(cvar(r, 0.1)), 4),
                "fall_rate": round(float(g["terminated"].mean()), 4),
            }
        )
    return pd.DataFrame(rows)
