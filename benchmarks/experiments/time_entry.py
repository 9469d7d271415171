"""Milliseconds per gradient step of one YAML entry on pointmaze-medium's built-in dataset, as `train` runs it.

`benchmarks/speed.py` times the shipped sizes on synthetic data; this times a whole entry (its batch, networks,
`compile_losses`) through ``learn`` on the real dataset, after a warm-up that includes the compilation.

    python benchmarks/experiments/time_entry.py ALGO PRESET [--threads 1 2] [--steps 300] [--set KEY=VALUE ...]
    e.g. OPENBLAS_NUM_THREADS=1 python benchmarks/experiments/time_entry.py nfhiql cpu --threads 1 2

``--profile N`` then prints where N more steps spend their time (torch's profiler, by self CPU time).
"""
import argparse
import time

import torch as th

from sb3_nfhiql.algos import get_algo
from sb3_nfhiql.datasets import builtin_dataset_path, load_dataset
from sb3_nfhiql.hyperparams import default_config_path, read_hyperparams, safe_literal_eval

env = "pointmaze-medium-navigate-v0"
parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("algo"), parser.add_argument("preset")
parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
parser.add_argument("--steps", type=int, default=300)
parser.add_argument("--warmup", type=int, default=100)
parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
parser.add_argument("--profile", type=int, default=0, metavar="N", help="profile N more steps per thread count")
args = parser.parse_args()

cls = get_algo(args.algo)
hp = read_hyperparams(default_config_path(args.algo), env, cls, args.preset)
kwargs = {**hp.algo_kwargs, **{k: safe_literal_eval(v, k) for k, v in (s.split("=", 1) for s in args.set)}}
ds = load_dataset(builtin_dataset_path(env), seed=0)
for threads in args.threads:
    th.set_num_threads(threads)
    model = cls(hp.policy, dataset=ds, seed=0, device="cpu", verbose=0, **kwargs)
    model.learn(args.warmup)
    start = time.perf_counter()
    model.learn(args.steps, reset_num_timesteps=False)
    ms = 1000 * (time.perf_counter() - start) / args.steps
    print(f"{args.algo} {hp.entry} {args.set or ''} threads={threads}: {ms:.1f} ms per step", flush=True)
    if args.profile:
        from torch.profiler import ProfilerActivity, profile

        with profile(activities=[ProfilerActivity.CPU]) as prof:
            model.learn(args.profile, reset_num_timesteps=False)
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12), flush=True)
