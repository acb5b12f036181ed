"""Copy trained runs into the package as the shipped policy family (riskloco/policies/).

Usage: python scripts/ship_family.py RUN_DIR:COMMAND [RUN_DIR:COMMAND ...]

For each run folder it copies ``checkpoints/last.pt`` to ``riskloco/policies/<label>.pt`` and
writes ``<label>.json`` beside it (the command that trained it, the resolved config, wall time,
the walking check and the training curve from metrics.csv), then ``MANIFEST.json``.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pandas as pd

from riskloco.doctor import versions
from riskloco.policies import DIR
from riskloco.rl.checkpoint import load_checkpoint, load_policy
from riskloco.studies.core.common import atomic_write_text, family_order
from riskloco.studies.core.evaluate import policy_label
from riskloco.studies.core.walk import walk_metrics


def main(args: list[str]) -> None:
    members = []
    for arg in args:
        run, _, command = arg.partition(":")
        run = Path(run)
        ckpt = run / "checkpoints" / "last.pt"
        pol = load_policy(ckpt)
        label = policy_label(pol)
        stem = "ppo" if label == "PPO" else label.replace("alpha=", "cvar_ppo_a")
        raw = load_checkpoint(ckpt)
        dst = DIR / f"{stem}.pt"
        tmp = dst.with_suffix(".pt.tmp")
        shutil.copyfile(ckpt, tmp)  # the full checkpoint: it can be evaluated, exported or resumed
        tmp.replace(dst)
        m = pd.read_csv(run / "metrics.csv")
        ttw = run / "time_to_walk.json"
        ttw_d = json.loads(ttw.read_text()) if ttw.is_file() else None
        wm = walk_metrics(pol)
        rec = {
            "label": label,
            "algo": pol.algo,
            "alpha": pol.alpha,
            "file": dst.name,
            "command": command,
            "iterations": int(raw["iteration"]),
            "env_steps": int(raw["env_steps"]),
            "train_minutes": float(
                (m["env_steps"].diff().fillna(m["env_steps"].iloc[0]) / m["steps_per_s"]).sum() / 60
            ),
            "walk_check": {
                "tracking_error": wm.tracking_error,
                "survival": wm.survival,
                "walks": wm.walks,
            },
            "time_to_walk": {k: v for k, v in (ttw_d or {}).items() if k != "history"} or None,
            "versions": versions(),
            "config": raw["config"],
            "curve": {
                c: m[c].round(4).tolist()
                for c in ("env_steps", "mean_return", "cvar_return", "mean_length")
            },
        }
        atomic_write_text(DIR / f"{stem}.json", json.dumps(rec, indent=1))
        members.append(
            {
                k: rec[k]
                for k in (
                    "label",
                    "algo",
                    "alpha",
                    "file",
                    "env_steps",
                    "train_minutes",
                    "command",
                    "versions",
                )
            }
        )
        print(f"shipped {label}: {dst} ({dst.stat().st_size / 1e6:.2f} MB); {wm.describe()}")
    order = {lab: i for i, lab in enumerate(family_order([m["label"] for m in members]))}
    members.sort(key=lambda m: order[m["label"]])
    atomic_write_text(DIR / "MANIFEST.json", json.dumps({"members": members}, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
