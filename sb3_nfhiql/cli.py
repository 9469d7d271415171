"""``sb3-nfhiql``: train, enjoy (evaluate), generate datasets and plot learning curves, in rl-zoo's layout.

``sb3-nfhiql train`` with no argument is the main job: NF-HIQL on pointmaze-medium-navigate with the main entry
of ``zoo_configs/nfhiql.yml``, built-in data generated on first use, evaluated on the 5 tasks.

A mistake in the input (a flag, the YAML file, the dataset, a model zip) is reported as one line,
``sb3-nfhiql: error: ...``, with exit status 2, before any gradient step or file is written; ``--debug`` (or the
environment variable ``SB3_NFHIQL_DEBUG=1``) shows the full traceback instead.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import sys
import time
from collections.abc import Sequence
from typing import Any, NoReturn

import yaml

from sb3_nfhiql.cli_checks import (  # noqa: F401 - the command line's public names stay importable from here
    DEBUG_ENV_VAR,
    DEFAULT_ALGO,
    DEFAULT_ENV,
    PROG,
    TENSORBOARD_INSTALL,
    USER_ERRORS,
    MissingExtraError,
    _check_device,
    _check_folder,
    _check_int,
    _kv,
    _set_threads,
    _space_width,
    add_debug,
    check_widths,
    debug_requested,
    error_line,
    eval_settings,
    goal_env_widths,
    quiet_third_party_notices,
    require_tensorboard,
    run_reporting_errors,
)
from sb3_nfhiql.runs import (  # noqa: F401
    _discard_run_dir,
    _plain,
    _run_config,
    _run_ids,
    check_model_source,
    claim_run_dir,
    find_run_dir,
    holds_saved_model,
    load_run_model,
    model_file_name,
    next_run_dir,
    plot_runs,
    success_table,
    with_resumed_flags,
)


# ---- parser ------------------------------------------------------------------------------------------------
class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Defaults in the help, except None and False, whose meaning the help text itself says."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        # Identity, not equality: a default of 0 (``--seed``) is shown, though 0 == False.
        if action.default is None or action.default is False or action.default is argparse.SUPPRESS:
            return action.help
        return super()._get_help_string(action)


class _MainHelpFormatter(argparse.RawDescriptionHelpFormatter, _HelpFormatter):
    """The main parser's: its description is the module docstring, already broken into lines."""


class _Parser(argparse.ArgumentParser):
    """argparse's parser with its errors on one line, as the other input errors (argparse prints the usage too)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{PROG}: error: {message} (see: {self.prog} --help)\n")


def _add_common(p: argparse.ArgumentParser, default_episodes: str) -> None:
    from sb3_nfhiql.algos import ALGO_PATHS

    p.add_argument("--algo", default=DEFAULT_ALGO, help=f"algorithm name, one of {', '.join(ALGO_PATHS)}")
    p.add_argument("--env", default=None, help=f"env / dataset id (default {DEFAULT_ENV})")
    p.add_argument("-f", "--log-folder", default="logs", help="root of the runs")
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"], help="torch device")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    p.add_argument("--eval-episodes", type=int, default=None,
                   help=f"episodes per evaluation task (default: {default_episodes})")
    p.add_argument("--n-eval-envs", type=int, default=None,
                   help="envs per evaluation task (default: one per episode, up to 10)")
    p.add_argument("--eval-env-kwargs", type=str, nargs="*", default=None, help="key:value passed to the eval env")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("-v", "--verbose", type=int, default=1, help="0: quiet, 1: log lines and progress")
    add_debug(p, argparse.SUPPRESS)


def _add_model_source(p: argparse.ArgumentParser, default_episodes: str) -> None:
    """The flags that say which trained model to load, and how to run it (``enjoy``, ``plot-rollouts``)."""
    _add_common(p, default_episodes)
    p.add_argument("--exp-id", type=int, default=0, help="run number (0: the latest that holds the model)")
    p.add_argument("--load-best", action="store_true", help="load best_model.zip")
    p.add_argument("--load-checkpoint", type=int, default=None, help="load rl_model_N_steps.zip")
    p.add_argument("--model", default=None, help="path of a model zip (instead of a run folder)")
    p.add_argument("--stochastic", action="store_true", help="sample actions instead of the deterministic ones")
    p.add_argument("--allow-pickle", action="store_true",
                   help="load a zip without a manifest (sb3-nfhiql <= 0.3.0) by unpickling it: this runs any "
                   "code the file holds, so only for files from a source you trust")


def build_parser() -> argparse.ArgumentParser:
    """The ``sb3-nfhiql`` parser: ``train``, ``enjoy`` (alias ``eval``), ``generate``, ``plot``."""
    from sb3_nfhiql.datasets import BUILTIN_DATASETS

    parser = _Parser(prog=PROG, description=__doc__, formatter_class=_MainHelpFormatter)
    add_debug(parser, False)
    sub = parser.add_subparsers(dest="command", metavar="{train,enjoy,generate,plot,plot-rollouts,optimize,sweep}")

    train = parser.train_parser = sub.add_parser(  # type: ignore[attr-defined]
        "train", help="train an agent from an offline dataset", formatter_class=_HelpFormatter,
        description="Train an agent from an offline dataset into LOG_FOLDER/ALGO/ENV_N.")
    _add_common(train, "the YAML entry's eval_episodes, else 10")
    train.add_argument("-conf", "--conf-file", default=None, help="YAML hyperparameters (default zoo_configs/ALGO.yml)")
    train.add_argument("--preset", default=None, help="entry ENV@PRESET of the YAML file (cpu, main, authors); "
                       "default: 'main' when --env is not given (the main job), else the ENV "
                       "entry")
    train.add_argument("--dataset", default=None,
                       help=f"dataset path or built-in name ({', '.join(BUILTIN_DATASETS)}); default: the YAML "
                       "entry's dataset, else the env's built-in")
    train.add_argument("--dataset-fraction", type=float, default=None, help="keep this share of the episodes")
    train.add_argument("--dataset-episodes", type=int, default=None, help="episodes of a generated built-in dataset")
    train.add_argument("-n", "--n-timesteps", type=int, default=None, help="gradient steps (default: the YAML's)")
    train.add_argument("--eval-freq", type=int, default=None,
                       help="evaluate every N gradient steps (<= 0: never; default: a quarter of the run)")
    train.add_argument("--save-freq", type=int, default=-1, help="checkpoint every N gradient steps (<= 0: never)")
    train.add_argument("--resume-from", default=None, metavar="RUN_DIR", help="continue that run folder from its "
                       "latest rl_model_N_steps.zip to -n steps, with the flags it was started with unless given again")
    train.add_argument("--log-interval", type=int, default=None,
                       help="gradient steps between log lines (default: a twentieth of the run, at most 5000)")
    train.add_argument("-tb", "--tensorboard-log", default=None,
                       help=f"TensorBoard folder (needs tensorboard: {TENSORBOARD_INSTALL})")
    train.add_argument("-params", "--hyperparams", type=str, nargs="+", default=None,
                       help="key:value overrides of the YAML entry")
    train.add_argument("--precision", default=None, choices=["fp32", "bf16"],
                       help="training precision: bf16 = bfloat16 matmuls with float32 weights (needs AVX512-BF16, "
                       "AMX or a bfloat16 GPU); default: the YAML entry's, else fp32")
    train.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    train.add_argument("--no-final-eval", action="store_true", help="skip the final evaluation")

    enjoy = sub.add_parser("enjoy", aliases=["eval"], help="evaluate a trained run with OGBench's protocol",
                           formatter_class=_HelpFormatter,
                           description="Evaluate a trained run (the latest that holds the model, or --exp-id N) "
                           "or a model zip (--model).")
    _add_model_source(enjoy, "50")
    enjoy.add_argument("--video-dir", default=None, help="record one episode per task (needs MUJOCO_GL)")

    rollouts = sub.add_parser("plot-rollouts", help="draw a trained maze agent's episodes and subgoals to a PNG",
                              formatter_class=_HelpFormatter,
                              description="Draw each task's episodes of a trained run (found as enjoy finds it) "
                              "over the maze map: walls, start, goal, path, success, and the subgoals the high level "
                              "proposed. The episodes are those 'enjoy --n-eval-envs 1' evaluates with the same "
                              "--seed and --eval-episodes.")
    _add_model_source(rollouts, "3")
    rollouts.add_argument("-o", "--output", default="rollouts.png", help="image file to write")
    rollouts.add_argument("--tasks", type=int, nargs="+", default=[1, 2, 3, 4, 5], help="evaluation task ids")
    rollouts.add_argument("--subgoal-every", type=int, default=10,
                          help="draw the subgoal planned at most once per N steps (a policy may re-plan every step)")
    rollouts.add_argument("--title", default=None, help="figure title (default: the model's path)")

    gen = sub.add_parser("generate", help="generate a built-in dataset into the cache", formatter_class=_HelpFormatter,
                         description=f"Generate a built-in dataset into the cache. Built-in datasets: "
                         f"{', '.join(BUILTIN_DATASETS)}.")
    gen.add_argument("--env", default=DEFAULT_ENV, help=f"built-in dataset name, one of {', '.join(BUILTIN_DATASETS)}")
    gen.add_argument("--split", default="train", choices=["train", "val"], help="which split to generate")
    gen.add_argument("--num-episodes", type=int, default=None, help="episodes (default: 1000 for train, 100 for val)")
    gen.add_argument("--episode-length", type=int, default=None, help="rows per episode (default: 1001)")
    gen.add_argument("--seed", type=int, default=0, help="generation seed")
    gen.add_argument("--n-workers", type=int, default=1, help="processes generating episodes")
    gen.add_argument("--cache-dir", default=None,
                     help="cache folder (default: $SB3_NFHIQL_DATA_DIR, else ~/.cache/sb3_nfhiql/datasets)")
    add_debug(gen, argparse.SUPPRESS)

    plot = sub.add_parser("plot", help="plot success vs gradient steps of one or several runs",
                          formatter_class=_HelpFormatter)
    plot.add_argument("runs", nargs="+", help="run folders (holding evaluations.npz)")
    plot.add_argument("-o", "--output", default="learning_curve.png", help="image file to write")
    plot.add_argument("--title", default=None, help="plot title")
    add_debug(plot, argparse.SUPPRESS)

    from sb3_nfhiql.tune import optimize as tune_optimize
    from sb3_nfhiql.tune import sweep as tune_sweep

    tune_optimize.add_parser(sub)
    tune_sweep.add_parser(sub)
    return parser


# ---- commands ----------------------------------------------------------------------------------------------
def train(args: argparse.Namespace) -> pathlib.Path:
    """``sb3-nfhiql train``: every check, then the dataset, then the run folder, then training.

    :param args: the parsed ``train`` arguments
    :return: the run folder
    """
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.logger import Logger, make_output_format

    from sb3_nfhiql.algos import get_algo
    from sb3_nfhiql.datasets import BUILTIN_DATASETS, builtin_dataset_path, load_dataset
    from sb3_nfhiql.evaluation import GoalEvalCallback, evaluate_goal_reaching
    from sb3_nfhiql.hyperparams import HyperparamsError, default_config_path, read_hyperparams
    from sb3_nfhiql.runs import check_resumed_config, resume_point

    started = time.time()
    # 1. The flags, the YAML entry and the installed extras: cheap, so before anything slow.
    _check_int("-n/--n-timesteps", args.n_timesteps, 1)
    _check_int("--eval-episodes", args.eval_episodes, 1)
    _check_int("--n-eval-envs", args.n_eval_envs, 1)
    _check_int("--log-interval", args.log_interval, 1)
    _check_int("--dataset-episodes", args.dataset_episodes, 1)
    if args.dataset_fraction is not None and not 0.0 < args.dataset_fraction <= 1.0:
        raise ValueError(f"--dataset-fraction: expected a number in (0, 1], found {args.dataset_fraction}")
    _check_device(args.device)
    _set_threads(args.threads)
    _check_folder("-f/--log-folder", args.log_folder)
    if args.tensorboard_log is not None:
        _check_folder("-tb/--tensorboard-log", args.tensorboard_log)
    env_id = args.env or DEFAULT_ENV
    preset = args.preset if args.preset is not None else ("main" if args.env is None else "reference")
    algo_cls = get_algo(args.algo)
    resume = None if args.resume_from is None else resume_point("--resume-from", pathlib.Path(args.resume_from),
                                                                args.algo, env_id)
    conf = pathlib.Path(args.conf_file) if args.conf_file else default_config_path(args.algo)
    overrides = _kv(args.hyperparams, "-params")
    if args.precision is not None:  # the flag is -params precision:VALUE by another name
        if overrides.get("precision", args.precision) != args.precision:
            raise ValueError(f"--precision: expected the value of -params precision ({overrides['precision']!r}) or "
                             f"one of the two, found {args.precision!r}")
        overrides["precision"] = args.precision
    hp = read_hyperparams(conf, env_id, algo_cls, preset, overrides=overrides)
    cli_eval_env_kwargs = _kv(args.eval_env_kwargs, "--eval-env-kwargs")
    eval_env_kwargs = {**hp.env_kwargs, **cli_eval_env_kwargs}
    n_timesteps = args.n_timesteps if args.n_timesteps is not None else hp.n_timesteps
    eval_freq, eval_episodes, n_eval_envs = eval_settings(args, hp.raw, f"{conf}[{hp.entry!r}]", n_timesteps)
    log_interval = args.log_interval if args.log_interval is not None else max(min(n_timesteps // 20, 5000), 1)
    if args.tensorboard_log is not None:
        require_tensorboard(args.tensorboard_log)

    dataset_kwargs = dict(hp.algo_kwargs.pop("dataset_kwargs", {}) or {})
    source = args.dataset or hp.dataset or env_id
    yaml_episodes = dataset_kwargs.pop("generate_episodes", None)  # never a reader option: always taken out
    episodes = args.dataset_episodes if args.dataset_episodes is not None else yaml_episodes
    if episodes is not None and source not in BUILTIN_DATASETS:
        where = ("--dataset-episodes" if args.dataset_episodes is not None
                 else f"{conf}[{hp.entry!r}].dataset_kwargs.generate_episodes")
        raise ValueError(f"{where}: expected a built-in dataset to generate ({', '.join(BUILTIN_DATASETS)}), "
                         f"found the dataset {source!r}")

    # 2. The evaluation env's spaces, before the dataset (possibly generated, minutes) so that a wrong env id fails
    # at once. Skipped only when no evaluation will ever run (--eval-freq <= 0 and --no-final-eval): then no env is
    # needed, and the env id may name nothing that can be made.
    env_widths = None
    if eval_freq > 0 or not args.no_final_eval:
        env_widths = goal_env_widths(env_id, eval_env_kwargs)

    # 3. The dataset, checked against the env: a dataset of another env would train, save and then crash at the
    # first evaluation.
    source_path: str | None = None
    if isinstance(source, str) and source in BUILTIN_DATASETS and not pathlib.Path(source).exists():
        # Generated on first use, by as many processes as there are cores.
        source_path = str(builtin_dataset_path(source, num_episodes=episodes, n_workers=min(os.cpu_count() or 1, 4),
                                               verbose=args.verbose))
    dataset = load_dataset(source_path or source, fraction=args.dataset_fraction, seed=args.seed, **dataset_kwargs)
    if env_widths is not None:
        found = {"observation": dataset.obs_dim, "goal": dataset.goal_dim, "action": dataset.action_dim}
        check_widths("dataset", f"dataset {source!r} ({dataset.name})", found, env_id, env_widths)
    print(f"Dataset: {dataset!r}")

    # 4. The model: a bad hyperparameter value is refused by its constructor, still before the folder exists.
    try:
        model = algo_cls(
            hp.policy, env=None, dataset=dataset, seed=args.seed, device=args.device, verbose=args.verbose,
            tensorboard_log=args.tensorboard_log, **hp.algo_kwargs,
        )
    except AssertionError as exc:
        # SB3 checks some constructor arguments with assert (learning_rate: "must be a float or a callable"): at this
        # point, before any step, that is a value of the entry or of -params, not a bug.
        raise HyperparamsError(f"{conf}[{hp.entry!r}]: {algo_cls.__name__} refused a value: {exc}") from exc
    if resume:  # bit-identical to a run that never stopped (optimiser, sampler and RNG states are saved)
        model = algo_cls.load(resume[0], dataset=dataset, device=args.device, verbose=args.verbose,
                              tensorboard_log=args.tensorboard_log)
        print(f"Resuming {resume[0]} at step {model.num_timesteps}")

    # 5. Training starts: the run folder exists from here on, and goes away again if nothing was saved in it.
    run_dir, created = (resume[0].parent, []) if resume else claim_run_dir(args.log_folder, args.algo, env_id)
    tb_dir: pathlib.Path | None = None
    logger: Logger | None = None
    try:
        params_dir = run_dir / env_id
        params_dir.mkdir(parents=True, exist_ok=True)
        config = _run_config(args, hp, conf, preset, overrides, n_timesteps, eval_freq, eval_episodes, n_eval_envs,
                             log_interval, source, source_path, episodes, cli_eval_env_kwargs, eval_env_kwargs)
        if resume:
            check_resumed_config("--resume-from", params_dir / "config.yml", config)
        (params_dir / "config.yml").write_text(yaml.safe_dump(config, sort_keys=True))
        # env_kwargs as rl-zoo's enjoy reads them from args.yml
        saved_args = {**{k: v for k, v in sorted(vars(args).items()) if k != "func"},
                      "env_kwargs": _plain(hp.env_kwargs) or None}
        (params_dir / "args.yml").write_text(yaml.safe_dump(saved_args))
        print(f"Run folder: {run_dir}  (entry {hp.entry!r} of {conf})")

        log_dir = run_dir / f"resumed_at_{resume[1]}" if resume else run_dir  # SB3's CSV writer truncates
        formats = [make_output_format(f, str(log_dir)) for f in (["stdout", "csv"] if args.verbose else ["csv"])]
        if args.tensorboard_log is not None:
            # rl-zoo's layout: TB/ENV/ALGO_N, N the run folder's number.
            tb_dir = pathlib.Path(args.tensorboard_log) / env_id / f"{args.algo}_{run_dir.name.rsplit('_', 1)[1]}"
            formats.append(make_output_format("tensorboard", str(tb_dir)))
        logger = Logger(str(log_dir), formats)
        model.set_logger(logger)

        callbacks: list[Any] = []
        if eval_freq > 0:
            callbacks.append(
                GoalEvalCallback(
                    env_id, eval_freq=eval_freq, episodes_per_task=eval_episodes, n_envs=n_eval_envs, seed=args.seed,
                    env_kwargs=eval_env_kwargs, best_model_save_path=run_dir, log_path=run_dir, verbose=args.verbose,
                )
            )
            if resume and (run_dir / "evaluations.npz").exists():
                callbacks[0].restore(run_dir / "evaluations.npz", up_to=model.num_timesteps)
        if args.save_freq > 0:
            callbacks.append(
                CheckpointCallback(save_freq=args.save_freq, save_path=str(run_dir), name_prefix="rl_model")
            )
        model.learn(n_timesteps - (model.num_timesteps if resume else 0), callback=callbacks, log_interval=log_interval,
                    progress_bar=not args.no_progress, reset_num_timesteps=not resume)
        model.save(run_dir / f"{env_id}.zip")
        print(f"Saved {run_dir / (env_id + '.zip')}")
    except BaseException:
        # Nothing to load from it: an empty folder would only be picked by `enjoy` as "the latest run".
        if not holds_saved_model(run_dir):
            if logger is not None:
                logger.close()  # stops TensorBoard's writer thread, which would recreate its folder
            _discard_run_dir(run_dir, created)
            if tb_dir is not None:
                shutil.rmtree(tb_dir, ignore_errors=True)
        raise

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
    best = _best_evaluation(callbacks)
    if best is not None:
        summary["best_eval"] = best
        print(f"Best evaluation: {best['success']:.1%} at step {best['timestep']} ({best['model']}: "
              "enjoy --load-best)")
    summary["total_seconds"] = time.time() - started
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    model.logger.close()
    print(f"Done in {summary['total_seconds']:.0f} s")
    return run_dir


def _best_evaluation(callbacks: list[Any]) -> dict[str, Any] | None:
    """The evaluation ``best_model.zip`` holds (the first of the highest, as the callback keeps it), or None."""
    from sb3_nfhiql.evaluation import GoalEvalCallback

    evaluator = callbacks[0] if callbacks and isinstance(callbacks[0], GoalEvalCallback) else None
    best = evaluator.best_evaluation() if evaluator is not None and evaluator.best_model_save_path else None
    if best is None:
        return None
    return {"timestep": int(best[0]), "success": best[1], "model": "best_model.zip"}


def enjoy(args: argparse.Namespace) -> Any:
    """``sb3-nfhiql enjoy``: load a run's model (or ``--model``), check it against the env, evaluate it.

    :param args: the parsed ``enjoy`` arguments
    :return: the evaluation result
    """
    from sb3_nfhiql.evaluation import evaluate_goal_reaching

    check_model_source(args)
    env_id = args.env or DEFAULT_ENV
    model, path, env_kwargs = load_run_model(args, env_id)
    print(f"Loaded {path}")
    episodes = args.eval_episodes if args.eval_episodes is not None else 50
    result = evaluate_goal_reaching(
        model, env_id, episodes_per_task=episodes, deterministic=not args.stochastic,
        n_envs=args.n_eval_envs if args.n_eval_envs is not None else min(episodes, 10),
        seed=args.seed, env_kwargs=env_kwargs, progress_bar=True, render_video_dir=args.video_dir,
    )
    print(success_table(result))
    return result


def generate(args: argparse.Namespace) -> pathlib.Path:
    """``sb3-nfhiql generate``: a built-in dataset into the cache.

    :param args: the parsed ``generate`` arguments
    :return: the file
    """
    from sb3_nfhiql.datasets import BUILTIN_DATASETS, builtin_dataset_path

    if args.env not in BUILTIN_DATASETS:
        raise ValueError(f"generate --env: expected a built-in dataset name, one of {list(BUILTIN_DATASETS)}, "
                         f"found {args.env!r}")
    _check_int("--num-episodes", args.num_episodes, 1)
    _check_int("--episode-length", args.episode_length, 2)  # an episode needs a next state
    _check_int("--n-workers", args.n_workers, 1)
    path = builtin_dataset_path(
        args.env, split=args.split, num_episodes=args.num_episodes, episode_length=args.episode_length,
        seed=args.seed, cache_dir=args.cache_dir, n_workers=args.n_workers,
    )
    print(path)
    return path


def _dispatch(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    if args.command == "train":
        train(args)
    elif args.command in ("enjoy", "eval"):
        enjoy(args)
    elif args.command == "generate":
        generate(args)
    elif args.command == "plot":
        print(plot_runs(args.runs, args.output, args.title))
    elif args.command == "plot-rollouts":
        from sb3_nfhiql.rollouts import plot_rollouts

        print(plot_rollouts(args))
    elif args.command == "optimize":
        from sb3_nfhiql.tune import optimize as tune_optimize

        tune_optimize.run(args)
    elif args.command == "sweep":
        from sb3_nfhiql.tune import sweep as tune_sweep

        tune_sweep.run(args)
    else:
        parser.print_help()
        return 2
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The ``sb3-nfhiql`` command; its exit status (2 after an input error, reported in one line on stderr).

    :param argv: the arguments (default ``sys.argv[1:]``)
    """
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if not [a for a in argv if a != "--debug"]:
        argv.append("train")  # the main job
    args = parser.parse_args(argv)
    quiet_third_party_notices()
    result = run_reporting_errors(lambda: _dispatch(parser, with_resumed_flags(args, argv, parser)), PROG,
                                  debug_requested(args.debug))
    return int(result)


if __name__ == "__main__":
    sys.exit(main())
