#!/usr/bin/env bash
# The data-efficiency study at 50k gradient steps: NF-HIQL and HIQL on pointmaze-medium, 100% and 50% of the
# episodes, 3 seeds, evaluations every 10k steps (20 episodes per task), CPUS threads per run.
#
# With CPUS=1 (the default): one queue per algorithm, side by side, each on one CPU (`--num-cpus 1`): HIQL's runs
# cost a sixth of NF-HIQL's, so a shared queue would leave HIQL waiting behind NF-HIQL. With CPUS > 1: one queue
# on CPUS cores per run, the algorithms of ALGOS in turn; a machine that holds a study for less than one
# one-CPU NF-HIQL run (~3.5 h here) finishes whole runs this way (~1.6 h each on 2 cores) instead of losing two
# half-done ones. Each queue goes seed by seed (both fractions of seed 0, then seed 1, ...), so that a stopped study
# holds whole pairs, and the scarce regime (the first 100 episodes against a seeded 50 of them), where the data is
# the limit, comes before the full one.
#
# Resumable on the same machine: a re-run skips the finished runs of OUT/REGIME/runs.jsonl and continues a stopped
# run from its latest checkpoint (every 10k steps). Across machines: before each regime the finished runs
# committed in RESULTS/REGIME are restored into OUT/REGIME/runs.jsonl, and after every pair the report
# (table.md, curves.png, unfinished runs included) and every run's evaluations are published there
# (benchmarks/experiments/publish_study.py); commit RESULTS to carry the study to the next machine.
#
#     bash benchmarks/experiments/data_study.sh [PRESET=cpu] [OUT=benchmarks/out/study50k] [ALGOS="nfhiql hiql"] \
#         [CPUS=1] [RESULTS=benchmarks/results/study50k_v0.4.3]
set -euo pipefail
preset=${1:-cpu}
out=${2:-benchmarks/out/study50k}
algos=${3:-nfhiql hiql}
cpus=${4:-1}
results=${5:-benchmarks/results/study50k_v0.4.3}
here=$(dirname "$0")
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1

pair() {  # pair ALGO REGIME SEED: both fractions of one seed, then the report, published
    local algo=$1 regime=$2 seed=$3 extra=()
    [[ $regime == scarce100 ]] && extra=(--dataset-episodes 100)
    sb3-nfhiql sweep --algos "$algo" --envs pointmaze-medium-navigate-v0 --fractions 1.0 0.5 --seeds "$seed" \
        --preset "$preset" -n 50000 --eval-freq 10000 --eval-episodes 20 --cpus-per-run "$cpus" --num-cpus "$cpus" \
        "${extra[@]}" -f "$out/$regime"
    python benchmarks/compare.py --report-only --out "$out/$regime" > /dev/null
    python "$here/publish_study.py" publish "$out/$regime" "$results/$regime"
}

queue() {  # queue ALGO...: every regime and seed, the given algorithms in turn, one run at a time
    local regime seed algo
    for regime in scarce100 full1000; do
        python "$here/publish_study.py" restore "$out/$regime" "$results/$regime"
        for seed in 0 1 2; do
            for algo in "$@"; do
                pair "$algo" "$regime" "$seed"
            done
        done
    done
}

mkdir -p "$out"
if [[ $cpus == 1 ]]; then
    for algo in $algos; do
        queue "$algo" > "$out.$algo.log" 2>&1 &
    done
    echo "queues started: $algos (logs: $out.ALGO.log)"
else
    # shellcheck disable=SC2086  # ALGOS is a list
    queue $algos > "$out.log" 2>&1 &
    echo "one queue started: $algos, $cpus CPUs per run (log: $out.log)"
fi
wait
