"""An Optuna study of :mod:`sb3_nfhiql.tune.optimize`: its settings, storage (a journal file by default, an RDB
URL to share it), sampler and pruner, the recovery of trials a dead process left running, and the attributes its
outputs are written from."""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import sys
import warnings
from typing import Any

from sb3_nfhiql.common.algorithm.budget import gemm_gflops
from sb3_nfhiql.tune.engines import is_journal_path, journal_storage, require

SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "none")


def _check(name: str, value: Any, ok: bool, expected: str) -> None:
    if not ok:
        raise ValueError(f"{name}: expected {expected}, found {value!r}")


@dataclasses.dataclass(frozen=True)
class StudySettings:
    """How the search runs, apart from the run each trial trains (:class:`~sb3_nfhiql.run_config.RunConfig`);
    the fields are :func:`optimize`'s parameters of the same names, checked when made.
    """

    n_trials: int = 20
    storage: str | None = None
    study_name: str | None = None
    sampler: str = "tpe"
    pruner: str | None = None
    n_jobs: int = 1
    max_total_trials: int | None = None
    space: str | None = None
    time_budget: float | None = None
    try_entry: bool = False

    def __post_init__(self) -> None:
        n_trials, n_jobs, budget = self.n_trials, self.n_jobs, self.time_budget
        _check("n_trials", n_trials, isinstance(n_trials, int) and n_trials >= 1, "an integer >= 1")
        _check("n_jobs", n_jobs, isinstance(n_jobs, int) and (n_jobs >= 1 or n_jobs == -1), "an integer >= 1 or -1")
        _check("sampler", self.sampler, self.sampler in SAMPLERS, f"one of {SAMPLERS}")
        _check("time_budget", budget, budget is None or (isinstance(budget, (int, float)) and budget > 0),
               "None or minutes > 0")
        _check("pruner", self.pruner, self.pruner is None or self.pruner in PRUNERS, f"one of {PRUNERS}")
        if budget is not None and self.pruner not in (None, "none"):
            raise ValueError(f"pruner: expected 'none' with a time budget (trials reach each evaluation at a "
                             f"different step, so a median over steps compares nothing), found {self.pruner!r}")
        _check("max_total_trials", self.max_total_trials, self.max_total_trials is None or self.max_total_trials >= 1,
               "None or >= 1")
        _check("try_entry", self.try_entry, isinstance(self.try_entry, bool), "True or False")

    @property
    def pruner_name(self) -> str:
        """The pruner: ``"median"`` by default, ``"none"`` with a time budget (trials then reach their evaluations
        at different steps, which a median over steps cannot compare)."""
        return self.pruner or ("median" if self.time_budget is None else "none")

    def space_name(self, preset: str) -> str:
        """The search ranges: the given ones, else ``"cpu"`` for the ``cpu`` preset, else ``"reference"``."""
        return self.space if self.space is not None else ("cpu" if preset == "cpu" else "reference")


def storage(storage: str | None, study_dir: pathlib.Path) -> tuple[Any, str]:
    optuna = require("optuna")
    if storage is None:
        path = study_dir / "journal.log"
        return journal_storage(path), str(path)
    if is_journal_path(storage):
        return journal_storage(storage), storage
    # An RDB URL: heartbeats let any process mark a trial whose process died as failed and retry it once.
    retry = getattr(optuna.storages, "RetryHeartbeatStaleTrialCallback", None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # heartbeats are marked experimental
        if retry is not None:  # Optuna >= 4.9; failed_trial_callback is deprecated there
            callback = {"heartbeat_stale_trial_callback": retry(max_retry=1)}
        else:
            callback = {"failed_trial_callback": optuna.storages.RetryFailedTrialCallback(max_retry=1)}
        rdb = optuna.storages.RDBStorage(storage, heartbeat_interval=60, grace_period=180, **callback)
    return rdb, storage


def retry_dead_trials(study: Any, worker: str) -> int:
    """Re-queue the trials left RUNNING by dead processes of this host (a journal has no heartbeat); trials of
    other hosts may be alive and are left alone."""
    from optuna.trial import TrialState

    host = worker.rpartition(":")[0]
    retried = 0
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        other_host, _, pid = str(t.user_attrs.get("worker", "")).rpartition(":")
        if other_host != host or not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
            continue  # still running
        except ProcessLookupError:
            pass
        except PermissionError:
            continue  # alive, another user's
        study.tell(t.number, state=TrialState.FAIL, skip_if_finished=True)
        entry = {ENTRY_ATTR: True} if t.user_attrs.get(ENTRY_ATTR) else {}
        study.enqueue_trial(t.params, user_attrs={"retry_of": t.number, **entry})
        retried += 1
    return retried


ENTRY_ATTR = "entry"  # the user attribute of the trial that trains the YAML entry itself, unchanged


def is_entry_trial(trial: Any) -> bool:
    """Whether ``trial`` (frozen or running) is the study's trial of the entry itself (``try_entry``)."""
    return bool(trial.user_attrs.get(ENTRY_ATTR))


def enqueue_entry(study: Any) -> bool:
    """Queue one trial that trains the YAML entry unchanged (no sampled values), unless the study already has
    one in any state; it then runs before any sampled trial, and the search's best is never below the entry it
    started from on its own objective. True when a trial was queued."""
    if any(is_entry_trial(t) for t in study.get_trials(deepcopy=False)):
        return False
    study.enqueue_trial({}, user_attrs={ENTRY_ATTR: True})
    return True


def make_sampler(name: str, seed: int) -> Any:
    optuna = require("optuna")
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # multivariate TPE is marked experimental
        return optuna.samplers.TPESampler(n_startup_trials=10, seed=seed, multivariate=True)


def make_pruner(name: str, n_timesteps: int) -> Any:
    optuna = require("optuna")
    if name == "none":
        return optuna.pruners.NopPruner()
    # Steps are gradient steps: no trial is stopped in its first third, nor before 5 trials have finished.
    return optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=n_timesteps // 3)


def open_study(config: Any, settings: StudySettings) -> tuple[Any, pathlib.Path, str]:
    """Create or load the study, refuse one started with another space or budget, and store what its outputs
    need (so that any process attached to it can write them); ``(study, its folder, where it is stored)``.

    :param config: the run every trial starts from (:class:`~sb3_nfhiql.run_config.RunConfig`)
    :param settings: the search
    """
    import torch as th

    optuna = require("optuna", "sb3-nfhiql optimize")
    flags, space_name, budget = config.flags, settings.space_name(config.preset), settings.time_budget
    study_name = settings.study_name or f"{flags.algo}-{config.env_id}" + (
        "" if config.preset == "reference" else f"@{config.preset}")
    study_dir = pathlib.Path(flags.log_folder) / "optuna" / study_name.replace("/", "_")
    study_dir.mkdir(parents=True, exist_ok=True)
    storage_obj, storage_text = storage(settings.storage, study_dir)
    optuna.logging.set_verbosity(optuna.logging.WARNING)  # one line per trial of ours instead
    study = optuna.create_study(storage=storage_obj, study_name=study_name, direction="maximize",
                                pruner=make_pruner(settings.pruner_name, config.n_timesteps), load_if_exists=True)
    started_with = study.user_attrs.get("space", "reference" if study.trials else space_name)
    # The same parameter names with other ranges would make the sampler's history and best.yml lie.
    _check("space", space_name, started_with == space_name, f"{started_with!r}, the space study {study_name!r} "
           "was started with (or another --study-name)")
    budget_started = study.user_attrs.get("time_budget_minutes", budget) if study.trials else budget
    # A study's objective is success at its budget: trials of another budget would be ranked as if comparable.
    _check("time_budget", budget, budget_started == budget,
           f"{budget_started!r} minutes, the budget study {study_name!r} was started with (or another --study-name)")
    attrs = {"command": " ".join(sys.argv), "algo": flags.algo, "env_id": config.env_id, "entry": config.hp.entry,
             "base_entry": json.dumps(config.hp.raw, default=str), "n_timesteps": config.n_timesteps,
             "eval_episodes": config.eval_episodes, "space": space_name, "time_budget_minutes": budget,
             "threads": th.get_num_threads()}
    if "gemm_gflops" not in study.user_attrs:  # measured once per study, not at every resume
        attrs["gemm_gflops"] = gemm_gflops()
    for key, value in attrs.items():
        if key not in study.user_attrs:
            study.set_user_attr(key, value)
    return study, study_dir, storage_text
