"""NF-HIQL whose high-level advantages are divided by their batch standard deviation before the AWR weights, so
that ``high_alpha`` is a temperature in units of the advantages' spread, and the weighting no longer sharpens as
the value's scale grows (the mechanism of the dip between 3k and 10k steps: docs/notes/the_dip.md). An experiment,
not a package option: ``--set tau=0.05`` lets the value's horizon grow ~10x faster.

    python benchmarks/experiments/high_adv_norm.py SEED OUT [--steps 6000] [--every 1500] [--alpha 1.0]
        [--plain] [--preset cpu] [--set KEY=VALUE ...]

Writes ``OUT/nfhiql_sSEED_norm{alpha}[_KEY=VALUE]/model_{step}_steps.zip`` every ``--every`` steps, then scores
each checkpoint on held-out episodes (env seed 1000, 20 per task) into ``rows.jsonl`` beside it. One thread.
Resumable: a run whose last checkpoint exists is not retrained.
"""
import argparse
import json
import pathlib

import torch as th
from stable_baselines3.common.callbacks import CheckpointCallback

from sb3_nfhiql import NFHIQL
from sb3_nfhiql.common.algorithm.losses import MAX_AWR_WEIGHT, awr_info, awr_loss, awr_weights, prefixed
from sb3_nfhiql.datasets import builtin_dataset_path, load_dataset
from sb3_nfhiql.evaluation import evaluate_goal_reaching
from sb3_nfhiql.hyperparams import default_config_path, read_hyperparams, safe_literal_eval
from sb3_nfhiql.nfhiql.losses import hiql_passes, low_actor_loss, value_loss

th.set_num_threads(1)
ENV = "pointmaze-medium-navigate-v0"


class NormalisedHighNFHIQL(NFHIQL):
    """NF-HIQL with ``A_h / std(A_h)`` in the high level's AWR weights (std of the batch, no gradient)."""

    def compute_losses(self, batch):
        p, x = self.policy, hiql_passes(self.policy, batch)
        v_loss, v_info = value_loss(x, batch, self.discount, self.expectile)
        adv = x.high_adv / (x.high_adv.std() + 1e-6)
        weights = awr_weights(adv, self.high_alpha, MAX_AWR_WEIGHT)
        high_loss = awr_loss(p.high_actor.log_prob(x.high_target, p.high_context(x.s, x.high_goals)), weights)
        high_info = awr_info(high_loss, x.high_adv, weights, p.high_actor.max_log_scale())
        low_loss, low_info = low_actor_loss(p, x, batch, self.low_alpha)
        info = {**prefixed("value", v_info), **prefixed("high_actor", high_info), **prefixed("low_actor", low_info)}
        return v_loss + high_loss + low_loss, info


parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("seed", type=int)
parser.add_argument("out", type=pathlib.Path)
parser.add_argument("--steps", type=int, default=6000)
parser.add_argument("--every", type=int, default=1500)
parser.add_argument("--alpha", type=float, default=1.0, help="high_alpha, in units of the advantages' std")
parser.add_argument("--plain", action="store_true", help="the baseline: NF-HIQL as shipped (the preset's high_alpha)")
parser.add_argument("--preset", default="cpu")
parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
args = parser.parse_args()

changes = {k: safe_literal_eval(v, k) for k, v in (item.split("=", 1) for item in args.set)}
cls = NFHIQL if args.plain else NormalisedHighNFHIQL
variant = "plain" if args.plain else f"norm{args.alpha:g}"
run = args.out / (f"nfhiql_s{args.seed}_{variant}" + "".join(f"_{k}={v}" for k, v in changes.items()))
run = pathlib.Path(str(run).replace('"', ""))
last = run / f"model_{args.steps}_steps.zip"
if not last.exists():
    hp = read_hyperparams(default_config_path("nfhiql"), ENV, NFHIQL, args.preset)
    kwargs = {**hp.algo_kwargs, **changes, **({} if args.plain else {"high_alpha": args.alpha})}
    dataset = load_dataset(builtin_dataset_path(ENV), seed=args.seed)
    model = cls(hp.policy, dataset=dataset, seed=args.seed, device="cpu", **kwargs)
    model.learn(args.steps, callback=CheckpointCallback(args.every, str(run), name_prefix="model"), log_interval=300)
rows = run / "rows.jsonl"
done = {json.loads(line)["step"] for line in rows.read_text().splitlines()} if rows.exists() else set()
for step in range(args.every, args.steps + 1, args.every):
    if step in done:
        continue
    model = cls.load(run / f"model_{step}_steps.zip", device="cpu")
    result = evaluate_goal_reaching(model, ENV, episodes_per_task=20, n_envs=10, seed=1000)
    per_task = [float(s) for s in result.task_success_rates]
    row = {"seed": args.seed, "step": step, "variant": variant, "changes": changes, "env_seed": 1000,
           "overall": result.overall_success, "per_task": per_task}
    with rows.open("a") as f:
        f.write(json.dumps(row) + "\n")
    print(json.dumps(row), flush=True)
