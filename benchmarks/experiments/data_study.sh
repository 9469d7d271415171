#!/usr/bin/env bash
# The data-efficiency study at 50k gradient steps: NF-HIQL and HIQL on pointmaze-medium, 100% and 50% of the
# episodes, 3 seeds, evaluations every 10k steps (20 episodes per task), one Ray task per run, one thread each.
# Resumable: re-running skips the runs already in OUT/runs.jsonl. The scarce regime (the first 100 episodes
# against a seeded 50 of them) comes first: it is the one where the data is the limit.
#
#     bash benchmarks/experiments/data_study.sh [PRESET=cpu] [OUT=benchmarks/out/study50k]
set -euo pipefail
preset=${1:-cpu}
out=${2:-benchmarks/out/study50k}
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
common=(--algos nfhiql hiql --envs pointmaze-medium-navigate-v0 --fractions 1.0 0.5 --seeds 0 1 2
        --preset "$preset" -n 50000 --eval-freq 10000 --eval-episodes 20 --cpus-per-run 1)
sb3-nfhiql sweep "${common[@]}" --dataset-episodes 100 -f "$out/scarce100"
python benchmarks/compare.py --report-only --out "$out/scarce100"
sb3-nfhiql sweep "${common[@]}" -f "$out/full1000"
python benchmarks/compare.py --report-only --out "$out/full1000"
