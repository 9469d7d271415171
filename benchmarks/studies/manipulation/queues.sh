# Sourced by run.sh and tune.sh: generate every env's dataset once, then run the caller's `queue` function once per
# queue, side by side, each into its own log (appended to).
#
#     run_queues SCRIPT LOG_PREFIX   (uses the caller's $envs, $queues and queue())

run_queues() {
    local script=$1 prefix=$2 env q
    # One generating process per queue, as the queues will use a core each (a file does not depend on it: each
    # episode is seeded by its index): cube-single in ~16 minutes on two cores, ~30 on one.
    local workers; workers=$(wc -w <<< "$queues")
    for env in $envs; do  # once, before two queues could race for the same file
        echo "dataset $env (log: ${prefix}generate.log)"
        sb3-nfhiql generate --env "$env" --n-workers "$workers" >> "${prefix}generate.log" 2>&1 || {
            echo "$script: error: generating $env failed (see ${prefix}generate.log)" >&2; exit 1; }
    done
    for q in $queues; do
        queue "$q" >> "${prefix}${q//,/-}.log" 2>&1 &  # appended: a resumed study keeps its earlier runs' lines
    done
    echo "queues started: $queues (logs: ${prefix}QUEUE.log)"
    wait
}
