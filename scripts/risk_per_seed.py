"""Per-run (per-seed) mean, CVaR_0.1 and fall rate of the dose-response study's final policies,
from the study's episode CSV (``riskloco study risk`` writes it). The study's own tables pool
the seeds with a t term across them; this shows whether the seeds agree in direction.

Usage: python scripts/risk_per_seed.py STUDY/risk_episodes.csv OUT.csv
   e.g. python scripts/risk_per_seed.py runs/risk_study/risk_episodes.csv results/risk_study/risk_per_seed.csv
"""

from __future__ import annotations

import sys

import pandas as pd

from riskloco.io import atomic_write_text
from riskloco.rl.risk import cvar


def main(src: str, dst: str) -> None:
    import torch

    df = pd.read_csv(src)
    rows = []
    for (cond, run), g in df.groupby(["condition", "run"], sort=True):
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
    out = pd.DataFrame(rows)
    atomic_write_text(dst, out.to_csv(index=False))
    print(out.to_string(index=False))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    main(sys.argv[1], sys.argv[2])
