"""Bandit benchmark: regret on synthetic arms and decision cost per step:
``riskloco bench bandit``.

    riskloco bench bandit                                 # print the tables
    riskloco bench bandit --write-docs docs/bandits.md    # also update the docs' table

Every bandit runs the same problems at the same horizons; trials run as the worlds of one
batched bandit; regret is mean +- std over trials. Returns are block returns, R estimated.

* stationary (K = 6, the policy family's size): Gaussian arms, means 0.4, 0.5, ..., 0.9,
  sd 0.15; the paper's Eq. (problem2), ``H * mu* - sum_e X_e`` on the realised returns.
* switching, K = 6: the same arms; half-way the best arm (0.9) drops to 0.3, so arm 4 (0.8)
  becomes best. Dynamic regret ``sum_e (mu*_e - X_e)`` with the best mean of each phase.
* switching, K = 2: arm 0 0.9 -> 0.1 half-way, arm 1 0.5 throughout, sd 0.1, clipped to
  [0, 1] (the case the sliding window is built for: few, well separated arms).
* risky-vs-safe (K = 6): arm 0 has the highest mean (1.1) but a heavy lower tail (30 % of
  blocks at -2); arms 1-5 are safe Gaussians with means 0.4 ... 0.8. Reported: share of the
  last 20 % of pulls on the arm with the best CVaR_0.25 (arm 5).

Decision cost: one ``select`` + one ``update`` (K = 6) after a history of ``--history``
pulls, for a scalar bandit and for a batched one over M = 1000 worlds.
"""

from __future__ import annotations

import platform
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

import riskloco.bandit as rb
from riskloco.domains import SEED, Each, Int, Maybe
from riskloco.io import atomic_write_text
from riskloco.limits import check_memory
from riskloco.paths import InputFile

START, END = "<!-- bench:start -->", "<!-- bench:end -->"


__all__ = ["BanditBenchConfig", "bench_bandit"]


@dataclass(frozen=True)
class BanditBenchConfig:
    """Sizes of the bandit benchmark."""

    trials: Annotated[int, Int(2, 10**6)] = 200
    """independent trials per problem"""
    horizons: Annotated[tuple[int, ...], Each(Int(10, 10**7))] = (500, 2000)
    """pulls (blocks); 500 blocks of T = 10 steps = the paper's 5000 control steps"""
    worlds: Annotated[int, Int(1, 10**7)] = 1000
    """M for the batched decision-cost measurement"""
    history: Annotated[int, Int(0, 10**7)] = 500
    """pulls made before the decision cost is timed"""
    timing_reps: Annotated[int, Int(1, 10**6)] = 300
    """timed select+update calls"""
    seed: Annotated[int, SEED] = 0
    """seed of the synthetic returns."""
    write_docs: Annotated[str | None, Maybe(InputFile(suffixes=(".md",)))] = None
    """a Markdown file (docs/bandits.md in a source checkout) whose table between the bench
    markers is replaced by the new one."""

    def cross_checks(self, flag) -> None:
        """The arrays fit in memory: the regret runs hold (trials x horizon) returns and
        choices per bandit, the decision cost (timing_reps x worlds) returns and a window of
        up to 1000 pulls per world."""
        regret = 8.0 * self.trials * max(self.horizons, default=0) * 8
        cost = 8.0 * self.worlds * (self.timing_reps + 1000 + 4 * len(MEANS))
        check_memory(
            f"{flag('trials')}, {flag('horizons')}, {flag('worlds')}, {flag('timing_reps')}",
            regret + cost,
        )


CONFIGS: list[tuple[str, str, dict]] = [
    ("eb-ucb", "eb-ucb", {}),
    ("ucb1", "ucb1", {}),
    ("thompson", "thompson", {"seed": 0}),
    ("sw-eb-ucb (W=300)", "sw-eb-ucb", {"window": 300}),
    ("sw-eb-ucb (W=1000)", "sw-eb-ucb", {"window": 1000}),
    ("cvar-ucb (alpha=0.25)", "cvar-ucb", {"alpha": 0.25}),
]

SD = 0.15
MEANS = np.array([0.4, 0.5, 0.6, 0.7, 0.8, 0.9])
MEANS_AFTER = np.array([0.4, 0.5, 0.6, 0.7, 0.8, 0.3])
# risky-vs-safe: arm 0 = 0.7 x N(RISKY_HIGH, sd) + 0.3 x (-2): mean 1.1, CVaR_0.25 = -2;
# arms 1..5 = N(0.4 .. 0.8, sd): the best CVaR_0.25 is arm 5's (about 0.61)
SAFE_MEANS = np.array([0.0, 0.4, 0.5, 0.6, 0.7, 0.8])
RISKY_HIGH = (1.1 + 0.3 * 2.0) / 0.7


def run(name, params, k, m, horizon, sampler, seed):
    """Run one batched bandit; returns arms [H, M] and returns [H, M]."""
    b = rb.make_batched(name, k, m, **params)
    rng = np.random.default_rng(seed)
    arms_log = np.empty((horizon, m), dtype=np.int64)
    x_log = np.empty((horizon, m))
    for t in range(horizon):
        a = b.select()
        x = sampler(a, t, rng)
        b.update(a, x)
        arms_log[t], x_log[t] = a, x
    return arms_log, x_log


def stationary(a, t, rng):
    return rng.normal(MEANS[a], SD)


def switching6(horizon):
    def sampler(a, t, rng):
        return rng.normal((MEANS if t < horizon // 2 else MEANS_AFTER)[a], SD)

    return sampler


def switching2(horizon):
    def sampler(a, t, rng):
        mu = np.where(a == 0, 0.9 if t < horizon // 2 else 0.1, 0.5)
        return np.clip(rng.normal(mu, 0.1), 0.0, 1.0)

    return sampler


def risky_vs_safe(a, t, rng):
    safe = rng.normal(SAFE_MEANS[a], SD)
    risky = np.where(rng.random(a.shape) < 0.3, -2.0, rng.normal(RISKY_HIGH, SD, a.shape))
    return np.where(a == 0, risky, safe)


def fmt(x: np.ndarray) -> str:
    return f"{x.mean():.1f} ± {x.std(ddof=1):.1f}"


def regret_table(args: BanditBenchConfig) -> list[str]:
    h_short, h_long = min(args.horizons), max(args.horizons)
    half = h_long // 2
    rows = [
        f"| bandit | stationary R({h_short}) | stationary R({h_long}) "
        f"| switching K=6 R({h_long}) | switching K=2 R({h_long}) "
        "| risky-vs-safe: share on CVaR-best arm |",
        "|---|---|---|---|---|---|",
    ]
    m, seed = args.trials, args.seed
    for label, name, params in CONFIGS:
        t0 = time.perf_counter()
        _, x = run(name, params, 6, m, h_long, stationary, seed)
        reg = np.arange(1, h_long + 1)[:, None] * MEANS.max() - np.cumsum(x, axis=0)
        _, x6 = run(name, params, 6, m, h_long, switching6(h_long), seed + 1)
        dyn6 = half * 0.9 + (h_long - half) * 0.8 - x6.sum(axis=0)
        _, x2 = run(name, params, 2, m, h_long, switching2(h_long), seed + 2)
        dyn2 = half * 0.9 + (h_long - half) * 0.5 - x2.sum(axis=0)
        arms_r, _ = run(name, params, 6, m, half, risky_vs_safe, seed + 3)
        share = (arms_r[-half // 5 :] == 5).mean()
        rows.append(
            f"| {label} | {fmt(reg[h_short - 1])} | {fmt(reg[-1])} | {fmt(dyn6)} "
            f"| {fmt(dyn2)} | {share:.2f} |"
        )
        print(rows[-1], f"({time.perf_counter() - t0:.1f} s)", flush=True)
    return rows


def timing_table(args: BanditBenchConfig) -> list[str]:
    rows = [
        f"| bandit | scalar: µs per decision | batched, M = {args.worlds}: ms per call "
        f"| batched: µs per world-decision |",
        "|---|---|---|---|",
    ]
    k = len(MEANS)
    for label, name, params in CONFIGS:
        rng = np.random.default_rng(args.seed)
        s = rb.make(name, k, **params)
        for _ in range(args.history):
            a = s.select()
            s.update(a, float(rng.normal(MEANS[a], SD)))
        xs = rng.normal(0.6, SD, args.timing_reps * 2)
        t0 = time.perf_counter()
        for i in range(args.timing_reps * 2):
            a = s.select()
            s.update(a, float(xs[i]))
        scalar_us = (time.perf_counter() - t0) / (args.timing_reps * 2) * 1e6

        b = rb.make_batched(name, k, args.worlds, **params)
        for _ in range(args.history):
            a = b.select()
            b.update(a, rng.normal(MEANS[a], SD))
        xb = rng.normal(0.6, SD, (args.timing_reps, args.worlds))
        t0 = time.perf_counter()
        for i in range(args.timing_reps):
            a = b.select()
            b.update(a, xb[i])
        call_s = (time.perf_counter() - t0) / args.timing_reps
        rows.append(
            f"| {label} | {scalar_us:.0f} | {call_s * 1e3:.2f} | {call_s / args.worlds * 1e6:.2f} |"
        )
        print(rows[-1], flush=True)
    return rows


def bench_bandit(args: Annotated[BanditBenchConfig, tyro.conf.arg(name="")]) -> str:
    """Regret of every bandit on synthetic problems and its decision cost; returns the
    Markdown tables (also printed)."""
    if args.trials < 2 or args.worlds < 1 or args.history < 0 or args.timing_reps < 1:
        raise ValueError(
            "need --trials >= 2, --worlds >= 1, --history >= 0 and --timing-reps >= 1, got "
            f"{args.trials}, {args.worlds}, {args.history}, {args.timing_reps}"
        )
    if not args.horizons or min(args.horizons) < 10:
        raise ValueError(f"--horizons must be integers >= 10, got {args.horizons}")
    docs = None
    if args.write_docs is not None:
        docs = Path(args.write_docs)
        if not docs.is_file():
            raise ValueError(f"--write-docs {docs}: file not found (give docs/bandits.md)")
        if START not in docs.read_text() or END not in docs.read_text():
            raise ValueError(f"--write-docs {docs} lacks the {START} / {END} markers")
    print(f"regret: {args.trials} trials, horizons {args.horizons}", flush=True)
    reg = regret_table(args)
    print(f"\ndecision cost after {args.history} pulls, K = {len(MEANS)}", flush=True)
    tim = timing_table(args)
    machine = f"{platform.processor() or platform.machine()}, numpy {np.__version__}"
    text = "\n".join(
        [
            f"Regret (mean ± std over {args.trials} trials; "
            f"`riskloco bench bandit`, seed {args.seed}):",
            "",
            *reg,
            "",
            f"Decision cost (select + update, K = {len(MEANS)}, after {args.history} pulls; "
            f"{machine}; 2 shared CPU cores):",
            "",
            *tim,
        ]
    )
    if docs is not None:
        doc = docs.read_text()
        new = re.sub(
            re.escape(START) + ".*?" + re.escape(END),
            lambda _: f"{START}\n{text}\n{END}",
            doc,
            flags=re.S,
        )
        atomic_write_text(docs, new)
        print(f"\nwrote the tables into {docs}")
    return text
