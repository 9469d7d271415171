"""OGBench's own JAX HIQL trained on one of our datasets, its value read at named points: the worker half of
``benchmarks/value_reference.py``, which starts it in OGBench's virtual environment.

Like ``ogbench_worker.py`` it imports only NumPy, JAX and OGBench's ``impls/`` (never this package). It trains
``impls/main.py``'s loop (an ``HGCDataset`` batch, then ``agent.update``) for ``--steps`` updates with the config
overrides it is given, and at each of ``--checkpoints`` writes one line ``OGB {"event": "values", ...}`` with
``V(s, g) = mean(v1, v2)`` of the online value network at every point, for the one goal.

    VENV/bin/python benchmarks/ogbench_value_worker.py --impls OGBENCH/impls --dataset DATA.npz \
        --config '{"batch_size": 128, ...}' --points '{"start": [8.32, 16.69], ...}' --goal 3.31 11.52 \
        --steps 20000 --checkpoints 5000 10000 20000 --seed 0

The dataset is a file in OGBench's own layout (``observations``, ``actions``, ``terminals`` marking each episode's
last step), turned into transitions as OGBench's ``load_dataset`` does for a regular (non-compact) dataset: each
episode's last observation is only a next observation.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time
from typing import Any

from ogbench_worker import configured, load_hiql, pin_cpus, run_protocol, send


def transitions(path: pathlib.Path) -> dict[str, Any]:
    """``observations, actions, next_observations, terminals`` (terminal = the episode's last transition)."""
    import numpy as np

    with np.load(path) as file:
        obs = file["observations"].astype(np.float32)
        actions = file["actions"].astype(np.float32)
        ends = file["terminals"].astype(bool)
    keep = ~ends  # an episode's last row has no next observation
    next_keep = np.concatenate([[False], keep[:-1]])
    last = np.concatenate([ends[1:], [True]])[keep]
    return dict(observations=obs[keep], actions=actions[keep], next_observations=obs[next_keep],
                terminals=last.astype(np.float32))


def train(args: argparse.Namespace, out: Any) -> None:
    cpus = pin_cpus(args.threads)
    import jax
    import numpy as np

    hiql = load_hiql(pathlib.Path(args.impls))
    from utils.datasets import Dataset, HGCDataset  # OGBench's impls/utils

    config = configured(hiql, args.config)
    overrides = json.loads(args.config)
    np.random.seed(args.seed)  # their sampler draws from NumPy's global generator, as impls/main.py seeds it
    fields = transitions(pathlib.Path(args.dataset))
    points = json.loads(args.points)
    names = list(points)
    obs = np.asarray([points[n] for n in names], np.float32)
    goals = np.repeat(np.asarray([args.goal], np.float32), len(names), axis=0)
    if args.standardize:  # as our policies scale their inputs: by the dataset's mean and std
        mean, std = fields["observations"].mean(0), fields["observations"].std(0) + 1e-6
        for key in ("observations", "next_observations"):
            fields[key] = (fields[key] - mean) / std
        obs, goals = (obs - mean) / std, (goals - mean) / std
    dataset = HGCDataset(Dataset.create(**fields), config)
    example = dataset.sample(1)
    agent = hiql.HIQLAgent.create(args.seed, example["observations"], example["actions"], config)
    checkpoints = sorted(set(args.checkpoints) | {args.steps})
    send(out, event="ready", cpus=cpus, jax=jax.__version__, size=int(dataset.size),
         config={k: config[k] for k in sorted(overrides)})
    t = time.perf_counter()
    for step in range(1, args.steps + 1):
        agent, info = agent.update(dataset.sample(config["batch_size"]))
        if step in checkpoints:
            v1, v2 = agent.network.select("value")(obs, goals)
            values = np.asarray((v1 + v2) / 2)
            send(out, event="values", step=step, seconds=time.perf_counter() - t,
                 values={n: float(v) for n, v in zip(names, values)},
                 value_loss=float(info["value/value_loss"]) if "value/value_loss" in info else None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--impls", required=True, help="OGBench's impls/ folder (with agents/hiql.py)")
    parser.add_argument("--dataset", required=True, help="an .npz in OGBench's layout")
    parser.add_argument("--config", default="{}", help="JSON: overrides of impls/agents/hiql.py's get_config()")
    parser.add_argument("--points", required=True, help='JSON: {"name": [x, y], ...}')
    parser.add_argument("--goal", type=float, nargs="+", required=True)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--checkpoints", type=int, nargs="*", default=[])
    parser.add_argument("--standardize", action="store_true",
                        help="standardise observations (and the points and goal) by the dataset's mean and std")
    parser.add_argument("--threads", type=int, default=1, help="CPUs to pin this process to")
    parser.add_argument("--seed", type=int, default=0)
    run_protocol(train, parser.parse_args())


if __name__ == "__main__":
    main()
