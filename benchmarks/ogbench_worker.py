"""OGBench's own JAX HIQL update, timed inside OGBench's virtual environment: the worker half of
``benchmarks/ogbench_reference.py``, which starts it (one process per thread count) and talks to it line by line.

It imports only NumPy, JAX and OGBench's ``impls/agents/hiql.py`` and ``impls/utils/`` from the checkout it is
given, never this package, so it runs in a venv with nothing but ``jax jaxlib flax optax distrax ml_collections``.

    VENV/bin/python benchmarks/ogbench_worker.py --impls OGBENCH/impls --threads 1 --steps 20

Protocol: every line it writes for the parent starts with ``OGB `` and carries one JSON object (anything else a
library prints goes to stderr). First ``{"event": "ready", ...}`` after building the agent and compiling its update;
then, for each ``round`` line read from stdin, ``{"event": "round", ...}`` with the ms of each of ``--steps``
updates on a fixed batch (``update_ms``) and of ``--steps`` sample-then-update steps (``step_ms``), and the cores
each kind used; ``quit`` or the end of stdin ends it. A failure is reported as ``{"event": "error", "message": ...}``.
(distrax brings TensorFlow Probability's JAX substrate with it, not TensorFlow.)
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import pathlib
import sys
import time
import traceback
from collections.abc import Callable
from typing import Any, TextIO

PREFIX = "OGB "


def pin_cpus(threads: int) -> list[int]:
    """Restrict this process to its first ``threads`` allowed CPUs, before JAX starts: XLA sizes its CPU thread
    pool from the affinity mask (jax-ml/jax#1539), the one limit it is known to honour. Linux only: elsewhere
    nothing is pinned and an empty list returned."""
    if not hasattr(os, "sched_setaffinity"):
        return []
    cpus = sorted(os.sched_getaffinity(0))[:threads]
    os.sched_setaffinity(0, cpus)
    return cpus


def load_agent(impls: pathlib.Path, name: str) -> Any:
    """``impls/agents/<name>.py`` as a module. By file path: ``agents/__init__`` would import every other agent too.
    ``impls`` goes on ``sys.path`` because the agents import ``utils.encoders`` etc. (``utils/__init__`` is empty)."""
    sys.path.insert(0, str(impls))
    spec = importlib.util.spec_from_file_location(f"ogbench_agents_{name}", impls / "agents" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # flax's dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


def load_hiql(impls: pathlib.Path) -> Any:
    """``impls/agents/hiql.py`` (see :func:`load_agent`)."""
    return load_agent(impls, "hiql")


def configured(module: Any, overrides_json: str) -> Any:
    """The agent module's ``get_config()`` with the JSON overrides laid over it (lists become tuples); a key the
    config does not have is refused."""
    config = module.get_config()
    overrides = json.loads(overrides_json)
    unknown = sorted(set(overrides) - set(config))
    if unknown:
        raise KeyError(f"config keys {config['agent_name']} does not have: {unknown}")
    for key, value in overrides.items():
        config[key] = tuple(value) if isinstance(value, list) else value
    return config


def synthetic_episodes(obs_dim: int, act_dim: int, episodes: int, length: int, seed: int) -> dict[str, Any]:
    """Random-walk episodes, the same recipe as ``benchmarks/speed.py``'s ``synthetic_dataset``, as the fields
    OGBench's ``Dataset.create`` takes (its non-compact form: ``next_observations`` stored)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    n = episodes * length
    obs = np.cumsum(rng.standard_normal((n, obs_dim)).astype(np.float32) * 0.1, axis=0)
    next_obs = np.concatenate([obs[1:], obs[-1:]])
    terminals = np.zeros(n, np.float32)
    terminals[length - 1 :: length] = 1.0
    actions = rng.uniform(-1, 1, (n, act_dim)).astype(np.float32)
    return dict(observations=obs, actions=actions, next_observations=next_obs, terminals=terminals)


class Reference:
    """OGBench's HIQL agent at its default config, its dataset sampler, and a fixed batch for update-only timing."""

    def __init__(self, impls: pathlib.Path, obs_dim: int, act_dim: int, seed: int) -> None:
        import jax
        import numpy as np

        hiql = load_hiql(impls)  # puts impls on sys.path first
        from utils.datasets import Dataset, HGCDataset  # OGBench's impls/utils, not a package of ours

        self.config = hiql.get_config()
        np.random.seed(seed)  # their sampler draws from NumPy's global generator, as impls/main.py seeds it
        fields = synthetic_episodes(obs_dim, act_dim, episodes=50, length=201, seed=seed)
        self.dataset = HGCDataset(Dataset.create(**fields), self.config)
        example = self.dataset.sample(1)  # as impls/main.py: ex_observations (1, obs_dim), ex_actions (1, act_dim)
        self.agent = hiql.HIQLAgent.create(seed, example["observations"], example["actions"], self.config)
        # Already on the device, so "update" times the jitted update alone.
        self.batch = jax.device_put(self.dataset.sample(self.config["batch_size"]))
        self.jax = jax

    def update(self, batch: Any) -> None:
        # The update is asynchronous: wait for the new agent and its info, or the time would be dispatch only.
        self.agent, info = self.agent.update(batch)
        self.jax.block_until_ready((self.agent, info))

    def update_fixed(self) -> None:
        self.update(self.batch)

    def sample_and_update(self) -> None:
        # impls/main.py's training loop: a fresh NumPy batch from HGCDataset, then agent.update.
        self.update(self.dataset.sample(self.config["batch_size"]))

    def summary(self) -> dict[str, Any]:
        keys = ("batch_size", "value_hidden_dims", "actor_hidden_dims", "layer_norm", "rep_dim", "subgoal_steps",
                "discount", "tau", "expectile", "low_alpha", "high_alpha", "lr", "const_std", "low_actor_rep_grad")
        return {k: self.config[k] for k in keys}


def timed_round(fn: Callable[[], None], steps: int) -> tuple[list[float], float]:
    """ms of each call, and the cores the calls used on average (CPU seconds of every thread / wall seconds)."""
    times = []
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for _ in range(steps):
        t = time.perf_counter()
        fn()
        times.append(1000 * (time.perf_counter() - t))
    return times, (time.process_time() - cpu0) / max(time.perf_counter() - wall0, 1e-9)


def os_threads() -> int | None:
    """Threads this process runs (Linux), XLA's pool included: what pinning left."""
    task = pathlib.Path("/proc/self/task")
    return len(list(task.iterdir())) if task.is_dir() else None


def send(out: TextIO, **message: Any) -> None:
    out.write(PREFIX + json.dumps(message) + "\n")
    out.flush()


def run_protocol(work: Callable[[argparse.Namespace, TextIO], None], args: argparse.Namespace) -> None:
    """``work(args, out)`` with the protocol's stream as ``out`` and stdout sent to stderr (a stray print must not
    break the protocol); an exception is reported as an ``error`` message where the parent reads, then exit 1."""
    out, sys.stdout = sys.stdout, sys.stderr
    try:
        work(args, out)
    except Exception as exc:
        traceback.print_exc()
        send(out, event="error", message=f"{type(exc).__name__}: {exc}")
        sys.exit(1)


def serve(args: argparse.Namespace, out: TextIO) -> None:
    cpus = pin_cpus(args.threads)
    import jax

    t = time.perf_counter()
    ref = Reference(pathlib.Path(args.impls), args.obs_dim, args.act_dim, args.seed)
    build_s = time.perf_counter() - t
    # The first update compiles (tens of seconds). The NumPy batch (float64 rewards and masks, canonicalised to
    # float32) and the updated agent add dispatch-cache entries but reuse that executable: first_s shows it.
    first_s = [timed_round(fn, 1)[0][0] / 1000 for fn in (ref.update_fixed, ref.sample_and_update)]
    for _ in range(args.warmup):
        ref.update_fixed()
        ref.sample_and_update()
    import flax

    send(out, event="ready", build_s=build_s, first_update_s=first_s[0], first_sample_update_s=first_s[1],
         jax=jax.__version__, flax=flax.__version__,
         devices=[str(d) for d in jax.devices()], cpus=cpus, os_threads=os_threads(),
         xla_flags=os.environ.get("XLA_FLAGS", ""), config=ref.summary(),
         batch={k: list(v.shape) for k, v in sorted(ref.batch.items())})
    for line in sys.stdin:
        command = line.strip()
        if command == "quit":
            return
        if command != "round":
            send(out, event="error", message=f"unknown command {command!r}: expected 'round' or 'quit'")
            continue
        update_ms, update_cores = timed_round(ref.update_fixed, args.steps)
        step_ms, step_cores = timed_round(ref.sample_and_update, args.steps)
        send(out, event="round", update_ms=update_ms, update_cores=update_cores, step_ms=step_ms,
             step_cores=step_cores)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--impls", required=True, help="OGBench's impls/ folder (with agents/hiql.py)")
    parser.add_argument("--threads", type=int, default=1, help="CPUs to pin this process to")
    parser.add_argument("--steps", type=int, default=20, help="timed updates per round")
    parser.add_argument("--warmup", type=int, default=3, help="untimed updates of each kind after compiling")
    parser.add_argument("--obs-dim", type=int, default=29)
    parser.add_argument("--act-dim", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    run_protocol(serve, parser.parse_args())


if __name__ == "__main__":
    main()
