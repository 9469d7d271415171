"""The paper's comparison: algorithms x tasks x data fraction x seeds, in the OGBench protocol.

    python benchmarks/compare.py --config cpu --seeds 0 1 2 --workers 2          # sized for a 2-core CPU
    python benchmarks/compare.py --config full --device cuda --seeds 0 1 2 3 4    # the paper's protocol (1M steps)
    python benchmarks/compare.py --report-only --out benchmarks/out/compare       # table and plots from raw results
    python benchmarks/compare.py --config cpu --max-episodes 100 --out benchmarks/out/scarce  # 100 vs 50 episodes

Each run trains from a fresh copy of the dataset (``fraction`` keeps a seeded random half of the episodes; the
seed of the split is the run's seed), evaluates on the 5 tasks at regular points, and reports the mean of the
last three evaluations (OGBench: 800k, 900k, 1M). Raw results go to ``runs.jsonl``; ``table.md`` has the paper's
form (mean +- std over seeds); ``curves.png`` and ``fractions.png`` the plots.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import multiprocessing as mp
import pathlib
import statistics
import time
from typing import Any

CONFIGS: dict[str, dict[str, Any]] = {
    # zoo_configs' ENV@cpu entries, a few evaluations with few episodes: fits a 2-core CPU.
    "cpu": dict(
        preset="cpu", algos=["nfhiql", "hiql"], tasks=["pointmaze-medium-navigate-v0"], fractions=[1.0, 0.5],
        n_timesteps=None, n_evals=4, episodes_per_task=10, n_eval_envs=10,
    ),
    # The paper's / OGBench's protocol: reference entries, 1M steps, evaluations every 100k, 50 episodes per task.
    "full": dict(
        preset="reference", algos=["nfhiql", "hiql", "gciql", "nfgciql", "gcbc"],
        tasks=["pointmaze-medium-navigate-v0", "pointmaze-large-navigate-v0", "antmaze-medium-navigate-v0",
               "antsoccer-medium-navigate-v0", "antsoccer-arena-navigate-v0", "cube-single-play-v0", "scene-play-v0"],
        fractions=[1.0, 0.5], n_timesteps=1_000_000, n_evals=10, episodes_per_task=50, n_eval_envs=10,
    ),
}


@dataclasses.dataclass
class Run:
    algo: str
    task: str
    fraction: float
    seed: int
    preset: str
    n_timesteps: int | None
    n_evals: int
    episodes_per_task: int
    n_eval_envs: int
    device: str
    threads: int
    data_dir: str
    max_episodes: int | None = None


def run_one(run: Run) -> dict[str, Any]:
    import torch as th

    from sb3_nfhiql.algos import get_algo
    from sb3_nfhiql.datasets import load_dataset
    from sb3_nfhiql.evaluation import GoalEvalCallback
    from sb3_nfhiql.hyperparams import default_config_path, read_hyperparams

    th.set_num_threads(run.threads)
    started = time.time()
    cls = get_algo(run.algo)
    hp = read_hyperparams(default_config_path(run.algo), run.task, cls, run.preset)
    steps = run.n_timesteps or hp.n_timesteps
    kwargs = dict(hp.algo_kwargs)
    kwargs.pop("dataset_kwargs", None)
    from sb3_nfhiql.datasets import BUILTIN_DATASETS

    # Built-in datasets are generated; the others (antmaze, antsoccer) are OGBench files the user downloaded.
    source = hp.dataset or (run.task if run.task in BUILTIN_DATASETS else str(pathlib.Path(run.data_dir) / f"{run.task}.npz"))
    if run.max_episodes is None:
        dataset = load_dataset(source, fraction=None if run.fraction == 1.0 else run.fraction, seed=run.seed)
    else:  # a scarce-data regime: the first max_episodes episodes are "100%", a seeded half of them "50%"
        dataset = load_dataset(source, num_episodes=run.max_episodes)
        if run.fraction != 1.0:
            dataset = dataset.subsample(fraction=run.fraction, seed=run.seed)
    model = cls(hp.policy, dataset=dataset, seed=run.seed, device=run.device, **kwargs)
    eval_cb = GoalEvalCallback(
        run.task, eval_freq=max(steps // run.n_evals, 1), episodes_per_task=run.episodes_per_task,
        n_envs=run.n_eval_envs, seed=1000 + run.seed, env_kwargs=hp.env_kwargs, verbose=0,
    )
    model.learn(steps, callback=eval_cb, log_interval=max(steps // 10, 1))
    task_success = [list(map(float, t)) for t in eval_cb.evaluations_task_successes]
    successes = [statistics.mean(t) for t in task_success]  # OGBench: mean over tasks of per-task success
    return {
        **dataclasses.asdict(run), "n_timesteps": steps, "episodes": dataset.num_episodes,
        "timesteps": [int(t) for t in eval_cb.evaluations_timesteps], "success": successes,
        "task_success": task_success, "final": statistics.mean(successes[-3:]), "seconds": time.time() - started,
    }


def report(out: pathlib.Path) -> str:
    """Markdown table (mean +- std over seeds of the final success, %) and plots, from ``runs.jsonl``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines() if line.strip()]
    algos = sorted({r["algo"] for r in rows}, key=["nfhiql", "hiql", "nfgciql", "gciql", "gcbc"].index)
    tasks = sorted({r["task"] for r in rows})
    fractions = sorted({r["fraction"] for r in rows}, reverse=True)

    def cell(algo: str, task: str, fraction: float) -> tuple[list[float], str]:
        vals = [100 * r["final"] for r in rows if (r["algo"], r["task"], r["fraction"]) == (algo, task, fraction)]
        if not vals:
            return vals, "-"
        sd = statistics.stdev(vals) if len(vals) > 1 else 0.0
        return vals, f"{statistics.mean(vals):.1f} ± {sd:.1f} (n={len(vals)})"

    lines = []
    for fraction in fractions:
        lines.append(f"\n**{int(100 * fraction)}% of the dataset** (success %, mean ± std over seeds)\n")
        lines.append("| task | " + " | ".join(a.upper() for a in algos) + " |")
        lines.append("|---" * (len(algos) + 1) + "|")
        for task in tasks:
            lines.append(f"| {task} | " + " | ".join(cell(a, task, fraction)[1] for a in algos) + " |")
    if len(fractions) == 2:
        lines.append("\n**Drop from 100% to 50% of the data** (percentage points, mean over seeds; lower is better)\n")
        lines.append("| task | " + " | ".join(a.upper() for a in algos) + " |")
        lines.append("|---" * (len(algos) + 1) + "|")
        for task in tasks:
            cells = []
            for a in algos:
                full, half = cell(a, task, fractions[0])[0], cell(a, task, fractions[1])[0]
                cells.append(f"{statistics.mean(full) - statistics.mean(half):+.1f}" if full and half else "-")
            lines.append(f"| {task} | " + " | ".join(cells) + " |")
    table = "\n".join(lines)
    (out / "table.md").write_text(table + "\n")

    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for algo, fraction in itertools.product(algos, fractions):
            runs = [r for r in rows if (r["algo"], r["task"], r["fraction"]) == (algo, task, fraction)]
            if not runs:
                continue
            curve = 100 * np.mean([r["success"] for r in runs], axis=0)
            ax.plot(runs[0]["timesteps"], curve, marker="o", linestyle="-" if fraction == 1.0 else "--",
                    label=f"{algo} {int(100 * fraction)}%")
        ax.set_title(task)
        ax.set_xlabel("gradient steps")
        ax.set_ylabel("success (%)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.6), squeeze=False)
    width = 0.8 / max(len(fractions), 1)
    for ax, task in zip(axes[0], tasks):
        for i, fraction in enumerate(fractions):
            means, sds = [], []
            for a in algos:
                vals = cell(a, task, fraction)[0] or [0.0]
                means.append(statistics.mean(vals))
                sds.append(statistics.stdev(vals) if len(vals) > 1 else 0.0)
            ax.bar(np.arange(len(algos)) + i * width, means, width, yerr=sds, capsize=3, label=f"{int(100 * fraction)}%")
        ax.set_xticks(np.arange(len(algos)) + width * (len(fractions) - 1) / 2, [a.upper() for a in algos])
        ax.set_ylabel("success (%)")
        ax.set_title(task)
        ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fractions.png", dpi=110)
    plt.close(fig)
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="cpu", choices=list(CONFIGS))
    parser.add_argument("--algos", nargs="+", default=None)
    parser.add_argument("--tasks", nargs="+", default=None)
    parser.add_argument("--fractions", nargs="+", type=float, default=None)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("-n", "--n-timesteps", type=int, default=None, help="override the steps of every run")
    parser.add_argument("--workers", type=int, default=1, help="runs in parallel (one torch thread each)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per run")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--data-dir", default=str(pathlib.Path("~/.ogbench/data").expanduser()),
                        help="folder of OGBench .npz files for tasks without a built-in generator")
    parser.add_argument("--max-episodes", type=int, default=None,
                        help="keep the first N episodes as the 100%% dataset (a scarce-data regime)")
    parser.add_argument("--out", default="benchmarks/out/compare")
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.report_only:
        cfg = CONFIGS[args.config]
        done = set()
        if (out / "runs.jsonl").exists():  # resume: skip finished runs
            for line in (out / "runs.jsonl").read_text().splitlines():
                r = json.loads(line)
                done.add((r["algo"], r["task"], r["fraction"], r["seed"]))
        runs = [
            Run(a, t, f, s, cfg["preset"], args.n_timesteps or cfg["n_timesteps"], cfg["n_evals"],
                cfg["episodes_per_task"], cfg["n_eval_envs"], args.device, args.threads, args.data_dir, args.max_episodes)
            for s, t, f, a in itertools.product(
                args.seeds, args.tasks or cfg["tasks"], args.fractions or cfg["fractions"], args.algos or cfg["algos"]
            )
            if (a, t, f, s) not in done
        ]
        # Generate each dataset once, before the workers race for it.
        from sb3_nfhiql.datasets import BUILTIN_DATASETS, builtin_dataset_path

        for task in {r.task for r in runs}:
            if task in BUILTIN_DATASETS:
                builtin_dataset_path(task, n_workers=args.workers)
        started = time.time()
        print(f"{len(runs)} runs, {args.workers} at a time", flush=True)
        ctx = mp.get_context("spawn")
        with ctx.Pool(args.workers, maxtasksperchild=1) as pool, open(out / "runs.jsonl", "a") as f:
            for i, result in enumerate(pool.imap_unordered(run_one, runs), 1):
                f.write(json.dumps(result) + "\n")
                f.flush()
                print(
                    f"[{i}/{len(runs)}] {result['algo']} {result['task']} {result['fraction']:.0%} seed {result['seed']}:"
                    f" success {100 * result['final']:.1f}% ({result['seconds']:.0f} s; elapsed {time.time() - started:.0f} s)",
                    flush=True,
                )
    print(report(out))


if __name__ == "__main__":
    main()
