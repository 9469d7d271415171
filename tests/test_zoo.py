"""rl-zoo3's own ExperimentManager and enjoy, driven through sb3_nfhiql.zoo."""

from __future__ import annotations

import tempfile

import numpy as np
import pytest
import yaml

pytest.importorskip("rl_zoo3")

from sb3_nfhiql import NFHIQL  # noqa: E402
from sb3_nfhiql.hyperparams import HyperparamsError  # noqa: E402
from sb3_nfhiql.zoo import main, prepare_train_argv  # noqa: E402

ENV = "pointmaze-medium-navigate-v0"


@pytest.fixture()
def tiny_conf(tmp_path, monkeypatch):
    from sb3_nfhiql.datasets import builtin_dataset_path

    monkeypatch.setenv("SB3_NFHIQL_DATA_DIR", str(tmp_path / "data"))
    data = builtin_dataset_path(ENV, num_episodes=2, episode_length=201, verbose=0)
    conf = tmp_path / "conf.yml"
    conf.write_text(
        f"{ENV}:\n  n_timesteps: 40\n  batch_size: 32\n  subgoal_steps: 5\n  dataset: {data}\n"
        "  eval_episodes: 1\n  env_kwargs:\n    time_limit: 15\n"
        '  policy_kwargs: "dict(value_hidden=(32, 32), high_actor_kwargs=dict(n_couplings=2, hidden=(16, 16)), '
        'low_actor_kwargs=dict(n_couplings=2, hidden=(16, 16)))"\n'
    )
    return conf


def test_yaml_env_kwargs_reach_the_eval_env(tiny_conf, tmp_path) -> None:
    entry = tmp_path / "entry.yml"
    argv = prepare_train_argv(["--algo", "nfhiql", "--env", ENV, "-conf", str(tiny_conf)], entry)
    assert argv[argv.index("--eval-env-kwargs") + 1] == "time_limit:15"
    assert argv[argv.index("--eval-episodes") + 1] == "5"
    assert str(tiny_conf) not in argv  # replaced by the resolved one-entry file
    assert argv[argv.index("-conf") + 1] == str(entry) and list(yaml.safe_load(entry.read_text())) == [ENV]


def test_yaml_eval_freq_becomes_the_zoo_flag_unless_given(tiny_conf, tmp_path) -> None:
    tiny_conf.write_text(tiny_conf.read_text() + "  eval_freq: 20\n")
    entry = tmp_path / "entry.yml"
    argv = prepare_train_argv(["--algo", "nfhiql", "--env", ENV, "-conf", str(tiny_conf)], entry)
    assert argv[argv.index("--eval-freq") + 1] == "20"
    assert "eval_freq" not in yaml.safe_load(entry.read_text())[ENV]  # the zoo would pass it to the constructor
    argv = prepare_train_argv(["--algo", "nfhiql", "--env", ENV, "-conf", str(tiny_conf), "--eval-freq", "7"], entry)
    assert argv.count("--eval-freq") == 1 and argv[argv.index("--eval-freq") + 1] == "7"
    tiny_conf.write_text(tiny_conf.read_text().replace("eval_episodes: 1", "eval_episodes: 2.5"))
    with pytest.raises(HyperparamsError, match=r"\.eval_episodes: expected an integer >= 1, found 2.5"):
        prepare_train_argv(["--algo", "nfhiql", "--env", ENV, "-conf", str(tiny_conf)], entry)  # was truncated to 2


def test_zoo_train_then_load_and_enjoy(tiny_conf, tmp_path, capsys, monkeypatch) -> None:
    logs = tmp_path / "logs"
    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))  # where the resolved YAML goes, and must not stay
    assert main(["train", "--algo", "nfhiql", "--env", ENV, "-conf", str(tiny_conf), "-f", str(logs), "--eval-freq",
                 "20", "--seed", "0", "--device", "cpu"]) == 0
    # Only the wrapper's YAML is ours to clean (SB3's default logger folder and maze XML files also land there).
    assert not list(temp.rglob("*.yml")) and not list(temp.glob("sb3_nfhiql-zoo-*"))
    run = logs / "nfhiql" / f"{ENV}_1"
    assert (run / f"{ENV}.zip").exists() and (run / "evaluations.npz").exists()
    evaluations = np.load(run / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [20, 40]
    assert "successes" in evaluations.files, "the zoo's EvalCallback logs success from info['is_success']"
    model = NFHIQL.load(run / f"{ENV}.zip")
    assert model.num_timesteps == 40
    assert main(["enjoy", "--algo", "nfhiql", "--env", ENV, "-f", str(logs), "--no-render", "-n", "20",
                 "--deterministic", "--device", "cpu"]) == 0
    assert "Atari" not in capsys.readouterr().err


def test_zoo_enjoy_loads_a_run_of_our_cli(tmp_path, monkeypatch) -> None:
    from sb3_nfhiql.cli import main as cli

    monkeypatch.setenv("SB3_NFHIQL_DATA_DIR", str(tmp_path / "data"))
    logs = tmp_path / "logs"
    assert cli(["train", "--env", ENV, "-n", "10", "--dataset-episodes", "2", "--eval-freq", "0", "--no-final-eval",
                "--no-progress", "-f", str(logs), "-params", "batch_size:16",
                "policy_kwargs:dict(value_hidden=(16,), high_actor_kwargs=dict(n_couplings=1, hidden=(8,)), "
                "low_actor_kwargs=dict(n_couplings=1, hidden=(8,)))"]) == 0
    assert main(["enjoy", "--algo", "nfhiql", "--env", ENV, "-f", str(logs), "--no-render", "-n", "5", "--device",
                 "cpu", "--env-kwargs", "time_limit:5"]) == 0


def test_zoo_enjoy_refuses_run_files_that_would_run_code(tmp_path, monkeypatch, capsys) -> None:
    """rl-zoo3's enjoy reads config.yml / args.yml with yaml.UnsafeLoader and evals a string ``normalize``: the
    wrapper reads them first and refuses, in one line, anything that would run; the payloads' marker never appears."""
    from sb3_nfhiql.cli import main as cli

    monkeypatch.setenv("SB3_NFHIQL_DATA_DIR", str(tmp_path / "data"))
    logs = tmp_path / "logs"
    assert cli(["train", "--env", ENV, "-n", "4", "--dataset-episodes", "2", "--eval-freq", "0", "--no-final-eval",
                "--no-progress", "-v", "0", "-f", str(logs), "-params", "batch_size:8",
                "policy_kwargs:dict(value_hidden=(8,), high_actor_kwargs=dict(n_couplings=1, hidden=(8,)), "
                "low_actor_kwargs=dict(n_couplings=1, hidden=(8,)))"]) == 0
    params = logs / "nfhiql" / f"{ENV}_1" / ENV
    good_config, good_args = (params / "config.yml").read_text(), (params / "args.yml").read_text()
    marker = tmp_path / "marker"
    write_marker = f"__import__('pathlib').Path({str(marker)!r}).write_text('code ran')"
    unknown_tag = "could not determine a constructor for the tag"
    hostile = [
        ("config.yml", good_config + f'normalize: "{write_marker}"\n', "normalize: expected true, false or a mapping"),
        ("config.yml", f"!!python/object/apply:os.system ['touch {marker}']\n", unknown_tag),
        ("args.yml", good_args + f"evil: !!python/object/apply:os.system ['touch {marker}']\n", unknown_tag),
        ("args.yml", good_args.replace("env_kwargs: null", "env_kwargs: [1, 2]"), "env_kwargs: expected a mapping"),
        ("config.yml", None, "expected a regular file"),  # a link to /dev/zero: read until memory runs out
    ]
    enjoy = ["enjoy", "--algo", "nfhiql", "--env", ENV, "-f", str(logs), "--no-render", "-n", "2", "--device", "cpu"]
    for name, text, message in hostile:
        (params / name).unlink()
        if text is None:
            (params / name).symlink_to("/dev/zero")
        else:
            (params / name).write_text(text)
        assert main(enjoy) == 2, name
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and message in err and str(params / name) in err, err
        assert not marker.exists()
        (params / name).unlink()
        (params / "config.yml").write_text(good_config)
        (params / "args.yml").write_text(good_args)
    assert main(enjoy) == 0  # the run as our train wrote it
