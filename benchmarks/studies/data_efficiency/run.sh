#!/usr/bin/env bash
# The data-efficiency study at 50k gradient steps: NF-HIQL and HIQL on pointmaze-medium, 100% and 50% of the
# episodes, 3 seeds, evaluations every 10k steps (20 episodes per task), CPUS threads per run, with today's
# `@cpu` entries (PRESET). The published study (this folder) ran the `@cpu` entries of 0.4.3-0.4.8: reproduce it
# with `git checkout v0.4.8 && bash benchmarks/experiments/data_study.sh` (this script's path at that release).
#
# With CPUS=1 and AT_ONCE=1 (the defaults): one queue per algorithm, side by side, each on one CPU
# (`--num-cpus 1`): HIQL's runs cost a sixth of NF-HIQL's, so a shared queue would leave HIQL waiting behind
# NF-HIQL. Otherwise: one queue, the algorithms of ALGOS in turn, AT_ONCE runs of a pair (1 or 2) at a time on
# CPUS cores each (`--num-cpus CPUS*AT_ONCE`). Which is fastest is the machine's: on 0.4.4's 2-core machine an
# NF-HIQL step took 60 ms on 2 threads and ~115 ms on 1 thread beside a second run, so CPUS=1 AT_ONCE=2 (both
# runs of a pair at once, one thread each) finished a pair in 95 min where CPUS=2 AT_ONCE=1 takes ~2 h. Both
# finish whole pairs, where the two per-algorithm queues leave two half-done NF-HIQL runs to a machine held for
# less than ~3 h. Each queue goes seed by seed (both fractions of seed 0, then seed 1, ...), so that a stopped
# study holds whole pairs, and the scarce regime (the first 100 episodes against a seeded 50 of them), where the
# data is the limit, comes before the full one.
#
# Resumable on the same machine: a re-run skips the finished runs of OUT/REGIME/runs.jsonl and continues a stopped
# run from its latest checkpoint (every 10k steps). Across machines: before each regime the finished runs
# committed in RESULTS/REGIME are restored into OUT/REGIME/runs.jsonl, and after every pair the report
# (table.md, curves.png, unfinished runs included) and every run's evaluations are published there
# (benchmarks/publish_study.py); commit RESULTS to carry the study to the next machine.
#
#     bash benchmarks/studies/data_efficiency/run.sh [PRESET=cpu] [OUT=benchmarks/out/study50k] \
#         [ALGOS="nfhiql hiql"] [CPUS=1] [RESULTS=benchmarks/studies/data_efficiency_cpu] [AT_ONCE=1]
set -euo pipefail
preset=${1:-cpu}
out=${2:-benchmarks/out/study50k}
algos=${3:-nfhiql hiql}
cpus=${4:-1}
results=${5:-benchmarks/studies/data_efficiency_cpu}
at_once=${6:-1}
if [[ $at_once != 1 && $at_once != 2 ]]; then
    echo "run.sh: error: AT_ONCE must be 1 or 2 (the runs of a pair), got '$at_once'" >&2
    exit 2
fi
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1

pair() {  # pair ALGO REGIME SEED: both fractions of one seed, then the report, published
    local algo=$1 regime=$2 seed=$3 extra=()
    [[ $regime == scarce100 ]] && extra=(--dataset-episodes 100)
    sb3-nfhiql sweep --algos "$algo" --envs pointmaze-medium-navigate-v0 --fractions 1.0 0.5 --seeds "$seed" \
        --preset "$preset" -n 50000 --eval-freq 10000 --eval-episodes 20 --cpus-per-run "$cpus" \
        --num-cpus "$((cpus * at_once))" "${extra[@]}" -f "$out/$regime"
    python benchmarks/compare.py --report-only --out "$out/$regime" > /dev/null
    python benchmarks/publish_study.py publish "$out/$regime" "$results/$regime"
}

queue() {  # queue ALGO...: every regime and seed, the given algorithms in turn, one run at a time
    local regime seed algo
    for regime in scarce100 full1000; do
        python benchmarks/publish_study.py restore "$out/$regime" "$results/$regime"
        for seed in 0 1 2; do
            for algo in "$@"; do
                pair "$algo" "$regime" "$seed"
            done
        done
    done
}

mkdir -p "$out"
if [[ $cpus == 1 && $at_once == 1 ]]; then
    for algo in $algos; do
        queue "$algo" > "$out.$algo.log" 2>&1 &
    done
    echo "queues started: $algos (logs: $out.ALGO.log)"
else
    # shellcheck disable=SC2086  # ALGOS is a list
    queue $algos > "$out.log" 2>&1 &
    echo "one queue started: $algos, $at_once run(s) at a time on $cpus CPU(s) each (log: $out.log)"
fi
wait
