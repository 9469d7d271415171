"""The command line: a short training run on a tiny generated dataset, rl-zoo's layout, enjoy, plot; YAML checks."""

from __future__ import annotations

import json
import pathlib
import re

import numpy as np
import pytest
import yaml

from sb3_nfhiql.algos import ALGO_PATHS, get_algo
from sb3_nfhiql.cli import main
from sb3_nfhiql.hyperparams import HyperparamsError, read_hyperparams

ENV = "pointmaze-medium-navigate-v0"
TINY = (
    'policy_kwargs:dict(value_hidden=(32, 32), high_actor_kwargs=dict(n_couplings=2, hidden=(16, 16)), '
    'low_actor_kwargs=dict(n_couplings=2, hidden=(16, 16)))'
)
CONFIGS = pathlib.Path(__file__).resolve().parent.parent / "zoo_configs"


@pytest.fixture()
def data_dir(tmp_path, monkeypatch) -> pathlib.Path:
    monkeypatch.setenv("SB3_NFHIQL_DATA_DIR", str(tmp_path / "data"))
    return tmp_path / "data"


def test_train_writes_zoo_layout_then_enjoy_and_plot(tmp_path, data_dir, capsys) -> None:
    logs = tmp_path / "logs"
    args = [
        "train", "--algo", "nfhiql", "--env", ENV, "-n", "60", "--dataset-episodes", "3", "--eval-freq", "30",
        "--eval-episodes", "1", "--save-freq", "30", "-f", str(logs), "--eval-env-kwargs", "max_episode_steps:20",
        "--threads", "1", "--no-progress", "-params", "batch_size:32", TINY,
    ]
    assert main(args) == 0
    run = logs / "nfhiql" / f"{ENV}_1"
    for name in (f"{ENV}.zip", "best_model.zip", "rl_model_30_steps.zip", "rl_model_60_steps.zip", "evaluations.npz",
                 "progress.csv", "learning_curve.png", "summary.json", f"{ENV}/config.yml", f"{ENV}/args.yml"):
        assert (run / name).exists(), name
    evaluations = np.load(run / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [30, 60]
    assert evaluations["successes"].shape == (2, 5)  # 5 tasks x 1 episode
    config = yaml.safe_load((run / ENV / "config.yml").read_text())
    assert config["batch_size"] == 32 and config["entry"] == ENV
    out = capsys.readouterr().out
    assert "Final evaluation" in out and "Best evaluation: " in out
    best = json.loads((run / "summary.json").read_text())["best_eval"]
    means = evaluations["successes"].mean(axis=1).tolist()
    assert best == {"timestep": [30, 60][means.index(max(means))], "success": max(means), "model": "best_model.zip"}

    model = get_algo("nfhiql").load(run / f"{ENV}.zip")
    assert model.num_timesteps == 60 and model.batch_size == 32

    # A second run gets the next number.
    second = list(args)
    second[second.index("-n") + 1] = "5"
    second[second.index("--eval-freq") + 1] = "5"
    assert main([*second, "--no-final-eval"]) == 0
    assert (logs / "nfhiql" / f"{ENV}_2" / f"{ENV}.zip").exists()

    assert main(["enjoy", "--algo", "nfhiql", "--env", ENV, "-f", str(logs), "--exp-id", "1", "--load-best",
                 "--eval-episodes", "1", "--eval-env-kwargs", "max_episode_steps:10"]) == 0
    assert "overall" in capsys.readouterr().out
    assert main(["plot", str(run), str(logs / "nfhiql" / f"{ENV}_2"), "-o", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").stat().st_size > 1000


@pytest.mark.parametrize("algo", sorted(ALGO_PATHS))
def test_without_env_train_runs_the_main_entry(algo, tmp_path, data_dir) -> None:
    """No --env is the main job: pointmaze-medium's ENV@main entry of every shipped file, not ENV@cpu."""
    logs = tmp_path / "logs"
    assert main(["train", "--algo", algo, "-n", "2", "--dataset-episodes", "2", "--eval-freq", "0", "--no-final-eval",
                 "-f", str(logs), "--threads", "1", "--no-progress", "-v", "0", "-params", "batch_size:8",
                 "compile_losses:False"]) == 0
    config = yaml.safe_load((logs / algo / f"{ENV}_1" / ENV / "config.yml").read_text())
    main_entry = read_hyperparams(CONFIGS / f"{algo}.yml", ENV, get_algo(algo), "main").raw
    assert config["entry"] == f"{ENV}@main" and config["eval_episodes"] == main_entry["eval_episodes"] == 20


def test_yaml_eval_freq_is_the_default_of_the_flag(tmp_path, data_dir, capsys) -> None:
    conf = _write(tmp_path, f"{ENV}:\n  n_timesteps: 6\n  policy: MultiInputPolicy\n  batch_size: 8\n  eval_freq: 3\n")
    base = ["train", "--env", ENV, "-conf", str(conf), "--dataset-episodes", "2", "--eval-episodes", "1",
            "--eval-env-kwargs", "max_episode_steps:5", "--threads", "1", "--no-progress", "--no-final-eval", "-v", "0",
            "-params", TINY]
    assert main([*base, "-f", str(tmp_path / "a")]) == 0
    assert np.load(tmp_path / "a" / "nfhiql" / f"{ENV}_1" / "evaluations.npz")["timesteps"].tolist() == [3, 6]
    assert main([*base, "-f", str(tmp_path / "b"), "--eval-freq", "6"]) == 0  # the flag wins
    assert np.load(tmp_path / "b" / "nfhiql" / f"{ENV}_1" / "evaluations.npz")["timesteps"].tolist() == [6]
    conf.write_text(conf.read_text().replace("eval_freq: 3", "eval_freq: 2.5"))
    assert main([*base, "-f", str(tmp_path / "c")]) == 2
    assert f"conf.yml['{ENV}'].eval_freq: expected an integer, found 2.5" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("algo", sorted(ALGO_PATHS))
def test_every_yaml_entry_builds_a_model(algo, small_point_dataset) -> None:
    path = CONFIGS / f"{algo}.yml"
    if not path.exists():
        pytest.skip(f"no {path.name}")
    data = yaml.safe_load(path.read_text())
    cls = get_algo(algo)
    for key in data:
        if key == "default":
            continue
        env_id, _, preset = key.partition("@")
        hp = read_hyperparams(path, env_id, cls, preset or "reference")
        assert hp.n_timesteps >= 1
        kwargs = dict(hp.algo_kwargs)
        kwargs.pop("dataset_kwargs", None)
        # Build with the entry's every setting on 2-D point data (spaces come from the dataset).
        model = cls(hp.policy, dataset=small_point_dataset, **kwargs)
        assert model.policy is not None, key


def _write(tmp_path, text: str) -> pathlib.Path:
    path = tmp_path / "conf.yml"
    path.write_text(text)
    return path


def test_unknown_yaml_key_is_named(tmp_path) -> None:
    path = _write(tmp_path, f"{ENV}:\n  batch_size: 64\n  bacth_size: 32\n")
    with pytest.raises(HyperparamsError, match="bacth_size"):
        read_hyperparams(path, ENV, get_algo("nfhiql"))


def test_bad_policy_kwargs_string_is_named(tmp_path) -> None:
    path = _write(tmp_path, f'{ENV}:\n  policy_kwargs: "dict(value_hidden=(64, 64)"\n')
    with pytest.raises(HyperparamsError, match="policy_kwargs"):
        read_hyperparams(path, ENV, get_algo("nfhiql"))


def test_missing_entry_and_preset_are_named(tmp_path) -> None:
    path = _write(tmp_path, f"{ENV}:\n  batch_size: 64\n")
    with pytest.raises(HyperparamsError, match="other-env"):
        read_hyperparams(path, "other-env", get_algo("nfhiql"))
    with pytest.raises(HyperparamsError, match="@cpu"):
        read_hyperparams(path, ENV, get_algo("nfhiql"), preset="cpu")


def test_preset_merges_over_env_over_default(tmp_path) -> None:
    path = _write(
        tmp_path,
        f"default:\n  batch_size: 8\n  discount: 0.9\n{ENV}:\n  batch_size: 64\n  tau: 0.01\n"
        f"{ENV}@cpu:\n  tau: 0.02\n",
    )
    hp = read_hyperparams(path, ENV, get_algo("nfhiql"), preset="cpu", overrides={"discount": 0.95})
    assert hp.algo_kwargs == {"batch_size": 64, "tau": 0.02, "discount": 0.95}


def test_unknown_algorithm_is_named() -> None:
    with pytest.raises(ValueError, match="algo.*'ppo'"):
        get_algo("ppo")


def test_malformed_yaml_is_a_clear_error(tmp_path) -> None:
    path = _write(tmp_path, f"{ENV}:\n  batch_size: [64\n")
    with pytest.raises(HyperparamsError, match="valid YAML"):
        read_hyperparams(path, ENV, get_algo("nfhiql"))
    path = _write(tmp_path, "- just\n- a list\n")
    with pytest.raises(HyperparamsError, match="mapping"):
        read_hyperparams(path, ENV, get_algo("nfhiql"))


def test_resume_from_continues_a_run_as_if_it_never_stopped(tmp_path, data_dir) -> None:
    import torch as th

    def args(logs: pathlib.Path, steps: int, *extra: str) -> list[str]:
        return ["train", "--algo", "nfhiql", "--env", ENV, "-n", str(steps), "--dataset-episodes", "3",
                "--eval-freq", "10", "--eval-episodes", "1", "--save-freq", "10", "-f", str(logs),
                "--eval-env-kwargs", "max_episode_steps:5", "--threads", "1", "--no-progress", "--no-final-eval",
                *extra, "-params", "batch_size:32", TINY]

    assert main(args(tmp_path / "straight", 20)) == 0
    assert main(args(tmp_path / "stopped", 10)) == 0  # a run that stopped after its first checkpoint
    run = tmp_path / "stopped" / "nfhiql" / f"{ENV}_1"
    assert main(args(tmp_path / "stopped", 20, "--resume-from", str(run))) == 0
    assert not (tmp_path / "stopped" / "nfhiql" / f"{ENV}_2").exists()  # the same folder, no new run

    straight_run = tmp_path / "straight" / "nfhiql" / f"{ENV}_1"
    a, b = (get_algo("nfhiql").load(r / f"{ENV}.zip", device="cpu") for r in (straight_run, run))
    assert a.num_timesteps == b.num_timesteps == 20
    for (name, pa), pb in zip(a.policy.state_dict().items(), b.policy.state_dict().values()):
        assert th.equal(pa, pb), name
    ea, eb = (np.load(r / "evaluations.npz") for r in (straight_run, run))
    assert eb["timesteps"].tolist() == [10, 20]  # the first part's evaluation kept, the second one appended
    np.testing.assert_array_equal(ea["task_successes"], eb["task_successes"])
    assert (run / "progress.csv").stat().st_size > 0 and (run / "resumed_at_10" / "progress.csv").exists()
    assert (run / "rl_model_20_steps.zip").exists()


def test_resume_from_alone_takes_the_runs_own_flags(tmp_path, data_dir, capsys) -> None:
    import torch as th

    flags = ["--algo", "nfhiql", "--env", ENV, "-n", "20", "--dataset-episodes", "3", "--eval-freq", "10",
             "--eval-episodes", "1", "--save-freq", "10", "--eval-env-kwargs", "max_episode_steps:5", "--threads", "1",
             "--no-progress", "--no-final-eval", "-params", "batch_size:32", TINY]
    assert main(["train", *flags, "-f", str(tmp_path / "straight")]) == 0
    assert main(["train", *flags, "-f", str(tmp_path / "stopped")]) == 0
    run = tmp_path / "stopped" / "nfhiql" / f"{ENV}_1"
    (run / f"{ENV}.zip").unlink(), (run / "rl_model_20_steps.zip").unlink()  # as if killed after step 10
    capsys.readouterr()
    assert main(["train", "--resume-from", str(run)]) == 0  # not one of the run's flags repeated
    assert f"Resuming {run / 'rl_model_10_steps.zip'} at step 10" in capsys.readouterr().out
    a, b = (get_algo("nfhiql").load(r / f"{ENV}.zip", device="cpu")
            for r in (tmp_path / "straight" / "nfhiql" / f"{ENV}_1", run))
    assert b.num_timesteps == 20 and b.batch_size == 32
    for (name, pa), pb in zip(a.policy.state_dict().items(), b.policy.state_dict().values()):
        assert th.equal(pa, pb), name
    # A flag given again wins over the saved one: -n extends the run; another algorithm is still refused.
    assert main(["train", "--resume-from", str(run), "-n", "30"]) == 0
    assert get_algo("nfhiql").load(run / f"{ENV}.zip", device="cpu").num_timesteps == 30
    capsys.readouterr()
    assert main(["train", "--resume-from", str(run), "--algo", "hiql"]) == 2
    assert "--resume-from: expected a run of --algo 'hiql', found a run of 'nfhiql'" in capsys.readouterr().err
    (run / "other-env").mkdir(), (run / "other-env" / "args.yml").write_text("algo: nfhiql\n")
    assert main(["train", "--resume-from", str(run)]) == 2
    err = capsys.readouterr().err
    assert f"expected one env's run in {run} (or --env ENV), found ['other-env', '{ENV}']" in err, err
    assert main(["train", "--resume-from", str(run), "--env", ENV, "-n", "40"]) == 0  # --env picks the run


def test_resume_from_refuses_what_it_cannot_continue(tmp_path, data_dir, capsys) -> None:
    base = ["train", "--algo", "nfhiql", "--env", ENV, "-n", "4", "--dataset-episodes", "3", "--eval-freq", "0",
            "--no-final-eval", "-f", str(tmp_path), "--threads", "1", "--no-progress", "-params", "batch_size:32", TINY]
    assert main([*base, "--save-freq", "2"]) == 0
    capsys.readouterr()
    run = tmp_path / "nfhiql" / f"{ENV}_1"
    cases = {
        "no_folder": ([*base[:-3], "--resume-from", str(tmp_path / "nowhere"), *base[-3:]],
                      "--resume-from: expected a run folder, found no folder at"),
        "other_algo": ([*base[:2], "hiql", *base[3:-1], "--resume-from", str(run)],
                       "--resume-from: expected a run of --algo 'hiql', found a run of 'nfhiql'"),
        "other_settings": ([*base[:-2], "batch_size:64", TINY, "--resume-from", str(run)],
                           "--resume-from: expected the settings the run was started with .*batch_size: 32 -> 64"),
    }
    for name, (argv, message) in cases.items():
        assert main(argv) == 2, name
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and re.search(message, err), (name, err)
    (run / "rl_model_2_steps.zip").unlink(), (run / "rl_model_4_steps.zip").unlink()
    assert main([*base, "--resume-from", str(run)]) == 2
    assert "expected rl_model_N_steps.zip checkpoints (train with --save-freq)" in capsys.readouterr().err


def test_resume_from_checks_the_flags_it_reads_from_args_yml(tmp_path, data_dir, capsys) -> None:
    """A value of the run's args.yml gets its flag's checks (type, choices), in one line naming the file and key."""
    base = ["train", "--algo", "nfhiql", "--env", ENV, "-n", "4", "--dataset-episodes", "3", "--eval-freq", "0",
            "--no-final-eval", "-f", str(tmp_path), "--threads", "1", "--no-progress", "--save-freq", "2",
            "-params", "batch_size:32", TINY]
    assert main(base) == 0
    run = tmp_path / "nfhiql" / f"{ENV}_1"
    (run / f"{ENV}.zip").unlink()
    saved = run / ENV / "args.yml"
    good = yaml.safe_load(saved.read_text())
    cases = {
        "threads": ("many", "threads: expected an integer (as --threads takes), found 'many'"),
        "dataset": ([1, 2], "dataset: expected a string (as --dataset takes), found [1, 2]"),
        "tensorboard_log": (5, "tensorboard_log: expected a string (as --tensorboard-log takes), found 5"),
        "precision": ("fp16", "precision: expected one of ['fp32', 'bf16'] (as --precision takes), found 'fp16'"),
        "no_progress": ("yes", "no_progress: expected true or false (as --no-progress takes), found 'yes'"),
        "hyperparams": ([1], "hyperparams: expected a list of strings (as --hyperparams takes), found [1]"),
    }
    for key, (value, message) in cases.items():
        saved.write_text(yaml.safe_dump({**good, key: value}))
        capsys.readouterr()
        assert main(["train", "--resume-from", str(run)]) == 2, key
        err = capsys.readouterr().err
        assert f"--resume-from: {saved}: {message}" in err and len(err.strip().splitlines()) == 1, err
    saved.write_text(yaml.safe_dump(good))
    assert main(["train", "--resume-from", str(run)]) == 0


def test_enjoy_refuses_an_endless_episode_from_the_run_files(tmp_path, data_dir, capsys) -> None:
    """``env_kwargs: {max_episode_steps: 1e9}`` in a downloaded run's config.yml made enjoy run forever."""
    logs = tmp_path / "logs"
    assert main(["train", "--env", ENV, "-n", "2", "--dataset-episodes", "2", "--eval-freq", "0", "--no-final-eval",
                 "-f", str(logs), "--threads", "1", "--no-progress", "-v", "0", "-params", "batch_size:8", TINY]) == 0
    config = logs / "nfhiql" / f"{ENV}_1" / ENV / "config.yml"
    good = yaml.safe_load(config.read_text())
    for key, value in (("max_episode_steps", 1e9), ("time_limit", 10**9), ("time_limit", "long")):
        config.write_text(yaml.safe_dump({**good, "env_kwargs": {key: value}}))
        capsys.readouterr()
        assert main(["enjoy", "--env", ENV, "-f", str(logs), "--eval-episodes", "1"]) == 2
        err = capsys.readouterr().err
        assert f"{config}: env_kwargs.{key}: expected an integer from 1 to 100000" in err, err
    config.write_text(yaml.safe_dump({**good, "env_kwargs": {"max_episode_steps": 5}}))
    assert main(["enjoy", "--env", ENV, "-f", str(logs), "--eval-episodes", "1"]) == 0
