"""What one training run is, resolved once: the ``train`` flags as a typed record (:class:`TrainFlags`, also what
``sweep`` and ``optimize`` build without a command line) and the run configuration they resolve to with the YAML
entry and ``-params`` (:class:`RunConfig`), which :class:`sb3_nfhiql.training.TrainingJob` runs.

Resolution checks every value and reads the YAML file, and nothing else: no dataset is loaded, no env is made, no
file is written. A mistake is a ``ValueError`` naming the flag (or the YAML entry's key), the expected and the found
value.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import shlex
import types
from collections.abc import Mapping
from typing import Any

from sb3_nfhiql.cli_checks import (
    DEFAULT_ALGO,
    DEFAULT_ENV,
    TENSORBOARD_INSTALL,
    _check_device,
    _check_folder,
    _check_int,
    _kv,
    add_common_arguments,
    require_tensorboard,
)


def add_train_arguments(train: argparse.ArgumentParser) -> None:
    """The ``train`` flags, on ``sb3-nfhiql train``'s parser or on :func:`train_parser`'s; their names (argparse
    ``dest``) are :class:`TrainFlags`'s fields.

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
    """A parser of ``train``'s flags alone; its namespace is the one ``sb3-nfhiql train`` gives, ``command="train"``
    included."""
    parser = argparse.ArgumentParser(prog="sb3-nfhiql train")
    add_train_arguments(parser)
    parser.set_defaults(command="train", debug=False)  # as the main parser's --debug and the subcommand give them
    return parser


@dataclasses.dataclass(frozen=True)
class TrainFlags:
    """The ``train`` flags, by their argparse names and with their defaults (``tests/test_cli.py`` holds the two
    to each other). ``-params`` and ``--eval-env-kwargs`` stay ``key:value`` strings, as on the command line, so
    that a record of flags is plain data (a sweep's run spec, a run's ``args.yml``).
    """

    algo: str = DEFAULT_ALGO
    env: str | None = None
    log_folder: str = "logs"
    device: str = "auto"
    threads: int | None = None
    eval_episodes: int | None = None
    n_eval_envs: int | None = None
    eval_env_kwargs: list[str] | None = None
    seed: int = 0
    verbose: int = 1
    conf_file: str | None = None
    preset: str | None = None
    dataset: str | None = None
    dataset_fraction: float | None = None
    dataset_episodes: int | None = None
    n_timesteps: int | None = None
    eval_freq: int | None = None
    save_freq: int = -1
    resume_from: str | None = None
    log_interval: int | None = None
    tensorboard_log: str | None = None
    hyperparams: list[str] | None = None
    precision: str | None = None
    no_progress: bool = False
    no_final_eval: bool = False

    @classmethod
    def from_namespace(cls, args: argparse.Namespace) -> TrainFlags:
        """The flags of a parsed ``train`` command line (its other names, ``command`` and ``debug``, dropped).

        :param args: ``sb3-nfhiql train``'s namespace, or :func:`train_parser`'s
        """
        return cls(**{f.name: getattr(args, f.name) for f in dataclasses.fields(cls)})

    def as_dict(self) -> dict[str, Any]:
        """The flags as plain data (``TrainFlags(**flags.as_dict())`` gives them back)."""
        return dataclasses.asdict(self)

    def command_line(self) -> str:
        """The ``sb3-nfhiql train`` command that gives these flags (defaults left out), for logs."""
        defaults = TrainFlags()
        options = {action.dest: action for action in train_parser()._actions if action.option_strings}
        words = ["sb3-nfhiql", "train"]
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if value == getattr(defaults, field.name):
                continue
            flag = max(options[field.name].option_strings, key=len)
            if isinstance(value, bool):
                words.append(flag)
            elif isinstance(value, list):
                words += [flag, *map(str, value)]
            else:
                words += [flag, str(value)]
        return shlex.join(words)


def _frozen(mapping: Mapping[str, Any]) -> Mapping[str, Any]:
    return types.MappingProxyType(dict(mapping))


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One run, resolved: the flags, the YAML entry with ``-params`` laid over it, and every value the run uses.

    Build it with :meth:`resolve`. Its mappings are read-only; :meth:`replace` gives a changed copy (a tuning
    trial's constructor arguments, a quiet model).

    :param flags: the flags it was resolved from
    :param env_id: the goal env (``--env``, else the main job's)
    :param preset: the entry's preset (``"reference"``: the ``ENV`` entry)
    :param conf: the YAML file read
    :param hp: the resolved entry (:class:`sb3_nfhiql.hyperparams.Hyperparams`)
    :param overrides: the ``-params`` values, parsed
    :param algo_kwargs: the algorithm's constructor arguments (the entry's, without ``dataset_kwargs``)
    :param dataset_kwargs: the dataset reader's arguments (the entry's ``dataset_kwargs``, without
        ``generate_episodes``)
    :param source: the dataset as named (a path or a built-in name)
    :param episodes: episodes of a generated built-in dataset (None: its default)
    :param n_timesteps: gradient steps of the whole run
    :param eval_freq: evaluation period (<= 0: never)
    :param eval_episodes: episodes per evaluation task
    :param n_eval_envs: envs per evaluation task
    :param log_interval: steps between log lines
    :param cli_eval_env_kwargs: ``--eval-env-kwargs``, parsed
    :param eval_env_kwargs: the evaluation env's arguments (the entry's ``env_kwargs`` updated with the flag's)
    :param resume: ``(checkpoint, its step)`` of ``--resume-from``, else None
    """

    flags: TrainFlags
    env_id: str
    preset: str
    conf: pathlib.Path
    hp: Any
    overrides: Mapping[str, Any]
    algo_kwargs: Mapping[str, Any]
    dataset_kwargs: Mapping[str, Any]
    source: str
    episodes: int | None
    n_timesteps: int
    eval_freq: int
    eval_episodes: int
    n_eval_envs: int
    log_interval: int
    cli_eval_env_kwargs: Mapping[str, Any]
    eval_env_kwargs: Mapping[str, Any]
    resume: tuple[pathlib.Path, int] | None = None

    @property
    def where(self) -> str:
        """``file[entry]``, as errors about the entry's values name it."""
        return f"{self.conf}[{self.hp.entry!r}]"

    @classmethod
    def resolve(cls, flags: TrainFlags, *, overrides: Mapping[str, Any] | None = None,
                eval_env_kwargs: Mapping[str, Any] | None = None) -> RunConfig:
        """Check ``flags`` and resolve them with the YAML entry.

        :param flags: the run's flags
        :param overrides: values laid over the entry after ``-params`` (a caller's that are not strings, such as
            a class)
        :param eval_env_kwargs: evaluation env arguments laid over ``--eval-env-kwargs``
        """
        from stable_baselines3.common.utils import get_device

        from sb3_nfhiql.algos import get_algo
        from sb3_nfhiql.common.nn.precision import check_precision
        from sb3_nfhiql.datasets import BUILTIN_DATASETS
        from sb3_nfhiql.hyperparams import (
            default_config_path,
            default_eval_episodes,
            default_eval_freq,
            read_hyperparams,
        )
        from sb3_nfhiql.runs import resume_point

        _check_int("-n/--n-timesteps", flags.n_timesteps, 1)
        _check_int("--eval-episodes", flags.eval_episodes, 1)
        _check_int("--n-eval-envs", flags.n_eval_envs, 1)
        _check_int("--log-interval", flags.log_interval, 1)
        _check_int("--dataset-episodes", flags.dataset_episodes, 1)
        _check_int("--threads", flags.threads, 1)
        if flags.dataset_fraction is not None and not 0.0 < flags.dataset_fraction <= 1.0:
            raise ValueError(f"--dataset-fraction: expected a number in (0, 1], found {flags.dataset_fraction}")
        _check_device(flags.device)
        _check_folder("-f/--log-folder", flags.log_folder)
        if flags.tensorboard_log is not None:
            _check_folder("-tb/--tensorboard-log", flags.tensorboard_log)
        env_id = flags.env or DEFAULT_ENV
        preset = flags.preset if flags.preset is not None else ("main" if flags.env is None else "reference")
        algo_cls = get_algo(flags.algo)
        resume = None if flags.resume_from is None else resume_point(
            "--resume-from", pathlib.Path(flags.resume_from), flags.algo, env_id)
        conf = pathlib.Path(flags.conf_file) if flags.conf_file else default_config_path(flags.algo)
        merged = {**_kv(flags.hyperparams, "-params"), **(overrides or {})}
        if flags.precision is not None:  # the flag is -params precision:VALUE by another name
            if merged.get("precision", flags.precision) != flags.precision:
                raise ValueError(f"--precision: expected the value of -params precision "
                                 f"({merged['precision']!r}) or one of the two, found {flags.precision!r}")
            merged["precision"] = flags.precision
        hp = read_hyperparams(conf, env_id, algo_cls, preset, overrides=merged)
        where = f"{conf}[{hp.entry!r}]"
        cli_env_kwargs = {**_kv(flags.eval_env_kwargs, "--eval-env-kwargs"), **(eval_env_kwargs or {})}
        n_timesteps = flags.n_timesteps if flags.n_timesteps is not None else hp.n_timesteps
        eval_freq = flags.eval_freq if flags.eval_freq is not None else default_eval_freq(hp.raw, n_timesteps, where)
        eval_episodes = (flags.eval_episodes if flags.eval_episodes is not None
                         else default_eval_episodes(hp.raw, where))
        if flags.tensorboard_log is not None:
            require_tensorboard(flags.tensorboard_log)
        algo_kwargs = dict(hp.algo_kwargs)
        if algo_kwargs.get("precision") is not None:  # refused here, not after the dataset has loaded
            check_precision(algo_kwargs["precision"], get_device(flags.device))
        dataset_kwargs = dict(algo_kwargs.pop("dataset_kwargs", {}) or {})
        source = flags.dataset or hp.dataset or env_id
        yaml_episodes = dataset_kwargs.pop("generate_episodes", None)  # never a reader option: taken out
        episodes = flags.dataset_episodes if flags.dataset_episodes is not None else yaml_episodes
        if episodes is not None and source not in BUILTIN_DATASETS:
            field = ("--dataset-episodes" if flags.dataset_episodes is not None
                     else f"{where}.dataset_kwargs.generate_episodes")
            raise ValueError(f"{field}: expected a built-in dataset to generate ({', '.join(BUILTIN_DATASETS)}), "
                             f"found the dataset {source!r}")
        return cls(
            flags=flags, env_id=env_id, preset=preset, conf=conf, hp=hp, overrides=_frozen(merged),
            algo_kwargs=_frozen(algo_kwargs), dataset_kwargs=_frozen(dataset_kwargs), source=str(source),
            episodes=episodes, n_timesteps=n_timesteps, eval_freq=eval_freq, eval_episodes=eval_episodes,
            n_eval_envs=flags.n_eval_envs if flags.n_eval_envs is not None else min(eval_episodes, 10),
            log_interval=(flags.log_interval if flags.log_interval is not None
                          else max(min(n_timesteps // 20, 5000), 1)),
            cli_eval_env_kwargs=_frozen(cli_env_kwargs), eval_env_kwargs=_frozen({**hp.env_kwargs, **cli_env_kwargs}),
            resume=resume,
        )

    @property
    def algo_cls(self) -> type:
        """The algorithm's class."""
        from sb3_nfhiql.algos import get_algo

        return get_algo(self.flags.algo)

    def replace(self, *, algo_kwargs: Mapping[str, Any] | None = None, **flags: Any) -> RunConfig:
        """A copy with other constructor arguments and/or flags that change no resolved value (``verbose``,
        ``no_progress``, ``no_final_eval``, ``seed``).

        :param algo_kwargs: the algorithm's constructor arguments (a tuning trial's sampled ones merged in)
        :param flags: flag values
        """
        cheap = {"verbose", "no_progress", "no_final_eval", "seed"}
        if set(flags) - cheap:
            raise ValueError(f"RunConfig.replace: expected flags among {sorted(cheap)} (the others change the "
                             f"resolution: resolve new flags instead), found {sorted(set(flags) - cheap)}")
        changes: dict[str, Any] = {"flags": dataclasses.replace(self.flags, **flags)}
        if algo_kwargs is not None:
            changes["algo_kwargs"] = _frozen(algo_kwargs)
        return dataclasses.replace(self, **changes)

    def record(self, source_path: str | None = None) -> dict[str, Any]:
        """What ``config.yml`` records: the YAML entry's keys (``-params`` merged in) with the values the run used,
        plus what the command line set; ``set_by_cli`` lists the keys whose value came from a flag.

        :param source_path: the generated file of a built-in dataset, if any
        """
        from sb3_nfhiql.runs import _plain

        flags, hp = self.flags, self.hp
        config: dict[str, Any] = {**_plain(hp.raw), "entry": hp.entry, "conf_file": str(self.conf),
                                  "preset": self.preset}
        config.update(
            n_timesteps=self.n_timesteps, eval_freq=self.eval_freq, eval_episodes=self.eval_episodes,
            n_eval_envs=self.n_eval_envs, save_freq=flags.save_freq, log_interval=self.log_interval, seed=flags.seed,
            dataset=self.source,
        )
        cli_set = {
            "n_timesteps": flags.n_timesteps, "eval_freq": flags.eval_freq, "eval_episodes": flags.eval_episodes,
            "n_eval_envs": flags.n_eval_envs, "log_interval": flags.log_interval, "dataset": flags.dataset,
            "dataset_fraction": flags.dataset_fraction, "dataset_episodes": flags.dataset_episodes,
            "tensorboard_log": flags.tensorboard_log, "eval_env_kwargs": flags.eval_env_kwargs or None,
        }
        set_by_cli = {k for k, v in cli_set.items() if v is not None} | set(self.overrides)
        if flags.save_freq != -1:
            set_by_cli.add("save_freq")
        if flags.seed != 0:
            set_by_cli.add("seed")
        if source_path is not None:
            config["dataset_path"] = source_path
        if flags.dataset_fraction is not None:
            config["dataset_fraction"] = flags.dataset_fraction
        if self.episodes is not None:
            config["dataset_episodes"] = self.episodes
        if flags.tensorboard_log is not None:
            config["tensorboard_log"] = flags.tensorboard_log
        if self.cli_eval_env_kwargs:
            # env_kwargs stays the YAML's (training and evaluation envs, read back by `enjoy`); these were for
            # evaluation.
            config["eval_env_kwargs"] = _plain(dict(self.eval_env_kwargs))
        config["set_by_cli"] = sorted(set_by_cli)
        return config
