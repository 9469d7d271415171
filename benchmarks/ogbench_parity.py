"""Our agents beside OGBench's own JAX agents on the same data, sizes, settings and steps, evaluated by the same
code on the same episodes: is ours at parity with the reference?

    python benchmarks/ogbench_parity.py --ogbench /tmp/ogbench --venv /tmp/ogb-venv \\
        --env cube-single-play-v0 --algos gciql gcivl hiql --seeds 0 1 --steps 20000 --eval-at 10000 15000 20000 \\
        --out benchmarks/studies/ogbench_parity/cube-single

For each algorithm, seed and side (``ours``, ``ogbench``) one run: train ``--steps`` updates on the built-in
dataset (``sb3_nfhiql.builtin_dataset_path(env)``, the same file for both sides), evaluate at each ``--eval-at``
step with :func:`sb3_nfhiql.evaluate_goal_reaching` (OGBench's 5 tasks, ``--eval-episodes`` per task, env seed
``--eval-seed``, deterministic actions: our heads' ``"zero"`` output, OGBench's ``sample_actions`` at temperature
0). OGBench's agent runs in its own venv (``benchmarks/ogbench_agent_worker.py``: their ``impls/`` only, never this
package) and answers the evaluation's observations with actions over a pipe, so both sides meet the same episodes.

Settings (both sides): OGBench's ``get_config()`` and its flags for cube and scene (GCIQL: DDPG+BC with
``alpha`` 1; GCIVL: ``alpha`` 10; HIQL: 10 subgoal steps), except the sizes (``--batch-size``, ``--hidden``: one
width for every network, 3 layers). Every run is one line of
``runs.jsonl`` in ``--out`` (written when it ends); a re-run skips the runs already there with the same settings.
A run of another method by ``sb3-nfhiql train`` (no OGBench side) joins the table with ``--record-run RUN_DIR
--record-command "sb3-nfhiql train ..."``, one line of ``other_runs.jsonl``.
One thread per side (``torch.set_num_threads(1)``; the worker pinned to one CPU).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from collections.abc import Sequence
from typing import Any

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from record_cells import mean_std  # noqa: E402

from ogbench_reference import WorkerProcess, impls_error, resolve_impls, venv_error, venv_python  # noqa: E402

WORKER = HERE / "ogbench_agent_worker.py"
ALGOS = ("gciql", "gcivl", "hiql", "gcbc")
# What each algorithm sets beyond the shared defaults, in our argument names (OGBench's get_config() uses the same
# ones): OGBench's values and its flags for cube and scene (impls/hyperparameters.sh).
SETTINGS: dict[str, dict[str, Any]] = {
    "gciql": dict(expectile=0.9, alpha=1.0, actor_loss="ddpgbc"),
    "gcivl": dict(expectile=0.9, alpha=10.0),
    "hiql": dict(expectile=0.7, high_alpha=3.0, low_alpha=3.0, subgoal_steps=10, rep_dim=10),
    "gcbc": {},
}


def our_kwargs(algo: str, args: argparse.Namespace) -> dict[str, Any]:
    hidden = (args.hidden,) * 3
    if algo == "hiql":
        policy = dict(value_hidden=hidden, high_actor_kwargs=dict(hidden=hidden), low_actor_kwargs=dict(hidden=hidden))
    elif algo == "gcbc":
        policy = dict(actor_kwargs=dict(hidden=hidden))
    else:
        policy = dict(value_hidden=hidden, actor_kwargs=dict(hidden=hidden))
    return dict(learning_rate=args.lr, batch_size=args.batch_size, policy_kwargs=policy, **SETTINGS[algo])


def ogbench_config(algo: str, args: argparse.Namespace) -> dict[str, Any]:
    hidden = [args.hidden] * 3
    config = dict(lr=args.lr, batch_size=args.batch_size, actor_hidden_dims=hidden, **SETTINGS[algo])
    if algo != "gcbc":
        config["value_hidden_dims"] = hidden
    return config


class WorkerPolicy:
    """OGBench's agent in its venv, with SB3's ``predict`` (what :func:`evaluate_goal_reaching` calls)."""

    def __init__(self, algo: str, seed: int, dataset: pathlib.Path, args: argparse.Namespace) -> None:
        self.worker = WorkerProcess(
            [str(venv_python(args.venv)), str(WORKER), "--impls", str(args.impls), "--agent", algo, "--dataset",
             str(dataset), "--config", json.dumps(ogbench_config(algo, args)), "--seed", str(seed), "--threads", "1"],
            threads=1)

    def train(self, steps: int) -> float:
        """``steps`` more updates; the worker's training seconds so far."""
        return self.worker.request(json.dumps({"cmd": "train", "steps": steps}), "trained")["seconds"]

    def predict(self, observation: dict[str, Any], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[Any, Any]:
        import numpy as np

        message = {"cmd": "act", "observations": np.asarray(observation["observation"]).tolist(),
                   "goals": np.asarray(observation["desired_goal"]).tolist()}
        return np.asarray(self.worker.request(json.dumps(message), "actions")["actions"], np.float32), state

    def close(self) -> None:
        self.worker.close()


class OurPolicy:
    """Our agent behind the same two calls as :class:`WorkerPolicy`."""

    def __init__(self, algo: str, seed: int, dataset: pathlib.Path, args: argparse.Namespace) -> None:
        import torch as th

        from sb3_nfhiql import load_dataset
        from sb3_nfhiql.algos import get_algo

        th.set_num_threads(1)
        self.model = get_algo(algo)(dataset=load_dataset(dataset), seed=seed, device="cpu", **our_kwargs(algo, args))
        self.seconds = 0.0

    def train(self, steps: int) -> float:
        t = time.perf_counter()
        self.model.learn(steps, reset_num_timesteps=False)
        self.seconds += time.perf_counter() - t
        return self.seconds

    def predict(self, observation: dict[str, Any], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[Any, Any]:
        return self.model.predict(observation, state, episode_start, deterministic=deterministic)

    def close(self) -> None:
        pass


def run_key(algo: str, side: str, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    """What makes two runs the same run: a row whose key differs is not skipped."""
    return dict(env=args.env, algo=algo, side=side, seed=seed, steps=args.steps, eval_at=sorted(args.eval_at),
                eval_episodes=args.eval_episodes, eval_seed=args.eval_seed, dataset_episodes=args.dataset_episodes,
                max_episode_steps=args.max_episode_steps,
                ours=our_kwargs(algo, args) if side == "ours" else None,
                ogbench=ogbench_config(algo, args) if side == "ogbench" else None)


def one_run(algo: str, side: str, seed: int, args: argparse.Namespace) -> dict[str, Any]:
    from sb3_nfhiql import evaluate_goal_reaching
    from sb3_nfhiql.datasets import builtin_dataset_path

    dataset = builtin_dataset_path(args.env, num_episodes=args.dataset_episodes)
    agent = (OurPolicy if side == "ours" else WorkerPolicy)(algo, seed, dataset, args)
    curve: list[dict[str, Any]] = []
    try:
        done = 0
        for step in sorted(args.eval_at):
            seconds = agent.train(step - done)
            done = step
            t = time.perf_counter()
            env_kwargs = {} if args.max_episode_steps is None else {"max_episode_steps": args.max_episode_steps}
            result = evaluate_goal_reaching(agent, args.env, episodes_per_task=args.eval_episodes,
                                            n_envs=args.eval_episodes, seed=args.eval_seed, env_kwargs=env_kwargs)
            curve.append(dict(step=step, overall=100 * result.overall_success,
                              tasks=[100 * float(s) for s in result.task_success_rates], train_seconds=seconds,
                              eval_seconds=time.perf_counter() - t))
            print(f"{side:8s} {algo} seed {seed} step {step}: {curve[-1]['overall']:5.1f}% "
                  f"(tasks {' '.join(f'{s:.0f}' for s in curve[-1]['tasks'])}; train {seconds:.0f} s)", flush=True)
    finally:
        agent.close()
    return {**run_key(algo, side, seed, args), "curve": curve}


def read_runs(path: pathlib.Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []


def last_three(curve: list[dict[str, Any]]) -> float:
    """OGBench's protocol: the mean of the last three evaluations."""
    tail = curve[-3:]
    return sum(point["overall"] for point in tail) / len(tail)


def tasks_last_three(curves: Sequence[list[dict[str, Any]]]) -> str:
    """Each task's success over the last three evaluations, mean over the runs: ``80/0/0/0/0`` (an env's overall
    figure can hide that only one of its tasks is solved)."""
    per_run = [[sum(p["tasks"][i] for p in curve[-3:]) / len(curve[-3:]) for i in range(len(curve[-1]["tasks"]))]
               for curve in curves]
    return "/".join(f"{sum(run[i] for run in per_run) / len(per_run):.0f}" for i in range(len(per_run[0])))


def table(runs: list[dict[str, Any]], other_runs: Sequence[dict[str, Any]] = ()) -> list[str]:
    """The markdown table of one env's runs (the study's report.md and the results record print the same): per
    method and side the mean success at each evaluation step, the last three evaluations per seed and per task, and
    the seconds per 1k updates; then one row per ``other_runs`` entry (a ``train`` run, :func:`train_run_row`)."""
    import statistics

    from sb3_nfhiql.algos import display_name

    steps = sorted({p["step"] for r in runs for p in r["curve"]})
    settings = runs[0]["ours"] or runs[0]["ogbench"]
    lines = [f"**{runs[0]['env']}** (batch {settings['batch_size']}, {runs[0]['eval_episodes']} episodes per task, "
             f"{max(r['steps'] for r in runs) // 1000}k updates)",
             "", "| method | side | " + " | ".join(f"{s // 1000}k" for s in steps)
             + " | last three (per seed) | per task, last three | s per 1k steps |",
             "|---|---|" + "---|" * (len(steps) + 3)]
    for algo in dict.fromkeys(r["algo"] for r in runs):
        for side, label in (("ours", "ours"), ("ogbench", "OGBench JAX")):
            group = sorted((r for r in runs if (r["algo"], r["side"]) == (algo, side)), key=lambda r: r["seed"])
            if not group:
                continue
            cells = []
            for step in steps:
                values = [p["overall"] for r in group for p in r["curve"] if p["step"] == step]
                cells.append(f"{statistics.mean(values):.1f}" if values else "-")
            finals = [last_three(r["curve"]) for r in group]
            speed = statistics.mean(r["curve"][-1]["train_seconds"] / r["steps"] * 1000 for r in group)
            lines.append(f"| {display_name(algo)} | {label} | " + " | ".join(cells) + f" | {mean_std(finals)} "
                         f"({', '.join(f'{f:.0f}' for f in finals)}) | {tasks_last_three([r['curve'] for r in group])} "
                         f"| {speed:.1f} |")
    for run in other_runs:
        cells = [next((f"{p['overall']:.1f}" for p in run["curve"] if p["step"] == step), "-") for step in steps]
        lines.append(f"| {display_name(run['algo'])} | ours, `train` (seed {run['seed']}, {run['entry']}) | "
                     + " | ".join(cells) + f" | - | - | {run['seconds_per_1k']:.1f} |")
    return lines


def train_run_row(run_dir: pathlib.Path, command: str) -> dict[str, Any]:
    """A ``sb3-nfhiql train`` run folder as a row of ``other_runs.jsonl``: its entry and seed, the curve of its
    evaluation callback (``evaluations.npz``) and its training seconds per 1k steps (``summary.json``)."""
    import numpy as np
    import yaml

    (config_path,) = sorted(run_dir.glob("*/config.yml"))
    config = yaml.safe_load(config_path.read_text())
    flags = yaml.safe_load((config_path.parent / "args.yml").read_text())
    summary = json.loads((run_dir / "summary.json").read_text())
    with np.load(run_dir / "evaluations.npz") as ev:
        curve = [dict(step=int(t), overall=100 * float(s.mean()), tasks=[100 * float(x) for x in ts])
                 for t, s, ts in zip(ev["timesteps"], ev["successes"], ev["task_successes"])]
    return dict(env=config_path.parent.name, algo=flags["algo"], seed=flags["seed"], entry=config["entry"],
                command=command, curve=curve, seconds_per_1k=summary["train_seconds"] / curve[-1]["step"] * 1000,
                final_eval=summary.get("final_eval"))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ogbench", type=pathlib.Path, required=True, help="an OGBench checkout or its impls/")
    parser.add_argument("--venv", type=pathlib.Path, required=True, help="the JAX worker's virtual environment")
    parser.add_argument("--env", default="cube-single-play-v0", help="a built-in dataset name")
    parser.add_argument("--algos", nargs="+", default=["gciql", "gcivl", "hiql"], choices=ALGOS)
    parser.add_argument("--sides", nargs="+", default=["ours", "ogbench"], choices=("ours", "ogbench"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--eval-at", type=int, nargs="+", default=[10000, 15000, 20000])
    parser.add_argument("--eval-episodes", type=int, default=10, help="per task (OGBench: 50)")
    parser.add_argument("--eval-seed", type=int, default=10_000, help="env seed of the evaluation episodes")
    parser.add_argument("--max-episode-steps", type=int, default=None, help="evaluation episode limit (the env's)")
    parser.add_argument("--dataset-episodes", type=int, default=None, help="episodes of the dataset (default 1000)")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--hidden", type=int, default=256, help="width of every network (3 layers)")
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--out", type=pathlib.Path, required=True, help="folder of runs.jsonl and report.md")
    parser.add_argument("--report", action="store_true", help="only write the report of the runs already there")
    parser.add_argument("--record-run", type=pathlib.Path, default=None, metavar="RUN_DIR",
                        help="add a `sb3-nfhiql train` run folder to other_runs.jsonl (no training), then report")
    parser.add_argument("--record-command", default=None, help="the train command of --record-run, for its row")
    return parser


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    impls = resolve_impls(args.ogbench)
    if args.record_run is not None:
        if not (args.record_run / "evaluations.npz").is_file() or not (args.record_run / "summary.json").is_file():
            parser.error(f"--record-run: expected a finished train run folder (evaluations.npz, summary.json), "
                         f"found {str(args.record_run)!r}")
        if not args.record_command:
            parser.error("--record-command: expected the train command of --record-run, found none")
        args.report = True
    if impls is None and "ogbench" in args.sides and not args.report:
        parser.error(impls_error(args.ogbench))
    if "ogbench" in args.sides and not args.report and not venv_python(args.venv).is_file():
        parser.error(venv_error(args.venv))
    args.impls = impls
    if max(args.eval_at) != args.steps or min(args.eval_at) < 1:
        parser.error(f"--eval-at: expected steps in [1, --steps] ending at --steps {args.steps}, found {args.eval_at}")
    for flag in ("steps", "eval_episodes", "batch_size", "hidden"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag.replace('_', '-')}: expected a positive count, found {getattr(args, flag)}")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "runs.jsonl"
    if not args.report:
        for seed in args.seeds:
            for algo in args.algos:
                for side in args.sides:
                    key = json.loads(json.dumps(run_key(algo, side, seed, args)))  # as the file holds it
                    if any({k: r.get(k) for k in key} == key for r in read_runs(path)):
                        print(f"skip {side} {algo} seed {seed}: in {path}")
                        continue
                    row = one_run(algo, side, seed, args)
                    with open(path, "a") as f:
                        f.write(json.dumps(row) + "\n")
    if args.record_run is not None:
        with open(args.out / "other_runs.jsonl", "a") as f:
            f.write(json.dumps(train_run_row(args.record_run, args.record_command)) + "\n")
    runs = read_runs(path)
    if runs:
        text = "\n".join(table(runs, read_runs(args.out / "other_runs.jsonl")))
        (args.out / "report.md").write_text(text + "\n")
        print(text)


if __name__ == "__main__":
    main()
