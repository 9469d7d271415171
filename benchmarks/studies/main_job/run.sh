#!/usr/bin/env bash
# The main job as a user runs it: `sb3-nfhiql train --seed S` (NF-HIQL, pointmaze-medium's @main entry, torch's
# default threads) from an empty data cache, so that data generation is inside the wall time; then its final
# model (and its best, where it kept one) on held-out episodes (env seed 1000, 20 per task: episodes no choice
# was made on). One seed at a time, nothing else running. Resumable: a seed whose summary is in OUT is skipped.
#
#     bash benchmarks/studies/main_job/run.sh OUT [SEEDS...]
#     e.g. bash benchmarks/studies/main_job/run.sh benchmarks/studies/main_job/v0.9.1 0 1 2 3 4
set -euo pipefail
out=$1; shift
seeds=${*:-0 1 2 3 4}
here=$(dirname "$0")
mkdir -p "$out"
for seed in $seeds; do
    [[ -f $out/seed$seed/summary.json ]] && continue
    data=$(mktemp -d) logs=$(mktemp -d)
    start=$(date +%s.%N)
    rc=0
    SB3_NFHIQL_DATA_DIR=$data sb3-nfhiql train --seed "$seed" -f "$logs" --no-progress > "$out/train_seed$seed.log" 2>&1 \
        || rc=$?
    wall=$(echo "$(date +%s.%N) - $start" | bc)
    echo "seed $seed rc $rc wall $(printf %.1f "$wall") s" >> "$out/wall_times.txt"
    run=$logs/nfhiql/pointmaze-medium-navigate-v0_1
    mkdir -p "$out/seed$seed"
    cp "$run/summary.json" "$run/evaluations.npz" "$run/progress.csv" "$out/seed$seed/"
    models=("$run/pointmaze-medium-navigate-v0.zip")
    [[ -f $run/best_model.zip ]] && models+=("$run/best_model.zip")  # the best of the run's evaluations
    python benchmarks/heldout.py "$out/heldout.jsonl" "${models[@]}" --seed "$seed"
    rm -rf "$data" "$logs"
done
