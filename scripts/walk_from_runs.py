"""Time to walk read off finished training runs (post hoc), for runs trained from scratch.

For each run folder, every saved checkpoint (``ckpt_XXXXXX.pt``, every ``save_interval``
iterations) is checked with the walking criterion of ``riskloco.studies.core.walk`` (the one
``riskloco bench walk`` uses: 64 x 20 s episodes, full command range, deterministic actions);
the training wall time up to that checkpoint is the sum of the iterations' times in
``metrics.csv`` (batch / steps_per_s). Prints and writes a JSON per run: the first checkpoint
that walks, its env steps and training minutes.

Usage: python scripts/walk_from_runs.py RUN_DIR [RUN_DIR ...] [--out OUT] [--all]
   e.g. python scripts/walk_from_runs.py runs/risk_study/runs/ppo_s0 --out results/time_to_walk
"""

from __future__ import annotations

import argparse
import csv
import re
from pathlib import Path

from riskloco.io import atomic_write_json
from riskloco.rl.checkpoint import load_policy
from riskloco.studies.core.walk import walk_metrics


def iteration_minutes(metrics: Path) -> dict[int, float]:
    """iteration -> cumulative training minutes (from env_steps and steps_per_s)."""
    out, total, prev = {}, 0.0, 0
    with open(metrics) as f:
        for row in csv.DictReader(f):
            it, steps = int(row["iteration"]), int(row["env_steps"])
            total += (steps - prev) / float(row["steps_per_s"])
            prev = steps
            out[it] = total / 60.0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--out", default="results/time_to_walk")
    ap.add_argument(
        "--all",
        action="store_true",
        help="check every checkpoint, not only up to the first that walks",
    )
    a = ap.parse_args()
    Path(a.out).mkdir(parents=True, exist_ok=True)
    for run in map(Path, a.runs):
        minutes = iteration_minutes(run / "metrics.csv")
        ckpts = sorted(run.glob("checkpoints/ckpt_*.pt"))
        rows, first = [], None
        for ck in ckpts:
            it = int(re.findall(r"\d+", ck.name)[0])
            pol = load_policy(ck)
            m = walk_metrics(pol)
            row = {
                "iteration": it,
                "env_steps": None,
                "train_minutes": round(minutes.get(it, float("nan")), 2),
                "tracking_error": round(m.tracking_error, 4),
                "survival": round(m.survival, 4),
                "walks": m.walks,
            }
            rows.append(row)
            print(run.name, ck.name, m.describe(), f"{row['train_minutes']} min", flush=True)
            if m.walks and first is None:
                first = row
                if not a.all:
                    break
        with open(run / "metrics.csv") as f:
            steps_at = {int(r["iteration"]): int(r["env_steps"]) for r in csv.DictReader(f)}
        for r in rows:
            r["env_steps"] = steps_at.get(r["iteration"])
        res = {"run": str(run), "first_walking": first, "checks": rows}
        atomic_write_json(Path(a.out) / f"{run.name}_posthoc.json", res)


if __name__ == "__main__":
    main()
