"""Evaluate a trained model with each level's deterministic strategy and re-planning interval (20 episodes per
task, env seed 1000 unless ``--seed`` says otherwise; resumable: results are appended to a jsonl and configurations
already there are skipped).

    python benchmarks/experiments/eval_strategies.py [--seed S] ALGO MODEL.zip OUT.jsonl HIGH:LOW:N:SPREAD[:INTERVAL]...
    e.g. zero:zero:16:1.0  mode:zero:16:1.0  zero:zero:16:1.0:12
A flat policy (NF-GCIQL) has one actor: HIGH is its strategy, LOW and INTERVAL are ignored (write ``-``).
Besides the package's strategies, ``mean`` (this script's only, PyTorch only): the mean of the head's outputs over
N fixed antithetic base points (u, -u) of the given spread, the flow's counterpart of a Gaussian's mean.
``--seed S`` with a run's training seed repeats the evaluations that ``sb3-nfhiql train``/``sweep`` make during
training (task k starts from env seed S + 1000 k), so that a checkpoint scores on the same episodes as those.
"""
import argparse
import json
import pathlib
import time
import types

import torch as th

from sb3_nfhiql.algos import get_algo
from sb3_nfhiql.evaluation import evaluate_goal_reaching


def mean_output(head, context, strategy=None):
    half = head.mode_points(head.n_samples // 2 + 1, head.best_of_n_temperature)[1:].to(context)
    u = th.cat([half, -half])
    x, _ = head.push(u.repeat_interleave(context.shape[0], dim=0), context.repeat(u.shape[0], 1))
    return x.view(u.shape[0], context.shape[0], head.dim).mean(0)


th.set_num_threads(1)
parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--seed", type=int, default=1000, help="env seed of each task's first episode (task k: + 1000 k)")
parser.add_argument("algo"), parser.add_argument("path"), parser.add_argument("out", type=pathlib.Path)
parser.add_argument("configs", nargs="+", metavar="HIGH:LOW:N:SPREAD[:INTERVAL]")
args = parser.parse_args()
algo, path, out = args.algo, args.path, args.out
configs = [(c.split(":") + ["1"])[:5] for c in args.configs]  # high:low:n:spread[:subgoal_update_interval]
done = {json.loads(line)["config"] for line in out.read_text().splitlines()} if out.exists() else set()
model = get_algo(algo).load(path, device="cpu")
for high, low, n, spread, interval in configs:
    key = f"{path}|{high}/{low}/{n}/{spread}" + (f"/k{interval}" if interval != "1" else "") + (
        f"|seed{args.seed}" if args.seed != 1000 else "")
    if key in done:
        continue
    policy = model.policy
    levels = ((policy.high_actor, high), (policy.low_actor, low)) if hasattr(policy, "high_actor") else (
        (policy.actor, high),)
    for head, strategy in levels:
        head.__dict__.pop("deterministic", None)
        if strategy == "mean":
            head.deterministic = types.MethodType(mean_output, head)
            strategy = "best_of_n"  # a strategy without a NumPy pass, so that predict calls the method above
        head.deterministic_strategy, head.n_samples, head.best_of_n_temperature = strategy, int(n), float(spread)
    if hasattr(policy, "subgoal_update_interval"):
        policy.subgoal_update_interval = int(interval)
    model.policy._drop_numpy_policy()
    t = time.time()
    r = evaluate_goal_reaching(model, "pointmaze-medium-navigate-v0", episodes_per_task=20, n_envs=10, seed=args.seed)
    row = {"config": key, "overall": r.overall_success, "per_task": [float(x) for x in r.task_success_rates],
           "seconds": time.time() - t}
    print(row, flush=True)
    with out.open("a") as f:
        f.write(json.dumps(row) + "\n")
