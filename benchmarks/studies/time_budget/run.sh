#!/usr/bin/env bash
# NF-HIQL and HIQL at an equal wall-clock budget: each method's pointmaze-medium @cpu entry (NF-HIQL in bf16, its
# faster precision here; HIQL in float32, which bf16 does not speed up) trained for MINUTES of wall clock on one
# thread, the two methods side by side on a 2-core machine (one core each), seeds 0-2; then each final model on
# held-out episodes (env seed 1000, 20 per task). Resumable: finished runs and evaluations are skipped.
#
#     bash benchmarks/studies/time_budget/run.sh [MINUTES=15] [OUT=logs/budget15]
set -euo pipefail
minutes=${1:-15}
out=${2:-logs/budget15}
here=$(dirname "$0")
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
train=benchmarks/experiments/train_cpu_preset.py
for seed in 0 1 2; do
    python "$train" nfhiql "$seed" 1000000 "$out" --set precision='"bf16"' --minutes "$minutes" &
    python "$train" hiql "$seed" 1000000 "$out" --minutes "$minutes"
    wait
done
python benchmarks/heldout.py "$here/rows.jsonl" --finished "$out"
