"""Every user mistake on the command line is caught before work starts: one line on stderr,
``sb3-nfhiql: error: ...``, exit status 2, no run folder (no file at all) left behind.

The table rows run ``python -m sb3_nfhiql ...`` (and ``python -m sb3_nfhiql.zoo ...``) as subprocesses, each in a
folder of its own, on a tiny point dataset and a tiny YAML; they run two at a time in a module fixture, since
each costs one interpreter start (torch's import, about 2.5 s). The run-folder lifecycle, config.yml, ``--help``
and the zoo wrapper's temporary YAML are checked in-process.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import os
import pathlib
import subprocess
import sys
import tempfile
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import torch as th
import yaml

from sb3_nfhiql import GoalDataset
from sb3_nfhiql.formats.npz import save_npz

from conftest import point_dataset

ENV = "pointmaze-medium-navigate-v0"
ROOT = pathlib.Path(__file__).resolve().parent.parent
TINY_ENTRY = {
    "n_timesteps": 2,
    "batch_size": 8,
    "subgoal_steps": 5,
    "eval_episodes": 1,
    "policy_kwargs": "dict(value_hidden=(8,), high_actor_kwargs=dict(n_couplings=1, hidden=(8,)), "
    "low_actor_kwargs=dict(n_couplings=1, hidden=(8,)))",
}
CLI_PREFIX = "sb3-nfhiql: error:"
ZOO_PREFIX = "python -m sb3_nfhiql.zoo: error:"


def _has(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


HAS_TENSORBOARD = _has("tensorboard")
HAS_ZOO = _has("rl_zoo3")


@dataclasses.dataclass(frozen=True)
class Row:
    """One bad input: the arguments (``{in}`` is the folder of the shared inputs) and a fragment of the message.

    :param id: the test id
    :param argv: the arguments after ``python -m <module>``
    :param fragment: a piece of the one-line message
    :param module: ``sb3_nfhiql`` or ``sb3_nfhiql.zoo``
    :param prepare: makes files in the row's folder before the call (they are part of the "before" snapshot)
    :param skip: a reason to skip the row on this machine, or None
    :param slow: run only with ``-m slow`` (each row costs an interpreter start: the default suite keeps the rows
        that cover one kind of check each)
    """

    id: str
    argv: tuple[str, ...]
    fragment: str
    module: str = "sb3_nfhiql"
    prepare: Callable[[pathlib.Path], None] | None = None
    skip: str | None = None
    slow: bool = False


def _empty_run(folder: pathlib.Path) -> None:
    (folder / "logs" / "nfhiql" / f"{ENV}_1").mkdir(parents=True)  # what a crashed 0.4.0 run left behind


def _file_for_logs(folder: pathlib.Path) -> None:
    (folder / "logs").write_text("not a folder")


TRAIN = ("train", "--env", ENV, "-conf", "{in}/tiny.yml", "--dataset", "{in}/point.npz", "--no-progress")
ROWS = [
    Row("dataset-of-another-env", (*TRAIN[:-3], "--dataset", "{in}/wide.npz", "--no-progress"),
        "observation width: expected 2 (the env's), found 3 (the dataset's)"),
    Row("missing-dataset", (*TRAIN[:-3], "--dataset", "{in}/missing.npz"), "missing.npz"),
    Row("unknown-algo", (*TRAIN, "--algo", "ppo"), "'ppo'"),
    Row("missing-conf", ("train", "--env", ENV, "-conf", "{in}/nope.yml"), "nope.yml", slow=True),
    Row("missing-preset-entry", (*TRAIN, "--preset", "gpu"), f"'{ENV}@gpu'"),
    Row("unknown-yaml-key", (*TRAIN, "-params", "bacth_size:32"), "bacth_size", slow=True),
    Row("params-without-colon", (*TRAIN, "-params", "batch_size"), "-params: expected key:value", slow=True),
    Row("code-in-policy-kwargs", (*TRAIN, "-params", "policy_kwargs:__import__('os')"), "__import__", slow=True),
    Row("bad-hyperparameter-value", (*TRAIN, "-params", "batch_size:0"), "batch_size: expected an integer in [1, "),
    Row("sb3-assert-on-value", (*TRAIN, "-params", "learning_rate:abc"), "learning rate schedule", slow=True),
    Row("zero-timesteps", (*TRAIN, "-n", "0"), "-n/--n-timesteps: expected an integer >= 1, found 0"),
    Row("not-an-int", (*TRAIN, "-n", "abc"), "invalid int value: 'abc'"),
    Row("fraction-out-of-range", (*TRAIN, "--dataset-fraction", "1.5"), "--dataset-fraction", slow=True),
    Row("zero-threads", (*TRAIN, "--threads", "0"), "--threads", slow=True),
    Row("eval-env-kwargs-without-colon", (*TRAIN, "--eval-env-kwargs", "max_episode_steps"), "--eval-env-kwargs",
        slow=True),
    Row("episodes-of-a-file", (*TRAIN, "--dataset-episodes", "3"), "--dataset-episodes", slow=True),
    Row("log-folder-is-a-file", TRAIN, "-f/--log-folder: expected a folder", prepare=_file_for_logs, slow=True),
    Row("unknown-env", (*TRAIN[:2], "nope-v0", *TRAIN[3:]), "'nope-v0'"),
    Row("tensorboard-missing", (*TRAIN, "-tb", "tb"), 'pip install "sb3-nfhiql[tensorboard]"',
        skip="tensorboard is installed here" if HAS_TENSORBOARD else None),
    Row("cuda-missing", (*TRAIN, "--device", "cuda"), "--device",
        skip="CUDA is available here" if th.cuda.is_available() else None, slow=True),
    Row("generate-unknown-name", ("generate", "--env", "nope"), "cube-single-play-v0"),
    Row("enjoy-no-runs", ("enjoy", "--env", ENV), "found no run folder", slow=True),
    Row("enjoy-only-an-empty-run", ("enjoy", "--env", ENV), f"found run folders without it: ['{ENV}_1']",
        prepare=_empty_run),
    Row("enjoy-zip-of-another-algo", ("enjoy", "--algo", "hiql", "--model", "{in}/nfhiql.zip"), "--algo nfhiql"),
    Row("enjoy-missing-zip", ("enjoy", "--model", "{in}/missing.zip"), "--model", slow=True),
    Row("enjoy-model-of-another-env", ("enjoy", "--env", "PointMaze_Medium-v3", "--model", "{in}/nfhiql.zip"),
        "observation width: expected 4 (the env's), found 2 (the model's)", slow=True),
    Row("plot-without-evaluations", ("plot", "{in}", "-o", "c.png"), "evaluations.npz", slow=True),
    Row("zoo-unknown-algo", ("train", "--algo", "ppo"), "'ppo'", module="sb3_nfhiql.zoo",
        skip=None if HAS_ZOO else "rl_zoo3 is not installed", slow=True),
    Row("zoo-unknown-env", ("train", "--env", "pointmaze-medum-navigate-v0", "-conf", "{in}/tiny.yml"),
        f"closest registered id: '{ENV}'", module="sb3_nfhiql.zoo",
        skip=None if HAS_ZOO else "rl_zoo3 is not installed"),
    Row("zoo-missing-preset-entry", ("train", "--env", ENV, "-conf", "{in}/tiny.yml", "--preset", "gpu"),
        f"'{ENV}@gpu'", module="sb3_nfhiql.zoo", skip=None if HAS_ZOO else "rl_zoo3 is not installed", slow=True),
]


@dataclasses.dataclass
class Outcome:
    """What one subprocess did: its status, stderr and whether its folder changed."""

    returncode: int
    stderr: str
    written: list[str]


def _tree(folder: pathlib.Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def _subprocess_env(folder: pathlib.Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "SB3_NFHIQL_DEBUG"}
    env.update(
        PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),  # this checkout
        SB3_NFHIQL_DATA_DIR=str(folder / "data"),  # a generated dataset would show up as a written file
        OMP_NUM_THREADS="1",
        MPLBACKEND="Agg",
    )
    env.update(extra)
    return env


def _run(module: str, argv: list[str], folder: pathlib.Path, **env: str) -> Outcome:
    before = _tree(folder)
    proc = subprocess.run([sys.executable, "-m", module, *argv], cwd=folder, capture_output=True, text=True,
                          timeout=300, env=_subprocess_env(folder, **env))
    return Outcome(proc.returncode, proc.stderr, sorted(_tree(folder) - before))


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """The shared inputs: a point dataset (width 2, as the env), one of width 3, a tiny YAML, an NF-HIQL zip."""
    from sb3_nfhiql import NFHIQL
    from sb3_nfhiql.hyperparams import eval_policy_kwargs

    folder = tmp_path_factory.mktemp("inputs")
    data = point_dataset(num_episodes=3, length=30)
    save_npz(data, folder / "point.npz")
    # pointmaze-medium-navigate-v0's observations are 2 wide, as the point's: a padded column makes the mismatch.
    wide = np.concatenate([data.observations, data.observations[:, :1]], axis=1)
    save_npz(GoalDataset(wide, data.actions, wide, data.terminals), folder / "wide.npz")
    # `default` too, so that an unknown --env passes the YAML and reaches the env check.
    (folder / "tiny.yml").write_text(yaml.safe_dump({ENV: TINY_ENTRY, "default": TINY_ENTRY}))
    model = NFHIQL(dataset=data, batch_size=8, subgoal_steps=5, device="cpu",
                   policy_kwargs=eval_policy_kwargs(TINY_ENTRY["policy_kwargs"]))
    model.save(folder / "nfhiql.zip")
    return folder


DEBUG_CALLS = {"debug-flag": ("--debug",), "debug-env": ()}  # the second sets SB3_NFHIQL_DEBUG=1 instead


def _selected(request: pytest.FixtureRequest) -> set[str]:
    """The row and debug-call ids of the tests this session runs (a slow row is run only when selected)."""
    ids = set()
    for item in request.session.items:
        params = getattr(getattr(item, "callspec", None), "params", {})
        if isinstance(params.get("row"), Row):
            ids.add(params["row"].id)
        if params.get("key") in DEBUG_CALLS:
            ids.add(params["key"])
    return ids


@pytest.fixture(scope="module")
def outcomes(inputs: pathlib.Path, tmp_path_factory: pytest.TempPathFactory,
             request: pytest.FixtureRequest) -> dict[str, Outcome]:
    """The selected rows of :data:`ROWS` and debug calls, run two at a time (the start of torch dominates)."""
    selected = _selected(request)
    calls: dict[str, tuple[str, list[str], pathlib.Path, dict[str, str]]] = {}
    for row in ROWS:
        if row.skip or row.id not in selected:
            continue
        folder = tmp_path_factory.mktemp(row.id)
        if row.prepare is not None:
            row.prepare(folder)
        calls[row.id] = (row.module, [a.replace("{in}", str(inputs)) for a in row.argv], folder, {})
    unknown_algo = [a.replace("{in}", str(inputs)) for a in (*TRAIN, "--algo", "ppo")]
    for key, flags in DEBUG_CALLS.items():
        if key in selected:
            env = {} if flags else {"SB3_NFHIQL_DEBUG": "1"}
            calls[key] = ("sb3_nfhiql", [*flags, *unknown_algo], tmp_path_factory.mktemp(key), env)
    with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
        futures = {key: pool.submit(_run, module, argv, folder, **env)
                   for key, (module, argv, folder, env) in calls.items()}
        return {key: future.result() for key, future in futures.items()}


@pytest.mark.parametrize(
    "row", [pytest.param(row, id=row.id, marks=[pytest.mark.slow] if row.slow else []) for row in ROWS]
)
def test_bad_input_is_one_line_before_any_file(row: Row, outcomes: dict[str, Outcome]) -> None:
    if row.skip:
        pytest.skip(row.skip)
    out = outcomes[row.id]
    lines = out.stderr.splitlines()
    prefix = ZOO_PREFIX if row.module == "sb3_nfhiql.zoo" else CLI_PREFIX
    assert out.returncode == 2, out.stderr
    assert len(lines) == 1 and lines[0].startswith(prefix), out.stderr
    assert row.fragment in lines[0], lines[0]
    assert out.written == [], f"files written before the error: {out.written}"


def test_the_table_covers_enough_distinct_mistakes() -> None:
    assert len({(row.argv, row.prepare) for row in ROWS}) == len(ROWS)
    assert len([row for row in ROWS if not row.slow]) >= 12  # in the default suite


@pytest.mark.parametrize("key", ["debug-flag", pytest.param("debug-env", marks=pytest.mark.slow)])
def test_debug_shows_the_traceback(key: str, outcomes: dict[str, Outcome]) -> None:
    out = outcomes[key]
    assert out.returncode == 1
    assert out.stderr.startswith("Traceback (most recent call last)"), out.stderr
    assert out.stderr.strip().splitlines()[-1].startswith("ValueError: algo: expected one of")
    assert CLI_PREFIX not in out.stderr


# ---- in-process: the error path of main itself -------------------------------------------------------------
def test_a_bug_keeps_its_traceback_and_an_input_error_does_not(monkeypatch, capsys) -> None:
    from sb3_nfhiql import cli

    def bug(args: Any) -> None:
        raise RuntimeError("a bug")

    monkeypatch.setattr(cli, "generate", bug)
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(["generate"])

    def missing_key(args: Any) -> None:
        raise KeyError("observations: expected the key, found\nonly ['x']")  # multi-line, KeyError's quotes

    monkeypatch.setattr(cli, "generate", missing_key)
    assert cli.main(["generate"]) == 2
    assert capsys.readouterr().err == "sb3-nfhiql: error: observations: expected the key, found only ['x']\n"


def test_help_lists_builtin_datasets_and_defaults(monkeypatch, capsys) -> None:
    from sb3_nfhiql.cli import build_parser
    from sb3_nfhiql.datasets import BUILTIN_DATASETS

    monkeypatch.setenv("COLUMNS", "400")  # argparse wraps at the terminal width, also inside hyphenated names
    for command in ("generate", "train", "enjoy", "plot"):
        with pytest.raises(SystemExit) as exit_info:
            build_parser().parse_args([command, "--help"])
        assert exit_info.value.code == 0
        text = capsys.readouterr().out
        assert "(default: " in text, command
        if command == "generate":
            assert all(name in text for name in BUILTIN_DATASETS)
            assert "(default: train)" in text and "(default: 0)" in text


# ---- in-process: the run folder and config.yml --------------------------------------------------------------
def _train_argv(inputs: pathlib.Path, logs: pathlib.Path, *extra: str) -> list[str]:
    return ["train", "--env", ENV, "-conf", str(inputs / "tiny.yml"), "--dataset", str(inputs / "point.npz"),
            "-f", str(logs), "--no-progress", "--threads", "1", "--eval-freq", "0", "--no-final-eval", *extra]


def test_failed_run_leaves_no_folder_but_a_run_with_a_checkpoint_keeps_it(inputs, tmp_path, monkeypatch) -> None:
    from sb3_nfhiql import NFHIQL
    from sb3_nfhiql.cli import main

    logs = tmp_path / "logs"

    def crash(self: Any, *args: Any, **kwargs: Any) -> None:
        assert (pathlib.Path(self.logger.dir) / ENV / "config.yml").is_file()  # training had started
        raise RuntimeError("crash in the first step")

    monkeypatch.setattr(NFHIQL, "learn", crash)
    with pytest.raises(RuntimeError, match="first step"):
        main(_train_argv(inputs, logs))
    assert not logs.exists(), "the run folder and the folders made for it are removed"

    def interrupted_after_a_checkpoint(self: Any, *args: Any, **kwargs: Any) -> None:
        self.save(pathlib.Path(self.logger.dir) / "rl_model_1_steps.zip")
        raise KeyboardInterrupt

    monkeypatch.setattr(NFHIQL, "learn", interrupted_after_a_checkpoint)
    with pytest.raises(KeyboardInterrupt):
        main(_train_argv(inputs, logs))
    assert (logs / "nfhiql" / f"{ENV}_1" / "rl_model_1_steps.zip").is_file()


def test_config_records_the_cli_values_and_enjoy_skips_runs_without_a_model(inputs, tmp_path) -> None:
    from sb3_nfhiql.cli import main
    from sb3_nfhiql.runs import find_run_dir

    logs = tmp_path / "logs"
    assert main(_train_argv(inputs, logs, "-n", "3", "--dataset-fraction", "0.7", "--eval-episodes", "2",
                            "--log-interval", "1", "--seed", "4", "-params", "batch_size:4")) == 0
    run = logs / "nfhiql" / f"{ENV}_1"
    config = yaml.safe_load((run / ENV / "config.yml").read_text())
    assert config["n_timesteps"] == 3  # the YAML said 2
    assert config["eval_freq"] == 0 and config["eval_episodes"] == 2 and config["log_interval"] == 1
    assert config["batch_size"] == 4 and config["subgoal_steps"] == 5  # -params over the entry, the entry kept
    assert config["dataset"] == str(inputs / "point.npz") and config["dataset_fraction"] == 0.7
    assert config["seed"] == 4 and config["entry"] == ENV
    assert set(config["set_by_cli"]) >= {"n_timesteps", "eval_freq", "eval_episodes", "dataset", "dataset_fraction",
                                         "batch_size", "log_interval", "seed"}
    (logs / "nfhiql" / f"{ENV}_2").mkdir()  # a folder without a model, newer
    assert find_run_dir(str(logs), "nfhiql", ENV, model_file=f"{ENV}.zip") == run
    with pytest.raises(FileNotFoundError, match="best_model.zip"):
        find_run_dir(str(logs), "nfhiql", ENV, model_file="best_model.zip")


def test_tb_writes_the_train_scalars_to_its_folder(inputs, tmp_path, monkeypatch) -> None:
    """``-tb`` wiring without tensorboard installed: a recording stand-in for torch's SummaryWriter."""
    import types

    import stable_baselines3.common.logger as sb3_logger

    from sb3_nfhiql.cli import main

    writers: list[Any] = []

    class RecordingWriter:
        def __init__(self, log_dir: str) -> None:
            self.log_dir, self.scalars, self.closed = log_dir, [], False
            writers.append(self)

        def add_scalar(self, key: str, value: Any, step: int) -> None:
            self.scalars.append((key, step))

        def add_text(self, *args: Any) -> None:
            pass

        def flush(self) -> None:
            pass

        def close(self) -> None:
            self.closed = True

    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", types.SimpleNamespace(SummaryWriter=RecordingWriter))
    monkeypatch.setattr(sb3_logger, "SummaryWriter", RecordingWriter)
    assert main(_train_argv(inputs, tmp_path / "logs", "-tb", str(tmp_path / "tb"))) == 0
    (writer,) = writers
    assert pathlib.Path(writer.log_dir) == tmp_path / "tb" / ENV / "nfhiql_1"  # rl-zoo's TB/ENV/ALGO_N
    assert ("train/value/value_loss", 2) in writer.scalars and writer.closed
    config = yaml.safe_load((tmp_path / "logs" / "nfhiql" / f"{ENV}_1" / ENV / "config.yml").read_text())
    assert config["tensorboard_log"] == str(tmp_path / "tb")


@pytest.mark.skipif(not HAS_TENSORBOARD, reason="tensorboard is not installed (the 'tensorboard' extra)")
def test_tensorboard_logs_when_installed(inputs, tmp_path) -> None:
    from sb3_nfhiql.cli import main

    assert main(_train_argv(inputs, tmp_path / "logs", "-tb", str(tmp_path / "tb"))) == 0
    assert list((tmp_path / "tb").rglob("events.out.tfevents.*"))


# ---- the zoo wrapper's temporary YAML --------------------------------------------------------------------------
@pytest.mark.skipif(not HAS_ZOO, reason="rl_zoo3 is not installed")
@pytest.mark.parametrize("outcome", ["returns", "fails"])
def test_zoo_removes_its_yaml_after_train(outcome, inputs, tmp_path, monkeypatch) -> None:
    import rl_zoo3.train

    from sb3_nfhiql import zoo

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # what tempfile.gettempdir() returns
    monkeypatch.setattr(sys, "argv", list(sys.argv))
    seen: list[pathlib.Path] = []

    def fake_train() -> None:
        conf = pathlib.Path(sys.argv[sys.argv.index("-conf") + 1])
        assert conf.is_file() and conf.is_relative_to(tmp_path)
        assert list(yaml.safe_load(conf.read_text())) == [ENV]  # the one resolved entry
        seen.append(conf)
        if outcome == "fails":
            raise RuntimeError("rl-zoo3 failed")

    monkeypatch.setattr(rl_zoo3.train, "train", fake_train)
    argv = ["train", "--algo", "nfhiql", "--env", ENV, "-conf", str(inputs / "tiny.yml")]
    if outcome == "fails":
        with pytest.raises(RuntimeError, match="rl-zoo3 failed"):
            zoo.main(argv)
    else:
        assert zoo.main(argv) == 0
    assert seen and not seen[0].exists()
    assert list(tmp_path.iterdir()) == []  # the temporary folder around it too


@pytest.mark.slow  # rl-zoo3's own failure in a subprocess; the in-process test above covers both outcomes
@pytest.mark.skipif(not HAS_ZOO, reason="rl_zoo3 is not installed")
def test_zoo_leaves_no_yaml_when_rl_zoo_refuses_its_arguments(inputs, tmp_path) -> None:
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out = _run("sb3_nfhiql.zoo", ["train", "--env", ENV, "-conf", str(inputs / "tiny.yml"), "-n", "abc"], tmp_path,
               TMPDIR=str(tmp))
    assert out.returncode == 2 and "invalid int value: 'abc'" in out.stderr  # rl-zoo3's argparse, after our YAML
    assert not list(tmp.rglob("*.yml")) and not list(tmp.glob("sb3_nfhiql-zoo-*"))
