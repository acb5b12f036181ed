"""The risk study's screen (docs/risk.md 'Screen'): every member scored against the PPO of
its own training distribution by the number stated in advance (:func:`screen_scores`), the
frontier of what each member costs at nominal and buys in the shifted worlds
(:func:`screen_frontier`), both from one draw of every world's bootstrap replicates
(:func:`world_replicates`), and the decision (:func:`screen_decision`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from riskloco.studies.core.stats import SHARES, replicate
from riskloco.studies.risk.runs import RunSpec

__all__ = [
    "FRONTIER_METRICS",
    "SCREEN_METRIC",
    "SCREEN_NOMINAL_SHARE",
    "SCREEN_SPAWN_POINTS",
    "screen_decision",
    "screen_frontier",
    "screen_scores",
    "world_replicates",
]


#: the screen's rule, stated before it runs (docs/risk.md 'Screen')
SCREEN_METRIC = "cvar_0.1"
SCREEN_NOMINAL_SHARE = 0.10  # the nominal mean within 10% of PPO's
SCREEN_SPAWN_POINTS = 0.01  # spawn falls within 1 point (of episodes) of PPO's


def screen_scores(
    eps: pd.DataFrame,
    specs: Sequence[RunSpec],
    n_boot: int,
    spawn_steps: int,
    seed: int = 0,
    world_reps: dict | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The screen's score of every member against the PPO of its own training distribution
    (and of PPO on a perturbed distribution against PPO on the nominal one: what the
    randomisation alone buys).

    Score: the mean over the worlds (every part of every condition but 'nominal': the
    paper's eight and, with scenes, ramp and grass) of the paired CVaR_0.1 difference of
    episode return, member - reference, with a 95% interval from the same bootstrap
    replicates averaged over the worlds. Guards, on the nominal worlds: the mean return at
    least (1 - 0.10) x the reference's (|.| for a negative one), and the share of episodes that
    fell within ``spawn_steps`` of a reset at most 0.01 above the reference's. ``eligible`` =
    both guards hold; the winner is the eligible member with the highest score.

    Args: eps: :func:`evaluate_runs`' episodes; specs; n_boot; spawn_steps; seed;
    world_reps: :func:`world_replicates` of ``eps`` (computed here when None).
    Returns: (scores: one row per member, best first; worlds: one row per member and world).
    """
    spec_of = {sp.label: sp for sp in specs}
    pairs = _screen_pairs(specs)
    if world_reps is None:
        world_reps = world_replicates(eps, n_boot, seed, spawn_steps)
    pw, reps_diff = _screen_world_differences(world_reps, pairs)
    mean, spawn = _nominal_guards(eps, spawn_steps)
    rows = []
    for a, b in pairs:
        d = pw[(pw["member"] == a) & (pw["reference"] == b)] if len(pw) else pw
        lo, hi = _world_mean_interval(reps_diff[(a, b)])
        m_a, m_b = float(mean.get(a, np.nan)), float(mean.get(b, np.nan))
        s_a, s_b = float(spawn.get(a, np.nan)), float(spawn.get(b, np.nan))
        nominal_ok = bool(m_a >= m_b - SCREEN_NOMINAL_SHARE * abs(m_b))
        spawn_ok = bool(s_a <= s_b + SCREEN_SPAWN_POINTS)
        rows.append(
            {
                "member": a,
                "family": spec_of[a].family if a in spec_of else "",
                "alpha": spec_of[a].alpha if a in spec_of else float("nan"),
                "reference": b,
                "score": float(d["difference"].mean()) if len(d) else float("nan"),
                "lo": float(lo),
                "hi": float(hi),
                "worlds": int(len(d)),
                "nominal_mean": m_a,
                "reference_nominal_mean": m_b,
                "spawn_fall_share": s_a,
                "reference_spawn_fall_share": s_b,
                "nominal_ok": nominal_ok,
                "spawn_ok": spawn_ok,
                "eligible": nominal_ok and spawn_ok,
            }
        )
    scores = pd.DataFrame(rows)
    if len(scores):
        scores = scores.sort_values(
            ["eligible", "score"], ascending=[False, False], kind="stable"
        ).reset_index(drop=True)
    return scores, pw


def _nominal_guards(eps: pd.DataFrame, spawn_steps: int) -> tuple[pd.Series, pd.Series]:
    """Per policy on the nominal worlds: the mean episode return, and the share of episodes
    that fell within ``spawn_steps`` of a reset (the screen's two guards)."""
    nom = eps[eps["condition"] == "nominal"]
    mean = nom.groupby("policy")["return"].mean()
    spawn = (
        (nom["terminated"].astype(bool) & (nom["length"] <= spawn_steps))
        .groupby(nom["policy"])
        .mean()
    )
    return mean, spawn


def _world_mean_interval(reps: list[np.ndarray]) -> tuple[float, float]:
    """The 95% interval of the mean over the worlds from each world's replicates
    (``[n_boot]`` each); NaN without worlds."""
    if not reps:
        return float("nan"), float("nan")
    lo, hi = np.nanpercentile(np.nanmean(np.stack(reps), axis=0), [2.5, 97.5])
    return lo, hi


def _screen_pairs(specs: Sequence[RunSpec]) -> list[tuple[str, str]]:
    """(member, reference) pairs: each member against the PPO of its training distribution,
    and PPO on another distribution against PPO on the nominal one."""
    ppo = {s.dist: s.label for s in specs if s.algo == "ppo"}
    pairs: list[tuple[str, str]] = []
    for sp in specs:
        if sp.algo == "ppo":
            ref = ppo.get("nominal") if sp.dist != "nominal" else None
        else:
            ref = ppo.get(sp.dist)
        if ref is not None and (sp.label, ref) not in pairs:
            pairs.append((sp.label, ref))
    return pairs


def world_replicates(eps: pd.DataFrame, n_boot: int, seed: int, spawn_steps: int) -> dict:
    """``{(condition, part): Replicates}``: every world's bootstrap replicates of the
    :data:`FRONTIER_METRICS` (which hold the score's :data:`SCREEN_METRIC`), drawn once for
    the score and the frontier (the resampling does not depend on the metrics asked for, so
    CVaR_0.1's replicates are those of a call that asks for it alone). Each world draws from a
    stream of its own (``seed`` + its index): with one stream for all, every world got the
    same multinomial weights and seed-term draws, and the score's interval summed correlated
    terms (issue 31; the screen's committed intervals predate this)."""
    out = {}
    parts = eps[["condition", "part"]].drop_duplicates().itertuples(index=False)
    for i, (cond, part) in enumerate(parts):
        g = eps[(eps["condition"] == cond) & (eps["part"] == part)]
        out[(cond, part)] = replicate(
            g.drop(columns=["condition"]),
            FRONTIER_METRICS,
            n_boot=n_boot,
            seed=seed + i,
            spawn_steps=spawn_steps,
        )
    return out


def _screen_world_differences(
    world_reps: dict, pairs: list[tuple[str, str]]
) -> tuple[pd.DataFrame, dict[tuple[str, str], list[np.ndarray]]]:
    """Per world (every part of every condition but 'nominal'), each pair's paired
    difference of :data:`SCREEN_METRIC` (one row per pair and world) and its bootstrap
    replicates ``{pair: [[n_boot] per world]}``."""
    per_world, reps_diff = [], {pair: [] for pair in pairs}
    for (cond, part), reps in world_reps.items():
        if cond == "nominal":
            continue
        for a, b in pairs:
            if a not in reps.policies or b not in reps.policies:
                continue
            c = reps.compare(SCREEN_METRIC, a, b)
            r = reps.reps[SCREEN_METRIC]
            reps_diff[(a, b)].append(r[:, reps.policies.index(a)] - r[:, reps.policies.index(b)])
            per_world.append(
                {"member": a, "reference": b, "condition": cond, "world": part,
                 "difference": c.estimate, "lo": c.lo, "hi": c.hi}
            )  # fmt: skip
    return pd.DataFrame(per_world), reps_diff


#: what the frontier reports per world: the return's mean and tail, and the falls, split
FRONTIER_METRICS = ("mean", "cvar_0.1", "fall_rate", "spawn_fall_rate", "walk_fall_rate")
#: metrics where lower is better (the falls: the shares)
_LOWER_BETTER = SHARES


def screen_frontier(
    eps: pd.DataFrame,
    specs: Sequence[RunSpec],
    n_boot: int,
    spawn_steps: int,
    seed: int = 0,
    world_reps: dict | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """What each screened member costs at nominal and buys in the shifted worlds, against
    the PPO of its training distribution (the pairs of :func:`screen_scores`): the frontier
    the screen reports beside its decision.

    Per world (the nominal one too) and metric of :data:`FRONTIER_METRICS`: the paired
    difference member - reference with its 95% interval, ``better``/``worse`` when the
    interval excludes 0 in the member's favour / against it (falls: lower is better).
    Per member: the nominal mean's difference and its share of the reference's, the mean
    over the shifted worlds of the fall-rate differences (all falls, spawn falls, falls
    once walking; intervals from the worlds' replicates averaged like the score), and how
    many of the paper's eight worlds and of the scenes the member is better / worse in,
    by CVaR_0.1 or fall rate beyond the interval.

    ``world_reps``: :func:`world_replicates` of ``eps`` (computed here when None).

    Returns: (frontier: one row per member; per_world: one row per member, world, metric).
    """
    pairs = _screen_pairs(specs)
    if world_reps is None:
        world_reps = world_replicates(eps, n_boot, seed, spawn_steps)
    rows, reps_of = [], {(pair, m): [] for pair in pairs for m in _LOWER_BETTER}
    for (cond, part), reps in world_reps.items():
        for a, b in pairs:
            if a not in reps.policies or b not in reps.policies:
                continue
            for m in FRONTIER_METRICS:
                c = reps.compare(m, a, b)
                up, down = bool(c.lo > 0), bool(c.hi < 0)  # beyond the interval
                better, worse = (down, up) if m in _LOWER_BETTER else (up, down)
                rows.append(
                    {"member": a, "reference": b, "condition": cond, "world": part,
                     "metric": m, "difference": c.estimate, "lo": c.lo, "hi": c.hi,
                     "better": better, "worse": worse}
                )  # fmt: skip
                if cond != "nominal" and m in _LOWER_BETTER:
                    r = reps.reps[m]
                    i, j = reps.policies.index(a), reps.policies.index(b)
                    reps_of[((a, b), m)].append(r[:, i] - r[:, j])
    pw = pd.DataFrame(rows)
    front = _frontier_rows(pw, pairs, reps_of)
    if len(front):
        by_seed = _frontier_by_seed(eps, pairs)
        front = front.merge(by_seed, on=["member", "reference"], how="left")
    return front, pw


def _frontier_by_seed(eps: pd.DataFrame, pairs: list[tuple[str, str]]) -> pd.DataFrame:
    """Per pair, each training seed's point estimates (member seed k - reference seed k):
    the nominal mean return and the shifted worlds' mean fall-rate difference, as text
    (``"s0 -0.61, s1 -4.05"``): with two seeds the pooled interval's seed term is wide, and
    whether the seeds agree in direction is what a reader can still see."""
    g = eps.groupby(["policy", "seed", "condition", "part"], sort=False)
    cell = g.agg(mean=("return", "mean"), fall=("terminated", "mean")).reset_index()
    rows = []
    for a, b in pairs:
        ca, cb = cell[cell["policy"] == a], cell[cell["policy"] == b]
        both = ca.merge(cb, on=["seed", "condition", "part"], suffixes=("_a", "_b"))
        nom, nfall = [], []
        for sd, x in both.groupby("seed", sort=True):
            n = x[x["condition"] == "nominal"]
            sh = x[x["condition"] != "nominal"]
            if len(n):
                nom.append(f"s{sd} {float(n['mean_a'].iloc[0] - n['mean_b'].iloc[0]):+.2f}")
            if len(sh):
                nfall.append(f"s{sd} {100 * float((sh['fall_a'] - sh['fall_b']).mean()):+.1f}")
        rows.append(
            {"member": a, "reference": b, "nominal_mean_diff_by_seed": ", ".join(nom),
             "fall_points_by_seed": ", ".join(nfall)}
        )  # fmt: skip
    return pd.DataFrame(rows)


def _frontier_rows(pw: pd.DataFrame, pairs: list[tuple[str, str]], reps_of: dict) -> pd.DataFrame:
    """:func:`screen_frontier`'s per-member table from its per-world rows."""
    out = []
    for a, b in pairs:
        d = pw[(pw["member"] == a) & (pw["reference"] == b)] if len(pw) else pw
        if d.empty:
            continue
        nom = d[(d["condition"] == "nominal") & (d["metric"] == "mean")]
        row: dict[str, Any] = {"member": a, "reference": b}
        if len(nom):
            n = nom.iloc[0]
            row.update(nominal_mean_diff=n["difference"], nominal_lo=n["lo"], nominal_hi=n["hi"])
        shifted = d[d["condition"] != "nominal"]
        for m in _LOWER_BETTER:
            x = shifted[shifted["metric"] == m]["difference"]
            reps = reps_of.get(((a, b), m)) or []
            lo = hi = float("nan")
            if reps:  # a share's difference lies in [-1, 1] (the seed term can overshoot)
                lo, hi = np.nanpercentile(np.nanmean(np.stack(reps), axis=0), [2.5, 97.5])
                lo, hi = max(float(lo), -1.0), min(float(hi), 1.0)
            row.update({f"{m}_diff": float(x.mean()), f"{m}_lo": float(lo), f"{m}_hi": float(hi)})
        for label, cond in (("paper_worlds", "perturbed"), ("scenes", "scenes")):
            w = d[(d["condition"] == cond) & d["metric"].isin(["cvar_0.1", "fall_rate"])]
            row[f"{label}_better"] = int(w[w["better"]]["world"].nunique())
            row[f"{label}_worse"] = int(w[w["worse"]]["world"].nunique())
        out.append(row)
    return pd.DataFrame(out)


def screen_decision(scores: pd.DataFrame) -> tuple[str | None, str]:
    """The screen's decision (docs/risk.md 'Screen') on :func:`screen_scores`' table:
    ``(winning family or None, the reason in words)``.

    A risk-aware family (a candidate on a training distribution) qualifies when its best
    member is eligible with a score whose interval lies above 0 and every other member of it
    is eligible with a score not below 0 beyond its interval (hi >= 0). The winner is the
    qualifying family whose best member scores highest."""
    if scores.empty:
        return None, "no member was scored"
    risky = scores[~scores["member"].str.startswith("PPO")]
    best: tuple[float, str] | None = None
    for fam, g in risky.groupby("family", sort=False):
        g = g.sort_values("score", ascending=False)
        top, rest = g.iloc[0], g.iloc[1:]
        ok = bool(top["eligible"]) and top["lo"] > 0
        ok = ok and bool(rest["eligible"].all()) and bool((rest["hi"] >= 0).all())
        if ok and (best is None or top["score"] > best[0]):
            best = (float(top["score"]), str(fam))
    if best is None:
        return None, (
            "no candidate qualifies (an eligible member with a score above 0 beyond its "
            "interval, and its other alphas eligible and not below 0): the default stays the "
            "paper's estimator"
        )
    fam = best[1] or "paper"
    return best[1], f"{fam} (best member's score {best[0]:.3f})"
