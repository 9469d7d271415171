"""rl-zoo3 integration: ``python -m sb3_nfhiql.zoo train|enjoy ...`` runs rl-zoo3's own entry points with the
package's algorithms in ``rl_zoo3.ALGOS`` and its goal envs in gymnasium's registry.

    python -m sb3_nfhiql.zoo train --algo nfhiql --env pointmaze-medium-navigate-v0 -conf zoo_configs/nfhiql.yml --preset cpu
    python -m sb3_nfhiql.zoo enjoy --algo nfhiql --env pointmaze-medium-navigate-v0 -f logs --no-render -n 2000

rl-zoo3 has no plugin mechanism and bites an offline algorithm in three places, which this wrapper mends
(docs/DESIGN.md): the YAML entry is resolved with :func:`sb3_nfhiql.hyperparams.read_hyperparams` (our
``default`` / ``ENV`` / ``ENV@PRESET`` merge, checked keys) and handed to the zoo as a one-entry file that names
the dataset; YAML ``env_kwargs`` are forwarded to the evaluation env (the zoo drops them); ``eval_episodes``
becomes ``--eval-episodes``. Success is logged by the zoo's EvalCallback from ``info["is_success"]``, which the
goal envs report.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from typing import Any, Optional, Sequence

import gymnasium as gym
import yaml

from sb3_nfhiql.algos import ALGO_PATHS, get_algo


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


def _flag_value(argv: list[str], *names: str) -> Optional[str]:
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


def prepare_train_argv(argv: list[str]) -> list[str]:
    """Our flags -> rl-zoo3's: a resolved one-entry YAML, forwarded eval env kwargs and episode count."""
    from sb3_nfhiql.hyperparams import default_config_path, read_hyperparams

    algo = _flag_value(argv, "--algo") or "nfhiql"
    env_id = _flag_value(argv, "--env") or "pointmaze-medium-navigate-v0"
    preset = _flag_value(argv, "--preset") or "reference"
    conf = _flag_value(argv, "-conf", "--conf-file") or str(default_config_path(algo))
    hp = read_hyperparams(conf, env_id, get_algo(algo), preset)
    entry: dict[str, Any] = {k: v for k, v in hp.raw.items() if k not in ("eval_episodes", "env_kwargs", "dataset")}
    entry["dataset"] = hp.dataset or env_id
    entry.setdefault("n_envs", 1)  # offline: eval and save frequencies are divided by n_envs
    if hp.env_kwargs:
        entry["env_kwargs"] = hp.env_kwargs
    tmp = tempfile.NamedTemporaryFile("w", suffix=f"-{algo}.yml", delete=False)
    with tmp:
        yaml.safe_dump({env_id: entry}, tmp)
    out = _drop_flag(_drop_flag(_drop_flag(argv, "--preset"), "-conf"), "--conf-file")
    out += ["-conf", tmp.name]
    if "--algo" not in out:
        out += ["--algo", algo]
    if "--env" not in out:
        out += ["--env", env_id]
    if hp.env_kwargs and "--eval-env-kwargs" not in out:
        out += ["--eval-env-kwargs", *(f"{k}:{v!r}" for k, v in hp.env_kwargs.items())]
    if "--eval-episodes" not in out and "eval_episodes" in hp.raw:
        # The zoo counts episodes over all tasks of the env (they cycle); five tasks, so five times ours.
        out += ["--eval-episodes", str(5 * int(hp.raw["eval_episodes"]))]
    return out


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m sb3_nfhiql.zoo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=["train", "enjoy"])
    args, rest = parser.parse_known_args(argv)
    register()
    if args.command == "train":
        from rl_zoo3.train import train

        sys.argv = ["rl_zoo3.train", *prepare_train_argv(list(rest))]
        train()
    else:
        from rl_zoo3.enjoy import enjoy

        sys.argv = ["rl_zoo3.enjoy", *rest]
        enjoy()


if __name__ == "__main__":
    main()
