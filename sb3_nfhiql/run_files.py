"""YAML files a user hands the package, read within bounds (:func:`load_yaml`), and the checks of a run folder's
``config.yml`` and ``args.yml`` before rl-zoo3's ``enjoy`` reads them.

rl-zoo3 reads both with ``yaml.UnsafeLoader`` (any ``!!python/object`` tag constructs and calls what it names) and
``eval``s a string ``normalize``: a downloaded run folder would run its author's code. So ``python -m
sb3_nfhiql.zoo enjoy`` reads the two files first, with a loader that knows only plain YAML and the two Python tags
that rl-zoo3's own ``yaml.dump`` writes (``collections.OrderedDict`` and ``tuple``), and checks the keys enjoy acts
on. A file that passes holds nothing the unsafe loader could run, so rl-zoo3 may then read it as it does.
"""

from __future__ import annotations

import pathlib
from typing import Any

import yaml

#: a run file larger than this is no file either writer makes (a link to /dev/zero would be read forever)
MAX_RUN_FILE_BYTES = 1 << 20
#: the bound of a zoo config (the shipped ones are ~20 kB)
MAX_YAML_BYTES = 16 << 20
#: values in a YAML file once its aliases are expanded
MAX_YAML_NODES = 1_000_000
#: the longest evaluation episode a run file may ask for (OGBench's longest task is 4,000 steps)
MAX_EPISODE_STEPS = 100_000
EPISODE_LIMIT_KEYS = ("max_episode_steps", "time_limit")


class RunFileError(ValueError):
    """A run folder's YAML file that ``enjoy`` must not read."""


class _RunFileLoader(yaml.SafeLoader):
    """Plain YAML plus rl-zoo3's ``OrderedDict`` (a list of key-value pairs) and ``tuple``, as plain values."""


def _ordered_dict(loader: _RunFileLoader, node: yaml.Node) -> dict[str, Any]:
    args = loader.construct_sequence(node, deep=True)  # [[[key, value], ...]]: OrderedDict's reduce arguments
    pairs = args[0] if len(args) == 1 and isinstance(args[0], list) else None
    if pairs is None or not all(isinstance(p, list) and len(p) == 2 and isinstance(p[0], str) for p in pairs):
        raise yaml.constructor.ConstructorError(None, None, "an OrderedDict that is not a list of [key, value]",
                                                node.start_mark)
    return dict(pairs)


_RunFileLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _ordered_dict)
_RunFileLoader.add_constructor(
    "tag:yaml.org,2002:python/tuple", lambda loader, node: tuple(loader.construct_sequence(node, deep=True))
)


def expanded_nodes(data: Any, limit: int) -> int:
    """How many values ``data`` holds once its YAML aliases are expanded (a shared list counts at every use, as a
    traversal meets it), counted up to ``limit`` + 1 with each distinct container sized once."""
    sizes: dict[int, int] = {}

    def size(node: Any) -> int:
        if not isinstance(node, (dict, list, tuple)):
            return 1
        if id(node) not in sizes:
            children = [v for pair in node.items() for v in pair] if isinstance(node, dict) else list(node)
            total = 1
            for child in children:
                total = min(total + size(child), limit + 1)
            sizes[id(node)] = total
        return sizes[id(node)]

    return size(data)


def load_yaml(path: pathlib.Path, where: str, error: type[Exception] = ValueError,
              max_bytes: int = MAX_YAML_BYTES, loader: type = yaml.SafeLoader) -> Any:
    """A YAML file a user hands the package (a zoo config, a run's files), read within bounds: a regular file of at
    most ``max_bytes`` (not ``/dev/zero``), nesting Python can parse, and at most :data:`MAX_YAML_NODES` values
    once aliases are expanded (an alias bomb of a few hundred bytes holds a billion).

    :param path: the file
    :param where: how messages name it (a flag, or the path)
    :param error: the exception class to raise
    :param max_bytes: the size bound
    :param loader: the PyYAML loader (safe ones only)
    """
    if not path.is_file():
        raise error(f"{where}: expected a regular YAML file, found {'a special file' if path.exists() else 'nothing'} "
                    f"at {str(path)!r}")
    size = path.stat().st_size
    if size > max_bytes:
        raise error(f"{where}: expected a YAML file of at most {max_bytes} bytes, found {size}")
    try:
        data = yaml.load(path.read_text(), Loader=loader)  # noqa: S506 - a safe loader (SafeLoader or a subclass)
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        problem = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise error(f"{where}: expected valid YAML, found a parse error: {problem}") from exc
    except RecursionError as exc:
        raise error(f"{where}: expected YAML nested at most a few hundred levels, found deeper nesting") from exc
    try:
        nodes = expanded_nodes(data, MAX_YAML_NODES)
    except RecursionError as exc:
        raise error(f"{where}: expected YAML nested at most a few hundred levels, found deeper nesting") from exc
    if nodes > MAX_YAML_NODES:
        raise error(f"{where}: expected at most {MAX_YAML_NODES} values with its aliases expanded, found more (an "
                    "alias bomb?)")
    return data


def read_run_file(path: pathlib.Path) -> dict[str, Any] | None:
    """The mapping in a run folder's YAML file, None when there is no such file; :class:`RunFileError` otherwise.

    :param path: ``RUN/ENV/config.yml`` or ``RUN/ENV/args.yml``
    """
    if not path.exists() and not path.is_symlink():
        return None
    if path.is_symlink() or not path.is_file():
        raise RunFileError(f"{path}: expected a regular file written by a training run, found a link or a special file")
    data = load_yaml(path, str(path), RunFileError, MAX_RUN_FILE_BYTES, _RunFileLoader)
    if not isinstance(data, dict):
        raise RunFileError(f"{path}: expected a mapping of settings, found {type(data).__name__}")
    return data


def _check_env_kwargs(path: pathlib.Path, data: dict[str, Any]) -> None:
    value = data.get("env_kwargs")
    if value is not None and not isinstance(value, dict):
        raise RunFileError(f"{path}: env_kwargs: expected a mapping or null, found {type(value).__name__}")
    for key in EPISODE_LIMIT_KEYS:
        limit = (value or {}).get(key)
        if limit is not None and not (isinstance(limit, int) and not isinstance(limit, bool)
                                      and 1 <= limit <= MAX_EPISODE_STEPS):
            # a file's 1e9-step episode would evaluate forever; a longer one can still be asked for explicitly
            raise RunFileError(f"{path}: env_kwargs.{key}: expected an integer from 1 to {MAX_EPISODE_STEPS} (a "
                               f"longer episode is given on the command line), found {limit!r}")


def run_env_kwargs(path: pathlib.Path) -> dict[str, Any]:
    """The ``env_kwargs`` of a run's ``config.yml`` (empty without the file), checked as :func:`check_run_files`
    checks them.

    :param path: ``RUN/ENV/config.yml``
    """
    config = read_run_file(path)
    if config is None:
        return {}
    _check_env_kwargs(path, config)
    return dict(config.get("env_kwargs") or {})


def check_run_files(params_dir: pathlib.Path) -> None:
    """Refuse a run's ``config.yml`` / ``args.yml`` that rl-zoo3's ``enjoy`` would run code from.

    :param params_dir: ``LOG_FOLDER/ALGO/ENV_N/ENV``, the folder enjoy reads them from
    """
    config = read_run_file(params_dir / "config.yml")
    if config is not None:
        normalize = config.get("normalize", False)
        if not isinstance(normalize, (bool, dict)):
            # rl-zoo3 evals a string normalize; these algorithms never normalise (offline data, goal envs)
            raise RunFileError(f"{params_dir / 'config.yml'}: normalize: expected true, false or a mapping, found "
                               f"{type(normalize).__name__} {normalize!r:.60}")
        _check_env_kwargs(params_dir / "config.yml", config)
    args = read_run_file(params_dir / "args.yml")
    if args is not None:
        _check_env_kwargs(params_dir / "args.yml", args)


def zoo_params_dir(folder: str, algo: str, env: str, exp_id: int) -> pathlib.Path | None:
    """The ``ENV`` folder of the run rl-zoo3's ``enjoy`` picks (its ``get_model_path``), None when there is none.

    :param folder: ``-f``
    :param algo: ``--algo``
    :param env: ``--env``
    :param exp_id: ``--exp-id`` (0: the latest run)
    """
    from rl_zoo3.utils import get_latest_run_id

    root = pathlib.Path(folder) / algo
    if exp_id == 0:
        exp_id = get_latest_run_id(str(root), env)
    run = root / f"{env}_{exp_id}" if exp_id > 0 else root
    return run / env if run.is_dir() else None


__all__ = [
    "MAX_EPISODE_STEPS", "MAX_RUN_FILE_BYTES", "MAX_YAML_BYTES", "MAX_YAML_NODES", "RunFileError", "check_run_files",
    "expanded_nodes", "load_yaml", "read_run_file", "run_env_kwargs", "zoo_params_dir",
]
