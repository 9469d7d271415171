"""The run pipeline's record types: the ``train`` flags as a frozen record that the command line, ``sweep`` and
``optimize`` all build, and the configuration resolved from it once."""

from __future__ import annotations

import dataclasses
import shlex

import pytest

from sb3_nfhiql.run_config import RunConfig, TrainFlags, train_parser


def test_the_flags_record_is_the_train_parser() -> None:
    """Same names, same defaults: a flag added to one and not the other fails here, not in a sweep task."""
    parsed = {k: v for k, v in vars(train_parser().parse_args([])).items() if k not in ("command", "debug")}
    assert parsed == TrainFlags().as_dict()


def test_a_command_line_gives_back_its_flags() -> None:
    flags = TrainFlags(algo="hiql", env="pointmaze-medium-navigate-v0", seed=3, dataset_fraction=0.5, threads=1,
                       hyperparams=["batch_size:64", "learning_rate:0.001"], eval_env_kwargs=["max_steps:50"],
                       no_progress=True, save_freq=10, conf_file="my conf.yml")
    line = flags.command_line()
    assert line.startswith("sb3-nfhiql train ") and "'my conf.yml'" in line  # quoted for a shell
    parsed = train_parser().parse_args(shlex.split(line)[2:])
    assert TrainFlags.from_namespace(parsed) == flags
    assert TrainFlags(**flags.as_dict()) == flags  # plain data, as a sweep's run spec holds it


def test_the_resolved_run_is_frozen_and_replaces_only_what_it_does_not_resolve() -> None:
    config = RunConfig.resolve(TrainFlags(env="pointmaze-medium-navigate-v0", preset="cpu", n_timesteps=40))
    assert config.n_timesteps == 40 and config.log_interval == 2 and config.eval_freq == 10  # a quarter of the run
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.n_timesteps = 5  # type: ignore[misc]
    with pytest.raises(TypeError):
        config.algo_kwargs["batch_size"] = 1  # type: ignore[index]
    quiet = config.replace(verbose=0, algo_kwargs={**config.algo_kwargs, "batch_size": 8})
    assert quiet.flags.verbose == 0 and quiet.algo_kwargs["batch_size"] == 8 and config.flags.verbose == 1
    assert config.algo_kwargs["batch_size"] != 8
    with pytest.raises(ValueError, match=r"RunConfig.replace: expected flags among .* found \['n_timesteps'\]"):
        config.replace(n_timesteps=3)


def test_resolution_names_the_flag_before_any_work(tmp_path) -> None:
    with pytest.raises(ValueError, match=r"--dataset-fraction: expected a number in \(0, 1\], found 1.5"):
        RunConfig.resolve(TrainFlags(dataset_fraction=1.5))
    with pytest.raises(ValueError, match=r"--threads: expected an integer >= 1, found 0"):
        RunConfig.resolve(TrainFlags(threads=0))
    with pytest.raises(ValueError, match=r"--precision: expected the value of -params precision \('fp32'\)"):
        RunConfig.resolve(TrainFlags(precision="bf16", hyperparams=["precision:'fp32'"]))
    with pytest.raises(ValueError, match=r"--dataset-episodes: expected a built-in dataset to generate"):
        RunConfig.resolve(TrainFlags(dataset=str(tmp_path / "mine.npz"), dataset_episodes=5))
    assert not list(tmp_path.iterdir())  # nothing read or written


def test_bf16_without_the_hardware_is_refused_before_the_dataset_loads(monkeypatch) -> None:
    from sb3_nfhiql.common.nn import precision

    monkeypatch.setattr(precision, "_cpu_flags", lambda: {"cpu_name": "Old CPU"})
    with pytest.raises(ValueError, match="precision: expected a device with bfloat16 hardware for 'bf16', found "
                                         "that Old CPU has neither"):
        RunConfig.resolve(TrainFlags(precision="bf16", device="cpu"))
    monkeypatch.setattr(precision, "_cpu_flags", lambda: {"avx512_bf16": True})
    assert RunConfig.resolve(TrainFlags(precision="bf16", device="cpu")).algo_kwargs["precision"] == "bf16"


def test_the_record_says_which_values_the_command_line_set() -> None:
    config = RunConfig.resolve(TrainFlags(env="pointmaze-medium-navigate-v0", preset="cpu", n_timesteps=40, seed=2,
                                          hyperparams=["batch_size:64"]))
    record = config.record()
    assert record["n_timesteps"] == 40 and record["batch_size"] == 64 and record["seed"] == 2
    assert record["set_by_cli"] == ["batch_size", "n_timesteps", "seed"]
    assert record["entry"] == "pointmaze-medium-navigate-v0@cpu"
