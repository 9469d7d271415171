"""Evaluate every finished time-budget run of a folder on held-out episodes, one JSON row per run.

    python benchmarks/studies/time_budget/evaluate.py RUNS_FOLDER ROWS.jsonl [--episodes 20] [--env-seed 1000]

A run folder holds ``model_final.zip`` and ``budget.json`` (``train_cpu_preset.py --minutes``) or ``run.json``
(``value_warmup.py``); its row carries what that file says (the budget, the steps reached, the GEMM rate, ...),
and the success overall and per task (deterministic actions, task k
from env seed ``--env-seed + 1000 k``, as ``enjoy --seed`` evaluates). Runs already in ROWS are skipped.
"""

import argparse
import json
import pathlib
import re

import torch as th

from sb3_nfhiql.algos import get_algo
from sb3_nfhiql.evaluation import evaluate_goal_reaching

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("runs", type=pathlib.Path)
parser.add_argument("rows", type=pathlib.Path)
parser.add_argument("--episodes", type=int, default=20)
parser.add_argument("--env-seed", type=int, default=1000)
args = parser.parse_args()
th.set_num_threads(1)
done = {json.loads(line)["run"] for line in args.rows.read_text().splitlines()} if args.rows.exists() else set()
for final in sorted(args.runs.glob("*/model_final.zip")):
    run = final.parent
    meta = next((run / name for name in ("budget.json", "run.json") if (run / name).exists()), None)
    if run.name in done or meta is None:
        continue
    algo, seed = re.match(r"([a-z]+)_s(\d+)", run.name).groups()
    model = get_algo(algo).load(run / "model_final.zip", device="cpu")
    result = evaluate_goal_reaching(model, "pointmaze-medium-navigate-v0", episodes_per_task=args.episodes,
                                    n_envs=10, seed=args.env_seed)
    row = {"run": run.name, "algo": algo, "seed": int(seed), **json.loads(meta.read_text()),
           "env_seed": args.env_seed, "overall": result.overall_success,
           "per_task": [float(x) for x in result.task_success_rates]}
    print(row, flush=True)
    with args.rows.open("a") as f:
        f.write(json.dumps(row) + "\n")
