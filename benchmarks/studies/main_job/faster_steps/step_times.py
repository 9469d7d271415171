"""ms per NF-HIQL step of pointmaze-medium's ``@cpu`` entry, the two cheaper candidates and the entry with
averaged weights (``ema_decay``, the main job's since 0.10.0), turn by turn in one process on one thread
(synthetic data of pointmaze's widths, eager: the runs compile, which changes all of them alike).

    OMP_NUM_THREADS=1 python benchmarks/studies/main_job/faster_steps/step_times.py [--rounds 4] [--steps 15]
        [--threads 1]
"""

import argparse
import pathlib
import statistics
import sys

import torch as th

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[3]))
from sb3_nfhiql.algos import get_algo  # noqa: E402
from sb3_nfhiql.hyperparams import default_config_path, read_hyperparams  # noqa: E402

from speed import synthetic_dataset  # noqa: E402
from step_limit import median_ms  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--rounds", type=int, default=4)
parser.add_argument("--steps", type=int, default=15)
parser.add_argument("--threads", type=int, default=1)
args = parser.parse_args()
th.set_num_threads(args.threads)
cls = get_algo("nfhiql")
hp = read_hyperparams(default_config_path("nfhiql"), "pointmaze-medium-navigate-v0", cls, "cpu")
base = {k: v for k, v in hp.algo_kwargs.items() if k not in ("dataset_kwargs", "compile_losses")}
pk = base["policy_kwargs"]
smaller = {**pk, "high_actor_kwargs": {**pk["high_actor_kwargs"], "n_couplings": 4, "hidden": (256, 256),
                                       "context_encoder": (256, 256)},
           "low_actor_kwargs": {**pk["low_actor_kwargs"], "hidden": (128, 128)}}
candidates = {"@cpu entry": {}, "batch 128": {"batch_size": 128},
              "batch 128, smaller flows": {"batch_size": 128, "policy_kwargs": smaller},
              "@cpu entry, averaged weights": {"ema_decay": 0.999}}
data = synthetic_dataset(2, 2)
models = {}
for name, change in candidates.items():
    models[name] = cls(hp.policy, dataset=data, seed=0, device="cpu", compile_losses=False, **{**base, **change})
    models[name].learn(30)
    models[name].policy.set_training_mode(True)
times: dict[str, list[float]] = {name: [] for name in models}
for _ in range(args.rounds):
    for name, model in models.items():
        times[name].append(median_ms(model.train_step, args.steps))
for name, values in times.items():
    params = sum(p.numel() for p in models[name].policy.parameters())
    print(f"{name}: {statistics.median(values):.1f} ms per step (rounds: "
          f"{', '.join(f'{v:.1f}' for v in values)}), {params / 1e6:.2f}M parameters")
