#!/usr/bin/env bash
# The comparison on the manipulation tasks: NF-HIQL, HIQL, NF-GCBC, GCIQL and GCIVL at 100% and 50% of the
# episodes, 3 seeds, each method's `ENV@cpu` entry (50k steps, batch 256, evaluations every 10k steps on 10
# episodes per task), OGBench's protocol (5 tasks; a run's figure is the mean of its last three evaluations).
#
# Two queues side by side, one CPU and one torch thread each (QUEUES: comma-separated algorithms per queue; the
# default splits the cost about evenly: a flow step costs several Gaussian ones). Each queue goes env by env, seed
# by seed, both fractions of one seed in turn, so a stopped study holds whole pairs. The datasets are generated
# first, once, a process per queue (cube-single: ~16 min on two cores, ~30 on one; scene: ~45 on one).
#
# Resumable, across machines too: before each env the finished runs committed in RESULTS/ENV are restored into
# OUT/ENV/runs.jsonl; a stopped run continues from its latest checkpoint (every evaluation); after every pair the
# report (table.md, curves.png) and every run's evaluations are published to RESULTS/ENV
# (benchmarks/publish_study.py). Commit RESULTS to carry the study to the next machine; the record's tables
# (`python benchmarks/report.py --write`) read it.
# A stopped run's checkpoints stay on its machine: for a session that may be the machine's last, plan.py picks
# the runs that can finish in its minutes and writes their script instead.
#
# Ray runs its workers at nice 15: beside other work they get only what it leaves (RAY_worker_niceness=0 to
# compete for the CPUs on equal terms).
#
#     bash benchmarks/studies/manipulation/run.sh
#     ENVS=cube-single-play-v0 SEEDS=0 N=300 EPISODES=1 OUT=/tmp/smoke RESULTS=/tmp/smoke_results \
#         bash benchmarks/studies/manipulation/run.sh                                        # a smoke test
set -euo pipefail
envs=${ENVS:-cube-single-play-v0 scene-play-v0}
queues=${QUEUES:-nfhiql,gciql,gcivl nfgcbc,hiql}
seeds=${SEEDS:-0 1 2}
out=${OUT:-benchmarks/out/manipulation}
results=${RESULTS:-benchmarks/studies/manipulation}
preset=(--preset "${PRESET:-cpu}")  # PRESET=tuned CONF=FOLDER: the entries tune.sh found (tuned/, ENV@tuned)
[[ -n ${CONF:-} ]] && preset+=(-conf "$CONF")
steps=()  # N and EPISODES (per task) shrink the runs for a smoke test; the study leaves them unset
[[ -n ${N:-} ]] && steps=(-n "$N" --eval-freq "$((N / 5))")
[[ -n ${EPISODES:-} ]] && steps+=(--eval-episodes "$EPISODES")
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1

pair() {  # pair ALGO ENV SEED: both fractions of one seed, then the report, published
    local algo=$1 env=$2 seed=$3
    sb3-nfhiql sweep --algos "$algo" --envs "$env" --fractions 1.0 0.5 --seeds "$seed" "${preset[@]}" \
        "${steps[@]}" --cpus-per-run 1 --num-cpus 1 -f "$out/$env"
    python benchmarks/compare.py --report-only --out "$out/$env" > /dev/null
    python benchmarks/publish_study.py publish "$out/$env" "$results/$env"
}

queue() {  # queue ALGO,ALGO,...: every env and seed, these algorithms in turn
    local env seed algo
    for env in $envs; do
        python benchmarks/publish_study.py restore "$out/$env" "$results/$env"
        for seed in $seeds; do
            for algo in ${1//,/ }; do
                pair "$algo" "$env" "$seed"
            done
        done
    done
}

mkdir -p "$out"
. "$(dirname "$0")/queues.sh"
run_queues run.sh "$out."
