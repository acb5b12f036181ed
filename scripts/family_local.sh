#!/bin/bash
# The local reproduction's family (5 alphas + PPO, 3 seeds, 10M env steps each) trained with
# `riskloco sweep` into the folder `riskloco reproduce --scale local` reads, then the rest of
# the reproduction. Resumable: run it again after an interruption.
set -euo pipefail
cd "$(dirname "$0")/.."
R=${R:-.venv/bin/riskloco}
$R sweep --algos ppo,cvar-ppo --alphas 0.05 0.1 0.25 0.5 0.75 --seeds 3 --steps 10000000 \
    --num-envs 1024 --root results/reproduce_local/runs/family
$R reproduce --scale local
