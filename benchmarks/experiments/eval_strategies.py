"""Evaluate a trained model with each level's deterministic strategy and re-planning interval (20 episodes per
task, env seed 1000; resumable: results are appended to a jsonl and configurations already there are skipped).

    python benchmarks/experiments/eval_strategies.py ALGO MODEL.zip OUT.jsonl HIGH:LOW:N:SPREAD[:INTERVAL] ...
    e.g. zero:zero:16:1.0  mode:zero:16:1.0  zero:zero:16:1.0:12
A flat policy (NF-GCIQL) has one actor: HIGH is its strategy, LOW and INTERVAL are ignored (write ``-``).
"""
import json, pathlib, sys, time
import torch as th
from sb3_nfhiql.algos import get_algo
from sb3_nfhiql.evaluation import evaluate_goal_reaching

th.set_num_threads(1)
algo, path, out = sys.argv[1], sys.argv[2], pathlib.Path(sys.argv[3])
configs = [(c.split(":") + ["1"])[:5] for c in sys.argv[4:]]  # high:low:n:spread[:subgoal_update_interval]
done = {json.loads(l)["config"] for l in out.read_text().splitlines()} if out.exists() else set()
model = get_algo(algo).load(path, device="cpu")
for high, low, n, spread, interval in configs:
    key = f"{path}|{high}/{low}/{n}/{spread}" + (f"/k{interval}" if interval != "1" else "")
    if key in done:
        continue
    policy = model.policy
    levels = ((policy.high_actor, high), (policy.low_actor, low)) if hasattr(policy, "high_actor") else (
        (policy.actor, high),)
    for head, strategy in levels:
        head.deterministic_strategy, head.n_samples, head.best_of_n_temperature = strategy, int(n), float(spread)
    if hasattr(policy, "subgoal_update_interval"):
        policy.subgoal_update_interval = int(interval)
    model.policy._drop_numpy_policy()
    t = time.time()
    r = evaluate_goal_reaching(model, "pointmaze-medium-navigate-v0", episodes_per_task=20, n_envs=10, seed=1000)
    row = {"config": key, "overall": r.overall_success, "per_task": [float(x) for x in r.task_success_rates],
           "seconds": time.time() - t}
    print(row, flush=True)
    with out.open("a") as f:
        f.write(json.dumps(row) + "\n")
