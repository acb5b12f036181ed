#!/usr/bin/env bash
# PPO convergence pilot on the 'robust' distribution (issue 31 item 6, docs/risk.md 'The alpha
# study'): seeds 0 and 1 to 40M env steps, a checkpoint every 40 iterations, from a worktree
# pinned at commit 308970b so that later changes cannot change what it trains; resumable: a
# rerun continues each seed from its last.pt. Then, per seed:
#   riskloco study convergence --run runs/pilot/ppo_robust_s0 --out results/alpha_study/pilot/s0
# Usage: scripts/alpha_pilot.sh [WORKTREE] [RUNS]   (defaults: ../riskloco-pilot beside the
# repository, and runs/pilot; started with nohup in the background)
set -u
REPO=$(cd "$(dirname "$0")/.." && pwd)
WT=${1:-$REPO/../riskloco-pilot}
RUNS=${2:-$REPO/runs/pilot}
[ -d "$WT" ] || git -C "$REPO" worktree add --detach "$WT" 308970b
cd "$WT"
export PYTHONPATH=$WT
PY=$REPO/.venv/bin/python
for seed in 0 1; do
  run=$RUNS/ppo_robust_s$seed
  if [ -f "$run/DONE" ]; then continue; fi
  args=(train --algo ppo --seed $seed --steps 40000000 --env.scenario robust --env.num-envs 1024
        --runner.log-dir $RUNS --runner.run-name ppo_robust_s$seed
        --runner.save-interval 40 --runner.no-progress)
  if [ -f "$run/checkpoints/last.pt" ]; then
    args=(train --resume "$run/checkpoints/last.pt" --runner.no-progress)
  fi
  echo "$(date -u +%FT%TZ) start seed $seed: ${args[*]}"
  nice -n 10 $PY -c "import sys; from riskloco.cli import main; sys.argv[0] = 'riskloco'; sys.exit(main())" "${args[@]}"
  rc=$?
  echo "$(date -u +%FT%TZ) end seed $seed rc=$rc"
  if [ $rc -eq 0 ]; then touch "$run/DONE"; else exit $rc; fi
done
