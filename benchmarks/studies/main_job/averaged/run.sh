#!/usr/bin/env bash
# Averaged weights against trained weights: train_averaged.py for each seed (15 minutes, one thread), then every
# zip it saved (trained and averaged, every 2.5k steps and at the end) on the selection episodes (env seed 5000,
# 20 per task; not the held-out env seed 1000). Resumable: finished runs and scored zips are skipped. One queue per
# core:
#
#     SEEDS=10 taskset -c 0 bash benchmarks/studies/main_job/averaged/run.sh OUT &
#     SEEDS=11 taskset -c 1 bash benchmarks/studies/main_job/averaged/run.sh OUT
set -euo pipefail
out=${1:-logs/averaged}
here=$(dirname "$0")
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
for seed in ${SEEDS:-10 11}; do
    python "$here/train_averaged.py" "$seed" "$out"
done
for run in "$out"/nfhiql_s*/; do
    python benchmarks/heldout.py "$out/$(basename "$run").selection.jsonl" "$run"*.zip --env-seed 5000
done
