#!/usr/bin/env bash
# The data-efficiency study at 50k gradient steps: NF-HIQL and HIQL on pointmaze-medium, 100% and 50% of the
# episodes, 3 seeds, evaluations every 10k steps (20 episodes per task), one thread per run.
#
# One queue per algorithm, side by side, each on one CPU (`--num-cpus 1`): HIQL's runs cost a sixth of NF-HIQL's,
# so a shared queue would leave HIQL waiting behind NF-HIQL. Each queue goes seed by seed (both fractions of seed
# 0, then seed 1, ...), so that a stopped study holds whole pairs, and the scarce regime (the first 100 episodes
# against a seeded 50 of them), where the data is the limit, comes before the full one. Resumable: a re-run skips
# the finished runs of OUT/REGIME/runs.jsonl and continues a stopped run from its latest checkpoint (every 10k
# steps). After every pair the report (OUT/REGIME/table.md, curves.png) is written again, unfinished runs included.
#
#     bash benchmarks/experiments/data_study.sh [PRESET=cpu] [OUT=benchmarks/out/study50k] [ALGOS="nfhiql hiql"]
set -euo pipefail
preset=${1:-cpu}
out=${2:-benchmarks/out/study50k}
algos=${3:-nfhiql hiql}
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1

queue() {  # queue ALGO: every regime and seed of one algorithm, one run at a time
    local algo=$1 regime seed
    for regime in scarce100 full1000; do
        local extra=()
        [[ $regime == scarce100 ]] && extra=(--dataset-episodes 100)
        for seed in 0 1 2; do
            sb3-nfhiql sweep --algos "$algo" --envs pointmaze-medium-navigate-v0 --fractions 1.0 0.5 --seeds "$seed" \
                --preset "$preset" -n 50000 --eval-freq 10000 --eval-episodes 20 --cpus-per-run 1 --num-cpus 1 \
                "${extra[@]}" -f "$out/$regime"
            python benchmarks/compare.py --report-only --out "$out/$regime" > /dev/null
        done
    done
}

mkdir -p "$out"
for algo in $algos; do
    queue "$algo" > "$out.$algo.log" 2>&1 &
done
echo "queues started: $algos (logs: $out.ALGO.log)"
wait
