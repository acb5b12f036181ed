"""The walking criterion's tracking error by the old and the new rule, in one rollout.

Until 2026-12-23 ``walk_metrics`` scored each step with ``env.commands`` and ``env.frame``
read after the step: at a step where a command was resampled it scored the velocity against
the next command, and at a world's last step (every episode times out there) it scored the
respawned world's first frame against its new command. It now reads ``info["walk"]``, the
step's own tracking error against the command the policy saw. This script evaluates each
checkpoint once and accumulates both, so the change is measured on the same episodes; the
``walks`` decision and the survival do not depend on the rule.

Usage: python scripts/walk_rule_change.py CKPT [CKPT ...] --out results/go1/walk_checks.json
   e.g. python scripts/walk_rule_change.py RUN/checkpoints/ckpt_000{320,360,400,480,560,640,652}.pt --out results/go1/walk_checks.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from riskloco.envs.velocity import VelocityEnv
from riskloco.io import atomic_write_json
from riskloco.rl.checkpoint import load_checkpoint, load_policy
from riskloco.studies.core.walk import walk_metrics


def both_rules(ckpt: Path) -> dict:
    """walk_metrics of ``ckpt`` (the new rule) and, from the same episodes, the old rule's
    tracking error."""
    old_err, terms = [], []
    real_step = VelocityEnv.step

    def step(self, actions):
        out = real_step(self, actions)
        f = self.frame  # after the step: resampled commands, respawned worlds
        old_err.append(torch.norm(self.commands[:, :2] - f.base_lin_vel_b[:, :2], dim=1))
        terms.append(out[3].clone())
        return out

    VelocityEnv.step = step
    try:
        m = walk_metrics(load_policy(ckpt))
    finally:
        VelocityEnv.step = real_step
    err, term = torch.stack(old_err).double(), torch.stack(terms)
    alive_before = torch.cat([torch.ones_like(term[:1]), ~term[:-1]]).cumprod(0).bool()
    live = alive_before & ~term
    old = float((err * live).sum() / live.sum().clamp(min=1))
    meta = load_checkpoint(ckpt)
    return {
        "checkpoint": ckpt.name,
        "iteration": int(meta.get("iteration", -1)),
        "env_steps": int(meta.get("env_steps", -1)),
        "tracking_error": m.tracking_error,
        "tracking_error_old_rule": old,
        "survival": m.survival,
        "return": m.mean_return,
        "walks": m.walks,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    rows = []
    for ck in a.checkpoints:
        r = both_rules(ck)
        rows.append(r)
        print(
            f"{ck.name}: tracking error {r['tracking_error']:.4f} m/s (old rule "
            f"{r['tracking_error_old_rule']:.4f}), survival {r['survival']:.1%}, "
            f"{'WALKS' if r['walks'] else 'does not walk'}",
            flush=True,
        )
    atomic_write_json(a.out, rows)


if __name__ == "__main__":
    main()
