#!/usr/bin/env bash
# The alpha study of issue 31 (docs/risk.md, "The alpha study"), end to end and resumable.
#  1. restore: finished runs from results/alpha_study/records (their final policy and records),
#     an unfinished one from results/alpha_study/resume/study_<run> (its full checkpoint and
#     its training curves so far), for each run the runs folder does not hold yet (a fresh
#     machine);
#  2. train, and only train: every run not finished at 25M steps, by the training step of
#     commit a48fd31 (`train_all`, in a worktree pinned there, so later changes cannot change
#     what it trains); then each finished run's records and final policy kept in
#     results/alpha_study/records by this checkout (`keep_records`);
#  3. convergence (amendments 2 and 4): each run's checkpoints (alpha-DPPO at alpha 0.05 and
#     1), on this checkout; a run resumed here from its committed checkpoint keeps the rows of
#     its committed curve for the checkpoints it no longer has;
#  4. the reading (amendment 3): `riskloco study alpha` on this checkout, which finds every run
#     finished, evaluates the 20 policies (cached per policy) and writes the report.
# Usage: scripts/alpha_study.sh [WORKTREE] [RUNS]   (defaults: ../riskloco-study beside the
# repository, and runs/alpha_study); start it with nohup in the background. Steps 3 and 4 run
# only when all ten runs are finished.
set -eu
PIN=a48fd31
STEPS=25000000
REPO=$(cd "$(dirname "$0")/.." && pwd)
abs() { mkdir -p "$1" && (cd "$1" && pwd); }
WT=${1:-$REPO/../riskloco-study}
OUT=$(abs "${2:-$REPO/runs/alpha_study}")
REC=$REPO/results/alpha_study/records
PY=${PY:-$REPO/.venv/bin/python}  # the interpreter (override for a dry run)
riskloco() { (cd "$REPO" && nice -n 10 "$PY" -c "import sys; from riskloco.cli import main; sys.argv[0] = 'riskloco'; sys.exit(main())" "$@"); }

R=$OUT/runs
for run in "$REC"/*/; do
  [ -d "$run" ] || continue
  n=$(basename "$run")
  [ -f "$R/$n/DONE" ] && continue
  mkdir -p "$R/$n/checkpoints"
  cp "$run"/config.json "$run"/metrics.csv "$run"/DONE "$R/$n/"
  cp "$run/policy.pt" "$R/$n/checkpoints/last.pt"
  [ -f "$run/alpha_bins.csv.gz" ] && cp "$run/alpha_bins.csv.gz" "$R/$n/"
  echo "restored finished run $n from $run"
done
for run in "$REPO"/results/alpha_study/resume/study_*/; do
  [ -d "$run" ] || continue
  n=$(basename "$run"); n=${n#study_}
  [ -f "$R/$n/checkpoints/last.pt" ] && continue
  mkdir -p "$R/$n/checkpoints"
  cp "$run"/config.json "$run"/metrics.csv "$R/$n/"
  cp "$run/last.pt" "$R/$n/checkpoints/"
  [ -f "$run/alpha_bins.csv.gz" ] && cp "$run/alpha_bins.csv.gz" "$R/$n/"  # the curves so far
  echo "restored unfinished run $n from $run"
done

[ -d "$WT" ] || git -C "$REPO" worktree add --detach "$WT" "$PIN"
WT=$(cd "$WT" && pwd)
if [ "$(git -C "$WT" rev-parse HEAD)" != "$(git -C "$REPO" rev-parse "$PIN^{commit}")" ]; then
  echo "$WT is not at $PIN: the study trains only on $PIN's trainer" >&2; exit 2
fi
echo "$(date -u +%FT%TZ) training on $PIN ($WT)"
(cd "$WT" && PYTHONPATH=$WT nice -n 10 "$PY" -c "
from pathlib import Path
from riskloco.studies.alpha_study import train_all
from riskloco.studies.core.configs import AlphaStudy
cfg = AlphaStudy(out='$OUT', seeds=5, steps=$STEPS, progress=False)
train_all(cfg, Path('$R'), None)")
# the finished runs' records, by this checkout (a record already there is left as it is)
(cd "$REPO" && "$PY" -c "
from pathlib import Path
from riskloco.studies.alpha_study import keep_records
from riskloco.studies.core.configs import AlphaStudy
print('records kept:', *keep_records(AlphaStudy(seeds=5, steps=$STEPS), Path('$R'), Path('$REC')))")

finished=0
for d in "$R"/*/DONE; do
  [ -f "$d" ] || continue
  s=$("$PY" -c "import json, sys; print(json.load(open(sys.argv[1])).get('env_steps', 0))" "$d")
  case $s in '' | *[!0-9]*) s=0 ;; esac
  [ "$s" -ge "$STEPS" ] && finished=$((finished + 1))
done
if [ "$finished" -lt 10 ]; then
  echo "$(date -u +%FT%TZ) $finished of 10 runs finished: rerun this script to go on"; exit 0
fi
CONV=$REPO/results/alpha_study/convergence
for s in 0 1 2 3 4; do
  for run in ppo_robust_s$s alpha-dppo_robust_s$s; do
    if ! ls "$R/$run/checkpoints"/ckpt_*.pt > /dev/null 2>&1; then
      # restored from its records: no numbered checkpoint here; its committed curve is kept
      echo "$run: no numbered checkpoints here; its committed convergence is kept"
    elif [ "${run%%_*}" = ppo ]; then  # amendment 2
      riskloco study convergence --run "$R/$run" --worlds 128 --out "$CONV/$run"
    else  # amendment 4: alpha-DPPO at alpha 0.05 and 1
      for a in 0.05 1; do
        riskloco study convergence --run "$R/$run" --alpha $a --worlds 128 \
          --out "$CONV/${run}_a$a"
      done
    fi
  done
done
echo "$(date -u +%FT%TZ) reading the study on $(git -C "$REPO" rev-parse --short HEAD)"
riskloco study alpha --out "$OUT" --seeds 5 --steps "$STEPS" --records "$REC" --no-progress
