#!/bin/bash
# Ship seed 0 of every member of the local family (results/reproduce_local/runs/family) into
# riskloco/policies/, with the history of each run in its command string.
set -euo pipefail
cd "$(dirname "$0")/.."
F=results/reproduce_local/runs/family
SWEEP="riskloco sweep --algos ppo,cvar-ppo --alphas 0.05 0.1 0.25 0.5 0.75 --seeds 2 --steps 10000000 --num-envs 1024 --root $F (scripts/family_local.sh)"
OLD="iterations 1-326 (8M steps) trained for the #11 dose-response study (scripts/risk_study_*.sh, commit 53d43a9, same physics and, as shown line-identical, the same training code), continued to 10M steps by"
WARM="the first 150 iterations are ppo_a1_s0's (the shared lambda warm-up, docs/risk.md)"
.venv/bin/python scripts/ship_family.py \
  "$F/cvar-ppo_a0.05_s0:$OLD $SWEEP; $WARM" \
  "$F/cvar-ppo_a0.1_s0:$SWEEP; $WARM (started by scripts/warm_start_cvar.py and riskloco train --resume to iteration 250, then continued by the sweep)" \
  "$F/cvar-ppo_a0.25_s0:$OLD $SWEEP; $WARM" \
  "$F/cvar-ppo_a0.5_s0:$SWEEP; $WARM" \
  "$F/cvar-ppo_a0.75_s0:$SWEEP; $WARM" \
  "$F/ppo_a1_s0:$OLD $SWEEP"
