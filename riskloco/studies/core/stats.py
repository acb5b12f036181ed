"""Paired statistics for comparing policies that met the same worlds.

Every study evaluates all policies on the same worlds (the eval env is rebuilt from the same
seed for each policy), so the difference between two policies is measured *paired*: the
bootstrap resamples the worlds jointly, one draw of worlds for every policy and seed, which
keeps the part of the noise the policies share (a hard world is hard for all of them) out
of the difference. Episodes of one world are not independent (the same terrain, gains and
command stream), so the world, not the episode, is the resampled unit (a cluster bootstrap).

The rule (documented in the reports that use it):

* **one seed per policy**: percentile interval of a cluster bootstrap over worlds, worlds
  drawn jointly for all policies;
* **several seeds**: each replicate is the mean over seeds of the per-seed metric on the
  jointly resampled worlds, plus a seed term ``s / sqrt(k) * T_{k-1}`` (``s`` the standard
  deviation of the per-seed metric over the ``k`` seeds, ``T`` a Student t draw with ``k - 1``
  degrees of freedom, independent per policy: seeds are independent trainings). With two
  seeds the seed term is heavy tailed on purpose: two trainings say little about a third.
  The world and seed parts overlap a little (seed-to-seed spread includes some world noise),
  so the interval is, if anything, conservative.

Metrics (``metric`` strings): ``mean`` (mean episode return), ``cvar_<a>`` (lower-tail
CVaR_a of the episode return, the same estimator as :func:`riskloco.rl.risk.cvar`, with
fractional weight at the boundary), ``fall_rate`` (share of episodes that ended in a fall),
and the falls split by the time since the spawn (the episode's start; ``spawn_steps``
control steps, 50 = 1 s at 50 Hz): ``spawn_fall_rate`` (share of episodes that fell within
the first ``spawn_steps`` steps) and ``walk_fall_rate`` (share of the episodes that lived
past ``spawn_steps`` steps that fell after them). The two need the episodes' ``length``.
Intervals are 95% percentile intervals; an estimate whose interval contains 0 (a
difference) or the threshold (a ratio) is a tie, whichever policy is named first.

**Bounded metrics**: where a metric can only take values in ``[m, M]`` (``fall_rate`` and
any share in ``[0, 1]``, a time-to-live in ``[0, time limit]``; ``replicate(bounds=...)``),
a policy's interval is intersected with ``[m, M]`` and a difference's with
``[m - M, M - m]``. The true value lies in that range, so the intersection keeps the
interval's coverage; without it the heavy-tailed two-seed term gives share differences
such as ``[-3.3, 3.3]``, which no reader can use. The verdict is unchanged by it (a tie
stays a tie).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pandas as pd

__all__ = [
    "Comparison",
    "Replicates",
    "replicate",
    "seed_comparisons",
    "weighted_cvar",
    "metric_value",
    "ratio_parts",
    "SPAWN_STEPS",
    "SHARES",
    "SPAWN_SPLIT",
    "cluster_weights",
    "fmt_ci",
    "welch_interval",
    "t95",
    "t_interval",
]

_CVAR = re.compile(r"^cvar_([0-9.eE+-]+)$")
LEVEL = 0.95
#: control steps after an episode's start that count as the spawn (1 s at 50 Hz)
SPAWN_STEPS = 50
#: metrics that are a share of episodes: a ratio of per-episode sums (:func:`ratio_parts`)
SHARES = ("fall_rate", "spawn_fall_rate", "walk_fall_rate")
#: shares that need the episodes' length
SPAWN_SPLIT = ("spawn_fall_rate", "walk_fall_rate")


def _metric_alpha(metric: str) -> float | None:
    if metric == "mean" or metric in SHARES:
        return None
    m = _CVAR.match(metric)
    if not m:
        raise ValueError(
            f"unknown metric {metric!r}; valid: mean, cvar_<alpha>, {', '.join(SHARES)}"
        )
    a = float(m.group(1))
    if not 0.0 < a <= 1.0:
        raise ValueError(f"CVaR level in {metric!r} must lie in (0, 1], got {a}")
    return a


def weighted_cvar(sorted_x: np.ndarray, w: np.ndarray, alpha: float) -> np.ndarray:
    """Lower-tail CVaR_alpha of weighted samples.

    ``CVaR = (1/alpha) sum_i x_(i) * (min(F_i, alpha) - min(F_{i-1}, alpha))`` with ``F_i``
    the cumulative weight share of the ``i`` smallest samples; with unit weights this is
    :func:`riskloco.rl.risk.cvar` (the boundary sample at its fractional weight).

    Args:
        sorted_x: ``[n]`` samples sorted ascending.
        w: ``[B, n]`` non-negative weights (e.g. bootstrap multiplicities), in the order of
            ``sorted_x``.
        alpha: level in (0, 1].
    Returns:
        ``[B]``; NaN where a row's weights sum to 0.
    """
    w = np.asarray(w, dtype=np.float64)
    tot = w.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        cum = np.cumsum(w, axis=1) / tot
        prev = cum - w / tot
        take = np.clip(np.minimum(cum, alpha) - np.minimum(prev, alpha), 0.0, None)
        x = np.asarray(sorted_x, dtype=np.float64)
        x0 = x[0] if x.size else 0.0
        # shifted by the smallest sample: exact for constant samples, less cancellation
        out = x0 + take @ (x - x0) / take.sum(axis=1)
    return np.where(tot[:, 0] > 0, out, np.nan)


def ratio_parts(
    metric: str,
    returns: np.ndarray,
    fell: np.ndarray,
    length: np.ndarray | None = None,
    spawn_steps: int = SPAWN_STEPS,
) -> tuple[np.ndarray, np.ndarray]:
    """``(num, den)``, each ``[n]``: the metric (``mean`` or a share) is
    ``sum(w * num) / sum(w * den)`` for episode weights ``w``.

    Raises:
        ValueError: a spawn-split share without ``length``.
    """
    r = np.asarray(returns, dtype=np.float64)
    f = np.asarray(fell, dtype=np.float64)
    if metric == "mean":
        return r, np.ones_like(r)
    if metric == "fall_rate":
        return f, np.ones_like(f)
    if length is None:
        raise ValueError(f"metric {metric!r} needs the episodes' length (column 'length')")
    early = np.asarray(length) <= int(spawn_steps)
    if metric == "spawn_fall_rate":
        return f * early, np.ones_like(f)
    if metric == "walk_fall_rate":
        return f * ~early, (~early).astype(np.float64)
    raise ValueError(f"{metric!r} is not a ratio metric; valid: mean, {', '.join(SHARES)}")


def metric_value(
    returns: np.ndarray,
    fell: np.ndarray,
    metric: str,
    length: np.ndarray | None = None,
    spawn_steps: int = SPAWN_STEPS,
) -> float:
    """The point estimate of ``metric`` on one set of episodes (``length``: ``[n]`` control
    steps, needed by the spawn-split shares); NaN when it is undefined (no episode, or for
    ``walk_fall_rate`` none that lived past the spawn)."""
    a = _metric_alpha(metric)
    r = np.asarray(returns, dtype=np.float64)
    if r.size == 0:
        return float("nan")
    if a is None:
        num, den = ratio_parts(metric, r, fell, length, spawn_steps)
        return float(num.sum() / den.sum()) if den.sum() > 0 else float("nan")
    return float(weighted_cvar(np.sort(r), np.ones((1, r.size)), a)[0])


def cluster_weights(n_clusters: int, n_boot: int, rng: np.random.Generator) -> np.ndarray:
    """``[n_boot, n_clusters]`` bootstrap multiplicities (each row sums to ``n_clusters``)."""
    return rng.multinomial(n_clusters, np.full(n_clusters, 1.0 / n_clusters), size=n_boot).astype(
        np.float64
    )


def fmt_ci(est: float, lo: float, hi: float, fmt: str = ".3f") -> str:
    """``'0.123 [0.100, 0.150]'`` (``'n/a'`` for a NaN estimate)."""
    if est is None or not math.isfinite(est):
        return "n/a"
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{est:{fmt}} [n/a]"
    return f"{est:{fmt}} [{lo:{fmt}}, {hi:{fmt}}]"


def _t_quantile(dof: float, q: float = 0.975) -> float:
    if q != 0.975:
        raise ValueError("only the two-sided 95% quantile is tabulated")
    return t95(int(max(1, math.floor(dof))))


def welch_interval(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    """Mean difference ``mean(a) - mean(b)`` of two independent samples (e.g. per-seed
    training figures: trainings share no worlds, so there is nothing to pair) with a Welch
    95% interval. Returns ``(estimate, lo, hi, dof)``; NaN bounds when either side has fewer
    than 2 values."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    est = float(a.mean() - b.mean()) if a.size and b.size else float("nan")
    if a.size < 2 or b.size < 2:
        return est, float("nan"), float("nan"), float("nan")
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    if se == 0.0:
        return est, est, est, float("inf")
    dof = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    h = _t_quantile(dof) * se
    return est, est - h, est + h, float(dof)


@dataclass(frozen=True)
class Comparison:
    """One paired comparison of ``a`` against ``b`` on ``metric``.

    ``kind="difference"``: ``estimate = value(a) - value(b)``, a tie when the interval
    contains 0. ``kind="ratio"``: ``estimate = value(a) / value(b)``, compared with
    ``threshold``. ``note`` says why an estimate is undefined (e.g. a ratio over a value
    <= 0), never silently NaN.
    """

    metric: str
    a: str
    b: str
    kind: Literal["difference", "ratio"]
    estimate: float
    lo: float
    hi: float
    threshold: float = 0.0
    seeds_a: int = 1
    seeds_b: int = 1
    worlds: int = 0
    note: str = ""

    @property
    def sign(self) -> int:
        """+1: ``a`` above the threshold beyond the interval, -1: below it, 0: a tie (or
        undefined)."""
        if not (math.isfinite(self.lo) and math.isfinite(self.hi)):
            return 0
        if self.lo > self.threshold:
            return 1
        if self.hi < self.threshold:
            return -1
        return 0

    @property
    def defined(self) -> bool:
        return math.isfinite(self.estimate) and math.isfinite(self.lo) and math.isfinite(self.hi)

    def text(self, fmt: str = ".3f") -> str:
        s = fmt_ci(self.estimate, self.lo, self.hi, fmt)
        return f"{s} ({self.note})" if self.note else s


@dataclass
class Replicates:
    """Bootstrap replicates of per-policy metrics on jointly resampled worlds (see the
    module docstring). ``point[metric]`` and ``reps[metric]`` are ``[P]`` and ``[B, P]`` in
    the order of ``policies``."""

    policies: list[str]
    seeds: dict[str, int]
    worlds: int
    point: dict[str, np.ndarray] = field(default_factory=dict)
    reps: dict[str, np.ndarray] = field(default_factory=dict)
    paired: bool = True
    undefined: dict[str, np.ndarray] = field(default_factory=dict)
    """``[P]`` per metric: replicates in which a policy had no episode in the resampled
    worlds (left out of its interval, and said so in every comparison that uses it)."""
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    """``(m, M)`` per bounded metric: the range its value can take (module docstring)."""

    def _clip(self, metric: str, lo: float, hi: float, diff: bool) -> tuple[float, float]:
        if metric not in self.bounds:
            return lo, hi
        m, big = self.bounds[metric]
        a, b = (m - big, big - m) if diff else (m, big)
        return (min(max(lo, a), b), max(min(hi, b), a))

    def _col(self, policy: str) -> int:
        try:
            return self.policies.index(policy)
        except ValueError:
            raise KeyError(f"no policy {policy!r}; have {', '.join(self.policies)}") from None

    def value(self, metric: str, policy: str) -> float:
        return float(self.point[metric][self._col(policy)])

    def interval(self, metric: str, policy: str) -> tuple[float, float]:
        """95% percentile interval of the policy's metric (both parts of the rule),
        within the metric's bounds where it has them."""
        lo, hi = _percentile(self.reps[metric][:, self._col(policy)])
        return self._clip(metric, lo, hi, diff=False)

    def compare(self, metric: str, a: str, b: str) -> Comparison:
        """``value(a) - value(b)`` with its paired interval."""
        i, j = self._col(a), self._col(b)
        est = float(self.point[metric][i] - self.point[metric][j])
        lo, hi = _percentile(self.reps[metric][:, i] - self.reps[metric][:, j])
        lo, hi = self._clip(metric, lo, hi, diff=True)
        return Comparison(
            metric,
            a,
            b,
            "difference",
            est,
            lo,
            hi,
            0.0,
            self.seeds[a],
            self.seeds[b],
            self.worlds,
            self._undefined_note(metric, i, j),
        )

    def _undefined_note(self, metric: str, *cols: int) -> str:
        u = self.undefined.get(metric)
        if u is None:
            return ""
        n = {self.policies[c]: int(u[c]) for c in cols if u[c]}
        if not n:
            return ""
        b = self.reps[metric].shape[0]
        return "; ".join(
            f"{k}: {v} of {b} replicates without episodes left out" for k, v in n.items()
        )

    def ratio(self, metric: str, a: str, b: str, threshold: float = 1.0) -> Comparison:
        """``value(a) / value(b)`` with its paired interval; undefined (with a note) when
        ``value(b) <= 0``."""
        i, j = self._col(a), self._col(b)
        va, vb = float(self.point[metric][i]), float(self.point[metric][j])
        base = dict(
            metric=metric,
            a=a,
            b=b,
            kind="ratio",
            threshold=threshold,
            seeds_a=self.seeds[a],
            seeds_b=self.seeds[b],
            worlds=self.worlds,
        )
        if not (math.isfinite(va) and math.isfinite(vb)) or vb <= 0.0:
            return Comparison(
                estimate=float("nan"),
                lo=float("nan"),
                hi=float("nan"),
                note=f"undefined: {b}'s {metric} is {vb:.3g} (a ratio needs a positive base)",
                **base,
            )
        rb = self.reps[metric][:, j]
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(rb > 0, self.reps[metric][:, i] / rb, np.nan)
        bad = int(np.count_nonzero(~np.isfinite(r)))
        note = ""
        if bad:
            # a replicate whose base is <= 0 has an unbounded ratio: count it at +-inf so the
            # interval widens instead of the replicate vanishing
            r = np.where(np.isfinite(r), r, np.inf)
            note = f"{bad} of {r.size} replicates had {b}'s {metric} <= 0 (counted as +inf)"
        lo, hi = _percentile(r)
        extra = self._undefined_note(metric, i, j)
        note = "; ".join(x for x in (note, extra) if x)
        return Comparison(estimate=va / vb, lo=lo, hi=hi, note=note, **base)

    def best_set(self, metric: str, higher_is_better: bool = True) -> list[str]:
        """The policy with the best point estimate and every policy whose paired difference
        from it is a tie: the policies this data cannot tell apart from the best."""
        vals = self.point[metric]
        if not np.isfinite(vals).any():
            return []
        top = int(np.nanargmax(vals) if higher_is_better else np.nanargmin(vals))
        out = [self.policies[top]]
        for j, p in enumerate(self.policies):
            if j == top or not np.isfinite(vals[j]):
                continue
            c = self.compare(metric, self.policies[top], p)
            if c.sign == 0:
                out.append(p)
        return out


def _percentile(x: np.ndarray) -> tuple[float, float]:
    x = np.asarray(x, dtype=np.float64)
    x = x[~np.isnan(x)]
    if x.size < 2:
        return float("nan"), float("nan")
    lo, hi = np.percentile(x, [100 * (1 - LEVEL) / 2, 100 * (1 + LEVEL) / 2])
    return float(lo), float(hi)


def replicate(
    episodes: pd.DataFrame,
    metrics: Sequence[str] = ("mean", "cvar_0.1", "fall_rate"),
    *,
    n_boot: int = 2000,
    seed: int = 0,
    world_col: str = "world",
    seed_term: bool = True,
    chunk: int = 100,
    bounds: dict[str, tuple[float, float]] | None = None,
    spawn_steps: int = SPAWN_STEPS,
) -> Replicates:
    """Bootstrap replicates of each policy's metrics on one scenario's episodes.

    Args:
        episodes: one row per episode with ``policy``, ``seed``, ``return``, ``terminated``
            and ``world_col`` (the world id, shared by all policies: world w of one policy
            is world w of every other). Without ``world_col`` every episode is its own
            cluster and the replicates are not paired (``paired=False``).
        metrics: metric names (module docstring).
        n_boot: number of replicates B.
        seed: seed of the resampling.
        seed_term: add the seed term for policies with several seeds (module docstring).
        chunk: replicates computed at a time (bounds memory: ``chunk x episodes``).
        bounds: ``{metric: (m, M)}``, the range a bounded metric can take (module
            docstring); the shares (``fall_rate``, ``spawn_fall_rate``,
            ``walk_fall_rate``) are always ``(0, 1)``.
        spawn_steps: control steps that count as the spawn (the spawn-split shares, which
            need a ``length`` column).
    Returns:
        :class:`Replicates`.
    Raises:
        ValueError: several scenarios in ``episodes``, NaN returns, unknown metric, a
            spawn-split share without a ``length`` column.
    """
    _check_episodes(episodes, metrics)
    paired = world_col in episodes.columns
    ep = episodes.reset_index(drop=True)
    clusters = ep[world_col].to_numpy() if paired else np.arange(len(ep))
    ids, cl_index = np.unique(clusters, return_inverse=True)
    from riskloco.studies.core.common import family_order

    policies = [p for p in family_order(ep["policy"].astype(str))]
    groups = _seed_groups(ep, cl_index, policies)
    seeds = {p: len(groups[p]) for p in policies}
    rng_of = {**{m: (0.0, 1.0) for m in SHARES}, **(bounds or {})}
    for m, (lo_b, hi_b) in rng_of.items():
        if not lo_b < hi_b:
            raise ValueError(
                f"bounds for {m!r} must be (min, max) with min < max; got {lo_b, hi_b}"
            )
    out = Replicates(
        policies, seeds, len(ids), paired=paired,
        bounds={m: rng_of[m] for m in metrics if m in rng_of},
    )  # fmt: skip
    rng = np.random.default_rng(seed)
    per_seed_point = {m: {p: [] for p in policies} for m in metrics}
    for p in policies:
        for r, fell, _c, ln in groups[p]:
            for m in metrics:
                per_seed_point[m][p].append(metric_value(r, fell, m, ln, spawn_steps))
    for m in metrics:
        out.point[m] = np.array([np.mean(per_seed_point[m][p]) for p in policies])
    _bootstrap_worlds(out, groups, metrics, n_boot, chunk, rng, spawn_steps)
    if seed_term:  # after the world draws: the same rng stream as one pass
        _add_seed_term(out, per_seed_point, metrics, n_boot, rng)
    return out


def _check_episodes(episodes: pd.DataFrame, metrics: Sequence[str]) -> None:
    """:func:`replicate`'s input checks (its Raises)."""
    if "scenario" in episodes.columns and episodes["scenario"].nunique() > 1:
        raise ValueError(
            "replicate() takes one scenario's episodes; got "
            + ", ".join(map(str, pd.unique(episodes["scenario"])))
        )
    for m in metrics:
        _metric_alpha(m)
    if "length" not in episodes.columns and any(m in SPAWN_SPLIT for m in metrics):
        raise ValueError(
            "the spawn-split shares ("
            + ", ".join(m for m in metrics if m in SPAWN_SPLIT)
            + ") need the episodes' length (column 'length')"
        )
    if episodes.empty:
        raise ValueError("no episodes to compare")
    nan = episodes["return"].isna()
    if nan.any():
        raise ValueError(
            f"{int(nan.sum())} episode return(s) are NaN (policies "
            + ", ".join(map(str, pd.unique(episodes.loc[nan, "policy"])))
            + "); statistics would drop them silently"
        )


#: one policy's episodes of one seed, sorted by return: returns [n], fell [n] (0/1), the
#: episodes' cluster (world) index [n], lengths [n] (None without a length column)
_Group = tuple[np.ndarray, np.ndarray, np.ndarray, "np.ndarray | None"]


def _seed_groups(
    ep: pd.DataFrame, cl_index: np.ndarray, policies: Sequence[str]
) -> dict[str, list[_Group]]:
    """Each policy's episodes split by seed (seeds in ascending order), sorted by return."""
    groups: dict[str, list[_Group]] = {p: [] for p in policies}
    has_len = "length" in ep.columns
    for (pol, _s), g in ep.groupby([ep["policy"].astype(str), "seed"], sort=True):
        r = g["return"].to_numpy(dtype=np.float64)
        order = np.argsort(r, kind="stable")
        groups[pol].append(
            (
                r[order],
                g["terminated"].to_numpy(dtype=np.float64)[order],
                cl_index[g.index.to_numpy()][order],
                g["length"].to_numpy()[order] if has_len else None,
            )
        )
    return groups


def _bootstrap_worlds(
    out: Replicates,
    groups: dict[str, list[_Group]],
    metrics: Sequence[str],
    n_boot: int,
    chunk: int,
    rng: np.random.Generator,
    spawn_steps: int,
) -> None:
    """Fill ``out.reps[m]`` ``[n_boot, P]``: per replicate, one draw of worlds for every
    policy and seed, each policy's metric averaged over its seeds; and ``out.undefined``."""
    policies, seeds = out.policies, out.seeds
    for m in metrics:
        out.reps[m] = np.empty((n_boot, len(policies)))
    done = 0
    while done < n_boot:
        b = min(chunk, n_boot - done)
        w = cluster_weights(out.worlds, b, rng)  # one draw of worlds for every policy and seed
        for j, p in enumerate(policies):
            acc = {m: np.zeros(b) for m in metrics}
            for r, fell, c, ln in groups[p]:
                we = w[:, c]  # [b, n] weight of each episode = its world's multiplicity
                tot = we.sum(axis=1)
                for m in metrics:
                    acc[m] += np.where(tot > 0, _weighted(m, r, fell, ln, we, spawn_steps), np.nan)
            for m in metrics:
                out.reps[m][done : done + b, j] = acc[m] / seeds[p]
        done += b
    for m in metrics:
        out.undefined[m] = np.isnan(out.reps[m]).sum(axis=0)


def _weighted(
    m: str, r: np.ndarray, fell: np.ndarray, ln: np.ndarray | None, we: np.ndarray, spawn: int
) -> np.ndarray:
    """``[b]``: metric ``m`` of one seed's episodes under the weights ``we`` ``[b, n]``."""
    a = _metric_alpha(m)
    with np.errstate(invalid="ignore", divide="ignore"):
        if a is None:
            num, den = ratio_parts(m, r, fell, ln, spawn)
            d = we @ den
            return np.where(d > 0, (we @ num) / d, np.nan)
        return weighted_cvar(r, we, a)


def _add_seed_term(
    out: Replicates,
    per_seed_point: dict[str, dict[str, list[float]]],
    metrics: Sequence[str],
    n_boot: int,
    rng: np.random.Generator,
) -> None:
    """Add ``s / sqrt(k) * T_{k-1}`` to each policy with ``k >= 2`` seeds (module docstring)."""
    for j, p in enumerate(out.policies):
        k = out.seeds[p]
        if k < 2:
            continue
        t = rng.standard_t(k - 1, size=n_boot)
        for m in metrics:
            s = float(np.std(per_seed_point[m][p], ddof=1))
            out.reps[m][:, j] += s / math.sqrt(k) * t


def verdict(c: Comparison, better: str = "higher") -> str:
    """``'a better'``-style words for a difference: which side wins beyond the interval, or
    ``'tie'``; for ``better='lower'`` (fall rate) a negative difference favours ``a``."""
    if not c.defined:
        return "n/a"
    s = c.sign if better == "higher" else -c.sign
    if s > 0:
        return f"{c.a} better"
    if s < 0:
        return f"{c.b} better"
    return "tie"


def seed_comparisons(
    episodes: pd.DataFrame,
    metrics: Sequence[str],
    a: str,
    b: str,
    *,
    n_boot: int = 2000,
    seed: int = 0,
    bounds: dict[str, tuple[float, float]] | None = None,
) -> list[tuple[int, list[Comparison]]]:
    """Each training seed's own paired difference ``a - b`` on each metric: seed ``s`` of
    ``a`` against seed ``s`` of ``b`` in the same worlds (a cluster bootstrap over worlds,
    :func:`replicate` on their episodes). ``[(s, [Comparison per metric]), ...]`` over the
    seeds both have, empty with fewer than two in common (or no ``seed`` column). Seed s of
    one member and seed s of another are independent trainings, so the pairing is by world
    only; these differences show whether the seeds agree in direction, which a pooled
    interval (its seed term) cannot with few seeds."""
    if "seed" not in episodes.columns:
        return []
    pol = episodes["policy"]
    seeds = sorted(set(episodes.loc[pol == a, "seed"]) & set(episodes.loc[pol == b, "seed"]))
    if len(seeds) < 2:
        return []
    out = []
    for s in seeds:
        sub = episodes[(episodes["seed"] == s) & pol.isin([a, b])]
        r = replicate(sub, metrics, n_boot=n_boot, seed=seed, bounds=bounds)
        out.append((int(s), [r.compare(m, a, b) for m in metrics]))
    return out


def paired_table(
    episodes: pd.DataFrame,
    baseline: str,
    metrics: Sequence[str] = ("mean", "cvar_0.1", "fall_rate"),
    *,
    n_boot: int = 2000,
    seed: int = 0,
) -> pd.DataFrame:
    """Every policy against ``baseline`` in every scenario, paired (worlds resampled jointly;
    the seed term where a policy has several seeds). One row per (scenario, policy, metric):
    ``difference`` (policy - baseline), ``lo``, ``hi`` (95%), ``verdict``, ``seeds``,
    ``baseline_seeds``, ``worlds``, ``note``. Empty when the baseline is absent."""
    rows = []
    if baseline not in set(episodes["policy"].astype(str)):
        return pd.DataFrame(
            columns=["scenario", "policy", "metric", "difference", "lo", "hi", "verdict"]
        )
    for scen, g in episodes.groupby("scenario", sort=False):
        reps = replicate(g, metrics, n_boot=n_boot, seed=seed)
        for p in reps.policies:
            if p == baseline:
                continue
            for m in metrics:
                c = reps.compare(m, p, baseline)
                rows.append(
                    {
                        "scenario": scen,
                        "policy": p,
                        "metric": m,
                        "difference": c.estimate,
                        "lo": c.lo,
                        "hi": c.hi,
                        "verdict": verdict(c, "lower" if m in SHARES else "higher"),
                        "seeds": c.seeds_a,
                        "baseline_seeds": c.seeds_b,
                        "worlds": c.worlds,
                        "note": c.note,
                    }
                )
    return pd.DataFrame(rows)


def paired_markdown(table: pd.DataFrame, baseline: str) -> str:
    """The paired table as Markdown: one row per (scenario, policy), one column per metric
    with ``difference [lo, hi] verdict``."""
    from riskloco.studies.core.common import markdown_table

    if table.empty:
        return f"_(no {baseline} in these results: no paired comparison)_"
    t = table.assign(
        cell=[
            f"{fmt_ci(d, lo, hi)} {v}"
            for d, lo, hi, v in zip(table["difference"], table["lo"], table["hi"], table["verdict"])
        ]
    )
    wide = t.pivot_table(
        index=["scenario", "policy"], columns="metric", values="cell", aggfunc="first", sort=False
    )
    wide = wide.reindex(columns=list(dict.fromkeys(table["metric"]))).reset_index()
    wide.columns.name = None
    wide = wide.rename(columns={m: f"{m} − {baseline}" for m in dict.fromkeys(table["metric"])})
    return markdown_table(wide)


_T975 = (
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
)  # fmt: skip


def t95(dof: int) -> float:
    """Two-sided 95% Student t quantile (t_0.975) for ``dof`` degrees of freedom: a table
    to 30, the Cornish-Fisher expansion beyond (error < 1e-4); NaN for dof < 1."""
    if dof < 1:
        return float("nan")
    if dof <= len(_T975):
        return _T975[dof - 1]
    z = 1.959963984540054
    return z + (z**3 + z) / (4 * dof) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * dof**2)


def t_interval(x: Sequence[float]) -> tuple[float, float, float]:
    """Mean of independent values (e.g. bandit trials, each its own world) with a Student t
    95% interval: ``(mean, lo, hi)``; NaN bounds with fewer than 2 values."""
    a = np.asarray(x, dtype=np.float64)
    if a.size == 0:
        return float("nan"), float("nan"), float("nan")
    m = float(a.mean())
    if a.size < 2:
        return m, float("nan"), float("nan")
    h = t95(a.size - 1) * float(a.std(ddof=1)) / math.sqrt(a.size)
    return m, m - h, m + h
