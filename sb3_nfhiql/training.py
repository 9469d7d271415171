"""One training run, as ``sb3-nfhiql train`` and every ``sweep`` task run it: the ``train`` flags resolved once into
a :class:`TrainingJob`, which prepares (checks, evaluation env, dataset, model) before anything is written, then
runs into its run folder (claim, config, callbacks, learn, save, final evaluation, summary).

A mistake in the input is found in :meth:`TrainingJob.__init__` or :meth:`TrainingJob.prepare`, before the run
folder exists; a run that saved nothing leaves no folder behind.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import time
from typing import Any

import yaml

from sb3_nfhiql.cli_checks import (
    DEFAULT_ENV,
    TENSORBOARD_INSTALL,
    _check_device,
    _check_folder,
    _check_int,
    _kv,
    _set_threads,
    add_common_arguments,
    check_widths,
    eval_settings,
    goal_env_widths,
    require_tensorboard,
)
from sb3_nfhiql.runs import (
    _discard_run_dir,
    _plain,
    _run_config,
    claim_run_dir,
    holds_saved_model,
    plot_runs,
    success_table,
)


def add_train_arguments(train: argparse.ArgumentParser) -> None:
    """The ``train`` flags, on ``sb3-nfhiql train``'s parser or on :func:`train_parser`'s.

    :param train: the parser to add them to
    """
    from sb3_nfhiql.datasets import BUILTIN_DATASETS

    add_common_arguments(train, "the YAML entry's eval_episodes, else 10")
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


def train_parser() -> argparse.ArgumentParser:
    """A parser of ``train``'s flags alone (what a sweep task parses its run's command line with); its namespace
    is the one ``sb3-nfhiql train`` gives, ``command="train"`` included."""
    parser = argparse.ArgumentParser(prog="sb3-nfhiql train")
    add_train_arguments(parser)
    parser.set_defaults(command="train", debug=False)  # as the main parser's --debug and the subcommand give them
    return parser


class TrainingJob:
    """One run of ``train``. The constructor checks the flags and resolves the YAML entry (cheap, nothing read
    or written); :meth:`prepare` makes the evaluation env's spaces, the dataset and the model; :meth:`run` trains
    into the run folder.

    :param args: the parsed ``train`` flags (``sb3-nfhiql train``'s, or :func:`train_parser`'s)
    """

    def __init__(self, args: argparse.Namespace) -> None:
        from sb3_nfhiql.algos import get_algo
        from sb3_nfhiql.datasets import BUILTIN_DATASETS
        from sb3_nfhiql.hyperparams import default_config_path, read_hyperparams
        from sb3_nfhiql.runs import resume_point

        self.args, self.started = args, time.time()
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
        self.env_id = args.env or DEFAULT_ENV
        self.preset = args.preset if args.preset is not None else ("main" if args.env is None else "reference")
        self.algo_cls = get_algo(args.algo)
        self.resume = None if args.resume_from is None else resume_point(
            "--resume-from", pathlib.Path(args.resume_from), args.algo, self.env_id)
        self.conf = pathlib.Path(args.conf_file) if args.conf_file else default_config_path(args.algo)
        self.overrides = _kv(args.hyperparams, "-params")
        if args.precision is not None:  # the flag is -params precision:VALUE by another name
            if self.overrides.get("precision", args.precision) != args.precision:
                raise ValueError(f"--precision: expected the value of -params precision "
                                 f"({self.overrides['precision']!r}) or one of the two, found {args.precision!r}")
            self.overrides["precision"] = args.precision
        hp = self.hp = read_hyperparams(self.conf, self.env_id, self.algo_cls, self.preset, overrides=self.overrides)
        self.where = f"{self.conf}[{hp.entry!r}]"
        self.cli_eval_env_kwargs = _kv(args.eval_env_kwargs, "--eval-env-kwargs")
        self.eval_env_kwargs = {**hp.env_kwargs, **self.cli_eval_env_kwargs}
        self.n_timesteps = args.n_timesteps if args.n_timesteps is not None else hp.n_timesteps
        self.eval_freq, self.eval_episodes, self.n_eval_envs = eval_settings(args, hp.raw, self.where,
                                                                             self.n_timesteps)
        self.log_interval = (args.log_interval if args.log_interval is not None
                             else max(min(self.n_timesteps // 20, 5000), 1))
        if args.tensorboard_log is not None:
            require_tensorboard(args.tensorboard_log)
        self.dataset_kwargs = dict(hp.algo_kwargs.pop("dataset_kwargs", {}) or {})
        self.source = args.dataset or hp.dataset or self.env_id
        yaml_episodes = self.dataset_kwargs.pop("generate_episodes", None)  # never a reader option: taken out
        self.episodes = args.dataset_episodes if args.dataset_episodes is not None else yaml_episodes
        if self.episodes is not None and self.source not in BUILTIN_DATASETS:
            where = ("--dataset-episodes" if args.dataset_episodes is not None
                     else f"{self.where}.dataset_kwargs.generate_episodes")
            raise ValueError(f"{where}: expected a built-in dataset to generate ({', '.join(BUILTIN_DATASETS)}), "
                             f"found the dataset {self.source!r}")
        self.source_path: str | None = None
        self.model: Any = None

    # ---- before the run folder exists --------------------------------------------------------------------------
    def prepare(self) -> Any:
        """The evaluation env's spaces, the dataset (checked against them) and the model; the model.

        The env comes first, as a wrong env id fails at once while a built-in dataset may take minutes to
        generate. It is skipped only when no evaluation will run (``--eval-freq <= 0`` and ``--no-final-eval``):
        then the env id may name nothing that can be made.
        """
        from sb3_nfhiql.datasets import BUILTIN_DATASETS, builtin_dataset_path, load_dataset
        from sb3_nfhiql.hyperparams import HyperparamsError

        args, hp = self.args, self.hp
        env_widths = None
        if self.eval_freq > 0 or not args.no_final_eval:
            env_widths = goal_env_widths(self.env_id, self.eval_env_kwargs)
        # A dataset of another env would train, save and then crash at the first evaluation.
        source = self.source
        if isinstance(source, str) and source in BUILTIN_DATASETS and not pathlib.Path(source).exists():
            # Generated on first use, by as many processes as there are cores.
            self.source_path = str(builtin_dataset_path(source, num_episodes=self.episodes,
                                                        n_workers=min(os.cpu_count() or 1, 4), verbose=args.verbose))
        dataset = load_dataset(self.source_path or source, fraction=args.dataset_fraction, seed=args.seed,
                               **self.dataset_kwargs)
        if env_widths is not None:
            found = {"observation": dataset.obs_dim, "goal": dataset.goal_dim, "action": dataset.action_dim}
            check_widths("dataset", f"dataset {source!r} ({dataset.name})", found, self.env_id, env_widths)
        print(f"Dataset: {dataset!r}")
        # A bad hyperparameter value is refused by the constructor, still before the folder exists.
        try:
            model = self.algo_cls(hp.policy, env=None, dataset=dataset, seed=args.seed, device=args.device,
                                  verbose=args.verbose, tensorboard_log=args.tensorboard_log, **hp.algo_kwargs)
        except AssertionError as exc:
            # SB3 checks some constructor arguments with assert (learning_rate: "must be a float or a callable"):
            # here, before any step, that is a value of the entry or of -params, not a bug.
            raise HyperparamsError(f"{self.where}: {self.algo_cls.__name__} refused a value: {exc}") from exc
        if self.resume:  # bit-identical to a run that never stopped (optimiser, sampler and RNG states are saved)
            model = self.algo_cls.load(self.resume[0], dataset=dataset, device=args.device, verbose=args.verbose,
                                       tensorboard_log=args.tensorboard_log)
            print(f"Resuming {self.resume[0]} at step {model.num_timesteps}")
        self.model = model
        return model

    # ---- the run folder -----------------------------------------------------------------------------------------
    def run(self) -> pathlib.Path:
        """Prepare (unless done), train into the run folder, save, evaluate the final model; the run folder."""
        if self.model is None:
            self.prepare()
        run_dir, created = (self.resume[0].parent, []) if self.resume else claim_run_dir(
            self.args.log_folder, self.args.algo, self.env_id)
        tb_dir: pathlib.Path | None = None
        logger: Any = None
        try:
            self._write_run_files(run_dir)
            logger, tb_dir = self._logger(run_dir)
            self.model.set_logger(logger)
            callbacks = self._callbacks(run_dir)
            done = self.model.num_timesteps if self.resume else 0
            self.model.learn(self.n_timesteps - done, callback=callbacks, log_interval=self.log_interval,
                             progress_bar=not self.args.no_progress, reset_num_timesteps=not self.resume)
            self.model.save(run_dir / f"{self.env_id}.zip")
            print(f"Saved {run_dir / (self.env_id + '.zip')}")
        except BaseException:
            # Nothing to load from it: an empty folder would only be picked by `enjoy` as "the latest run".
            if not holds_saved_model(run_dir):
                if logger is not None:
                    logger.close()  # stops TensorBoard's writer thread, which would recreate its folder
                _discard_run_dir(run_dir, created)
                if tb_dir is not None:
                    shutil.rmtree(tb_dir, ignore_errors=True)
            raise
        self._finish(run_dir, callbacks)
        return run_dir

    def _write_run_files(self, run_dir: pathlib.Path) -> None:
        """``ENV/config.yml`` (the resolved run, checked against a resumed one) and ``ENV/args.yml`` (the flags)."""
        from sb3_nfhiql.runs import check_resumed_config

        args, hp = self.args, self.hp
        params_dir = run_dir / self.env_id
        params_dir.mkdir(parents=True, exist_ok=True)
        config = _run_config(args, hp, self.conf, self.preset, self.overrides, self.n_timesteps, self.eval_freq,
                             self.eval_episodes, self.n_eval_envs, self.log_interval, self.source, self.source_path,
                             self.episodes, self.cli_eval_env_kwargs, self.eval_env_kwargs)
        if self.resume:
            check_resumed_config("--resume-from", params_dir / "config.yml", config)
        (params_dir / "config.yml").write_text(yaml.safe_dump(config, sort_keys=True))
        # env_kwargs as rl-zoo's enjoy reads them from args.yml
        saved_args = {**{k: v for k, v in sorted(vars(args).items()) if k != "func"},
                      "env_kwargs": _plain(hp.env_kwargs) or None}
        (params_dir / "args.yml").write_text(yaml.safe_dump(saved_args))
        print(f"Run folder: {run_dir}  (entry {hp.entry!r} of {self.conf})")

    def _logger(self, run_dir: pathlib.Path) -> tuple[Any, pathlib.Path | None]:
        """SB3's logger into the run folder (a resumed run's in a folder of its own: the CSV writer truncates) and
        TensorBoard's folder in rl-zoo's layout, ``TB/ENV/ALGO_N``."""
        from stable_baselines3.common.logger import Logger, make_output_format

        args = self.args
        log_dir = run_dir / f"resumed_at_{self.resume[1]}" if self.resume else run_dir
        formats = [make_output_format(f, str(log_dir)) for f in (["stdout", "csv"] if args.verbose else ["csv"])]
        tb_dir = None
        if args.tensorboard_log is not None:
            tb_dir = pathlib.Path(args.tensorboard_log) / self.env_id / f"{args.algo}_{run_dir.name.rsplit('_', 1)[1]}"
            formats.append(make_output_format("tensorboard", str(tb_dir)))
        return Logger(str(log_dir), formats), tb_dir

    def _callbacks(self, run_dir: pathlib.Path) -> list[Any]:
        """The evaluation callback (first, when evaluations run) and the checkpoint callback."""
        from stable_baselines3.common.callbacks import CheckpointCallback

        from sb3_nfhiql.evaluation import GoalEvalCallback

        args, callbacks = self.args, []
        if self.eval_freq > 0:
            evaluator = GoalEvalCallback(
                self.env_id, eval_freq=self.eval_freq, episodes_per_task=self.eval_episodes, n_envs=self.n_eval_envs,
                seed=args.seed, env_kwargs=self.eval_env_kwargs, best_model_save_path=run_dir, log_path=run_dir,
                verbose=args.verbose,
            )
            if self.resume and (run_dir / "evaluations.npz").exists():
                evaluator.restore(run_dir / "evaluations.npz", up_to=self.model.num_timesteps)
            callbacks.append(evaluator)
        if args.save_freq > 0:
            callbacks.append(CheckpointCallback(save_freq=args.save_freq, save_path=str(run_dir),
                                                name_prefix="rl_model"))
        return callbacks

    def _finish(self, run_dir: pathlib.Path, callbacks: list[Any]) -> None:
        """The learning curve, the final evaluation, the best one, and ``summary.json``."""
        from sb3_nfhiql.evaluation import GoalEvalCallback, evaluate_goal_reaching

        args, model = self.args, self.model
        summary: dict[str, Any] = {"run": str(run_dir), "n_timesteps": self.n_timesteps,
                                   "train_seconds": time.time() - self.started}
        if (run_dir / "evaluations.npz").exists():
            png = plot_runs([run_dir], run_dir / "learning_curve.png", title=f"{args.algo} on {self.env_id}")
            print(f"Learning curve: {png}")
        evaluator = callbacks[0] if callbacks and isinstance(callbacks[0], GoalEvalCallback) else None
        if not args.no_final_eval:
            last = evaluator.last_result if evaluator is not None else None
            if last is not None and evaluator.evaluations_timesteps[-1] == model.num_timesteps:
                result = last  # the callback has just evaluated the final model
            else:
                result = evaluate_goal_reaching(
                    model, self.env_id, episodes_per_task=self.eval_episodes, n_envs=self.n_eval_envs,
                    seed=args.seed + 1000, env_kwargs=self.eval_env_kwargs, progress_bar=not args.no_progress,
                )
            print(f"\nFinal evaluation ({self.eval_episodes} episodes per task, deterministic):\n"
                  f"{success_table(result)}")
            summary["final_eval"] = result.as_dict()
        best = evaluator.best_evaluation() if evaluator is not None and evaluator.best_model_save_path else None
        if best is not None:
            summary["best_eval"] = {"timestep": int(best[0]), "success": best[1], "model": "best_model.zip"}
            print(f"Best evaluation: {best[1]:.1%} at step {int(best[0])} (best_model.zip: enjoy --load-best)")
        summary["total_seconds"] = time.time() - self.started
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        model.logger.close()
        print(f"Done in {summary['total_seconds']:.0f} s")


def train(args: argparse.Namespace) -> pathlib.Path:
    """``sb3-nfhiql train``: :class:`TrainingJob` from the flags, run; the run folder.

    :param args: the parsed ``train`` flags
    """
    return TrainingJob(args).run()
