"""A study's own trials (sb3_nfhiql.tune.studies): the trial of the YAML entry itself (``try_entry``), which runs
first and once and can be the best, and the re-queue of trials a dead process left running."""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys

import pytest

try:
    import optuna
except ImportError as exc:  # the `sweep` extra is optional
    pytest.skip(f'sb3_nfhiql.tune needs optuna (pip install "sb3-nfhiql[sweep]"): {exc}', allow_module_level=True)

import yaml  # noqa: E402

from sb3_nfhiql.formats.npz import save_npz  # noqa: E402
from sb3_nfhiql.tune import optimize as optimize_module  # noqa: E402
from sb3_nfhiql.tune import spaces  # noqa: E402
from sb3_nfhiql.tune.engines import journal_storage  # noqa: E402
from sb3_nfhiql.tune.optimize import optimize  # noqa: E402
from sb3_nfhiql.tune.studies import StudySettings, enqueue_entry, is_entry_trial, retry_dead_trials  # noqa: E402

from conftest import point_dataset  # noqa: E402

ENV = "pointmaze-medium-navigate-v0"


@pytest.fixture(scope="module")
def gcbc_conf(tmp_path_factory):
    root = tmp_path_factory.mktemp("entry")
    data = save_npz(point_dataset(), root / "point.npz")
    conf = root / "gcbc.yml"
    conf.write_text(yaml.safe_dump({ENV: {
        "n_timesteps": 4, "batch_size": 32, "dataset": str(data), "eval_episodes": 1, "learning_rate": 0.001,
        "env_kwargs": {"max_episode_steps": 10}, "policy_kwargs": "dict(actor_kwargs=dict(hidden=(16,)))"}}))
    return conf


def test_the_entry_itself_is_one_trial_run_first_and_once(gcbc_conf, monkeypatch) -> None:
    drawn = []

    def space(trial):  # a value the constructor refuses: only the entry's own trial can complete
        drawn.append(trial.number)
        return {"batch_size": trial.suggest_int("batch_size", 0, 0), "learning_rate": 0.5}

    monkeypatch.setitem(spaces.SAMPLERS, "gcbc", space)
    logs = gcbc_conf.parent / "logs"
    kwargs = dict(n_timesteps=4, eval_freq=2, eval_episodes=1, log_folder=str(logs), conf_file=str(gcbc_conf),
                  device="cpu", verbose=0, try_entry=True)
    study = optimize("gcbc", ENV, n_trials=2, **kwargs)
    entry, sampled = study.trials
    assert is_entry_trial(entry) and entry.params == {} and entry.state.name == "COMPLETE"
    assert sorted(entry.intermediate_values) == [2, 4]  # evaluated like every trial
    assert sampled.state.name == "FAIL" and drawn == [1]  # the space never saw the entry's trial

    folder = logs / "optuna" / f"gcbc-{ENV}"
    best = yaml.safe_load((folder / "best.yml").read_text())[f"{ENV}@tuned"]
    assert best["batch_size"] == 32 and best["learning_rate"] == 0.001  # the entry, as written
    assert "the entry itself" in (folder / "trials.md").read_text()

    again = optimize("gcbc", ENV, n_trials=1, **kwargs)  # a re-run queues no second one
    assert [is_entry_trial(t) for t in again.trials] == [True, False, False]


def test_a_dead_entry_trial_is_requeued_as_the_entry() -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    study = optuna.create_study(direction="maximize")
    trial = study.ask()
    trial.set_user_attr("entry", True)
    trial.set_user_attr("worker", f"{socket.gethostname()}:{dead.pid}")
    assert retry_dead_trials(study, f"{socket.gethostname()}:{os.getpid()}") == 1
    failed, queued = study.get_trials(deepcopy=False)
    assert failed.state.name == "FAIL" and queued.state.name == "WAITING"
    assert is_entry_trial(queued) and queued.user_attrs["retry_of"] == 0
    assert not enqueue_entry(study)  # the study has its entry trial already


def test_the_entry_trial_runs_ahead_of_a_requeued_one(gcbc_conf) -> None:
    """A study stopped mid-trial and resumed with ``try_entry``: the entry's trial runs first, then the re-queued
    one with its parameters."""
    logs = gcbc_conf.parent / "resumed"
    kwargs = dict(n_timesteps=2, eval_freq=0, eval_episodes=1, log_folder=str(logs), conf_file=str(gcbc_conf),
                  device="cpu", verbose=0, sampler="random")
    optimize("gcbc", ENV, n_trials=1, **kwargs)
    storage = journal_storage(logs / "optuna" / f"gcbc-{ENV}" / "journal.log")
    study = optuna.load_study(study_name=f"gcbc-{ENV}", storage=storage)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    left = study.ask(fixed_distributions=study.trials[0].distributions)  # what a dead process left running
    left.set_user_attr("worker", f"{socket.gethostname()}:{dead.pid}")
    resumed = optimize("gcbc", ENV, n_trials=2, try_entry=True, **kwargs)
    states = [(t.number, t.state.name, is_entry_trial(t), t.user_attrs.get("retry_of")) for t in resumed.trials]
    assert states == [(0, "COMPLETE", False, None), (1, "FAIL", False, None), (2, "COMPLETE", True, None),
                      (3, "COMPLETE", False, 1)]


def test_try_entry_is_a_flag_and_is_checked(monkeypatch) -> None:
    seen = {}
    monkeypatch.setattr(optimize_module, "optimize", lambda *args, **kw: seen.update(kw))
    parser = argparse.ArgumentParser()
    optimize_module.add_parser(parser.add_subparsers())
    optimize_module.run(parser.parse_args(["optimize", "--try-entry"]))
    assert seen["try_entry"] is True
    optimize_module.run(parser.parse_args(["optimize"]))
    assert seen["try_entry"] is False
    with pytest.raises(ValueError, match=r"try_entry: expected True or False, found 'yes'"):
        StudySettings(try_entry="yes")
