"""Train NF-HIQL's pointmaze-medium @cpu entry (batch 128, as ``../faster_steps/``'s cheaper variant) for M minutes
on one thread and keep exponential moving averages of the policy's weights beside it: at every checkpoint (every
``--every`` steps) and at the end, the trained weights and each average are saved as their own zip
(``model_S.zip``, ``ema0.999_S.zip``, ...), so that one run answers whether averaged weights swing less between
checkpoints than the trained ones. The averages never feed back into training: the trained weights are the
same as a run without them.

Averaging covers every parameter of the policy (value, goal representation and both flows), so that the high
actor's subgoals and the representation the low actor reads stay from the same average. Early on the decay
is ``min(decay, (1 + t) / (10 + t))`` (the usual warm-up), so that the average does not remember the
initial weights.

Resumable: a run whose final zips exist is skipped.

    python benchmarks/studies/main_job/averaged/train_averaged.py SEED OUT [--minutes 15] [--decays 0.999 0.9995]
"""

import argparse
import json
import pathlib
import sys

import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_nfhiql import NFHIQL
from sb3_nfhiql.common.algorithm.budget import StopTrainingOnTimeBudget, gemm_gflops
from sb3_nfhiql.datasets import builtin_dataset_path, load_dataset
from sb3_nfhiql.hyperparams import default_config_path, read_hyperparams

ENV = "pointmaze-medium-navigate-v0"


class AveragedWeights(BaseCallback):
    """Exponential moving averages of the policy's parameters, one per decay, saved with the trained weights."""

    def __init__(self, decays: list[float], every: int, out: pathlib.Path) -> None:
        super().__init__()
        self.decays, self.every, self.out = decays, every, out
        self.averages: dict[float, list[th.Tensor]] = {}

    def _params(self) -> list[th.Tensor]:
        return [p.detach() for p in self.model.policy.parameters()]

    def _on_training_start(self) -> None:
        self.averages = {d: [p.clone() for p in self._params()] for d in self.decays}

    def _on_step(self) -> bool:
        t, params = self.model.num_timesteps, self._params()
        for decay, average in self.averages.items():
            th._foreach_lerp_(average, params, 1.0 - min(decay, (1 + t) / (10 + t)))
        if t % self.every == 0:
            self.save(str(t))
        return True

    def save(self, label: str) -> None:
        """``model_LABEL.zip`` with the trained weights and ``emaD_LABEL.zip`` with each average."""
        self.model.save(self.out / f"model_{label}.zip")
        trained = [p.clone() for p in self._params()]
        with th.no_grad():
            for decay, average in self.averages.items():
                th._foreach_copy_(self._params(), average)
                self.model.save(self.out / f"ema{decay}_{label}.zip")
            th._foreach_copy_(self._params(), trained)


parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("seed", type=int)
parser.add_argument("out", type=pathlib.Path)
parser.add_argument("--minutes", type=float, default=15.0)
parser.add_argument("--decays", type=float, nargs="+", default=[0.999, 0.9995])
parser.add_argument("--every", type=int, default=2500)
parser.add_argument("--batch-size", type=int, default=128)
args = parser.parse_args()
out = args.out / f"nfhiql_s{args.seed}_batch{args.batch_size}_minutes{args.minutes:g}"
if (out / "model_final.zip").exists():
    sys.exit(0)
out.mkdir(parents=True, exist_ok=True)
th.set_num_threads(1)
hp = read_hyperparams(default_config_path("nfhiql"), ENV, NFHIQL, "cpu")
kwargs = {**hp.algo_kwargs, "batch_size": args.batch_size}
model = NFHIQL(hp.policy, dataset=load_dataset(builtin_dataset_path(ENV), seed=args.seed), seed=args.seed,
               device="cpu", **kwargs)
averaged, budget = AveragedWeights(args.decays, args.every, out), StopTrainingOnTimeBudget(60 * args.minutes)
model.learn(1_000_000, callback=[averaged, budget], log_interval=1000)
(out / "budget.json").write_text(json.dumps({"minutes": args.minutes, "steps": model.num_timesteps,
                                             "training_seconds": budget.training_seconds(),
                                             "gemm_gflops": gemm_gflops(), "threads": 1}))
averaged.save("final")
print(out.name, "done at", model.num_timesteps, "steps", flush=True)
