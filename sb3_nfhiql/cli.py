"""``sb3-nfhiql``: train, enjoy (evaluate), generate datasets and plot learning curves, in rl-zoo's layout.

``sb3-nfhiql train`` with no argument is the main job: NF-HIQL on pointmaze-medium-navigate with the CPU entry
of ``zoo_configs/nfhiql.yml``, built-in data generated on first use, evaluated on the 5 tasks.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time
from typing import Any, Optional, Sequence

import numpy as np
import yaml

DEFAULT_ENV = "pointmaze-medium-navigate-v0"
DEFAULT_ALGO = "nfhiql"


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algo", default=DEFAULT_ALGO, help="algorithm name (nfhiql, hiql, gciql, nfgciql, gcbc)")
    p.add_argument("--env", default=None, help=f"env / dataset id (default {DEFAULT_ENV})")
    p.add_argument("-f", "--log-folder", default="logs", help="root of the runs")
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    p.add_argument("--eval-episodes", type=int, default=None, help="episodes per evaluation task")
    p.add_argument("--n-eval-envs", type=int, default=None, help="envs per evaluation task (default: one per episode, up to 10)")
    p.add_argument("--eval-env-kwargs", type=str, nargs="*", default=None, help="key:value passed to the eval env")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-v", "--verbose", type=int, default=1)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-nfhiql", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command")

    train = sub.add_parser("train", help="train an agent from an offline dataset")
    _add_common(train)
    train.add_argument("-conf", "--conf-file", default=None, help="YAML hyperparameters (default zoo_configs/ALGO.yml)")
    train.add_argument("--preset", default=None, help="entry ENV@PRESET of the YAML file (cpu, authors); "
                       "default: 'cpu' when --env is not given (the main job), else the ENV entry")
    train.add_argument("--dataset", default=None, help="dataset path or built-in name (default: the env's built-in)")
    train.add_argument("--dataset-fraction", type=float, default=None, help="keep this share of the episodes")
    train.add_argument("--dataset-episodes", type=int, default=None, help="episodes of a generated built-in dataset")
    train.add_argument("-n", "--n-timesteps", type=int, default=None, help="gradient steps (overrides the YAML)")
    train.add_argument("--eval-freq", type=int, default=None, help="evaluate every N gradient steps (<= 0: never)")
    train.add_argument("--save-freq", type=int, default=-1, help="checkpoint every N gradient steps (<= 0: never)")
    train.add_argument("--log-interval", type=int, default=None, help="gradient steps between log lines")
    train.add_argument("-tb", "--tensorboard-log", default=None, help="TensorBoard folder")
    train.add_argument("-params", "--hyperparams", type=str, nargs="+", default=None, help="key:value overrides")
    train.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    train.add_argument("--no-final-eval", action="store_true", help="skip the final evaluation")

    enjoy = sub.add_parser("enjoy", aliases=["eval"], help="evaluate a trained run with OGBench's protocol")
    _add_common(enjoy)
    enjoy.add_argument("--exp-id", type=int, default=0, help="run number (0: the latest)")
    enjoy.add_argument("--load-best", action="store_true", help="load best_model.zip")
    enjoy.add_argument("--load-checkpoint", type=int, default=None, help="load rl_model_N_steps.zip")
    enjoy.add_argument("--model", default=None, help="path of a model zip (instead of a run folder)")
    enjoy.add_argument("--stochastic", action="store_true", help="sample actions instead of the deterministic ones")
    enjoy.add_argument("--video-dir", default=None, help="record one episode per task (needs MUJOCO_GL)")
    enjoy.add_argument("--allow-pickle", action="store_true",
                       help="load a zip without a manifest (sb3-nfhiql <= 0.3.0) by unpickling it: this runs any "
                       "code the file holds, so only for files from a source you trust")

    gen = sub.add_parser("generate", help="generate a built-in dataset into the cache")
    gen.add_argument("--env", default=DEFAULT_ENV, help="built-in dataset name")
    gen.add_argument("--split", default="train", choices=["train", "val"])
    gen.add_argument("--num-episodes", type=int, default=None)
    gen.add_argument("--episode-length", type=int, default=None)
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--n-workers", type=int, default=1)
    gen.add_argument("--cache-dir", default=None)

    plot = sub.add_parser("plot", help="plot success vs gradient steps of one or several runs")
    plot.add_argument("runs", nargs="+", help="run folders (holding evaluations.npz)")
    plot.add_argument("-o", "--output", default="learning_curve.png")
    plot.add_argument("--title", default=None)
    return parser


# ---- helpers ----------------------------------------------------------------------------------------------
def _set_threads(threads: Optional[int]) -> None:
    if threads is not None:
        import torch as th

        if threads < 1:
            raise ValueError(f"--threads: expected an integer >= 1, found {threads}")
        th.set_num_threads(threads)


def _kv(items: Optional[list[str]]) -> dict[str, Any]:
    from sb3_nfhiql.hyperparams import parse_overrides

    return parse_overrides(items)


def next_run_dir(log_folder: str, algo: str, env_id: str) -> pathlib.Path:
    """rl-zoo's ``LOG/ALGO/ENV_N`` with N one more than the latest."""
    root = pathlib.Path(log_folder) / algo
    ids = [int(p.name.rsplit("_", 1)[1]) for p in root.glob(f"{env_id}_*") if p.name.rsplit("_", 1)[1].isdigit()]
    return root / f"{env_id}_{max(ids, default=0) + 1}"


def find_run_dir(log_folder: str, algo: str, env_id: str, exp_id: int = 0) -> pathlib.Path:
    root = pathlib.Path(log_folder) / algo
    if exp_id > 0:
        run = root / f"{env_id}_{exp_id}"
    else:
        ids = [int(p.name.rsplit("_", 1)[1]) for p in root.glob(f"{env_id}_*") if p.name.rsplit("_", 1)[1].isdigit()]
        if not ids:
            raise FileNotFoundError(f"--log-folder: expected runs {root}/{env_id}_N, found none")
        run = root / f"{env_id}_{max(ids)}"
    if not run.is_dir():
        raise FileNotFoundError(f"--exp-id: expected a run folder {run}, found none")
    return run


def success_table(result: Any) -> str:
    """Per-task success as a small markdown table."""
    lines = ["| task | success | mean length |", "|---|---|---|"]
    for t, s, n in zip(result.task_ids, result.task_success_rates, result.task_mean_lengths):
        lines.append(f"| {t} | {100 * s:.1f}% | {n:.0f} |")
    lines.append(f"| **overall** | **{100 * result.overall_success:.1f}%** | |")
    return "\n".join(lines)


def plot_runs(runs: Sequence[os.PathLike | str], output: os.PathLike | str, title: Optional[str] = None) -> pathlib.Path:
    """Success rate vs gradient steps from each run's ``evaluations.npz`` into a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for run in runs:
        path = pathlib.Path(run) / "evaluations.npz"
        if not path.exists():
            raise FileNotFoundError(f"runs: expected {path}, found no file")
        data = np.load(path, allow_pickle=False)
        success = 100 * np.asarray(data["successes"], float).mean(axis=1)
        ax.plot(data["timesteps"], success, marker="o", label=pathlib.Path(run).name)
    ax.set_xlabel("gradient steps")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title or "success vs gradient steps")
    fig.tight_layout()
    output = pathlib.Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(output, dpi=120)
    plt.close(fig)
    return output


# ---- commands ---------------------------------------------------------------------------------------------
def train(args: argparse.Namespace) -> pathlib.Path:
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.logger import configure

    from sb3_nfhiql.algos import get_algo
    from sb3_nfhiql.datasets import load_dataset
    from sb3_nfhiql.evaluation import GoalEvalCallback, evaluate_goal_reaching
    from sb3_nfhiql.hyperparams import default_config_path, read_hyperparams

    started = time.time()
    _set_threads(args.threads)
    env_id = args.env or DEFAULT_ENV
    preset = args.preset if args.preset is not None else ("cpu" if args.env is None else "reference")
    algo_cls = get_algo(args.algo)
    conf = pathlib.Path(args.conf_file) if args.conf_file else default_config_path(args.algo)
    # Everything the user wrote is checked before any data is generated or loaded.
    hp = read_hyperparams(conf, env_id, algo_cls, preset, overrides=_kv(args.hyperparams))
    eval_env_kwargs = {**hp.env_kwargs, **_kv(args.eval_env_kwargs)}
    n_timesteps = args.n_timesteps if args.n_timesteps is not None else hp.n_timesteps
    eval_freq = args.eval_freq if args.eval_freq is not None else max(n_timesteps // 4, 1)
    eval_episodes = args.eval_episodes if args.eval_episodes is not None else int(hp.raw.get("eval_episodes", 10))
    n_eval_envs = args.n_eval_envs or min(eval_episodes, 10)

    run_dir = next_run_dir(args.log_folder, args.algo, env_id)
    params_dir = run_dir / env_id
    params_dir.mkdir(parents=True, exist_ok=True)
    (params_dir / "config.yml").write_text(yaml.safe_dump({**hp.raw, "entry": hp.entry}, sort_keys=True))
    # env_kwargs as rl-zoo's enjoy reads them from args.yml
    saved_args = {**{k: v for k, v in sorted(vars(args).items()) if k != "func"}, "env_kwargs": hp.env_kwargs or None}
    (params_dir / "args.yml").write_text(yaml.safe_dump(saved_args))
    print(f"Run folder: {run_dir}  (entry {hp.entry!r} of {conf})")

    source = args.dataset or hp.dataset or env_id
    dataset_kwargs = dict(hp.algo_kwargs.pop("dataset_kwargs", {}) or {})
    episodes = args.dataset_episodes or dataset_kwargs.pop("generate_episodes", None)
    from sb3_nfhiql.datasets import BUILTIN_DATASETS, builtin_dataset_path

    if episodes is not None and source not in BUILTIN_DATASETS:
        raise ValueError(f"--dataset-episodes: expected a built-in dataset name, found {source!r}")
    if source in BUILTIN_DATASETS:
        # Generated on first use, by as many processes as there are cores.
        source = builtin_dataset_path(source, num_episodes=episodes, n_workers=min(os.cpu_count() or 1, 4), verbose=args.verbose)
    dataset = load_dataset(source, fraction=args.dataset_fraction, seed=args.seed, **dataset_kwargs)
    print(f"Dataset: {dataset!r}")

    model = algo_cls(
        hp.policy, env=None, dataset=dataset, seed=args.seed, device=args.device, verbose=args.verbose,
        tensorboard_log=args.tensorboard_log, **hp.algo_kwargs,
    )
    formats = ["stdout", "csv"] + (["tensorboard"] if _has_tensorboard() else [])
    model.set_logger(configure(str(run_dir), formats if args.verbose else ["csv"]))

    callbacks: list[Any] = []
    if eval_freq > 0:
        callbacks.append(
            GoalEvalCallback(
                env_id, eval_freq=eval_freq, episodes_per_task=eval_episodes, n_envs=n_eval_envs, seed=args.seed,
                env_kwargs=eval_env_kwargs, best_model_save_path=run_dir, log_path=run_dir, verbose=args.verbose,
            )
        )
    if args.save_freq > 0:
        callbacks.append(CheckpointCallback(save_freq=args.save_freq, save_path=str(run_dir), name_prefix="rl_model"))
    log_interval = args.log_interval or max(min(n_timesteps // 20, 5000), 1)
    model.learn(n_timesteps, callback=callbacks, log_interval=log_interval, progress_bar=not args.no_progress)
    model.save(run_dir / f"{env_id}.zip")
    print(f"Saved {run_dir / (env_id + '.zip')}")

    summary: dict[str, Any] = {"run": str(run_dir), "n_timesteps": n_timesteps, "train_seconds": time.time() - started}
    if (run_dir / "evaluations.npz").exists():
        png = plot_runs([run_dir], run_dir / "learning_curve.png", title=f"{args.algo} on {env_id}")
        print(f"Learning curve: {png}")
    if not args.no_final_eval:
        last = callbacks[0].last_result if callbacks and isinstance(callbacks[0], GoalEvalCallback) else None
        if last is not None and callbacks[0].evaluations_timesteps[-1] == model.num_timesteps:
            result = last  # the callback has just evaluated the final model
        else:
            result = evaluate_goal_reaching(
                model, env_id, episodes_per_task=eval_episodes, n_envs=n_eval_envs, seed=args.seed + 1000,
                env_kwargs=eval_env_kwargs, progress_bar=not args.no_progress,
            )
        print(f"\nFinal evaluation ({eval_episodes} episodes per task, deterministic):\n{success_table(result)}")
        summary["final_eval"] = result.as_dict()
    summary["total_seconds"] = time.time() - started
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"Done in {summary['total_seconds']:.0f} s")
    return run_dir


def _has_tensorboard() -> bool:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def enjoy(args: argparse.Namespace) -> Any:
    from sb3_nfhiql.algos import get_algo
    from sb3_nfhiql.evaluation import evaluate_goal_reaching

    _set_threads(args.threads)
    env_id = args.env or DEFAULT_ENV
    algo_cls = get_algo(args.algo)
    env_kwargs: dict[str, Any] = {}
    if args.model:
        path = pathlib.Path(args.model)
    else:
        run = find_run_dir(args.log_folder, args.algo, env_id, args.exp_id)
        if args.load_checkpoint is not None:
            path = run / f"rl_model_{args.load_checkpoint}_steps.zip"
        elif args.load_best:
            path = run / "best_model.zip"
        else:
            path = run / f"{env_id}.zip"
        config = run / env_id / "config.yml"
        if config.exists():
            env_kwargs = dict((yaml.safe_load(config.read_text()) or {}).get("env_kwargs") or {})
    env_kwargs.update(_kv(args.eval_env_kwargs))
    model = algo_cls.load(path, device=args.device, allow_pickle=args.allow_pickle)
    print(f"Loaded {path}")
    episodes = args.eval_episodes or 50
    result = evaluate_goal_reaching(
        model, env_id, episodes_per_task=episodes, deterministic=not args.stochastic,
        n_envs=args.n_eval_envs or min(episodes, 10),
        seed=args.seed, env_kwargs=env_kwargs, progress_bar=True, render_video_dir=args.video_dir,
    )
    print(success_table(result))
    return result


def generate(args: argparse.Namespace) -> pathlib.Path:
    from sb3_nfhiql.datasets import builtin_dataset_path

    path = builtin_dataset_path(
        args.env, split=args.split, num_episodes=args.num_episodes, episode_length=args.episode_length,
        seed=args.seed, cache_dir=args.cache_dir, n_workers=args.n_workers,
    )
    print(path)
    return path


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        argv = ["train"]  # the main job
    args = parser.parse_args(argv)
    if args.command == "train":
        train(args)
    elif args.command in ("enjoy", "eval"):
        enjoy(args)
    elif args.command == "generate":
        generate(args)
    elif args.command == "plot":
        print(plot_runs(args.runs, args.output, args.title))
    else:
        parser.print_help()
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
