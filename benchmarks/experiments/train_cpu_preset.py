"""Train NF-HIQL / HIQL on pointmaze-medium-navigate-v0 with the @cpu entries, checkpoints every 5k steps.

Resumable: a run whose final zip exists is skipped.

    python benchmarks/experiments/train_cpu_preset.py ALGO SEED [STEPS=20000] [OUT=logs/experiments]
"""
import pathlib, sys, time
import torch as th
from stable_baselines3.common.callbacks import CheckpointCallback
from sb3_nfhiql.algos import get_algo
from sb3_nfhiql.datasets import load_dataset, builtin_dataset_path
from sb3_nfhiql.hyperparams import default_config_path, read_hyperparams

th.set_num_threads(1)
env = "pointmaze-medium-navigate-v0"
steps = int(sys.argv[3]) if len(sys.argv) > 3 else 20000
algo, seed = sys.argv[1], int(sys.argv[2])
out = pathlib.Path(sys.argv[4] if len(sys.argv) > 4 else "logs/experiments") / f"{algo}_s{seed}"
if (out / f"model_{steps}.zip").exists():
    sys.exit(0)
cls = get_algo(algo)
hp = read_hyperparams(default_config_path(algo), env, cls, "cpu")
ds = load_dataset(builtin_dataset_path(env), seed=seed)
model = cls(hp.policy, dataset=ds, seed=seed, device="cpu", verbose=0, **hp.algo_kwargs)
t = time.time()
model.learn(steps, callback=CheckpointCallback(5000, str(out), name_prefix="model"), log_interval=1000)
model.save(out / f"model_{steps}.zip")
print(algo, seed, "done in", time.time() - t, flush=True)
