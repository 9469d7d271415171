"""rl-zoo3 integration: ``python -m sb3_nfhiql.zoo train|enjoy ...`` runs rl-zoo3's own entry points with the
package's algorithms in ``rl_zoo3.ALGOS`` and its goal envs in gymnasium's registry.

    python -m sb3_nfhiql.zoo train --algo nfhiql --env pointmaze-medium-navigate-v0 -conf zoo_configs/nfhiql.yml --preset cpu
    python -m sb3_nfhiql.zoo enjoy --algo nfhiql --env pointmaze-medium-navigate-v0 -f logs --no-render -n 2000

rl-zoo3 has no plugin mechanism and bites an offline algorithm in three places, which this wrapper mends
(docs/DESIGN.md): the YAML entry is resolved with :func:`sb3_nfhiql.hyperparams.read_hyperparams` (our
``default`` / ``ENV`` / ``ENV@PRESET`` merge, checked keys) and handed to the zoo as a one-entry file that names
the dataset; YAML ``env_kwargs`` are forwarded to the evaluation env (the zoo drops them); ``eval_episodes``
becomes ``--eval-episodes`` and ``eval_freq`` ``--eval-freq``. Success is logged by the zoo's EvalCallback from
``info["is_success"]``, which the goal envs report.

Before ``enjoy``, the run's ``config.yml`` and ``args.yml`` are read with a safe loader and checked
(:mod:`sb3_nfhiql.run_files`): rl-zoo3 reads them with an unsafe one and evals a string ``normalize``.

Our own checks (the YAML entry, ``--algo``, ``--env``, the run files) report a mistake in one line,
``python -m sb3_nfhiql.zoo: error: ...``, with exit status 2; ``--debug`` (or ``SB3_NFHIQL_DEBUG=1``) shows the
traceback instead.
"""  # noqa: E501 - the --help text (RawDescriptionHelpFormatter), printed as written

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import tempfile
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import yaml

from sb3_nfhiql.algos import ALGO_PATHS, get_algo

PROG = "python -m sb3_nfhiql.zoo"


def register() -> None:
    """Add the algorithms to ``rl_zoo3.ALGOS`` and the goal envs (also by their dataset names) to gymnasium."""
    import rl_zoo3

    for name in ALGO_PATHS:
        rl_zoo3.ALGOS[name] = get_algo(name)
    from sb3_nfhiql.envs import NAMESPACE, registered_goal_env_ids

    for env_id in registered_goal_env_ids():
        # Dataset-style names (pointmaze-medium-navigate-v0) are ours alone: register them without a namespace so
        # that zoo folders, YAML keys and our CLI's runs share one name.
        if env_id not in gym.registry and ("-navigate-" in env_id or "-play-" in env_id or "-stitch-" in env_id):
            gym.register(id=env_id, entry_point=gym.registry[f"{NAMESPACE}/{env_id}"].entry_point,
                         kwargs={"goal_env_id": env_id}, disable_env_checker=True)
    from sb3_nfhiql.tune.spaces import register_zoo_samplers

    register_zoo_samplers()  # -optimize / --trial-id: our search spaces in rl-zoo3's sampler and converter tables


def _flag_value(argv: list[str], *names: str) -> str | None:
    for i, arg in enumerate(argv):
        if arg in names and i + 1 < len(argv):
            return argv[i + 1]
    return None


def _drop_flag(argv: list[str], name: str) -> list[str]:
    out, skip = [], False
    for i, arg in enumerate(argv):
        if skip:
            skip = False
            continue
        if arg == name:
            skip = True
            continue
        out.append(arg)
    return out


def prepare_train_argv(argv: list[str], conf_path: str | os.PathLike | None = None) -> list[str]:
    """Our flags -> rl-zoo3's: a resolved one-entry YAML, forwarded eval env kwargs and episode count.

    :param argv: the ``train`` arguments as given to ``python -m sb3_nfhiql.zoo train``
    :param conf_path: where to write the one-entry YAML that rl-zoo3 reads. None: a new file in the temp folder,
        which the caller deletes (:func:`main` writes into a temporary folder that it removes afterwards)
    :return: the arguments for ``rl_zoo3.train``
    """
    from sb3_nfhiql.run_config import RunConfig, TrainFlags

    algo = _flag_value(argv, "--algo") or "nfhiql"
    env_id = _flag_value(argv, "--env") or "pointmaze-medium-navigate-v0"
    # The entry as `sb3-nfhiql train` resolves it (the same merge, checks and eval defaults); the zoo trains it.
    config = RunConfig.resolve(TrainFlags(algo=algo, env=env_id, preset=_flag_value(argv, "--preset") or "reference",
                                          conf_file=_flag_value(argv, "-conf", "--conf-file")))
    hp = config.hp
    cli_keys = ("eval_episodes", "eval_freq", "env_kwargs", "dataset")  # ours, not the zoo's: passed as flags
    entry: dict[str, Any] = {k: v for k, v in hp.raw.items() if k not in cli_keys}
    entry["dataset"] = hp.dataset or env_id
    entry.setdefault("n_envs", 1)  # offline: eval and save frequencies are divided by n_envs
    if hp.env_kwargs:
        entry["env_kwargs"] = hp.env_kwargs
    if conf_path is None:
        fd, name = tempfile.mkstemp(prefix="sb3_nfhiql-zoo-", suffix=f"-{algo}.yml")
        os.close(fd)
        conf_path = name
    pathlib.Path(conf_path).write_text(yaml.safe_dump({env_id: entry}))
    out = _drop_flag(_drop_flag(_drop_flag(argv, "--preset"), "-conf"), "--conf-file")
    out += ["-conf", os.fspath(conf_path)]
    if "--algo" not in out:
        out += ["--algo", algo]
    if "--env" not in out:
        out += ["--env", env_id]
    if hp.env_kwargs and "--eval-env-kwargs" not in out:
        out += ["--eval-env-kwargs", *(f"{k}:{v!r}" for k, v in hp.env_kwargs.items())]
    if "--eval-freq" not in out and "eval_freq" in hp.raw:
        out += ["--eval-freq", str(config.eval_freq)]
    if "--eval-episodes" not in out and "eval_episodes" in hp.raw:
        # The zoo counts episodes over all tasks of the env (they cycle); five tasks, so five times ours.
        out += ["--eval-episodes", str(5 * config.eval_episodes)]
    return out


def check_algo_and_env(argv: list[str], command: str) -> None:
    """Refuse an unknown ``--algo`` or ``--env`` before rl-zoo3 starts (its own errors are argparse usage or a
    traceback); call after :func:`register`.

    :param argv: the arguments for rl-zoo3
    :param command: ``"train"`` (our algorithms only: the YAML entry is resolved with them) or ``"enjoy"``
    """
    import rl_zoo3

    algo = _flag_value(argv, "--algo")
    if command == "train":
        get_algo(algo or "nfhiql")  # names the known ones
    elif algo is not None and algo not in rl_zoo3.ALGOS:
        raise ValueError(f"--algo: expected one of {sorted(ALGO_PATHS)} (or another of rl-zoo3's: "
                         f"{sorted(set(rl_zoo3.ALGOS) - set(ALGO_PATHS))}), found {algo!r}")
    env_id = _flag_value(argv, "--env")
    if env_id is not None and env_id not in gym.registry:
        import difflib

        close = difflib.get_close_matches(env_id, list(gym.registry), n=1)
        hint = f"closest registered id: {close[0]!r}" if close else "no close registered id"
        raise ValueError(f"--env: expected a registered gymnasium env id (the goal envs are also registered under "
                         f"their OGBench dataset names, e.g. 'pointmaze-medium-navigate-v0'), found {env_id!r} "
                         f"({hint})")


def check_enjoy_run_files(argv: list[str]) -> None:
    """Check the ``config.yml`` / ``args.yml`` of the run that rl-zoo3's ``enjoy`` is about to read
    (:mod:`sb3_nfhiql.run_files`): it reads them with an unsafe YAML loader and evals a string ``normalize``.

    :param argv: enjoy's arguments, as rl-zoo3 will parse them
    """
    from sb3_nfhiql.run_files import check_run_files, zoo_params_dir

    # The flags (and defaults) of rl-zoo3's enjoy that choose the run folder.
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("-f", "--folder", default="rl-trained-agents")
    parser.add_argument("--exp-id", type=int, default=0)
    flags, _ = parser.parse_known_args(argv)
    params_dir = zoo_params_dir(flags.folder, flags.algo, flags.env, flags.exp_id)
    if params_dir is not None:  # else rl-zoo3 names the missing folder
        check_run_files(params_dir)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sb3_nfhiql.zoo train|enjoy ...``; its exit status (2 after an input error, in one line on stderr,
    unless ``--debug`` or ``SB3_NFHIQL_DEBUG=1``).

    :param argv: the arguments (default ``sys.argv[1:]``)
    """
    from sb3_nfhiql.cli_checks import debug_requested, quiet_third_party_notices, run_reporting_errors

    parser = argparse.ArgumentParser(prog=PROG, description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=["train", "enjoy"])
    parser.add_argument("--debug", action="store_true",
                        help="show the full traceback of an input error (not passed on to rl-zoo3)")
    args, rest = parser.parse_known_args(argv)
    quiet_third_party_notices()
    result = run_reporting_errors(lambda: _run(args.command, list(rest)), PROG, debug_requested(args.debug))
    return int(result or 0)


def _run(command: str, rest: list[str]) -> int:
    register()
    check_algo_and_env(rest, command)
    if command == "train":
        from rl_zoo3.train import train

        # rl-zoo3 reads the YAML when it starts; the folder goes away when it returns or fails, so that no call
        # leaves a file in the temp folder.
        with tempfile.TemporaryDirectory(prefix="sb3_nfhiql-zoo-") as folder:
            algo = _flag_value(rest, "--algo") or "nfhiql"
            sys.argv = ["rl_zoo3.train", *prepare_train_argv(rest, pathlib.Path(folder) / f"{algo}.yml")]
            train()
    else:
        from rl_zoo3.enjoy import enjoy

        check_enjoy_run_files(rest)
        sys.argv = ["rl_zoo3.enjoy", *rest]
        enjoy()
    return 0


if __name__ == "__main__":
    sys.exit(main())
