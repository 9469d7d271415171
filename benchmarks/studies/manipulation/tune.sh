#!/usr/bin/env bash
# The same search budget for every method of the comparison: one Optuna study per (method, env) over the cpu
# space, TRIALS trials of STEPS gradient steps each (evaluated every STEPS/2 steps on 10 episodes per task, tuning
# env seeds), at 100% of the episodes, training seed 100 (not a comparison seed). One of the TRIALS is the ENV@cpu
# entry itself, unchanged (--try-entry), so that no method's tuned entry is below its shipped one on the objective.
# Two queues side by side, one core and one thread each (QUEUES as in run.sh). Then assemble.py writes each
# study's best trial into CONF/ALGO.yml as ENV@tuned, with the steps, evaluation frequency and episodes of the
# ENV@cpu entry it was tuned from, so that
#
#     CONF=benchmarks/studies/manipulation/tuned PRESET=tuned bash benchmarks/studies/manipulation/run.sh
#
# runs the comparison on the tuned entries. Resumable: each study is an Optuna journal under OUT (a re-run
# continues it up to TRIALS). Cost: 5 methods x 2 envs x TRIALS trials of ~25-60 minutes (cube-single, 20k steps,
# one core; the flows' steps cost the most): ~15 core-hours per env at TRIALS=5.
#
#     bash benchmarks/studies/manipulation/tune.sh
#     ENVS=cube-single-play-v0 TRIALS=1 STEPS=200 EPISODES=1 OUT=/tmp/tune CONF=/tmp/tuned bash .../tune.sh   # smoke test
set -euo pipefail
envs=${ENVS:-cube-single-play-v0 scene-play-v0}
queues=${QUEUES:-nfhiql,gciql,gcivl nfgcbc,hiql}
trials=${TRIALS:-5}  # 4 sampled + the entry itself
steps=${STEPS:-20000}
out=${OUT:-benchmarks/out/manipulation_tuning}
conf=${CONF:-benchmarks/studies/manipulation/tuned}
here=$(dirname "$0")
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1

queue() {  # queue ALGO,ALGO,...: every env, these algorithms in turn
    local env algo
    for env in $envs; do
        for algo in ${1//,/ }; do
            sb3-nfhiql optimize --algo "$algo" --env "$env" --preset cpu --space cpu -n "$steps" \
                --eval-freq "$((steps / 2))" --eval-episodes "${EPISODES:-10}" --max-total-trials "$trials" --try-entry \
                --threads 1 --seed 100 --study-name "$algo-$env" -f "$out"
        done
    done
}

mkdir -p "$out"
. "$here/queues.sh"
run_queues tune.sh "$out/"
python "$here/assemble.py" "$out" "$conf" --envs $envs --trials "$trials"
