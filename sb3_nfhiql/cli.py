"""``sb3-nfhiql``: train, enjoy (evaluate), generate datasets and plot learning curves, in rl-zoo's layout.

``sb3-nfhiql train`` with no argument is the main job: NF-HIQL on pointmaze-medium-navigate with the main entry
of ``zoo_configs/nfhiql.yml``, built-in data generated on first use, evaluated on the 5 tasks.

A mistake in the input (a flag, the YAML file, the dataset, a model zip) is reported as one line,
``sb3-nfhiql: error: ...``, with exit status 2, before any gradient step or file is written; ``--debug`` (or the
environment variable ``SB3_NFHIQL_DEBUG=1``) shows the full traceback instead.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from sb3_nfhiql.cli_checks import (
    DEFAULT_ENV,
    PROG,
    _check_int,
    add_common_arguments,
    add_debug,
    debug_requested,
    quiet_third_party_notices,
    run_reporting_errors,
)
from sb3_nfhiql.run_config import add_train_arguments
from sb3_nfhiql.runs import check_model_source, load_run_model, plot_runs, success_table, with_resumed_flags
from sb3_nfhiql.training import train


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


def _add_model_source(p: argparse.ArgumentParser, default_episodes: str) -> None:
    """The flags that say which trained model to load, and how to run it (``enjoy``, ``plot-rollouts``)."""
    add_common_arguments(p, default_episodes)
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
    add_train_arguments(train)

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
