#!/usr/bin/env bash
# Screen the 20k-step main-job candidates of candidates.yml on training seeds nothing else was chosen on (10, 11),
# each run on one core with one thread (two at a time), evaluated every 5k steps by the run's own callback (env
# seed = the training seed, 20 episodes per task), averaged weights acting (ema_decay 0.999). Resumable: a run
# whose summary is in OUT is skipped.
#
#     bash benchmarks/studies/main_job/steps20k/screening/screen.sh OUT CORE CANDIDATE SEED
#     e.g. screen.sh OUT 0 A 10 & screen.sh OUT 1 B 10 &
set -euo pipefail
out=$1 core=$2 cand=$3 seed=$4
here=$(dirname "$0")
run=$out/${cand}_s$seed
[[ -f $run/summary.json ]] && exit 0
logs=$(mktemp -d)
mkdir -p "$run"
OMP_NUM_THREADS=1 taskset -c "$core" sb3-nfhiql train --algo nfhiql --env pointmaze-medium-navigate-v0 \
    -conf "$here/candidates.yml" --preset "$cand" --seed "$seed" -n 20000 --eval-freq 5000 --eval-episodes 20 \
    --threads 1 -f "$logs" --no-progress -params ema_decay:0.999 > "$run/train.log" 2>&1
cp "$logs"/nfhiql/pointmaze-medium-navigate-v0_1/{summary.json,evaluations.npz,progress.csv} "$run/"
rm -rf "$logs"
