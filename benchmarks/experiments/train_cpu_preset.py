"""Train NF-HIQL / HIQL on pointmaze-medium-navigate-v0 with an entry of zoo_configs (``--preset``, default the
@cpu entries), checkpoints every 5k steps, on one thread.

``--minutes M`` trains for M minutes of wall clock instead (STEPS becomes a cap; the folder name records the
budget, the final zip is ``model_final.zip`` and ``budget.json`` holds the steps reached and the GEMM rate).

Resumable: a run whose final zip exists is skipped. ``--set`` changes one constructor argument of the preset and
``--policy`` one policy keyword (replacing that key of the preset's ``policy_kwargs``); each value is a
Python literal, and the run's folder name records every change, so variants of one seed never share a folder.

    python benchmarks/experiments/train_cpu_preset.py ALGO SEED [STEPS=20000] [OUT=logs/experiments]
        [--preset cpu] [--conf FILE.yml] [--set KEY=VALUE ...] [--policy KEY=VALUE ...] [--minutes M]
    e.g. ... nfhiql 0 20000 logs/ablation --policy low_actor_head='"gaussian"' \
             --policy 'low_actor_kwargs=dict(hidden=(256, 256, 256))'
"""
import argparse
import json
import pathlib
import re
import sys
import time

import torch as th
from stable_baselines3.common.callbacks import CheckpointCallback

from sb3_nfhiql.algos import get_algo
from sb3_nfhiql.common.algorithm.budget import StopTrainingOnTimeBudget, gemm_gflops
from sb3_nfhiql.datasets import builtin_dataset_path, load_dataset
from sb3_nfhiql.hyperparams import default_config_path, read_hyperparams, safe_literal_eval

th.set_num_threads(1)
env = "pointmaze-medium-navigate-v0"
parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("algo"), parser.add_argument("seed", type=int)
parser.add_argument("steps", type=int, nargs="?", default=20000)
parser.add_argument("out", nargs="?", default="logs/experiments")
parser.add_argument("--preset", default="cpu", help="the ENV@PRESET entry of zoo_configs/ALGO.yml")
parser.add_argument("--conf", type=pathlib.Path, default=None,
                    help="read the entry from this YAML file instead (e.g. an optimize study's best.yml)")
parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
parser.add_argument("--policy", action="append", default=[], metavar="KEY=VALUE")
parser.add_argument("--minutes", type=float, default=None, help="train for this many minutes (STEPS: the cap)")
args = parser.parse_args()


def pairs(items: list) -> dict:
    return {k: safe_literal_eval(v, k) for k, v in (item.split("=", 1) for item in items)}


changes, policy_changes = pairs(args.set), pairs(args.policy)
preset_tag = {} if args.preset == "cpu" else {"preset": args.preset}
budget_tag = {} if args.minutes is None else {"minutes": args.minutes}
tag = "".join(f"_{k}={v}" for k, v in {**preset_tag, **changes, **policy_changes, **budget_tag}.items())
tag = re.sub(r"[^A-Za-z0-9_.=,-]", "", tag.replace("actor_", "").replace("kwargs", "kw"))
out = pathlib.Path(args.out) / f"{args.algo}_s{args.seed}{tag}"
final = out / ("model_final.zip" if args.minutes is not None else f"model_{args.steps}.zip")
if final.exists():
    sys.exit(0)
cls = get_algo(args.algo)
hp = read_hyperparams(args.conf or default_config_path(args.algo), env, cls, args.preset)
kwargs = {**hp.algo_kwargs, **changes}
kwargs["policy_kwargs"] = {**kwargs.get("policy_kwargs", {}), **policy_changes}
print(out.name, kwargs, flush=True)
ds = load_dataset(builtin_dataset_path(env), seed=args.seed)
model = cls(hp.policy, dataset=ds, seed=args.seed, device="cpu", verbose=0, **kwargs)
t = time.time()
callbacks = [CheckpointCallback(5000, str(out), name_prefix="model")]
if args.minutes is not None:
    callbacks.append(StopTrainingOnTimeBudget(60 * args.minutes))
model.learn(args.steps, callback=callbacks, log_interval=1000)
if args.minutes is not None:
    (out / "budget.json").write_text(json.dumps({"minutes": args.minutes, "steps": model.num_timesteps,
                                                 "training_seconds": callbacks[-1].training_seconds(),
                                                 "gemm_gflops": gemm_gflops(), "threads": 1}))
model.save(final)
print(out.name, "done in", time.time() - t, flush=True)
