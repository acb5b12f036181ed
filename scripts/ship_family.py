"""Copy trained runs into the package as the shipped policy family (riskloco/policies/).

Usage: python scripts/ship_family.py SRC[@A,B,...]:COMMAND [SRC[@A,B,...]:COMMAND ...]

SRC is a run folder (its ``checkpoints/last.pt`` is shipped whole: it can be evaluated,
exported or resumed) or a study's records folder (its ``policy.pt``, weights and normalisers).
An alpha-conditioned network is shipped once, as ``alpha_dppo.pt``, with one member per level
given after ``@`` (``"conditioned": true``, so the commands bind it as ``FILE@ALPHA``); it
needs levels, and a plain checkpoint takes none. For each file it writes ``<stem>.json``
beside it (the command that trained it, the resolved config, wall time, the walking check of
each level and the training curve from metrics.csv), then ``MANIFEST.json`` of exactly the
members given (a conditioned network's levels first, alpha ascending, then family order); files of the old family that no member names are removed.

The alpha study's family, if its decision ships it (docs/risk.md, amendment 5):

    python scripts/ship_family.py \\
      results/alpha_study/records/alpha-dppo_robust_s0@0.05,0.1,0.25,0.5,1:"riskloco study alpha ..." \\
      results/alpha_study/records/ppo_robust_s0:"riskloco study alpha ..."
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd

from riskloco.doctor import versions
from riskloco.io import atomic_write_bytes
from riskloco.policies import DIR
from riskloco.rl.checkpoint import alpha_conditioned, load_checkpoint, load_policy
from riskloco.studies.core.common import atomic_write_text, family_order
from riskloco.studies.core.evaluate import policy_label
from riskloco.studies.core.walk import walk_metrics

MEMBER_KEYS = ("label", "algo", "alpha", "file", "env_steps", "train_minutes", "command",
               "versions")  # fmt: skip


def parse(arg: str) -> tuple[Path, Path, list[float], str]:
    """``SRC[@A,B]:COMMAND`` -> (the source folder, its checkpoint file, its levels (empty: a
    plain one), the command)."""
    spec, _, command = arg.partition(":")
    src, _, tail = spec.partition("@")
    levels = [float(a) for a in tail.split(",") if a.strip()] if tail else []
    bad = [a for a in levels if not 0.0 < a <= 1.0]
    if bad:
        raise SystemExit(f"{arg}: every level after '@' must be in (0, 1], got {bad}")
    run = Path(src)
    ckpt = next((p for p in (run / "checkpoints" / "last.pt", run / "policy.pt") if p.is_file()),
                None)  # fmt: skip
    if ckpt is None:
        raise SystemExit(f"{src}: neither checkpoints/last.pt (a run) nor policy.pt (records)")
    return run, ckpt, levels, command


def ship(src: Path, ckpt: Path, levels: list[float], command: str) -> list[dict]:
    """Copy one checkpoint into the package and describe it from its source folder's
    metrics.csv (and time_to_walk.json, if any); its MANIFEST members."""
    raw = load_checkpoint(ckpt)
    conditioned = alpha_conditioned(raw)
    if conditioned != bool(levels):
        need = "needs levels (SRC@0.05,0.25,1)" if conditioned else "takes no levels"
        raise SystemExit(f"{ckpt}: an {'alpha-conditioned' if conditioned else 'plain'} "
                         f"checkpoint {need}")  # fmt: skip
    specs = [f"{ckpt}@{a:g}" for a in levels] or [str(ckpt)]
    pols = [load_policy(s) for s in specs]
    labels = [policy_label(p) for p in pols]
    if conditioned:
        stem = raw["config"]["algo"].replace("-", "_")
    else:
        stem = "ppo" if labels[0] == "PPO" else labels[0].replace("alpha=", "cvar_ppo_a")
    dst = atomic_write_bytes(DIR / f"{stem}.pt", ckpt.read_bytes())
    m = pd.read_csv(src / "metrics.csv")
    ttw = src / "time_to_walk.json"
    ttw_d = json.loads(ttw.read_text()) if ttw.is_file() else None
    minutes = float(
        (m["env_steps"].diff().fillna(m["env_steps"].iloc[0]) / m["steps_per_s"]).sum() / 60
    )
    walks = {}
    for lab, pol in zip(labels, pols, strict=True):
        wm = walk_metrics(pol)
        walks[lab] = {"tracking_error": wm.tracking_error, "survival": wm.survival,
                      "walks": wm.walks}  # fmt: skip
        print(f"shipped {lab}: {dst} ({dst.stat().st_size / 1e6:.2f} MB); {wm.describe()}")
    rec = {
        **(
            {"labels": labels, "levels": levels}
            if conditioned
            else {"label": labels[0], "alpha": float(pols[0].alpha)}
        ),  # fmt: skip
        "algo": raw["config"]["algo"],
        "file": dst.name,
        "command": command,
        "iterations": int(raw["iteration"]),
        "env_steps": int(raw["env_steps"]),
        "train_minutes": minutes,
        "walk_check": walks if conditioned else walks[labels[0]],
        "time_to_walk": {k: v for k, v in (ttw_d or {}).items() if k != "history"} or None,
        "versions": versions(),
        "config": raw["config"],
        "curve": {
            c: m[c].round(4).tolist()
            for c in ("env_steps", "mean_return", "cvar_return", "mean_length")
            if c in m
        },  # fmt: skip
    }
    atomic_write_text(DIR / f"{stem}.json", json.dumps(rec, indent=1))
    members = []
    for lab, pol in zip(labels, pols, strict=True):
        row = {**rec, "label": lab, "algo": pol.algo, "alpha": float(pol.alpha)}
        members.append({k: row[k] for k in MEMBER_KEYS} | ({"conditioned": True}
                                                           if conditioned else {}))  # fmt: skip
    return members


def main(args: list[str]) -> None:
    if not args:
        raise SystemExit(__doc__)
    members = [m for arg in args for m in ship(*parse(arg))]
    order = {lab: i for i, lab in enumerate(family_order([m["label"] for m in members]))}
    # a conditioned network's levels first, alpha ascending; then the others in family order
    members.sort(key=lambda m: (0, m["alpha"]) if m.get("conditioned") else (1, order[m["label"]]))
    atomic_write_text(DIR / "MANIFEST.json", json.dumps({"members": members}, indent=1))
    named = {m["file"] for m in members}
    for old in sorted(DIR.glob("*.pt")):
        if old.name not in named:
            old.unlink()
            old.with_suffix(".json").unlink(missing_ok=True)
            print(f"removed {old.name} (not in the new family)")


if __name__ == "__main__":
    main(sys.argv[1:])
