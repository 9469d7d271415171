"""sb3_nfhiql.tune end to end on a tiny dataset: an Optuna study and its resume from a second process, rl-zoo3's
``-optimize`` with our samplers, a 2x2 Ray sweep with a re-run and failing runs; the search spaces and the
missing-engine message."""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import textwrap

import pytest

try:
    import optuna
    import ray
except ImportError as exc:  # the `sweep` extra is optional
    pytest.skip(f'sb3_nfhiql.tune needs optuna and ray (pip install "sb3-nfhiql[sweep]"): {exc}',
                allow_module_level=True)

import yaml  # noqa: E402

from sb3_nfhiql.algos import get_algo  # noqa: E402
from sb3_nfhiql.formats.npz import save_npz  # noqa: E402
from sb3_nfhiql.hyperparams import eval_policy_kwargs, read_hyperparams  # noqa: E402
from sb3_nfhiql.tune.engines import MissingEngineError, journal_storage, require  # noqa: E402
from sb3_nfhiql.tune.optimize import optimize  # noqa: E402
from sb3_nfhiql.tune.spaces import (  # noqa: E402
    CPU,
    SAMPLERS,
    SPACES,
    ZooSampler,
    get_space,
    merge_hyperparams,
    register_zoo_samplers,
    to_source,
)
from sb3_nfhiql.tune.sweep import RUNS_FILE, sweep  # noqa: E402

from conftest import point_dataset, policy_parameters, small_policy_kwargs  # noqa: E402

# pointmaze-medium has 2-D observations, goals and actions, as the point dataset: a registered goal env whose
# evaluation, 1 episode per task of at most 10 steps, takes a fraction of a second.
ENV = "pointmaze-medium-navigate-v0"
NFHIQL_TINY = ("dict(value_hidden=(32, 32), high_actor_kwargs=dict(n_couplings=2, hidden=(16, 16)), "
               "low_actor_kwargs=dict(n_couplings=2, hidden=(16, 16)))")
STEPS = ["-n", "4", "--eval-freq", "2", "--eval-episodes", "1"]


def _entry(data, algo: str, **extra) -> str:
    entry = {"n_timesteps": 4, "batch_size": 32, "dataset": str(data), "eval_episodes": 1,
             "env_kwargs": {"max_episode_steps": 10}, **extra}
    if algo == "nfhiql":
        entry.update(subgoal_steps=5, policy_kwargs=NFHIQL_TINY)
    else:
        entry.update(policy_kwargs="dict(actor_kwargs=dict(hidden=(16,)))")
    return yaml.safe_dump({ENV: entry})


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("tune")
    data = save_npz(point_dataset(), root / "point.npz")  # 20 episodes x 101 rows
    good, bad = root / "conf", root / "bad"
    for folder in (good, bad):
        folder.mkdir()
        (folder / "nfhiql.yml").write_text(_entry(data, "nfhiql"))
    (good / "gcbc.yml").write_text(_entry(data, "gcbc"))
    # A value only the constructor refuses: the run fails inside its Ray task, after every up-front check.
    (bad / "gcbc.yml").write_text(_entry(data, "gcbc", batch_size=0))
    return {"root": root, "data": data, "conf": good, "bad": bad}


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray of 2 CPUs for the module (sweep joins an initialised Ray instead of starting its own)."""
    ray.init(num_cpus=2, include_dashboard=False)
    yield
    ray.shutdown()


# ---- spaces ------------------------------------------------------------------------------------------------
def test_every_registered_algorithm_has_a_search_space() -> None:
    """optimize refuses an algorithm without one at run time: a new algorithm must bring its space."""
    from sb3_nfhiql.algos import ALGO_PATHS

    assert sorted(SAMPLERS) == sorted(ALGO_PATHS)


@pytest.mark.parametrize("algo", sorted(SAMPLERS))
def test_every_space_builds_its_algorithm(algo, small_point_dataset) -> None:
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1)).ask()
    sampled = SAMPLERS[algo](trial)
    kwargs = merge_hyperparams({"policy_kwargs": small_policy_kwargs(get_algo(algo))}, sampled)
    model = get_algo(algo)(dataset=small_point_dataset, **kwargs)
    for key, value in sampled.items():
        if key != "policy_kwargs":
            assert getattr(model, key) == value, key
    for head, head_kwargs in sampled.get("policy_kwargs", {}).items():
        assert getattr(model.policy, head)["n_couplings"] == head_kwargs["n_couplings"]
        if "value_hidden" in kwargs["policy_kwargs"]:
            assert model.policy.value_hidden == (32, 32)  # the base's value network survives the merge
    assert set(trial.params) >= {"learning_rate", "batch_size"}


# What the reference space drew before the "cpu" space existed: a study started then must rebuild its trials.
REFERENCE_PARAMS = {
    "hiql": {"learning_rate", "batch_size", "expectile", "high_alpha", "low_alpha", "subgoal_steps"},
    "nfhiql": {"learning_rate", "batch_size", "expectile", "high_alpha", "low_alpha", "subgoal_steps",
               "high_n_couplings", "high_width", "high_noise_std", "low_n_couplings", "low_width", "low_noise_std"},
}


@pytest.mark.parametrize("algo", ["hiql", "nfhiql"])
def test_the_reference_space_draws_what_it_drew(algo) -> None:
    trial = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
    sampled = get_space(algo)(trial)
    assert set(trial.params) == REFERENCE_PARAMS[algo]
    assert "value_hidden" not in sampled.get("policy_kwargs", {})


@pytest.mark.parametrize("algo", sorted(SAMPLERS))
def test_the_cpu_space_builds_its_algorithm_within_its_ranges(algo, small_point_dataset) -> None:
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=3))
    for _ in range(8):
        trial = study.ask()
        sampled = get_space(algo, "cpu")(trial)
        assert sampled["batch_size"] in CPU.batch_sizes and CPU.learning_rate[0] <= sampled["learning_rate"] <= 2e-3
        pk = sampled.get("policy_kwargs", {})
        if "value_hidden" in policy_parameters(get_algo(algo)):  # searched for every algorithm that has one
            assert pk["value_hidden"][0] in CPU.value_widths and len(pk["value_hidden"]) in CPU.value_depths
        heads = [pk[k] for k in ("high_actor_kwargs", "low_actor_kwargs", "actor_kwargs") if k in pk]
        for head in heads:
            if "n_couplings" in head:  # a flow: no 512-wide coupling nets on a CPU
                assert head["n_couplings"] <= CPU.couplings[1] and head["hidden"][0] in CPU.flow_widths
                assert len(head["hidden"]) in CPU.flow_depths
            else:  # HIQL's Gaussian actors: one size for both levels
                assert head["hidden"] == heads[0]["hidden"] and head["hidden"][0] in CPU.actor_widths
        if algo in ("hiql", "nfhiql"):
            assert len(heads) == 2
        model = get_algo(algo)(dataset=small_point_dataset, batch_size=32,
                               **{k: v for k, v in sampled.items() if k != "batch_size"})
        if pk.get("value_hidden"):
            assert model.policy.value_hidden == pk["value_hidden"]
        # FixedTrial rebuilds the trial: what best.yml and --trial-id do.
        assert get_space(algo, "cpu")(optuna.trial.FixedTrial(trial.params)) == sampled


def test_an_unknown_space_is_refused() -> None:
    with pytest.raises(ValueError, match=r"space: expected one of \['cpu', 'reference'\], found 'gpu'"):
        get_space("hiql", "gpu")
    assert sorted(SPACES) == ["cpu", "reference"]


def test_policy_kwargs_source_reads_back() -> None:
    import torch as th

    value = {"value_hidden": (512, 256), "optimizer_class": th.optim.AdamW,
             "high_actor_kwargs": {"hidden": (8,), "activation": th.nn.ReLU, "noise_std": 0.05, "squash": False}}
    assert eval_policy_kwargs(to_source(value)) == value


def test_zoo_samplers_are_registered_and_convert_back() -> None:
    from rl_zoo3 import hyperparams_opt

    register_zoo_samplers({"value_hidden": (32, 32)})
    sampler = hyperparams_opt.HYPERPARAMS_SAMPLER["nfhiql"]
    assert isinstance(sampler, ZooSampler) and "nfhiql" in hyperparams_opt.HYPERPARAMS_CONVERTER
    trial = optuna.create_study().ask()
    sampled = sampler(trial, 2, 1, {})
    assert sampled["policy_kwargs"]["value_hidden"] == (32, 32)
    assert hyperparams_opt.HYPERPARAMS_CONVERTER["nfhiql"](trial.params) == sampled


def test_a_missing_engine_names_the_extra(tiny, tmp_path, monkeypatch, capsys) -> None:
    with pytest.raises(MissingEngineError, match=r'pip install "sb3-nfhiql\[sweep\]"'):
        require("sb3_nfhiql_no_such_engine")
    from sb3_nfhiql import cli
    from sb3_nfhiql.tune import sweep as sweep_module

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails
    flags = ["--algos", "nfhiql", "--envs", ENV, "-conf", str(tiny["conf"]), "--preset", "reference",
             "-f", str(tmp_path)]
    # Like any input error of the command line: one line on stderr, exit status 2, no traceback.
    for main, prog in ((lambda: cli.main(["sweep", *flags]), "sb3-nfhiql"),
                       (lambda: sweep_module.main(flags), "python -m sb3_nfhiql.tune.sweep")):
        assert main() == 2
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert line.startswith(f"{prog}: error: ") and 'pip install "sb3-nfhiql[sweep]"' in line, line


# ---- optuna ------------------------------------------------------------------------------------------------
def test_study_writes_its_outputs_and_resumes_from_another_process(tiny) -> None:
    logs = tiny["root"] / "optuna_logs"
    conf = tiny["conf"] / "nfhiql.yml"
    study = optimize("nfhiql", ENV, dataset=str(tiny["data"]), n_trials=2, n_timesteps=4, eval_freq=2,
                     eval_episodes=1, log_folder=str(logs), conf_file=str(conf), sampler="random", threads=1,
                     device="cpu")
    assert [t.state.name for t in study.trials] == ["COMPLETE"] * 2
    for t in study.trials:
        assert sorted(t.intermediate_values) == [2, 4]  # every evaluation reported to the pruner
        assert t.value == t.intermediate_values[4] and 0.0 <= t.value <= 1.0
    assert [t.user_attrs["eval_seed"] for t in study.trials] == [10_000, 10_001]

    folder = logs / "optuna" / f"nfhiql-{ENV}"
    for name in ("journal.log", "best.yml", "trials.csv", "trials.md", "history.png", "importance.png"):
        assert (folder / name).exists(), name
    hp = read_hyperparams(folder / "best.yml", ENV, get_algo("nfhiql"), preset="tuned")
    best = study.best_trial
    assert hp.algo_kwargs["learning_rate"] == best.params["learning_rate"]
    pk = hp.algo_kwargs["policy_kwargs"]
    assert pk["high_actor_kwargs"]["n_couplings"] == best.params["high_n_couplings"]
    assert pk["value_hidden"] == (32, 32) and hp.n_timesteps == 4

    proc = subprocess.run(
        [sys.executable, "-m", "sb3_nfhiql.tune.optimize", "--algo", "nfhiql", "--env", ENV, "-conf", str(conf),
         "--dataset", str(tiny["data"]), "--n-trials", "2", *STEPS, "-f", str(logs), "--sampler", "random",
         "--threads", "1", "--device", "cpu"],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "2 trials so far" in proc.stdout and "[trial 3; 2/2] COMPLETE" in proc.stdout
    resumed = optuna.load_study(study_name=f"nfhiql-{ENV}", storage=journal_storage(folder / "journal.log"))
    assert [t.number for t in resumed.trials] == [0, 1, 2, 3]
    assert resumed.trials[2].params != resumed.trials[0].params  # the resumed sampler does not repeat the first draws
    assert len((folder / "trials.csv").read_text().splitlines()) == 1 + 4


def test_a_study_keeps_its_space(tiny) -> None:
    logs, conf = tiny["root"] / "spaces", str(tiny["conf"] / "gcbc.yml")
    study = optimize("gcbc", ENV, n_trials=1, n_timesteps=2, eval_freq=0, eval_episodes=1, log_folder=str(logs),
                     conf_file=conf, device="cpu", verbose=0, space="cpu")
    assert study.user_attrs["space"] == "cpu" and study.trials[0].params["batch_size"] in CPU.batch_sizes
    best = yaml.safe_load((logs / "optuna" / f"gcbc-{ENV}" / "best.yml").read_text())
    assert best[f"{ENV}@tuned"]["batch_size"] == study.trials[0].params["batch_size"]
    with pytest.raises(ValueError, match=r"space: expected 'cpu', the space study 'gcbc-.*' was started with.*"
                                         r"found 'reference'"):
        optimize("gcbc", ENV, n_trials=1, n_timesteps=2, log_folder=str(logs), conf_file=conf, device="cpu",
                 verbose=0, space="reference")


def test_a_time_budget_study_trains_as_many_steps_as_fit(tiny) -> None:
    """The objective is the success when the budget runs out; the study records what makes budgets comparable."""
    logs, conf = tiny["root"] / "budget", str(tiny["conf"] / "gcbc.yml")
    study = optimize("gcbc", ENV, n_trials=1, eval_episodes=1, log_folder=str(logs), conf_file=conf, device="cpu",
                     verbose=0, time_budget=0.01, threads=1)
    (trial,) = study.trials
    assert trial.state.name == "COMPLETE" and 0 <= trial.value <= 1
    assert 0 < trial.user_attrs["steps"] < 10**9 and trial.user_attrs["training_seconds"] >= 0.6
    attrs = study.user_attrs
    assert attrs["time_budget_minutes"] == 0.01 and attrs["threads"] == 1 and attrs["gemm_gflops"] > 0
    assert attrs["n_timesteps"] == 10**9  # no step cap without -n
    with pytest.raises(ValueError, match=r"time_budget: expected 0.01 minutes, the budget study .* found 0.02"):
        optimize("gcbc", ENV, n_trials=1, eval_episodes=1, log_folder=str(logs), conf_file=conf, device="cpu",
                 verbose=0, time_budget=0.02)
    with pytest.raises(ValueError, match="pruner: expected 'none' with a time budget .* found 'median'"):
        optimize("gcbc", ENV, n_trials=1, log_folder=str(logs), conf_file=conf, device="cpu", verbose=0,
                 time_budget=0.01, pruner="median")
    with pytest.raises(ValueError, match="time_budget: expected None or minutes > 0, found 0"):
        optimize("gcbc", ENV, n_trials=1, log_folder=str(logs), conf_file=conf, device="cpu", verbose=0,
                 time_budget=0)


def test_the_pruner_stops_a_trial_at_an_evaluation(tiny, monkeypatch) -> None:
    import sb3_nfhiql.tune.studies as studies_module

    class AlwaysPrune(optuna.pruners.BasePruner):
        def prune(self, study, trial) -> bool:
            return True

    monkeypatch.setattr(studies_module, "make_pruner", lambda name, n: AlwaysPrune())
    study = optimize("gcbc", ENV, n_trials=1, n_timesteps=4, eval_freq=2, eval_episodes=1,
                     log_folder=str(tiny["root"] / "pruned"), conf_file=str(tiny["conf"] / "gcbc.yml"), device="cpu",
                     verbose=0)
    (trial,) = study.trials
    assert trial.state.name == "PRUNED" and sorted(trial.intermediate_values) == [2]


def test_a_refused_trial_fails_alone_and_says_why(tiny, monkeypatch) -> None:
    from sb3_nfhiql.tune import spaces

    monkeypatch.setitem(spaces.SAMPLERS, "gcbc", lambda trial: {"batch_size": trial.suggest_int("batch_size", 0, 0)})
    logs = tiny["root"] / "refused"
    study = optimize("gcbc", ENV, n_trials=2, n_timesteps=4, log_folder=str(logs),
                     conf_file=str(tiny["conf"] / "gcbc.yml"), device="cpu", verbose=0)
    assert [t.state.name for t in study.trials] == ["FAIL", "FAIL"]  # the search went on after the first
    assert all("batch_size" in t.user_attrs["error"] for t in study.trials)
    folder = logs / "optuna" / f"gcbc-{ENV}"
    assert "batch_size" in (folder / "trials.md").read_text() and not (folder / "best.yml").exists()


# ---- rl-zoo3 -----------------------------------------------------------------------------------------------
ZOO_SCRIPT = textwrap.dedent(
    """
    import sys
    from sb3_nfhiql import zoo
    from sb3_nfhiql.tune.spaces import register_zoo_samplers

    register = zoo.register

    def register_with_samplers():  # what zoo.register() will do once the samplers are wired into it
        register()
        register_zoo_samplers()

    zoo.register = register_with_samplers
    sys.exit(zoo.main(sys.argv[1:]))
    """
)


def test_zoo_optimize_runs_our_search_space(tiny) -> None:
    pytest.importorskip("pandas", reason="rl-zoo3 writes its -optimize report with pandas")
    logs = tiny["root"] / "zoo_logs"
    journal = logs / "zoo.log"
    proc = subprocess.run(
        [sys.executable, "-c", ZOO_SCRIPT, "train", "--algo", "nfhiql", "--env", ENV, "-conf",
         str(tiny["conf"] / "nfhiql.yml"), "-f", str(logs), "-optimize", "--n-trials", "2", "-n", "4",
         "--n-evaluations", "2", "--storage", str(journal), "--study-name", "zoo", "--sampler", "random",
         "--pruner", "none", "--no-optim-plots", "--optimization-log-path", str(logs / "trials"), "--device", "cpu"],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    study = optuna.load_study(study_name="zoo", storage=journal_storage(journal))
    assert [t.state.name for t in study.trials] == ["COMPLETE"] * 2
    for t in study.trials:
        assert 0.0 <= t.value <= 1.0  # mean episode return = success rate on pointmaze
        model = get_algo("nfhiql").load(logs / "trials" / f"trial_{t.number}" / "best_model.zip")
        # The sampled flow sizes over the YAML entry's value network, not in place of it.
        assert model.policy.high_actor_kwargs["n_couplings"] == t.params["high_n_couplings"]
        assert model.policy.value_hidden == (32, 32) and model.batch_size == t.params["batch_size"]


# ---- ray ---------------------------------------------------------------------------------------------------
def test_sweep_skips_finished_runs_and_records_failures(tiny, local_ray) -> None:
    logs = tiny["root"] / "sweep_logs"
    common = dict(preset="reference", n_timesteps=4, eval_freq=2, eval_episodes=1, log_folder=str(logs), verbose=1)
    rows = sweep(["nfhiql"], [ENV], [1.0, 0.5], [0, 1], conf_file=str(tiny["conf"]), **common)
    assert sorted((r["fraction"], r["seed"]) for r in rows) == [(0.5, 0), (0.5, 1), (1.0, 0), (1.0, 1)]
    for row in rows:
        assert row["status"] == "ok", row
        assert row["timesteps"] == [2, 4] and 0.0 <= row["final_success"] <= 1.0
        assert sorted(row["task_success"]) == ["1", "2", "3", "4", "5"]
        assert (pathlib.Path(row["run_dir"]) / f"{ENV}.zip").exists()
        assert row["threads"] == 1 and row["device"] == "cpu"  # what reproduces the run, beside its settings
    assert len({r["run_dir"] for r in rows}) == 4  # LOG/nfhiql/ENV_1..4, one folder per run
    runs_file = logs / RUNS_FILE
    assert len(runs_file.read_text().splitlines()) == 4

    again = sweep(["nfhiql"], [ENV], [1.0, 0.5], [0, 1], conf_file=str(tiny["conf"]), **common)
    assert again == rows and len(runs_file.read_text().splitlines()) == 4  # nothing re-run

    # gcbc's entry has batch_size 0: its runs fail in their tasks, the new nfhiql run finishes beside them.
    mixed = sweep(["nfhiql", "gcbc"], [ENV], [1.0], [0, 2], conf_file=str(tiny["bad"]), **common)
    status = {(r["algo"], r["seed"]): r["status"] for r in mixed}
    assert status == {("nfhiql", 0): "ok", ("nfhiql", 2): "ok", ("gcbc", 0): "failed", ("gcbc", 2): "failed"}
    failed = [r for r in mixed if r["status"] == "failed"]
    assert all("batch_size" in r["error"] for r in failed), failed
    assert all("batch_size" in open(r["log"]).read() for r in failed)  # the traceback is in the run's log
    assert len(runs_file.read_text().splitlines()) == 4 + 3

    sweep(["nfhiql", "gcbc"], [ENV], [1.0], [0, 2], conf_file=str(tiny["bad"]), **common)
    lines = [json.loads(line) for line in runs_file.read_text().splitlines()]
    assert len(lines) == 7 + 2 and {r["algo"] for r in lines[7:]} == {"gcbc"}  # only the failed ones again


def test_sweep_checkpoints_at_the_entrys_eval_freq(tiny, tmp_path) -> None:
    from sb3_nfhiql.tune.sweep import plan_runs

    conf = tmp_path / "nfhiql.yml"
    conf.write_text(_entry(tiny["data"], "nfhiql", eval_freq=5))
    kwargs = dict(preset="reference", n_timesteps=12, eval_episodes=1, dataset=None, dataset_episodes=None,
                  data_dir=None, conf_file=str(conf), log_folder=tmp_path, threads=1, device="cpu", params=None)
    (spec,), _ = plan_runs(["nfhiql"], [ENV], [1.0], [0], eval_freq=None, **kwargs)
    assert spec["flags"]["save_freq"] == 5  # where train evaluates: the entry's
    (spec,), _ = plan_runs(["nfhiql"], [ENV], [1.0], [0], eval_freq=4, **kwargs)
    assert spec["flags"]["save_freq"] == 4
    for never in (0, -1):  # no evaluation: the checkpoints fall at each quarter, so the run can still resume
        (spec,), _ = plan_runs(["nfhiql"], [ENV], [1.0], [0], eval_freq=never, **kwargs)
        assert spec["flags"]["save_freq"] == 3


def test_a_stopped_sweep_run_resumes_from_its_checkpoint(tiny, tmp_path) -> None:
    import torch as th

    from sb3_nfhiql.tune.sweep import plan_runs, run_one, stopped_run

    (spec,), _ = plan_runs(["nfhiql"], [ENV], [1.0], [0], preset="reference", n_timesteps=4, eval_freq=2,
                           eval_episodes=1, dataset=None, dataset_episodes=None, data_dir=None,
                           conf_file=str(tiny["conf"]), log_folder=tmp_path, threads=1, device="cpu", params=None)
    assert spec["flags"]["save_freq"] == 2  # checkpoints at each evaluation
    first = run_one(spec)
    assert first["resumed_at"] is None
    run = pathlib.Path(first["run_dir"])
    straight = get_algo("nfhiql").load(run / f"{ENV}.zip", device="cpu")
    assert stopped_run(spec) is None  # finished: nothing to resume
    (run / f"{ENV}.zip").unlink(), (run / "rl_model_4_steps.zip").unlink()  # as if stopped after step 2
    assert stopped_run(spec) == run
    row = run_one(spec)
    assert row["status"] == "ok" and row["run_dir"] == str(run) and row["timesteps"] == [2, 4], row
    assert row["resumed_at"] == 2  # its seconds are those of steps 2-4 only
    assert "--resume-from" in pathlib.Path(row["log"]).read_text()
    resumed = get_algo("nfhiql").load(run / f"{ENV}.zip", device="cpu")
    assert resumed.num_timesteps == 4
    for (name, a), b in zip(straight.policy.state_dict().items(), resumed.policy.state_dict().values()):
        assert th.equal(a, b), name


def test_sweep_num_cpus_reaches_the_embedded_ray_and_is_checked(tiny, tmp_path, monkeypatch) -> None:
    from sb3_nfhiql.tune import sweep as sweep_module

    seen = {}
    monkeypatch.setattr(sweep_module, "sweep", lambda *a, **kw: seen.update(kw) or [])
    parser = argparse.ArgumentParser()
    sweep_module.add_parser(parser.add_subparsers())
    sweep_module.run(parser.parse_args(["sweep", "--num-cpus", "1"]))
    assert seen["num_cpus"] == 1  # the flag is not dropped on the way
    monkeypatch.undo()
    common = dict(preset="reference", n_timesteps=4, conf_file=str(tiny["conf"]), log_folder=str(tmp_path))
    # Each refused before any run starts: a task wanting 2 CPUs of a 1-CPU Ray would wait forever.
    with pytest.raises(ValueError, match=r"num_cpus: expected >= cpus_per_run \(2\), found 1"):
        sweep(["nfhiql"], [ENV], [1.0], [0], num_cpus=1, cpus_per_run=2, **common)
    with pytest.raises(ValueError, match=r"num_cpus: expected None when joining a cluster \(address\), found 2"):
        sweep(["nfhiql"], [ENV], [1.0], [0], num_cpus=2, address="auto", **common)
    assert not (tmp_path / RUNS_FILE).exists()


def test_optimize_reads_the_entrys_eval_episodes_as_train_does(tiny, tmp_path) -> None:
    from sb3_nfhiql.hyperparams import HyperparamsError

    conf = tmp_path / "gcbc.yml"
    conf.write_text(_entry(tiny["data"], "gcbc", eval_episodes=2.5))  # once truncated to 2 without a word
    with pytest.raises(HyperparamsError, match=r"gcbc.yml\[.*\]\.eval_episodes: expected an integer >= 1, found 2.5"):
        optimize("gcbc", ENV, n_trials=1, n_timesteps=2, log_folder=str(tmp_path), conf_file=str(conf), device="cpu")
    assert not (tmp_path / "optuna").exists()  # refused before the study is made


def test_a_sweep_runs_log_can_be_followed_while_it_trains(tiny, tmp_path, monkeypatch) -> None:
    from sb3_nfhiql import training
    from sb3_nfhiql.tune.sweep import plan_runs, run_one

    (spec,), _ = plan_runs(["nfhiql"], [ENV], [1.0], [0], preset="reference", n_timesteps=4, eval_freq=2,
                           eval_episodes=1, dataset=None, dataset_episodes=None, data_dir=None,
                           conf_file=str(tiny["conf"]), log_folder=tmp_path, threads=1, device="cpu", params=None)
    seen = []

    def train(args):  # what `tail -f` on the log shows while training is under way
        print("| n_updates | 2500 |")
        seen.append(pathlib.Path(spec["log"]).read_text())
        raise RuntimeError("stop here")

    monkeypatch.setattr(training, "train", train)
    row = run_one(spec)
    assert row["status"] == "failed" and "stop here" in row["error"]
    assert "| n_updates | 2500 |" in seen[0]  # on disk at once, not when a block of output fills


def test_trial_errors_are_written_as_text_not_formulas(tmp_path) -> None:
    """A trial's error quotes user input; a spreadsheet would run a cell starting with '=' as a formula."""
    from sb3_nfhiql.tune.report import write_trials

    study = optuna.create_study(direction="maximize")
    trial = study.ask()
    trial.set_user_attr("error", '=HYPERLINK("http://x.invalid","click")')
    study.tell(trial, state=optuna.trial.TrialState.FAIL)
    csv_path, _ = write_trials(study, tmp_path)
    import csv

    (row,) = list(csv.DictReader(csv_path.open()))
    assert row["error"] == "'" + '=HYPERLINK("http://x.invalid","click")'
