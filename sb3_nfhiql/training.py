"""One training run, as ``sb3-nfhiql train``, every ``sweep`` task and every ``optimize`` trial run it: a
:class:`TrainingJob` over a resolved :class:`~sb3_nfhiql.run_config.RunConfig`, which prepares (evaluation env,
dataset, model) before anything is written, then runs into its run folder (claim, config, callbacks, learn,
save, final evaluation, summary). A trial uses the same steps without the folder (:meth:`TrainingJob.prepare`,
:meth:`TrainingJob.learn`).

A mistake in the input is found when the configuration is resolved or in :meth:`TrainingJob.prepare`, before the
run folder exists; a run that saved nothing leaves no folder behind.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import time
from typing import Any

import yaml

from sb3_nfhiql.cli_checks import check_widths, goal_env_widths
from sb3_nfhiql.run_config import RunConfig, TrainFlags
from sb3_nfhiql.runs import _discard_run_dir, _plain, claim_run_dir, holds_saved_model, plot_runs, success_table


class TrainingJob:
    """One run of a resolved configuration. :meth:`prepare` makes the evaluation env's spaces, the dataset and the
    model; :meth:`learn` trains it with the given callbacks; :meth:`run` does both into the run folder.

    :param config: the run, resolved (:meth:`RunConfig.resolve`)
    """

    def __init__(self, config: RunConfig) -> None:
        self.config, self.started = config, time.time()
        self.source_path: str | None = None
        self.model: Any = None

    # ---- before the run folder exists --------------------------------------------------------------------------
    def load_dataset(self) -> Any:
        """The evaluation env's widths (where an evaluation will run), then the dataset, checked against them.

        The env comes first, as a wrong env id fails at once while a built-in dataset may take minutes to
        generate. It is skipped only when no evaluation will run (``--eval-freq <= 0`` and ``--no-final-eval``):
        then the env id may name nothing that can be made.
        """
        from sb3_nfhiql.datasets import BUILTIN_DATASETS, builtin_dataset_path, load_dataset
        from sb3_nfhiql.datasets.cache import FIRST_USE_WORKERS

        config, flags = self.config, self.config.flags
        env_widths = None
        if config.eval_freq > 0 or not flags.no_final_eval:
            env_widths = goal_env_widths(config.env_id, dict(config.eval_env_kwargs))
        source = config.source
        if source in BUILTIN_DATASETS and not pathlib.Path(source).exists():
            self.source_path = str(builtin_dataset_path(source, num_episodes=config.episodes,
                                                        n_workers=FIRST_USE_WORKERS, verbose=flags.verbose))
        dataset = load_dataset(self.source_path or source, fraction=flags.dataset_fraction, seed=flags.seed,
                               **config.dataset_kwargs)
        if env_widths is not None:
            # A dataset of another env would train, save and then crash at the first evaluation.
            found = {"observation": dataset.obs_dim, "goal": dataset.goal_dim, "action": dataset.action_dim}
            check_widths("dataset", f"dataset {source!r} ({dataset.name})", found, config.env_id, env_widths)
        if flags.verbose:
            print(f"Dataset: {dataset!r}")
        return dataset

    def prepare(self, dataset: Any = None) -> Any:
        """Set the torch threads, load the dataset (unless given: a study loads it once for all its trials) and make
        the model, or load the checkpoint it resumes from; the model.

        :param dataset: the dataset to train on (default: :meth:`load_dataset`'s)
        """
        from sb3_nfhiql.hyperparams import HyperparamsError

        config, flags = self.config, self.config.flags
        if flags.threads is not None:
            import torch as th

            if th.get_num_threads() != flags.threads:  # parallel trials share one pool: set once, not per trial
                th.set_num_threads(flags.threads)
        if dataset is None:
            dataset = self.load_dataset()
        algo_cls, hp = config.algo_cls, config.hp
        # A bad hyperparameter value is refused by the constructor, still before the folder exists.
        try:
            model = algo_cls(hp.policy, env=None, dataset=dataset, seed=flags.seed, device=flags.device,
                             verbose=flags.verbose, tensorboard_log=flags.tensorboard_log, **config.algo_kwargs)
        except AssertionError as exc:
            # SB3 checks some constructor arguments with assert (learning_rate: "must be a float or a callable"):
            # here, before any step, that is a value of the entry or of -params, not a bug.
            raise HyperparamsError(f"{config.where}: {algo_cls.__name__} refused a value: {exc}") from exc
        if config.resume:  # bit-identical to a run that never stopped (optimiser, sampler and RNG states are saved)
            model = algo_cls.load(config.resume[0], dataset=dataset, device=flags.device, verbose=flags.verbose,
                                  tensorboard_log=flags.tensorboard_log)
            print(f"Resuming {config.resume[0]} at step {model.num_timesteps}")
        self.model = model
        return model

    def learn(self, callbacks: list[Any]) -> Any:
        """Train the prepared model to the run's ``n_timesteps`` (from its step, when resumed); the model.

        :param callbacks: SB3 callbacks
        """
        config = self.config
        done = self.model.num_timesteps if config.resume else 0
        return self.model.learn(config.n_timesteps - done, callback=callbacks, log_interval=config.log_interval,
                                progress_bar=not config.flags.no_progress, reset_num_timesteps=not config.resume)

    # ---- the run folder -----------------------------------------------------------------------------------------
    def run(self) -> pathlib.Path:
        """Prepare (unless done), train into the run folder, save, evaluate the final model; the run folder."""
        config = self.config
        if self.model is None:
            self.prepare()
        run_dir, created = (config.resume[0].parent, []) if config.resume else claim_run_dir(
            config.flags.log_folder, config.flags.algo, config.env_id)
        tb_dir: pathlib.Path | None = None
        logger: Any = None
        try:
            self._write_run_files(run_dir)
            logger, tb_dir = self._logger(run_dir)
            self.model.set_logger(logger)
            callbacks = self._callbacks(run_dir)
            self.learn(callbacks)
            self.model.save(run_dir / f"{config.env_id}.zip")
            print(f"Saved {run_dir / (config.env_id + '.zip')}")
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

        config = self.config
        params_dir = run_dir / config.env_id
        params_dir.mkdir(parents=True, exist_ok=True)
        record = config.record(self.source_path)
        if config.resume:
            check_resumed_config("--resume-from", params_dir / "config.yml", record)
        (params_dir / "config.yml").write_text(yaml.safe_dump(record, sort_keys=True))
        # rl-zoo's enjoy reads env_kwargs from args.yml; `command` as a parsed `sb3-nfhiql train` holds it.
        saved_args = {**config.flags.as_dict(), "command": "train", "env_kwargs": _plain(config.hp.env_kwargs) or None}
        (params_dir / "args.yml").write_text(yaml.safe_dump(dict(sorted(saved_args.items()))))
        print(f"Run folder: {run_dir}  (entry {config.hp.entry!r} of {config.conf})")

    def _logger(self, run_dir: pathlib.Path) -> tuple[Any, pathlib.Path | None]:
        """SB3's logger into the run folder (a resumed run's in a folder of its own: the CSV writer truncates) and
        TensorBoard's folder in rl-zoo's layout, ``TB/ENV/ALGO_N``."""
        from stable_baselines3.common.logger import Logger, make_output_format

        config, flags = self.config, self.config.flags
        log_dir = run_dir / f"resumed_at_{config.resume[1]}" if config.resume else run_dir
        formats = [make_output_format(f, str(log_dir)) for f in (["stdout", "csv"] if flags.verbose else ["csv"])]
        tb_dir = None
        if flags.tensorboard_log is not None:
            tb_dir = (pathlib.Path(flags.tensorboard_log) / config.env_id
                      / f"{flags.algo}_{run_dir.name.rsplit('_', 1)[1]}")
            formats.append(make_output_format("tensorboard", str(tb_dir)))
        return Logger(str(log_dir), formats), tb_dir

    def _callbacks(self, run_dir: pathlib.Path) -> list[Any]:
        """The evaluation callback (first, when evaluations run) and the checkpoint callback."""
        from stable_baselines3.common.callbacks import CheckpointCallback

        from sb3_nfhiql.evaluation import GoalEvalCallback

        config, flags = self.config, self.config.flags
        callbacks: list[Any] = []
        if config.eval_freq > 0:
            evaluator = GoalEvalCallback(
                config.env_id, eval_freq=config.eval_freq, episodes_per_task=config.eval_episodes,
                n_envs=config.n_eval_envs, seed=flags.seed, env_kwargs=dict(config.eval_env_kwargs),
                best_model_save_path=run_dir, log_path=run_dir, verbose=flags.verbose,
            )
            if config.resume and (run_dir / "evaluations.npz").exists():
                evaluator.restore(run_dir / "evaluations.npz", up_to=self.model.num_timesteps)
            callbacks.append(evaluator)
        if flags.save_freq > 0:
            callbacks.append(CheckpointCallback(save_freq=flags.save_freq, save_path=str(run_dir),
                                                name_prefix="rl_model"))
        return callbacks

    def _finish(self, run_dir: pathlib.Path, callbacks: list[Any]) -> None:
        """The learning curve, the final evaluation, the best one, and ``summary.json``."""
        from sb3_nfhiql.evaluation import GoalEvalCallback, evaluate_goal_reaching

        config, flags, model = self.config, self.config.flags, self.model
        summary: dict[str, Any] = {"run": str(run_dir), "n_timesteps": config.n_timesteps,
                                   "train_seconds": time.time() - self.started}
        if (run_dir / "evaluations.npz").exists():
            png = plot_runs([run_dir], run_dir / "learning_curve.png", title=f"{flags.algo} on {config.env_id}")
            print(f"Learning curve: {png}")
        evaluator = callbacks[0] if callbacks and isinstance(callbacks[0], GoalEvalCallback) else None
        if not flags.no_final_eval:
            last = evaluator.last_result if evaluator is not None else None
            if last is not None and evaluator.evaluations_timesteps[-1] == model.num_timesteps:
                result = last  # the callback has just evaluated the final model
            else:
                result = evaluate_goal_reaching(
                    model, config.env_id, episodes_per_task=config.eval_episodes, n_envs=config.n_eval_envs,
                    seed=flags.seed + 1000, env_kwargs=dict(config.eval_env_kwargs),
                    progress_bar=not flags.no_progress,
                )
            print(f"\nFinal evaluation ({config.eval_episodes} episodes per task, deterministic):\n"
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


def train(args: argparse.Namespace | TrainFlags) -> pathlib.Path:
    """``sb3-nfhiql train``: the job of the flags, run; the run folder.

    :param args: the parsed ``train`` flags, or :class:`TrainFlags`
    """
    flags = args if isinstance(args, TrainFlags) else TrainFlags.from_namespace(args)
    return TrainingJob(RunConfig.resolve(flags)).run()
