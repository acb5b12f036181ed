"""Training curves of the shipped family (riskloco/policies/, one seed per member) from the
JSON records beside its checkpoints, mean and CVaR_0.25 of the training episodes' returns.

Usage: python scripts/plot_family_curves.py [OUT]   (default results/family_training_curves;
writes OUT.png and OUT.svg)
"""

from __future__ import annotations

import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from riskloco.policies import DIR, manifest  # noqa: E402
from riskloco.studies.core.common import save_figure  # noqa: E402


def main(out: str = "results/family_training_curves") -> None:
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    members = manifest()
    for m in members:
        rec = json.loads((DIR / m["file"].replace(".pt", ".json")).read_text())
        c = pd.DataFrame(rec["curve"]).dropna()
        for ax, col in zip(axes, ("mean_return", "cvar_return")):
            ax.plot(c["env_steps"], c[col].rolling(10, min_periods=1).mean(), label=m["label"])
    axes[0].set_ylabel("mean episode return (training)")
    axes[1].set_ylabel("CVaR_0.25 of episode returns (training)")
    for ax in axes:
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    steps = max(int(m["env_steps"]) for m in members)
    fig.suptitle(
        f"Shipped family: training curves, one seed each, {steps / 1e6:.0f}M steps "
        "(smoothed over 10 iterations)"
    )
    fig.tight_layout()
    print(save_figure(fig, out))


if __name__ == "__main__":
    main(*sys.argv[1:2])
