#!/usr/bin/env bash
# The alpha study of issue 31 (docs/risk.md, "The alpha study"), end to end and resumable.
#  1. restore: finished runs from results/alpha_study/records (their final policy and records),
#     an unfinished one from results/alpha_study/resume/study_<run> (its full checkpoint),
#     for each run the runs folder does not hold yet (a fresh machine);
#  2. train: every run not finished at 25M steps, on the trainer of commit a48fd31 (a worktree
#     pinned there, so later changes cannot change what it trains), records and each run's
#     final policy copied to results/alpha_study/records as it finishes;
#  3. convergence (amendment 2): each PPO run's checkpoints, on this checkout;
#  4. the reading: the same `riskloco study alpha` on this checkout, which finds every run
#     finished, evaluates the 20 policies (cached per policy) and writes the report.
# Usage: scripts/alpha_study.sh [WORKTREE] [RUNS]   (defaults: ../riskloco-study beside the
# repository, and runs/alpha_study); start it with nohup in the background. Steps 3 and 4 run
# only when all ten runs are finished.
set -eu
REPO=$(cd "$(dirname "$0")/.." && pwd)
WT=${1:-$REPO/../riskloco-study}
OUT=${2:-$REPO/runs/alpha_study}
REC=$REPO/results/alpha_study/records
PY=${PY:-$REPO/.venv/bin/python}  # the interpreter (override for a dry run)
ARGS=(study alpha --out "$OUT" --seeds 5 --steps 25000000 --records "$REC" --no-progress)
riskloco() { "$PY" -c "import sys; from riskloco.cli import main; sys.argv[0] = 'riskloco'; sys.exit(main())" "$@"; }

R=$OUT/runs
for run in "$REC"/*/; do
  [ -d "$run" ] || continue
  n=$(basename "$run")
  [ -f "$R/$n/DONE" ] && continue
  mkdir -p "$R/$n/checkpoints"
  cp "$run"/config.json "$run"/metrics.csv "$run"/DONE "$R/$n/"
  cp "$run/policy.pt" "$R/$n/checkpoints/last.pt"
  echo "restored finished run $n from $run"
done
for run in "$REPO"/results/alpha_study/resume/study_*/; do
  [ -d "$run" ] || continue
  n=$(basename "$run"); n=${n#study_}
  [ -f "$R/$n/checkpoints/last.pt" ] && continue
  mkdir -p "$R/$n/checkpoints"
  cp "$run"/config.json "$run"/metrics.csv "$R/$n/"
  cp "$run/last.pt" "$R/$n/checkpoints/"
  echo "restored unfinished run $n from $run"
done

[ -d "$WT" ] || git -C "$REPO" worktree add --detach "$WT" a48fd31
echo "$(date -u +%FT%TZ) training on $(git -C "$WT" rev-parse --short HEAD)"
(cd "$WT" && PYTHONPATH=$WT nice -n 10 "$PY" -c \
  "import sys; from riskloco.cli import main; sys.argv[0] = 'riskloco'; sys.exit(main())" "${ARGS[@]}")

done_runs=$(ls "$R"/*/DONE 2>/dev/null | wc -l)
if [ "$done_runs" -lt 10 ]; then
  echo "$(date -u +%FT%TZ) $done_runs of 10 runs finished: rerun this script to go on"; exit 0
fi
for s in 0 1 2 3 4; do
  if ls "$R/ppo_robust_s$s"/checkpoints/ckpt_*.pt > /dev/null 2>&1; then
    nice -n 10 riskloco study convergence --run "$R/ppo_robust_s$s" --worlds 128 \
      --out "$REPO/results/alpha_study/convergence/ppo_robust_s$s"
  else  # restored from its records: the committed curve is the one there is
    echo "ppo_robust_s$s: no numbered checkpoints here; its committed convergence is kept"
  fi
done
echo "$(date -u +%FT%TZ) reading the study on $(git -C "$REPO" rev-parse --short HEAD)"
nice -n 10 riskloco "${ARGS[@]}"
