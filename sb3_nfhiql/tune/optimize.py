"""``sb3-nfhiql optimize``: an Optuna study of one algorithm on one env, maximising OGBench's success rate.

    sb3-nfhiql optimize --algo nfhiql --env pointmaze-medium-navigate-v0 --preset cpu --n-trials 30 -n 5000
    # the same study from several machines: one RDB URL (or a journal file on a shared disk) and one name
    sb3-nfhiql optimize --algo nfhiql --env ... --storage postgresql://user:pw@host/db --study-name nfhiql-maze

Each trial trains the YAML entry (``read_hyperparams``) with the algorithm's search space laid over it
(:mod:`sb3_nfhiql.tune.spaces`), evaluates with :func:`~sb3_nfhiql.evaluation.evaluate_goal_reaching` every
``--eval-freq`` steps and reports the success rate to Optuna, whose pruner stops bad trials early. Tuning
evaluations use env seeds ``seed + 10000 + trial number``, never those of the evaluations a run reports.

The study lives in a journal file, ``LOG/optuna/STUDY/journal.log``, unless ``--storage`` names another: a killed
search resumes by re-running the same command (a trial the dead process left running on this host is re-queued
with its parameters). ``best.yml``, ``trials.csv``, ``trials.md``, ``history.png`` and ``importance.png`` are
written beside it.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

from sb3_nfhiql.common.algorithm.budget import StopTrainingOnTimeBudget
from sb3_nfhiql.evaluation import GoalEvalCallback
from sb3_nfhiql.tune.engines import is_journal_path, require
from sb3_nfhiql.tune.spaces import SPACES, get_space, merge_hyperparams
from sb3_nfhiql.tune.studies import (
    PRUNERS,
    SAMPLERS,
    StudySettings,
    enqueue_entry,
    is_entry_trial,
    make_sampler,
    open_study,
    retry_dead_trials,
)

# Offset of the env seeds of tuning evaluations: never one a reported evaluation uses (train: seed .. seed+5000).
TUNING_SEED_OFFSET = 10_000
# The step cap of a time-budget study without -n: the budget, not a step count, ends its trials.
NO_STEP_CAP = 10**9


# Errors that fail one trial, not the search: out of memory, a combination of values the model refuses.
CAUGHT = (RuntimeError, ValueError)


class TrialEvalCallback(GoalEvalCallback):
    """:class:`GoalEvalCallback` that reports every evaluation's success rate to an Optuna trial and stops
    training when the pruner says so.

    :param trial: the trial
    :param args: passed to :class:`GoalEvalCallback`
    :param kwargs: passed to :class:`GoalEvalCallback`
    """

    def __init__(self, trial: Any, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.trial = trial
        self.pruned = False

    def evaluate(self) -> bool:
        keep_going = super().evaluate()
        assert self.last_result is not None
        self.trial.report(self.last_result.overall_success, self.num_timesteps)
        if self.trial.should_prune():
            self.pruned = True
            return False
        return keep_going


def optimize(
    algo: str,
    env_id: str,
    dataset: str | None = None,
    n_trials: int = 20,
    n_timesteps: int | None = None,
    eval_freq: int | None = None,
    eval_episodes: int | None = None,
    storage: str | None = None,
    study_name: str | None = None,
    sampler: str = "tpe",
    pruner: str | None = None,
    n_jobs: int = 1,
    log_folder: str = "logs",
    conf_file: str | None = None,
    preset: str | None = None,
    seed: int = 0,
    threads: int | None = None,
    *,
    max_total_trials: int | None = None,
    dataset_fraction: float | None = None,
    overrides: dict[str, Any] | None = None,
    device: str = "auto",
    n_eval_envs: int | None = None,
    eval_env_kwargs: dict[str, Any] | None = None,
    verbose: int = 1,
    space: str | None = None,
    time_budget: float | None = None,
    try_entry: bool = False,
) -> Any:
    """Run (or resume, or join) an Optuna study of ``algo`` on ``env_id``; returns the ``optuna.Study``. Each trial
    is the :class:`~sb3_nfhiql.training.TrainingJob` of the resolved entry with the sampled values laid over it,
    without a run folder (:func:`run_study`).

    :param algo: algorithm name (one of :data:`sb3_nfhiql.tune.spaces.SAMPLERS`)
    :param env_id: goal env id, also the YAML key and, by default, the dataset name
    :param dataset: dataset path or name (default: the entry's ``dataset``, else the env's built-in dataset)
    :param n_trials: trials this process runs (each process attached to a shared study runs its own)
    :param n_timesteps: gradient steps per trial (default: the entry's ``n_timesteps``; with ``time_budget``, a cap,
        by default none)
    :param eval_freq: evaluate and report every this many steps (default: the entry's ``eval_freq``, else a
        quarter of the run; <= 0: only at the end)
    :param eval_episodes: episodes per task at each evaluation (default: the entry's ``eval_episodes``, else 10)
    :param storage: RDB URL (``sqlite:///...``, ``postgresql://...``) or journal file (``*.log``) shared by the
        processes of one study (default: ``LOG/optuna/STUDY/journal.log``)
    :param study_name: the study (default ``ALGO-ENV``, plus ``@PRESET`` for a preset)
    :param sampler: ``"tpe"`` or ``"random"``
    :param pruner: ``"median"`` or ``"none"`` (default ``"median"``, ``"none"`` with ``time_budget``)
    :param n_jobs: trials run at once by this process (threads; -1: one per core)
    :param log_folder: root of the logs; the study folder is ``LOG/optuna/STUDY``
    :param conf_file: YAML hyperparameters (default ``zoo_configs/ALGO.yml``)
    :param preset: entry ``ENV@PRESET`` (None or ``"reference"``: the ``ENV`` entry)
    :param seed: seed of the models, the dataset choice and the sampler (plus the trials already in the study, so
        that a resumed search does not repeat the first one's draws)
    :param threads: torch CPU threads (default: torch's choice, or cores / ``n_jobs`` for parallel trials)
    :param max_total_trials: stop once the study holds this many finished (complete or pruned) trials, counting
        those of every process (then ``n_trials`` is ignored)
    :param dataset_fraction: share of the episodes to train on
    :param overrides: ``-params`` values applied to the entry before the search space
    :param device: torch device
    :param n_eval_envs: envs per evaluation task (default: one per episode, up to 10)
    :param eval_env_kwargs: passed to the evaluation env, over the entry's ``env_kwargs``
    :param verbose: 0 silent, 1 one line per finished trial
    :param space: the search ranges, ``"reference"`` or ``"cpu"`` (:data:`sb3_nfhiql.tune.spaces.SPACES`; default
        ``"cpu"`` for the ``cpu`` preset, else ``"reference"``); a study keeps the space it was started with
    :param time_budget: minutes of training per trial, on this machine: each trial trains as many steps as fit
        (evaluations not counted; :class:`~sb3_nfhiql.common.algorithm.budget.StopTrainingOnTimeBudget`) and its
        objective is the success of the model it has when the budget runs out. The study records the budget, the
        threads and this machine's GEMM rate (``gemm_gflops``), and each trial its steps and training seconds:
        budgets are comparable across machines only at the same threads per trial, scaled by the GEMM rate
    :param try_entry: also train the entry itself, unchanged, as one trial of the study (queued once, before any
        other trial; it counts towards ``max_total_trials``), so that the best trial is never below the entry
        the search started from on its objective (the first 10 trials of TPE are random draws)
    """
    from sb3_nfhiql.run_config import RunConfig, TrainFlags

    settings = StudySettings(n_trials=n_trials, storage=storage, study_name=study_name, sampler=sampler,
                             pruner=pruner, n_jobs=n_jobs, max_total_trials=max_total_trials, space=space,
                             time_budget=time_budget, try_entry=try_entry)
    preset = preset or "reference"
    get_space(algo, settings.space_name(preset))  # an unknown algorithm or space, before anything is read
    require("optuna", "sb3-nfhiql optimize")
    if threads is None and n_jobs != 1:
        # Parallel trials share torch's one thread pool: more threads than cores in all makes every step crawl
        # (an NF-HIQL step at the @cpu sizes: 48 ms with 1 thread, 960 ms with 2 beside other work on 2 cores).
        cores = os.cpu_count() or 1
        threads = max(1, cores // (cores if n_jobs == -1 else n_jobs))
    if n_timesteps is None and time_budget is not None:
        n_timesteps = NO_STEP_CAP
    flags = TrainFlags(algo=algo, env=env_id, dataset=dataset, n_timesteps=n_timesteps, eval_freq=eval_freq,
                       eval_episodes=eval_episodes, log_folder=log_folder, conf_file=conf_file, preset=preset,
                       seed=seed, threads=threads, dataset_fraction=dataset_fraction, device=device,
                       n_eval_envs=n_eval_envs, verbose=verbose, no_progress=True)
    return run_study(RunConfig.resolve(flags, overrides=overrides, eval_env_kwargs=eval_env_kwargs), settings)


def run_study(config: Any, settings: StudySettings) -> Any:
    """The study of ``settings``, whose trials train ``config`` with sampled values; the ``optuna.Study``.

    :param config: the run every trial starts from (:class:`~sb3_nfhiql.run_config.RunConfig`)
    :param settings: the search
    """
    import torch as th

    from sb3_nfhiql.training import TrainingJob

    require("optuna", "sb3-nfhiql optimize")
    if config.flags.threads is not None:
        th.set_num_threads(config.flags.threads)
    data = TrainingJob(config).load_dataset()  # once, for every trial; a wrong env id fails before the download
    study, study_dir, storage_text = open_study(config, settings)
    worker = f"{socket.gethostname()}:{os.getpid()}"
    # The entry's trial is queued ahead of the re-queued ones: it is the one that says whether the search has to beat
    # anything at all. It is not counted in `existing`, which seeds the sampler as it did before there was one.
    queued = enqueue_entry(study) if settings.try_entry else False
    retried = retry_dead_trials(study, worker) if settings.storage is None or is_journal_path(settings.storage) else 0
    existing = len(study.trials) - int(queued)
    sampler_seed = config.flags.seed + existing
    if settings.storage is not None:  # processes joining a shared study at once would otherwise draw the same trials
        sampler_seed += os.getpid()
    study.sampler = make_sampler(settings.sampler, sampler_seed)
    if config.flags.verbose:
        print(f"Study {study.study_name!r} in {storage_text}: {existing} trials so far"
              + (f", {retried} re-queued from dead processes" if retried else "")
              + (", the entry itself queued as a trial" if queued else "")
              + f" (entry {config.hp.entry!r} of {config.conf})")
    objective = _objective(config, settings, data, worker)
    finished = [0]
    callbacks: list[Any] = [_progress(config.flags.verbose, finished, settings)]
    run_trials: int | None = settings.n_trials
    if settings.max_total_trials is not None:
        from optuna.study import MaxTrialsCallback
        from optuna.trial import TrialState

        states = (TrialState.COMPLETE, TrialState.PRUNED)
        if len(study.get_trials(deepcopy=False, states=states)) >= settings.max_total_trials:
            run_trials = 0
        else:
            callbacks.append(MaxTrialsCallback(settings.max_total_trials, states=states))
            run_trials = None
    started = time.time()
    try:
        if run_trials != 0:
            study.optimize(objective, n_trials=run_trials, n_jobs=settings.n_jobs, callbacks=callbacks,
                           gc_after_trial=True, catch=CAUGHT)
    finally:
        from sb3_nfhiql.tune.report import write_study_outputs

        lines = write_study_outputs(study, study_dir)
        if config.flags.verbose:
            print(f"{finished[0]} trials in {time.time() - started:.0f} s; {_best_text(study)}")
            print("\n".join(lines))
    return study


def _objective(config: Any, settings: StudySettings, data: Any, worker: str) -> Any:
    """A trial: the job of ``config`` with the space's sampled values merged into its constructor arguments,
    trained on ``data`` with the trial's evaluation (and time budget); the final model's success."""
    from sb3_nfhiql.common.utils import NonFiniteError
    from sb3_nfhiql.training import TrainingJob

    optuna = require("optuna", "sb3-nfhiql optimize")
    sample = get_space(config.flags.algo, settings.space_name(config.preset))
    budget = settings.time_budget

    def objective(trial: Any) -> float:
        eval_seed = config.flags.seed + TUNING_SEED_OFFSET + trial.number
        trial.set_user_attr("worker", worker)
        trial.set_user_attr("eval_seed", eval_seed)
        sampled = {} if is_entry_trial(trial) else sample(trial)
        job = TrainingJob(config.replace(algo_kwargs=merge_hyperparams(config.algo_kwargs, sampled), verbose=0))
        callback = TrialEvalCallback(
            trial, config.env_id, eval_freq=config.eval_freq, episodes_per_task=config.eval_episodes,
            n_envs=config.n_eval_envs, seed=eval_seed, env_kwargs=dict(config.eval_env_kwargs), verbose=0,
        )
        callbacks: list[Any] = [callback]
        if budget is not None:
            callbacks.append(StopTrainingOnTimeBudget(60 * budget, exclude=[callback]))
        try:
            model = job.prepare(dataset=data)
            job.learn(callbacks)
        except NonFiniteError as exc:  # these hyperparameters diverge: a bad result, not a broken search
            trial.set_user_attr("error", str(exc))
            raise optuna.TrialPruned(str(exc)) from exc
        except CAUGHT as exc:  # the trial fails (study.optimize catches it); its table row says why
            trial.set_user_attr("error", f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:2000])
            raise
        if budget is not None:
            trial.set_user_attr("steps", model.num_timesteps)
            trial.set_user_attr("training_seconds", round(callbacks[-1].training_seconds(), 1))
        if callback.pruned:
            raise optuna.TrialPruned(f"pruned at step {model.num_timesteps}")
        if not callback.evaluations_timesteps or callback.evaluations_timesteps[-1] != model.num_timesteps:
            callback.evaluate()  # the objective is the final model's success
        assert callback.last_result is not None
        return callback.last_result.overall_success

    return objective


def _progress(verbose: int, finished: list[int], settings: StudySettings) -> Any:
    """The study callback printing one line per finished trial (``finished[0]`` counts them)."""
    lock = threading.Lock()
    total = settings.max_total_trials if settings.max_total_trials is not None else settings.n_trials

    def progress(study: Any, trial: Any) -> None:
        with lock:
            finished[0] += 1
            count = finished[0]
        if not verbose:
            return
        best = _best_text(study)
        value = "" if trial.value is None else f" success {trial.value:.3f}"
        seconds = (trial.datetime_complete - trial.datetime_start).total_seconds() if trial.datetime_complete else 0.0
        params = "the entry itself" if is_entry_trial(trial) else " ".join(
            f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in trial.params.items())
        error = trial.user_attrs.get("error")
        if "steps" in trial.user_attrs:
            value += f" after {trial.user_attrs['steps']} steps"
        print(f"[trial {trial.number}; {count}/{total}] {trial.state.name}{value} in {seconds:.0f} s | {best} | "
              f"{params}" + (f" | {str(error).splitlines()[0][:200]}" if error else ""), flush=True)

    return progress


def _best_text(study: Any) -> str:
    from sb3_nfhiql.tune.report import best_trial

    best = best_trial(study)
    return "no completed trial yet" if best is None else f"best {best.value:.3f} (trial {best.number})"


# ---- command line ------------------------------------------------------------------------------------------
def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``optimize`` subcommand to ``sb3-nfhiql``'s subparsers (flags shared with ``train`` keep their
    meaning).

    :param subparsers: what ``ArgumentParser.add_subparsers`` returned
    :return: the subcommand's parser
    """
    from sb3_nfhiql.algos import ALGO_PATHS
    from sb3_nfhiql.tune.flags import DEFAULT_ENV, add_eval_flags, add_yaml_flags

    p = subparsers.add_parser("optimize", help="search hyperparameters with Optuna (objective: the success rate)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", default="nfhiql", help=f"algorithm name, one of {', '.join(ALGO_PATHS)}")
    p.add_argument("--env", default=None, help=f"env / dataset id (default {DEFAULT_ENV}, with --preset cpu)")
    add_yaml_flags(p)
    p.add_argument("--dataset", default=None, help="dataset path or built-in name (default: the YAML entry's "
                   "dataset, else the env's built-in)")
    p.add_argument("--dataset-fraction", type=float, default=None, help="keep this share of the episodes")
    p.add_argument("--n-trials", type=int, default=20, help="trials run by this process")
    p.add_argument("--max-total-trials", type=int, default=None,
                   help="stop once the study holds this many finished trials, from every process "
                   "(overrides --n-trials)")
    p.add_argument("-n", "--n-timesteps", type=int, default=None, help="gradient steps per trial (default: the YAML's)")
    p.add_argument("--eval-freq", type=int, default=None,
                   help="evaluate and report every N steps (default: a quarter of the trial; <= 0: at the end only)")
    p.add_argument("--storage", default=None, help="RDB URL (sqlite:///..., postgresql://...) or journal file (*.log) "
                   "of a shared study (default: LOG/optuna/STUDY/journal.log)")
    p.add_argument("--study-name", default=None, help="study name (default ALGO-ENV[@PRESET])")
    p.add_argument("--space", default=None, choices=sorted(SPACES),
                   help="search ranges (default: cpu with --preset cpu, else reference)")
    p.add_argument("--sampler", default="tpe", choices=SAMPLERS, help="Optuna sampler")
    p.add_argument("--pruner", default=None, choices=PRUNERS,
                   help="Optuna pruner (default: median; none with --time-budget)")
    p.add_argument("--time-budget", type=float, default=None, metavar="MINUTES",
                   help="objective: success after MINUTES of training per trial on this machine, steps as many as fit "
                   "(-n caps them; evaluations not counted); budgets compare across machines only at equal --threads, "
                   "scaled by the GEMM rate the study records")
    p.add_argument("--try-entry", action="store_true",
                   help="also train the YAML entry itself, unchanged, as one trial (queued once per study, before "
                   "any other; counted by --max-total-trials)")
    p.add_argument("--n-jobs", type=int, default=1, help="trials at once in this process (threads)")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    add_eval_flags(p)
    return p


def run(args: argparse.Namespace) -> Any:
    """``sb3-nfhiql optimize``: :func:`optimize` from parsed flags (a missing Optuna raises MissingEngineError, which
    the command line reports in one line with exit status 2, like every input error).

    :param args: the parsed flags
    """
    from sb3_nfhiql.hyperparams import parse_overrides
    from sb3_nfhiql.tune.flags import DEFAULT_ENV

    preset = args.preset if args.preset is not None else ("cpu" if args.env is None else "reference")
    return optimize(
        args.algo, args.env or DEFAULT_ENV, dataset=args.dataset, n_trials=args.n_trials,
        n_timesteps=args.n_timesteps, eval_freq=args.eval_freq, eval_episodes=args.eval_episodes,
        storage=args.storage, study_name=args.study_name, sampler=args.sampler, pruner=args.pruner,
        n_jobs=args.n_jobs, log_folder=args.log_folder, conf_file=args.conf_file, preset=preset, seed=args.seed,
        threads=args.threads, max_total_trials=args.max_total_trials, dataset_fraction=args.dataset_fraction,
        overrides=parse_overrides(args.hyperparams), device=args.device or "auto", n_eval_envs=args.n_eval_envs,
        eval_env_kwargs=parse_overrides(args.eval_env_kwargs), verbose=args.verbose,
        space=args.space, time_budget=args.time_budget, try_entry=args.try_entry,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sb3_nfhiql.tune.optimize FLAGS``: the subcommand on its own.

    :param argv: the flags (default ``sys.argv[1:]``)
    """
    from sb3_nfhiql.tune.flags import standalone_main

    return standalone_main("optimize", add_parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
