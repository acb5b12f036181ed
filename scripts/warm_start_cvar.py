"""Start a CVaR-PPO run from a PPO run's checkpoint at the end of lambda's warm-up, by hand
(``riskloco sweep`` and ``riskloco study risk`` do this themselves: ``riskloco.sweep.warm_start``).

CVaR-PPO holds lambda at 0 for its first W iterations and restarts its risk state when they
end, so a CVaR-PPO run is its seed's PPO run continued as CVaR-PPO from iteration W
(docs/risk.md). The new run's checkpoint is the PPO checkpoint with the CVaR-PPO config at the
member's alpha (warm-up W = the checkpoint's iteration) and a fresh risk state; ``riskloco
train --resume <new>/checkpoints/last.pt --steps N`` then trains it on. The #11 dose-response
runs were made this way.

    python scripts/warm_start_cvar.py runs/risk_study/runs/ppo_s0/checkpoints/ckpt_000150.pt \\
        runs/risk_study/runs/cvar-ppo_a0.25_s0 --alpha 0.25
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from riskloco.rl.checkpoint import load_checkpoint
from riskloco.rl.config import config_from_dict
from riskloco.sweep import warm_start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ppo_checkpoint")
    ap.add_argument("run_dir")
    ap.add_argument("--alpha", type=float, required=True)
    a = ap.parse_args()
    if not 0.0 < a.alpha < 1.0:
        raise SystemExit(f"--alpha must be in (0, 1), got {a.alpha}")
    ck = load_checkpoint(a.ppo_checkpoint)
    if ck["algo"] != "ppo":
        raise SystemExit(f"{a.ppo_checkpoint}: expected a PPO checkpoint, got algo={ck['algo']!r}")
    ppo = config_from_dict(ck["config"])
    run = Path(a.run_dir)
    lag = replace(ppo.risk.lagrangian, lam_warmup_iters=int(ck["iteration"]))
    cfg = replace(
        ppo,
        algo="cvar-ppo",
        risk=replace(ppo.risk, alpha=a.alpha, lagrangian=lag),
        runner=replace(
            ppo.runner, log_dir=str(run.parent.resolve()), run_name=run.name, resume=None
        ),
    )
    try:
        last = warm_start(a.ppo_checkpoint, cfg)
    except ValueError as e:
        raise SystemExit(str(e)) from None
    print(f"{run}: cvar-ppo alpha {a.alpha} from {a.ppo_checkpoint} at iteration {ck['iteration']}")
    print(f"train on with: riskloco train --resume {last} --steps N")


if __name__ == "__main__":
    main()
