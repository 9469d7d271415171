#!/usr/bin/env bash
# More steps in the main job's time: NF-HIQL's pointmaze-medium @cpu entry with a cheaper step, trained for 15
# minutes of wall clock on one thread (about what the main job's ~11 minutes of training buy on two), then each
# checkpoint (every 5k steps) and the final model on the selection episodes (env seed 5000, 20 per task; not the
# held-out env seed 1000 the main job is reported on). Seeds 10-11: not the seeds anything else was chosen on.
# Resumable: finished runs and evaluations are skipped. One queue per core:
#
#     CANDS=batch128 SEEDS="10 11" taskset -c 0 bash benchmarks/studies/main_job/faster_steps/candidates.sh OUT &
#     CANDS=smaller_flows SEEDS="10 11" taskset -c 1 bash benchmarks/studies/main_job/faster_steps/candidates.sh OUT
set -euo pipefail
out=${1:-logs/faster_steps}
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
train=benchmarks/experiments/train_cpu_preset.py
high='high_actor_kwargs=dict(n_couplings=4, hidden=(256, 256), noise_std=0.0727, context_encoder=(256, 256))'
low='low_actor_kwargs=dict(n_couplings=4, hidden=(128, 128), noise_std=0.0507)'
for seed in ${SEEDS:-10 11}; do
    for cand in ${CANDS:-batch128 smaller_flows}; do
        case $cand in
            batch128) python "$train" nfhiql "$seed" 1000000 "$out" --minutes 15 --set batch_size=128 ;;
            smaller_flows) python "$train" nfhiql "$seed" 1000000 "$out" --minutes 15 --set batch_size=128 \
                --policy "$high" --policy "$low" ;;
            *) echo "candidates.sh: error: CANDS: expected batch128 or smaller_flows, found $cand" >&2; exit 2 ;;
        esac
    done
done
for run in "$out"/nfhiql_s*/; do
    python benchmarks/heldout.py "$out/$(basename "$run").selection.jsonl" "$run"model_*.zip --env-seed 5000
done
