"""NF-HIQL with the value trained alone first: WARMUP value-only steps (the value loss of HIQL, its target network
updated as in training, no actor loss), then ``learn`` as usual for as many steps as fit in ``--minutes`` (or
STEPS). An experiment on the dip between 3k and 10k steps: the high level follows the value's advantages before
the value can tell far states apart, and a value step costs a fraction of an NF-HIQL step.

    python benchmarks/experiments/value_warmup.py SEED WARMUP OUT [--steps N] [--minutes M] [--preset cpu]
        [--set KEY=VALUE ...]

Writes ``OUT/nfhiql_sSEED_warmupW[_minutesM]/model_final.zip`` and ``run.json`` (warm-up seconds, steps, training
seconds). One thread. Resumable: a finished run is skipped.
"""
import argparse
import json
import pathlib
import sys
import time
import types

import torch as th
from stable_baselines3.common.utils import polyak_update

from sb3_nfhiql.algos import get_algo
from sb3_nfhiql.common.algorithm.budget import StopTrainingOnTimeBudget
from sb3_nfhiql.common.nn.precision import training_autocast
from sb3_nfhiql.datasets import builtin_dataset_path, load_dataset
from sb3_nfhiql.hyperparams import default_config_path, read_hyperparams, safe_literal_eval
from sb3_nfhiql.nfhiql.losses import value_loss

th.set_num_threads(1)
ENV = "pointmaze-medium-navigate-v0"


def value_passes(p, batch):
    """The three value evaluations ``value_loss`` reads, as ``hiql_passes`` computes them, and nothing of the
    actors' (a third of a full pass's value work)."""
    s, s_next = p.scale_obs(batch.observations), p.scale_obs(batch.next_observations)
    g = p.scale_goal(batch.value_goals)
    rep = p.goal_rep(s, g)
    v = p.values(s, rep)
    with th.no_grad():
        rep_next = p.goal_rep(s_next, g)
        target_v, target_next_v = p.values(th.cat([s, s_next]), th.cat([rep.detach(), rep_next]), target=True).chunk(
            2, dim=-1)
    return types.SimpleNamespace(v=v, target_v=target_v, target_next_v=target_next_v)

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("seed", type=int)
parser.add_argument("warmup", type=int, help="value-only steps before the joint training")
parser.add_argument("out", type=pathlib.Path)
parser.add_argument("--steps", type=int, default=20000, help="joint steps (a cap with --minutes)")
parser.add_argument("--minutes", type=float, default=None, help="wall-clock budget, warm-up included")
parser.add_argument("--preset", default="cpu")
parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
args = parser.parse_args()

changes = {k: safe_literal_eval(v, k) for k, v in (item.split("=", 1) for item in args.set)}
tag = f"_warmup{args.warmup}" + (f"_minutes{args.minutes:g}" if args.minutes else f"_steps{args.steps}")
tag += "".join(f"_{k}={v}" for k, v in changes.items()).replace('"', "")
run = args.out / f"nfhiql_s{args.seed}{tag}"
if (run / "model_final.zip").exists():
    sys.exit(0)
run.mkdir(parents=True, exist_ok=True)
cls = get_algo("nfhiql")
hp = read_hyperparams(default_config_path("nfhiql"), ENV, cls, args.preset)
kwargs = {**hp.algo_kwargs, **changes}
model = cls(hp.policy, dataset=load_dataset(builtin_dataset_path(ENV), seed=args.seed), seed=args.seed, device="cpu",
            verbose=0, **kwargs)
policy, started = model.policy, time.perf_counter()
policy.set_training_mode(True)
for _ in range(args.warmup):
    batch = model.sampler.sample(model.batch_size)
    with training_autocast(model.precision, model.device):
        loss, _ = value_loss(value_passes(policy, batch), batch, model.discount, model.expectile)
    model._clip_and_step(loss)
    for online, target in model.target_networks():
        polyak_update(list(online.parameters()), list(target.parameters()), model.tau)
warmup_seconds = time.perf_counter() - started
callbacks = []
if args.minutes is not None:
    callbacks.append(StopTrainingOnTimeBudget(max(60 * args.minutes - warmup_seconds, 1.0)))
model.learn(args.steps, callback=callbacks, log_interval=1000)
(run / "run.json").write_text(json.dumps({
    "seed": args.seed, "warmup": args.warmup, "warmup_seconds": warmup_seconds, "steps": model.num_timesteps,
    "seconds": time.perf_counter() - started, "minutes": args.minutes, "changes": changes}))
model.save(run / "model_final.zip")
print(run.name, json.load(open(run / "run.json")), flush=True)
