"""The alpha study's statistics and metrics (docs/risk.md, 'The alpha study'): pure functions of
its episode table, used by :mod:`riskloco.studies.alpha_study` (which re-exports them) and its
report, :mod:`riskloco.studies.alpha_report`.

* Student t by the regularized incomplete beta function (p-values exact in the far tail),
  the paired t over seeds, Holm's step-down and the detectable effect of a paired t;
* per policy, run, seed and world: episodes, fall rate, spawn falls, RMST, mean return; the
  fall rate over the ten shifted worlds; the pre-registered tests; CVaR of Monte-Carlo return
  pooled over seeds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from riskloco.envs.scenarios import PAPER_SCENARIOS

__all__ = [
    "CONTRASTS",
    "SHIFTED_WORLDS",
    "contrasts",
    "detectable_effect",
    "t_pvalue",
    "t_quantile",
    "holm",
    "paired_t",
    "per_policy_metrics",
    "per_seed_table",
    "per_world_contrasts",
    "pooled_cvar",
    "primary_tests",
    "shifted_fall_rate",
]

#: the ten shifted worlds of the primary metric: the paper's eight and two scenes
SHIFTED_WORLDS: tuple[str, ...] = (*PAPER_SCENARIOS, "ramp", "grass")


# ------------------------------------------------------------------------------ statistics


def _betainc(a: float, b: float, x: float) -> float:
    """The regularized incomplete beta function I_x(a, b) (x in [0, 1]), by the modified Lentz
    evaluation of its continued fraction, on the side of x where it converges fast
    (relative error about 1e-14)."""
    if x <= 0.0 or x >= 1.0:
        return 0.0 if x <= 0.0 else 1.0
    if x > (a + 1) / (a + b + 2):
        return 1.0 - _betainc(b, a, 1.0 - x)
    front = (
        math.exp(
            math.lgamma(a + b)
            - math.lgamma(a)
            - math.lgamma(b)
            + a * math.log(x)
            + b * math.log1p(-x)
        )
        / a
    )
    tiny = 1e-300
    f, c, d = tiny, tiny, 0.0
    for i in range(400):
        m = i // 2
        if i == 0:
            num = 1.0
        elif i % 2:  # d_{2m+1}
            num = -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))
        else:  # d_{2m}
            num = m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m))
        d = 1.0 + num * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + num / c
        c = c if abs(c) > tiny else tiny
        f *= c * d
        if abs(c * d - 1.0) < 1e-15:
            break
    return front * f


def t_pvalue(t: float, dof: int) -> float:
    """P(|T| >= |t|) for Student's t with ``dof`` degrees of freedom: I_{dof/(dof+t^2)}(dof/2,
    1/2), exact in the far tail too (no 1 - CDF cancellation)."""
    return _betainc(dof / 2, 0.5, dof / (dof + t * t))


def _t_cdf(x: float, dof: int) -> float:
    """Student t CDF (dof >= 1), from :func:`t_pvalue`."""
    p = t_pvalue(x, dof)
    return 1.0 - p / 2 if x >= 0 else p / 2


def t_quantile(q: float, dof: int) -> float:
    """The q-quantile of Student's t, q in (0, 1) (bisection on :func:`_t_cdf` over a
    bracket widened until it holds the quantile)."""
    if not 0.0 < q < 1.0:
        raise ValueError(f"t_quantile: q must be in (0, 1), got {q}")
    hi = 8.0
    while _t_cdf(hi, dof) < max(q, 1 - q):
        hi *= 2
    lo, hi = -hi, hi
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _t_cdf(mid, dof) < q else (lo, mid)
        if hi - lo <= 1e-12 * max(1.0, abs(mid)):
            break
    return (lo + hi) / 2


def paired_t(diffs: Sequence[float]) -> dict[str, float]:
    """Paired t over per-seed differences d[k]: ``mean``, ``lo``/``hi`` (two-sided 95%), ``sd``,
    ``n``, two-sided ``p`` and one-sided ``lo_one`` (95% lower bound). NaN where n < 2."""
    d = np.asarray(list(diffs), dtype=np.float64)
    n = int(d.size)
    out = {"mean": float(d.mean()) if n else math.nan, "n": float(n)}
    if n < 2:
        return {**out, "lo": math.nan, "hi": math.nan, "sd": math.nan, "p": math.nan,
                "lo_one": math.nan}  # fmt: skip
    sd = float(d.std(ddof=1))
    se = sd / math.sqrt(n)
    h = t_quantile(0.975, n - 1) * se  # the exact quantile, as p and lo_one use
    if se == 0:
        p = 1.0 if out["mean"] == 0 else 0.0
    else:
        p = t_pvalue(out["mean"] / se, n - 1)
    lo_one = out["mean"] - t_quantile(0.95, n - 1) * se
    return {**out, "lo": out["mean"] - h, "hi": out["mean"] + h, "sd": sd, "p": p,
            "lo_one": lo_one}  # fmt: skip


def holm(pvalues: dict[str, float], level: float = 0.05) -> dict[str, bool]:
    """Holm's step-down rejections at family-wise ``level``: ``{name: rejected}``."""
    order = sorted(pvalues, key=lambda k: (math.isnan(pvalues[k]), pvalues[k]))
    m = len(order)
    out = {k: False for k in order}
    for i, k in enumerate(order):
        p = pvalues[k]
        if math.isnan(p) or p > level / (m - i):
            break
        out[k] = True
    return out


def detectable_effect(sd: float, n: int, level: float = 0.05, power: float = 0.8) -> float:
    """The smallest true mean difference a two-sided paired t over ``n`` pairs detects with
    ``power`` when the per-pair differences have standard deviation ``sd`` (the
    (t_{1-level/2} + t_power) sd / sqrt(n) approximation to the noncentral t)."""
    if n < 2:
        raise ValueError(f"detectable_effect: a paired t needs at least 2 pairs, got n = {n}")
    dof = n - 1
    return (t_quantile(1 - level / 2, dof) + t_quantile(power, dof)) * sd / math.sqrt(n)


# ------------------------------------------------------------------------------ metrics


def per_policy_metrics(eps: pd.DataFrame, spawn_steps: int = 50, dt: float = 0.02) -> pd.DataFrame:
    """One row per (policy, run, seed, part): ``episodes``, ``fall_rate``, ``spawn_fall_rate``
    (a fall within ``spawn_steps``), ``rmst_s`` (mean seconds survived of the episode),
    ``mean`` return. ``eps`` holds ``policy``, ``run``, ``seed``, ``part``, ``return``,
    ``length``, ``terminated``."""
    g = eps.assign(
        spawn=eps["terminated"] & (eps["length"] <= spawn_steps),
        alive_s=eps["length"] * dt,
    ).groupby(["policy", "run", "seed", "part"], sort=False)
    return g.agg(
        episodes=("return", "size"),
        fall_rate=("terminated", "mean"),
        spawn_fall_rate=("spawn", "mean"),
        rmst_s=("alive_s", "mean"),
        mean=("return", "mean"),
    ).reset_index()


def shifted_fall_rate(metrics: pd.DataFrame) -> pd.DataFrame:
    """Per (policy, seed): the fall rate and RMST averaged over the ten shifted worlds (each
    world weighs the same), with ``worlds`` counted. A (policy, seed) evaluated in fewer than
    the ten has NaN figures (its ``worlds`` says how many), so no test pairs it."""
    sh = metrics[metrics["part"].isin(SHIFTED_WORLDS)]
    out = (
        sh.groupby(["policy", "seed"], sort=False)
        .agg(
            fall_rate=("fall_rate", "mean"), rmst_s=("rmst_s", "mean"), worlds=("part", "nunique")
        )  # fmt: skip
        .reset_index()
    )
    out.loc[out["worlds"] < len(SHIFTED_WORLDS), ["fall_rate", "rmst_s"]] = math.nan
    return out


def _paired(table: pd.DataFrame, a: str, b: str, col: str) -> tuple[list[int], np.ndarray]:
    """Seeds where both policies have ``col``, and the differences a - b on them."""
    wide = table.pivot(index="seed", columns="policy", values=col)
    if a not in wide or b not in wide:
        return [], np.zeros(0)
    both = wide[[a, b]].dropna()
    return [int(s) for s in both.index], (both[a] - both[b]).to_numpy()


def primary_tests(metrics: pd.DataFrame, noninferiority: float = 0.05) -> pd.DataFrame:
    """The pre-registered tests (docs/risk.md, 'The alpha study'; primaries on
    :func:`shifted_fall_rate`, so only seeds evaluated in all ten shifted worlds) as rows: ``test``, ``a``, ``b``,
    ``metric``, ``seeds``, paired-t columns, ``holm_reject`` (primaries only) and, for the
    non-inferiority row, ``margin`` and ``noninferior``."""
    fall = shifted_fall_rate(metrics)
    rows = []
    for name, a, b in (
        ("primary 1: knob", "alpha-dppo@0.05", "alpha-dppo@1"),
        ("primary 2: vs PPO", "alpha-dppo@0.25", "ppo"),
    ):
        seeds, d = _paired(fall, a, b, "fall_rate")
        rows.append({"test": name, "a": a, "b": b, "metric": "shifted fall rate",
                     "seeds": " ".join(map(str, seeds)), **paired_t(d)})  # fmt: skip
    rej = holm({r["test"]: r["p"] for r in rows})
    for r in rows:
        r["holm_reject"] = rej[r["test"]]
    nom = metrics[metrics["part"] == "nominal"]
    seeds, d = _paired(nom, "alpha-dppo@0.25", "ppo", "mean")
    ref = nom[nom["policy"] == "ppo"]["mean"].mean() if len(nom) else math.nan
    res = paired_t(d)
    margin = -noninferiority * abs(ref) if np.isfinite(ref) else math.nan
    rows.append({"test": "non-inferiority: nominal return", "a": "alpha-dppo@0.25", "b": "ppo",
                 "metric": "nominal mean return", "seeds": " ".join(map(str, seeds)), **res,
                 "margin": margin, "noninferior": bool(res["lo_one"] > margin)})  # fmt: skip
    return pd.DataFrame(rows)


def pooled_cvar(eps: pd.DataFrame, alpha: float = 0.1) -> pd.DataFrame:
    """CVaR_alpha of the Monte-Carlo returns pooled over seeds, per (policy, part), with the
    episode count (the mean of the ceil(alpha n) lowest)."""
    rows = []
    for (pol, part), g in eps.groupby(["policy", "part"], sort=False):
        r = np.sort(g["return"].to_numpy())
        k = max(1, math.ceil(round(alpha * len(r), 9)))
        rows.append({"policy": pol, "part": part, "episodes": len(r),
                     f"cvar_{alpha:g}": float(r[:k].mean())})  # fmt: skip
    return pd.DataFrame(rows)


#: the secondary contrasts of the frontier: each level against alpha 1, and against PPO
CONTRASTS: tuple[tuple[str, str], ...] = (
    ("alpha-dppo@0.05", "alpha-dppo@1"),
    ("alpha-dppo@0.25", "alpha-dppo@1"),
    ("alpha-dppo@0.05", "ppo"),
    ("alpha-dppo@0.25", "ppo"),
    ("alpha-dppo@1", "ppo"),
)


def per_seed_table(metrics: pd.DataFrame, walk: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per (policy, seed): ``shifted_falls`` and ``shifted_rmst_s`` (means over the
    ten shifted worlds, NaN where fewer were evaluated: :func:`shifted_fall_rate`),
    ``nominal_mean`` and ``nominal_falls``, and with ``walk`` (rows ``policy``, ``seed``,
    ``speed``, ``tracking_error``) the walking figures."""
    sh = shifted_fall_rate(metrics).set_index(["policy", "seed"])
    out = sh[["fall_rate", "rmst_s"]].rename(
        columns={"fall_rate": "shifted_falls", "rmst_s": "shifted_rmst_s"})  # fmt: skip
    nom = metrics[metrics["part"] == "nominal"].set_index(["policy", "seed"])
    out = out.join(nom[["mean", "fall_rate"]].rename(
        columns={"mean": "nominal_mean", "fall_rate": "nominal_falls"}), how="outer")  # fmt: skip
    if walk is not None and not walk.empty:
        cols = [c for c in ("speed", "tracking_error") if c in walk]
        out = out.join(walk.set_index(["policy", "seed"])[cols], how="left")
    return out.reset_index()


def contrasts(table: pd.DataFrame,
              pairs: Sequence[tuple[str, str]] = CONTRASTS) -> pd.DataFrame:  # fmt: skip
    """Paired t over seeds of a - b for every metric column of :func:`per_seed_table` and
    every pair present: rows ``a``, ``b``, ``metric`` and :func:`paired_t`'s columns (``n``
    the seeds paired for that figure). Secondary and descriptive: no multiplicity
    correction."""
    metrics = [c for c in table.columns if c not in ("policy", "seed")]
    have = set(table["policy"])
    rows = []
    for a, b in pairs:
        if a not in have or b not in have:
            continue
        for col in metrics:
            _, d = _paired(table, a, b, col)
            rows.append({"a": a, "b": b, "metric": col, **paired_t(d)})
    return pd.DataFrame(rows)


#: the primaries' two contrasts, per world (:func:`per_world_contrasts`)
WORLD_CONTRASTS: tuple[tuple[str, str], ...] = (
    ("alpha-dppo@0.05", "alpha-dppo@1"),
    ("alpha-dppo@0.25", "ppo"),
)


def per_world_contrasts(metrics: pd.DataFrame,
                        pairs: Sequence[tuple[str, str]] = WORLD_CONTRASTS) -> pd.DataFrame:  # fmt: skip
    """Paired t over seeds of the fall rate a - b in each world of ``metrics`` (rows of
    :func:`per_policy_metrics`) for every pair present: rows ``part``, ``a``, ``b`` and
    :func:`paired_t`'s columns. Exploratory: no multiplicity correction."""
    have = set(metrics["policy"])
    rows = []
    for part, g in metrics.groupby("part", sort=False):
        for a, b in pairs:
            if a in have and b in have:
                _, d = _paired(g, a, b, "fall_rate")
                rows.append({"part": part, "a": a, "b": b, **paired_t(d)})
    return pd.DataFrame(rows)
