"""Paired comparison of two policies evaluated in the same worlds by two `riskloco evaluate`
runs (same --scenarios, --protocol and --seed): per scenario, B minus A in mean return,
CVaR_0.1 and fall rate with 95% intervals (worlds resampled jointly), and a verdict; then the
fall rate split by time since the spawn (the first 1 s of an episode, and after it).

Usage:
    python scripts/compare_policies.py A_DIR B_DIR --names A B [--out OUT.md]

A_DIR and B_DIR are `riskloco evaluate --out` folders (their episodes.csv). Use it where the
two policies share a label (two PPO runs, say), which one `riskloco evaluate` run would merge.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from riskloco.io import atomic_write_text
from riskloco.studies.core.stats import paired_markdown, paired_table

SPAWN_STEPS = 50  # 1 s at the 50 Hz control rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", help="baseline: a `riskloco evaluate --out` folder")
    ap.add_argument("b", help="the other policy's `riskloco evaluate --out` folder")
    ap.add_argument("--names", nargs=2, default=("A", "B"), help="labels for A and B")
    ap.add_argument("--out", default=None, help="write the Markdown table here too")
    a = ap.parse_args()
    frames = []
    for folder, name in zip((a.a, a.b), a.names):
        f = Path(folder) / "episodes.csv"
        if not f.is_file() and f.with_suffix(".csv.gz").is_file():
            f = f.with_suffix(".csv.gz")  # a committed, gzipped table
        if not f.is_file():
            raise SystemExit(
                f"compare_policies: {f} not found (a `riskloco evaluate --out` folder?)"
            )
        frames.append(pd.read_csv(f).assign(policy=name))
    eps = pd.concat(frames, ignore_index=True)
    worlds = [set(zip(fr["scenario"], fr["world"])) for fr in frames]
    if worlds[0] != worlds[1]:
        raise SystemExit("compare_policies: the two evaluations did not run the same worlds")
    table = paired_table(eps, a.names[0], ["mean", "cvar_0.1", "fall_rate"], n_boot=2000)
    # falls split by time since the spawn: in the first second of an episode (over every
    # episode), and after it (over the episodes that lived past it)
    fell = eps["terminated"].astype(bool)
    early = eps.assign(
        scenario=eps["scenario"] + ", first 1 s", terminated=fell & (eps["length"] <= SPAWN_STEPS)
    )
    late = eps[eps["length"] > SPAWN_STEPS].assign(scenario=lambda d: d["scenario"] + ", after 1 s")
    split = paired_table(pd.concat([early, late]), a.names[0], ["fall_rate"], n_boot=2000)
    text = (
        f"{a.names[1]} minus {a.names[0]}, paired over the same worlds (95% intervals):\n\n"
        + paired_markdown(table, a.names[0])
        + f"\n\nFalls by time since the spawn (first {SPAWN_STEPS} control steps = 1 s: over "
        "every episode; after: over the episodes that lived past 1 s):\n\n"
        + paired_markdown(split, a.names[0])
        + "\n"
    )
    print(text)
    if a.out:
        atomic_write_text(a.out, text)


if __name__ == "__main__":
    main()
