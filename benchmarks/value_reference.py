"""The value at task 3's dead-end corner: ours against OGBench's own JAX HIQL, same dataset, sizes and steps.

Task 3 of pointmaze-medium starts in cell (5, 3) and ends in cell (4, 2). The two cells touch at one corner, between
two walls, and both real routes are 6 cells long (down-left through (6, 3), or up-right through (5, 4)). A value that
ranks the corner above the start cell's exits points the high level at a dead end. Cell (i, j) is centred at
x = 4 j - 4, y = 4 i - 4. This script reads ``V(s, g)`` at named points of those routes, for task 3's goal, with the
steps it implies (``V = -(1 - gamma^n) / (1 - gamma)``, gamma 0.99), and the margin that matters: the corner's value
minus the better exit's (positive = the dead end looks closer than the way out).

Sides (``--sides``), each trained per seed on the built-in pointmaze-medium-navigate-v0 data with the ``@cpu``
entry of ``zoo_configs/hiql.yml`` (``--preset``), the value read at every ``--checkpoints`` step:

- ``ours``: this package's HIQL (``--algos`` adds ``nfhiql``, whose value is trained the same way);
- ``ogbench``: OGBench's ``impls/agents/hiql.py`` in its own venv (``benchmarks/ogbench_value_worker.py``), with
  that entry's settings mapped onto its config, on the same file;
- ``ogbench-std``: the same with observations standardised by the dataset's mean and std, as our policies scale
  their inputs (OGBench feeds raw coordinates), so a difference between the first two can be traced to it or not.

Resumable: rows go to ``--out`` (JSON lines) as they come, and a (side, algo, seed) with its last checkpoint there
is skipped. One thread per process; run two sides at once in two processes on a 2-core machine.

    python benchmarks/value_reference.py --sides ours ogbench ogbench-std --ogbench OGBENCH --venv VENV \
        --seeds 0 1 2 --steps 20000 --out ROWS.jsonl
    python benchmarks/value_reference.py --report ROWS.jsonl [ROWS.jsonl ...]
    python benchmarks/value_reference.py --model hiql MODEL.zip        # one trained zip's values

OGBench's venv is the one ``benchmarks/ogbench_reference.py`` documents (jax jaxlib flax optax distrax
ml_collections).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import statistics
import subprocess
import sys
import tempfile
from typing import Any

from ogbench_worker import PREFIX

from ogbench_reference import resolve_impls, venv_python, worker_env

ENV = "pointmaze-medium-navigate-v0"
GAMMA = 0.99
POINTS = {"start (task 3)": (8.32, 16.69), "corner, between walls": (6.67, 14.7), "exit down, cell (6,3)": (8, 20),
          "exit right, cell (5,4)": (12, 16), "route right, cell (4,4)": (12, 12), "route right, cell (3,3)": (8, 8),
          "route left, cell (6,1)": (0, 20), "route left, cell (4,1)": (0, 12), "goal": (3.31, 11.52)}
CORNER, EXITS = "corner, between walls", ("exit down, cell (6,3)", "exit right, cell (5,4)")
WORKER = pathlib.Path(__file__).with_name("ogbench_value_worker.py")
SIDES = ("ours", "ogbench", "ogbench-std")


def implied_steps(v: float) -> float:
    """n with ``-(1 - gamma^n) / (1 - gamma) = v``; NaN outside the range a -1-per-step value can take."""
    return math.log1p(v * (1 - GAMMA)) / math.log(GAMMA) if -1 / (1 - GAMMA) < v < 0 else float("nan")


def corner_margin(values: dict[str, float]) -> float:
    return values[CORNER] - max(values[e] for e in EXITS)


def policy_values(policy: Any) -> dict[str, float]:
    """``V(s, g)`` (the ensemble's mean) of a trained policy at every point, for task 3's goal."""
    import torch as th

    names = list(POINTS)
    with th.no_grad():
        s = policy.scale_obs(th.tensor([POINTS[n] for n in names], dtype=th.float32))
        g = policy.scale_goal(th.tensor([POINTS["goal"]] * len(names), dtype=th.float32))
        v = policy.values(s, policy.goal_rep(s, g)).reshape(-1, len(names)).mean(0)
    return dict(zip(names, v.tolist()))


def entry(algo: str, preset: str) -> tuple[Any, dict[str, Any]]:
    from sb3_nfhiql.algos import get_algo
    from sb3_nfhiql.hyperparams import default_config_path, read_hyperparams

    cls = get_algo(algo)
    hp = read_hyperparams(default_config_path(algo), ENV, cls, preset)
    return cls, hp.algo_kwargs


def ogbench_config(kwargs: dict[str, Any]) -> dict[str, Any]:
    """Our HIQL entry in the names of OGBench's ``get_config()``; refused where it cannot say the same thing."""
    policy = kwargs.get("policy_kwargs", {})
    high = policy.get("high_actor_kwargs", {}).get("hidden")
    low = policy.get("low_actor_kwargs", {}).get("hidden")
    if high != low:
        raise SystemExit(f"OGBench's HIQL has one actor_hidden_dims: the entry's actors differ ({high} / {low})")
    config = {"lr": kwargs["learning_rate"], "actor_hidden_dims": list(high), "value_hidden_dims":
              list(policy["value_hidden"])}
    for key in ("batch_size", "discount", "tau", "expectile", "high_alpha", "low_alpha", "subgoal_steps", "rep_dim",
                "value_p_curgoal", "value_p_trajgoal", "value_p_randomgoal", "actor_p_curgoal", "actor_p_trajgoal",
                "actor_p_randomgoal"):
        if key in kwargs:
            config[key] = kwargs[key]
    return config


def train_ours(algo: str, seed: int, args: argparse.Namespace) -> list[dict[str, Any]]:
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_nfhiql.datasets import builtin_dataset_path, load_dataset

    th.set_num_threads(1)
    cls, kwargs = entry(algo, args.preset)
    kwargs.pop("n_timesteps", None)
    rows, checkpoints = [], sorted(set(args.checkpoints) | {args.steps})

    class ReadValues(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps in checkpoints:
                rows.append(dict(side="ours", algo=algo, seed=seed, step=self.num_timesteps,
                                 values=policy_values(self.model.policy)))
            return True

    ds = load_dataset(builtin_dataset_path(ENV), seed=seed)
    model = cls("MultiInputPolicy", dataset=ds, seed=seed, device="cpu", verbose=0, **kwargs)
    model.learn(args.steps, callback=ReadValues())
    return rows


def train_ogbench(side: str, seed: int, args: argparse.Namespace) -> list[dict[str, Any]]:
    from sb3_nfhiql.datasets import builtin_dataset_path

    impls = resolve_impls(pathlib.Path(args.ogbench))
    if impls is None:
        raise SystemExit(f"--ogbench: expected an OGBench checkout or its impls/ folder, found {args.ogbench!r}")
    _, kwargs = entry("hiql", args.preset)
    command = [str(venv_python(pathlib.Path(args.venv))), str(WORKER), "--impls", str(impls),
               "--dataset", str(builtin_dataset_path(ENV)), "--config", json.dumps(ogbench_config(kwargs)),
               "--points", json.dumps(POINTS), "--goal", *map(str, POINTS["goal"]), "--steps", str(args.steps),
               "--checkpoints", *map(str, args.checkpoints), "--seed", str(seed), "--threads", "1"]
    if side == "ogbench-std":
        command.append("--standardize")
    rows = []
    with tempfile.TemporaryFile(mode="w+") as err:
        proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=err, text=True, env=worker_env(1))
        assert proc.stdout is not None
        for line in proc.stdout:
            if not line.startswith(PREFIX):
                continue
            msg = json.loads(line[len(PREFIX):])
            if msg["event"] == "error":
                err.seek(0)
                raise SystemExit(f"the JAX worker failed: {msg['message']}\n{err.read()[-3000:]}")
            if msg["event"] == "values":
                rows.append(dict(side=side, algo="hiql", seed=seed, step=msg["step"], values=msg["values"],
                                 seconds=msg["seconds"]))
                print(f"{side} seed {seed} step {msg['step']}: corner margin {corner_margin(msg['values']):+.1f}",
                      flush=True)
        if proc.wait() != 0:
            err.seek(0)
            raise SystemExit(f"the JAX worker exited with status {proc.returncode}:\n{err.read()[-3000:]}")
    return rows


def read_rows(path: pathlib.Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []


def report(rows: list[dict[str, Any]]) -> str:
    """Per (side, algo, step): each point's mean V over seeds (and the steps it implies), then the corner margin
    per seed."""
    groups: dict[tuple[str, str, int], list[dict[str, float]]] = {}
    seeds: dict[tuple[str, str, int], list[int]] = {}
    for r in rows:
        key = (r["side"], r["algo"], r["step"])
        groups.setdefault(key, []).append(r["values"])
        seeds.setdefault(key, []).append(r["seed"])
    keys = sorted(groups, key=lambda k: (k[2], SIDES.index(k[0]) if k[0] in SIDES else 9, k[1]))
    head = ["point"] + [f"{side} {algo} @{step / 1000:g}k (n={len(groups[(side, algo, step)])})"
                        for side, algo, step in keys]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for name in POINTS:
        cells = []
        for k in keys:
            v = statistics.mean(g[name] for g in groups[k])
            cells.append(f"{v:.1f} (~{implied_steps(v):.0f})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    margins = []
    for k in keys:
        per_seed = sorted(zip(seeds[k], (corner_margin(g) for g in groups[k])))
        margins.append(", ".join(f"{m:+.1f}" for _, m in per_seed))
    lines.append("| **corner - better exit**, per seed | " + " | ".join(margins) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sides", nargs="+", choices=SIDES, default=["ours"])
    parser.add_argument("--algos", nargs="+", choices=("hiql", "nfhiql"), default=["hiql"],
                        help="our algorithms on the 'ours' side (OGBench's side is HIQL)")
    parser.add_argument("--ogbench", help="an OGBench checkout, or its impls/ folder (for the ogbench sides)")
    parser.add_argument("--venv", help="OGBench's venv (for the ogbench sides)")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--checkpoints", type=int, nargs="*", default=[3000, 6000, 10000])
    parser.add_argument("--out", default="benchmarks/out/value_reference.jsonl")
    parser.add_argument("--report", nargs="+", metavar="ROWS", help="print the table of rows files and exit")
    parser.add_argument("--model", nargs=2, metavar=("ALGO", "MODEL_ZIP"), help="print one zip's values and exit")
    args = parser.parse_args(argv)
    if args.model:
        from sb3_nfhiql.algos import get_algo

        values = policy_values(get_algo(args.model[0]).load(args.model[1], device="cpu").policy)
        for name, v in values.items():
            print(f"{name:24s} V = {v:7.2f}   ~{implied_steps(v):4.0f} steps")
        print(f"corner - better exit: {corner_margin(values):+.2f}")
        return
    if args.report:
        print(report([r for path in args.report for r in read_rows(pathlib.Path(path))]))
        return
    if any(s != "ours" for s in args.sides) and not (args.ogbench and args.venv):
        parser.error("the ogbench sides need --ogbench (a checkout or impls/) and --venv (its virtual environment)")
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for seed in args.seeds:
        for side in args.sides:
            for algo in args.algos if side == "ours" else ["hiql"]:
                done = any(r["side"] == side and r["algo"] == algo and r["seed"] == seed and r["step"] == args.steps
                           for r in read_rows(out))
                if done:
                    continue
                rows = train_ours(algo, seed, args) if side == "ours" else train_ogbench(side, seed, args)
                with out.open("a") as f:
                    f.writelines(json.dumps(r) + "\n" for r in rows)
                print(f"{side} {algo} seed {seed}: {len(rows)} rows -> {out}", flush=True)
    print(report(read_rows(out)))


if __name__ == "__main__":
    sys.exit(main())
