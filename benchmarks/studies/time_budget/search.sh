#!/usr/bin/env bash
# The same search budget for NF-HIQL and HIQL under the time objective: one Optuna study per method over the cpu
# space, TRIALS trials each, every trial trained for MINUTES of wall clock on one thread and scored by its last
# evaluation on tuning episodes (env seeds 10000 + trial; `sb3-nfhiql optimize --time-budget`), the two studies
# side by side, one core each. Then each study's best entry (its best.yml) trained for MINUTES on seeds 0-2, the
# two methods side by side, and every final model on held-out episodes (env seed 1000, 20 per task), as run.sh
# does for the shipped entries; rows go to search_rows.jsonl beside this script.
#
# Resumable: each study is an Optuna journal (a re-run continues it up to TRIALS), finished runs and evaluations
# are skipped. The budget is this machine's (see README: comparable across machines through the GEMM rate).
#
#     bash benchmarks/studies/time_budget/search.sh [MINUTES=15] [TRIALS=8] [OUT=logs/budget_search]
#     ROWS=/tmp/rows.jsonl EPISODES=1 bash benchmarks/studies/time_budget/search.sh 0.2 1 /tmp/smoke   # smoke test
set -euo pipefail
minutes=${1:-15}
trials=${2:-8}
out=${3:-logs/budget_search}
here=$(dirname "$0")
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
mkdir -p "$out"
cpu=0
for algo in nfhiql hiql; do
    taskset -c $cpu sb3-nfhiql optimize --algo "$algo" --preset cpu --space cpu --time-budget "$minutes" \
        --threads 1 --max-total-trials "$trials" --eval-episodes 10 --seed 0 --study-name "$algo-budget$minutes" \
        -f "$out/search" > "$out/search_$algo.log" 2>&1 &
    cpu=$((1 - cpu))
done
wait
for seed in 0 1 2; do
    for algo in nfhiql hiql; do
        python benchmarks/experiments/train_cpu_preset.py "$algo" "$seed" 1000000 "$out/best" --preset tuned \
            --conf "$out/search/optuna/$algo-budget$minutes/best.yml" --minutes "$minutes" &
    done
    wait
done
python benchmarks/heldout.py "${ROWS:-$here/search_rows.jsonl}" --finished "$out/best" --episodes "${EPISODES:-20}"
