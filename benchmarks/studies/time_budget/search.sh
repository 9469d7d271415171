#!/usr/bin/env bash
# The same search budget for NF-HIQL and HIQL under the time objective: one Optuna study per method over the cpu
# space, TRIALS trials each, every trial trained for MINUTES of wall clock on one thread and scored by its last
# evaluation on tuning episodes (env seeds 10000 + trial; `sb3-nfhiql optimize --time-budget`), the two studies
# side by side, one core each. Then each study's best entry (its best.yml) trained for MINUTES on seeds 0-2, the
# two methods side by side, and every final model on held-out episodes (env seed 1000, 20 per task), as run.sh
# does for the shipped entries.
#
# Resumable: each study is an Optuna journal, kept beside this script in search/ALGO/ with its trials table and
# best entry (a re-run, also on another machine, continues it up to TRIALS); finished runs and evaluations are
# skipped. Rows go to search/rows.jsonl. The budget is this machine's (see README: comparable across machines
# through the GEMM rate).
#
#     bash benchmarks/studies/time_budget/search.sh [MINUTES=15] [TRIALS=5] [OUT=logs/budget_search]
#     STUDY=/tmp/smoke/record EPISODES=1 bash benchmarks/studies/time_budget/search.sh 0.2 1 /tmp/smoke   # smoke test
set -euo pipefail
minutes=${1:-15}
trials=${2:-5}
out=${3:-logs/budget_search}
study=${STUDY:-$(dirname "$0")/search}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
mkdir -p "$out"
cpu=0
for algo in nfhiql hiql; do
    journal="$out/search/optuna/$algo-budget$minutes"
    if [ -f "$study/$algo/journal.log" ] && [ ! -f "$journal/journal.log" ]; then  # continue the committed study
        mkdir -p "$journal" && cp "$study/$algo/journal.log" "$journal/"
    fi
    taskset -c $cpu sb3-nfhiql optimize --algo "$algo" --preset cpu --space cpu --time-budget "$minutes" \
        --threads 1 --max-total-trials "$trials" --eval-episodes 10 --seed 0 --study-name "$algo-budget$minutes" \
        -f "$out/search" > "$out/search_$algo.log" 2>&1 &
    cpu=$((1 - cpu))
done
wait
for algo in nfhiql hiql; do
    mkdir -p "$study/$algo"
    cp "$out/search/optuna/$algo-budget$minutes"/{journal.log,trials.csv,trials.md,best.yml,history.png} "$study/$algo/"
done
for seed in 0 1 2; do
    for algo in nfhiql hiql; do
        python benchmarks/experiments/train_cpu_preset.py "$algo" "$seed" 1000000 "$out/best$trials" --preset tuned \
            --conf "$study/$algo/best.yml" --minutes "$minutes" &
    done
    wait
done
python benchmarks/heldout.py "$study/rows.jsonl" --finished "$out/best$trials" --episodes "${EPISODES:-20}"
