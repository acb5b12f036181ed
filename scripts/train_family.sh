#!/usr/bin/env bash
# How the shipped family was trained on the 2-core machine (one run after another; each
# uses both cores). PPO and CVaR-PPO alpha=0.25 come from the time-to-walk benchmark (the same
# Runner and TrainConfig as `riskloco train`, with a walking check every 1M env steps);
# alpha=0.05 is trained with `riskloco train` for the env steps PPO needed.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
STEPS=${STEPS:-8000000}
$BIN/riskloco bench walk --algo ppo --max-minutes 35
$BIN/riskloco bench walk --algo cvar-ppo --max-minutes 35
$BIN/riskloco train --algo cvar-ppo --alpha 0.05 --steps "$STEPS" --env.num-envs 1024 \
  --runner.log-dir runs/family --runner.run-name cvar-ppo_a0.05_s0 --runner.no-progress
