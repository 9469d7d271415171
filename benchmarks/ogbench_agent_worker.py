"""OGBench's own JAX agents (``impls/agents/{gcbc,gciql,gcivl,hiql}.py``) trained on one of our datasets and
asked for actions: the worker half of ``benchmarks/ogbench_parity.py``, which starts it in OGBench's virtual
environment and runs the evaluation episodes itself (the same code and seeds as for our agents).

Like ``ogbench_worker.py`` it imports only NumPy, JAX and OGBench's ``impls/`` (never this package). It builds
``impls/main.py``'s pieces (the agent's ``dataset_class`` over the dataset's transitions, the agent from
``get_config()`` with the given overrides), then answers JSON lines on stdin:

- ``{"cmd": "train", "steps": N}``: N more updates (a batch, then ``agent.update``, as ``impls/main.py``'s loop);
  replies ``{"event": "trained", "step": total, "seconds": ...}``;
- ``{"cmd": "act", "observations": [[...]], "goals": [[...]]}``: ``agent.sample_actions`` at temperature 0
  (OGBench's evaluation default, the deterministic action); replies ``{"event": "actions", "actions": [[...]]}``;
- ``quit``.

    VENV/bin/python benchmarks/ogbench_agent_worker.py --impls OGBENCH/impls --agent gciql --dataset DATA.npz \
        --config '{"batch_size": 256, "actor_loss": "awr", "alpha": 3.0}' --seed 0
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from typing import Any

from ogbench_value_worker import transitions
from ogbench_worker import configured, load_agent, pin_cpus, run_protocol, send

AGENTS = {"gcbc": "GCBCAgent", "gciql": "GCIQLAgent", "gcivl": "GCIVLAgent", "hiql": "HIQLAgent"}


def serve(args: argparse.Namespace, out: Any) -> None:
    cpus = pin_cpus(args.threads)
    import jax
    import numpy as np

    module = load_agent(pathlib.Path(args.impls), args.agent)
    from utils import datasets  # OGBench's impls/utils

    config = configured(module, args.config)
    np.random.seed(args.seed)  # their samplers draw from NumPy's global generator, as impls/main.py seeds it
    dataset_class = getattr(datasets, config["dataset_class"])
    dataset = dataset_class(datasets.Dataset.create(**transitions(pathlib.Path(args.dataset))), config)
    example = dataset.sample(1)
    agent = getattr(module, AGENTS[args.agent]).create(args.seed, example["observations"], example["actions"], config)
    act = jax.jit(lambda agent, obs, goals, key: agent.sample_actions(obs, goals, seed=key, temperature=0.0))
    key = jax.random.PRNGKey(args.seed)
    send(out, event="ready", cpus=cpus, jax=jax.__version__, size=int(dataset.size),
         config={k: config[k] for k in sorted(config) if not isinstance(config[k], dict)})
    step, seconds = 0, 0.0
    for line in sys.stdin:
        line = line.strip()
        if line == "quit":
            return
        message = json.loads(line)
        if message["cmd"] == "train":
            t = time.perf_counter()
            for _ in range(int(message["steps"])):
                agent, _ = agent.update(dataset.sample(config["batch_size"]))
            jax.block_until_ready(agent)
            step += int(message["steps"])
            seconds += time.perf_counter() - t
            send(out, event="trained", step=step, seconds=seconds)
        elif message["cmd"] == "act":
            key, sub = jax.random.split(key)
            obs = np.asarray(message["observations"], np.float32)
            goals = np.asarray(message["goals"], np.float32)
            send(out, event="actions", actions=np.asarray(act(agent, obs, goals, sub)).tolist())
        else:
            send(out, event="error", message=f"unknown command {message['cmd']!r}: expected train, act or quit")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--impls", required=True, help="OGBench's impls/ folder")
    parser.add_argument("--agent", required=True, choices=sorted(AGENTS))
    parser.add_argument("--dataset", required=True, help="an .npz in OGBench's layout")
    parser.add_argument("--config", default="{}", help="JSON: overrides of the agent's get_config()")
    parser.add_argument("--threads", type=int, default=1, help="CPUs to pin this process to")
    parser.add_argument("--seed", type=int, default=0)
    run_protocol(serve, parser.parse_args())


if __name__ == "__main__":
    main()
