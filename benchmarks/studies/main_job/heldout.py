"""Score a trained main-job model on held-out episodes (task k from env seed ``--env-seed + 1000 k``, 20 episodes
per task, deterministic actions) and append one row to a jsonl; a (seed, model) pair already there is skipped.

    python benchmarks/studies/main_job/heldout.py MODEL.zip SEED ROWS.jsonl [--env-seed 1000] [--episodes 20]
"""

import argparse
import json
import pathlib
import time

import torch as th

from sb3_nfhiql import NFHIQL
from sb3_nfhiql.evaluation import evaluate_goal_reaching

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("model", type=pathlib.Path)
parser.add_argument("seed", type=int, help="the run's training seed (recorded, not used)")
parser.add_argument("rows", type=pathlib.Path)
parser.add_argument("--env-seed", type=int, default=1000)
parser.add_argument("--episodes", type=int, default=20)
args = parser.parse_args()
rows = [json.loads(line) for line in args.rows.read_text().splitlines()] if args.rows.exists() else []
if any(r["seed"] == args.seed and r["model"] == args.model.name for r in rows):
    raise SystemExit(0)
th.set_num_threads(1)
model = NFHIQL.load(args.model, device="cpu")
start = time.perf_counter()
result = evaluate_goal_reaching(model, "pointmaze-medium-navigate-v0", episodes_per_task=args.episodes, n_envs=10,
                                seed=args.env_seed)
row = {"seed": args.seed, "model": args.model.name, "steps": int(model.num_timesteps), "env_seed": args.env_seed,
       "overall": float(result.overall_success), "per_task": [float(x) for x in result.task_success_rates],
       "seconds": time.perf_counter() - start}
with args.rows.open("a") as f:
    f.write(json.dumps(row) + "\n")
print(json.dumps(row))
