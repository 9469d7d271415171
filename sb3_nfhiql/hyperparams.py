"""rl-zoo-style hyperparameter files: env-id keys (and ``default``), evaluated ``policy_kwargs``, checked keys.

The shipped files (``zoo_configs/*.yml``) write every entry complete, with YAML anchors and ``<<`` merge keys, so
that rl-zoo's plain ``yaml.safe_load`` finds ``n_timesteps`` and ``policy`` in each; entries written the older way
(only what differs from ``default`` or from the env's entry) are still merged here.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import os
import pathlib
import sys
from typing import Any

from sb3_nfhiql.common.checkpoints.save_util import ALLOWED_CLASSES

# Keys a YAML entry may hold besides the algorithm's constructor arguments.
RESERVED_KEYS = (
    "n_timesteps", "policy", "policy_kwargs", "env_kwargs", "dataset", "dataset_kwargs", "n_envs", "eval_episodes",
    "eval_freq",
)
# Constructor arguments that the command line owns.
CLI_OWNED = ("self", "env", "seed", "device", "verbose", "tensorboard_log", "_init_setup_model")
CONFIG_DIR = pathlib.Path(__file__).resolve().parent.parent / "zoo_configs"


class HyperparamsError(ValueError):
    """A hyperparameter file or entry that cannot be used."""


@dataclasses.dataclass
class Hyperparams:
    """One resolved entry.

    :param entry: the YAML key it came from
    :param n_timesteps: gradient steps
    :param policy: policy alias
    :param algo_kwargs: the other constructor arguments, ``policy_kwargs`` evaluated
    :param env_kwargs: arguments of the goal env (training and evaluation)
    :param dataset: dataset path or name (None: the built-in dataset named after the env)
    :param raw: the entry as written, for ``config.yml``
    """

    entry: str
    n_timesteps: int
    policy: str
    algo_kwargs: dict[str, Any]
    env_kwargs: dict[str, Any]
    dataset: str | None
    raw: dict[str, Any]


# Names a policy_kwargs string may use, as rl-zoo files write them (nn.ReLU, th.optim.AdamW): activations and
# optimisers only. Everything else in such a string (calls other than dict(...), attributes, subscripts, imports)
# is refused before anything runs.
_SAFE_NAMES: dict[str, Any] = {
    f"{prefix}{path[len('torch.'):]}": cls
    for path, cls in ALLOWED_CLASSES.items()
    for prefix in ("th.", "torch.", "")
    if prefix or path.startswith("torch.nn.")
}
_CONSTANTS = {"True": True, "False": False, "None": None}


def _dotted(node: ast.AST) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        base = _dotted(node.value)
        return None if base is None else f"{base}.{node.attr}"
    return None


def safe_literal_eval(text: str, where: str) -> Any:
    """Evaluate a Python expression made of literals, tuples, lists, dicts, ``dict(key=...)`` calls and the
    allow-listed activation and optimiser names; a :class:`HyperparamsError` naming the first thing that is not.

    :param text: the expression
    :param where: what to name in the error
    """
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as e:
        raise HyperparamsError(
            f"{where}: expected a Python expression such as \"dict(...)\", found {text!r} ({e.msg})"
        ) from e

    def value(node: ast.AST) -> Any:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, str, bool, type(None))):
            return node.value
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            operand = value(node.operand)
            if isinstance(operand, (int, float)) and not isinstance(operand, bool):
                return -operand if isinstance(node.op, ast.USub) else operand
        if isinstance(node, ast.Tuple):
            return tuple(value(e) for e in node.elts)
        if isinstance(node, ast.List):
            return [value(e) for e in node.elts]
        if isinstance(node, ast.Dict) and None not in node.keys:
            return {value(k): value(v) for k, v in zip(node.keys, node.values)}
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args:
            if all(kw.arg is not None for kw in node.keywords):
                return {kw.arg: value(kw.value) for kw in node.keywords}
        name = _dotted(node)
        if name in _CONSTANTS:
            return _CONSTANTS[name]
        if name in _SAFE_NAMES:
            return _SAFE_NAMES[name]
        raise HyperparamsError(
            f"{where}: expected literals, dict(...) and allow-listed names (activations such as nn.ReLU, optimisers "
            f"such as th.optim.AdamW), found {ast.unparse(node)!r} in {text!r}"
        )

    return value(tree.body)


def eval_policy_kwargs(text: str | dict[str, Any], where: str = "policy_kwargs") -> dict[str, Any]:
    """Evaluate a ``policy_kwargs`` string as rl-zoo files write them (``dict(...)`` with ``nn`` and ``th`` names),
    with :func:`safe_literal_eval`: nothing in the string can run code."""
    if isinstance(text, dict):
        return text
    value = safe_literal_eval(str(text), where)
    if not isinstance(value, dict):
        raise HyperparamsError(
            f"{where}: expected an expression giving a dict, found {text!r} -> {type(value).__name__}"
        )
    return value


def parse_overrides(items: list[str] | None) -> dict[str, Any]:
    """``-params key:value`` pairs; values are Python literals (as rl-zoo's StoreDict), else strings."""
    out: dict[str, Any] = {}
    for item in items or []:
        if ":" not in item:
            raise HyperparamsError(f"-params: expected key:value, found {item!r}")
        key, value = item.split(":", 1)
        try:
            out[key] = safe_literal_eval(value, f"-params {key}")
        except HyperparamsError:  # plain strings such as a path
            out[key] = value
    return out


def constructor_keys(algo_cls: type) -> set[str]:
    return {name for name in inspect.signature(algo_cls.__init__).parameters if name not in CLI_OWNED}


def entry_int(raw: dict[str, Any], key: str, default: int, where: str, minimum: int | None = None) -> int:
    """The integer ``raw[key]`` of a resolved entry (``eval_freq``, ``eval_episodes``), else ``default``.

    :param raw: the resolved entry (:attr:`Hyperparams.raw`)
    :param key: the reserved key
    :param default: its value when the entry does not set it
    :param where: ``file[entry]``, named in the error of a value that is not an integer (>= ``minimum``)
    :param minimum: the smallest value allowed, if any
    """
    value = raw.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or (minimum is not None and value < minimum):
        expected = "an integer" + (f" >= {minimum}" if minimum is not None else "")
        raise HyperparamsError(f"{where}.{key}: expected {expected}, found {value!r}")
    return value


def default_eval_freq(raw: dict[str, Any], n_timesteps: int, where: str) -> int:
    """The evaluation period when no flag sets it: the entry's ``eval_freq``, else a quarter of the run.

    :param raw: the resolved entry
    :param n_timesteps: the run's gradient steps
    :param where: ``file[entry]``, named in the error of a bad value
    """
    return entry_int(raw, "eval_freq", max(n_timesteps // 4, 1), where)


def default_eval_episodes(raw: dict[str, Any], where: str) -> int:
    """Episodes per task of each evaluation when no flag sets them: the entry's ``eval_episodes``, else 10.

    :param raw: the resolved entry
    :param where: ``file[entry]``, named in the error of a bad value
    """
    return entry_int(raw, "eval_episodes", 10, where, minimum=1)


def is_complete_entry(value: Any) -> bool:
    """Whether a YAML entry holds what rl-zoo needs to run it (``n_timesteps`` and ``policy``) on its own.

    :param value: the entry as ``yaml.safe_load`` gives it (a mapping, or anything else for a malformed entry)
    """
    return isinstance(value, dict) and "n_timesteps" in value and "policy" in value


def _resolve_entry(data: dict[str, Any], key: str, env_id: str, path: pathlib.Path) -> dict[str, Any]:
    """The entry ``key`` (``env_id`` or ``env_id@PRESET``) of a loaded file, merged the older way if incomplete.

    A complete entry (:func:`is_complete_entry`) stands alone, as in rl-zoo: merging it over ``default`` again
    would bring back keys that its author left out. An incomplete one lists only what differs from its parent:
    ``ENV@PRESET`` from the resolved ``ENV`` (itself complete, or merged over ``default``), ``ENV`` from
    ``default``; a missing ``ENV`` counts as empty, so a preset of an unlisted env merges over ``default``.

    :param data: the loaded file
    :param key: the entry to resolve
    :param env_id: the env part of ``key``
    :param path: the file, for error messages
    """
    value = data.get(key) or {}
    if not isinstance(value, dict):
        raise HyperparamsError(f"{path}[{key!r}]: expected a mapping, found {type(value).__name__}")
    if is_complete_entry(value) or key == "default":
        return dict(value)
    parent = _resolve_entry(data, env_id, env_id, path) if key != env_id else _resolve_entry(data, "default", "", path)
    return {**parent, **value}


def read_hyperparams(
    path: str | os.PathLike,
    env_id: str,
    algo_cls: type,
    preset: str | None = "reference",
    overrides: dict[str, Any] | None = None,
) -> Hyperparams:
    """Resolve the entry for ``env_id`` (``ENV@PRESET`` for another preset, e.g. ``ENV@cpu``) and check its keys.

    An entry with ``n_timesteps`` and ``policy`` is complete, as rl-zoo reads it (the shipped files build theirs
    with YAML anchors and ``<<`` merge keys) and is used as it is. An entry without them is read the older way:
    ``ENV@PRESET`` merged over the resolved ``ENV``, ``ENV`` merged over ``default`` (:func:`_resolve_entry`).

    :param path: the YAML file
    :param env_id: the env / dataset name
    :param algo_cls: the algorithm, whose constructor decides which keys are allowed
    :param preset: ``"reference"`` (the reference sizes), ``"cpu"`` (sized for a 2-core CPU), ``"authors"``, ...
    :param overrides: ``-params`` values, applied last
    """
    path = pathlib.Path(path)
    if not path.exists():
        raise FileNotFoundError(f"-conf: expected an existing YAML file, found no file at {str(path)!r}")
    from sb3_nfhiql.run_files import load_yaml

    data = load_yaml(path, str(path), HyperparamsError) or {}
    if not isinstance(data, dict):
        raise HyperparamsError(f"{path}: expected a mapping of env ids to entries, found {type(data).__name__}")
    key = env_id if preset in (None, "", "reference") else f"{env_id}@{preset}"
    known = sorted(k for k in data if isinstance(k, str))
    if key != env_id and key not in data:
        raise HyperparamsError(f"{path}: expected an entry {key!r} for preset {preset!r}, found only {known}")
    if key not in data and "default" not in data:
        raise HyperparamsError(f"{path}: expected an entry {key!r} or 'default', found only {known}")
    entry = _resolve_entry(data, key, env_id, path)
    entry.update(overrides or {})
    allowed = constructor_keys(algo_cls) | set(RESERVED_KEYS)
    unknown = sorted(set(entry) - allowed)
    if unknown:
        raise HyperparamsError(
            f"{path}[{key!r}]: unknown key(s) {unknown} for {algo_cls.__name__}; expected some of {sorted(allowed)}"
        )
    algo_kwargs = {k: v for k, v in entry.items() if k not in RESERVED_KEYS}
    if "policy_kwargs" in entry:
        algo_kwargs["policy_kwargs"] = eval_policy_kwargs(entry["policy_kwargs"], f"{path}[{key!r}].policy_kwargs")
    if "dataset_kwargs" in entry:
        algo_kwargs["dataset_kwargs"] = dict(entry["dataset_kwargs"])
    n_timesteps = entry.get("n_timesteps", 1_000_000)
    if not (isinstance(n_timesteps, (int, float)) and n_timesteps >= 1):
        raise HyperparamsError(f"{path}[{key!r}].n_timesteps: expected a number >= 1, found {n_timesteps!r}")
    return Hyperparams(
        entry=key if key in data else "default",
        n_timesteps=int(n_timesteps),
        policy=entry.get("policy", "MultiInputPolicy"),
        algo_kwargs=algo_kwargs,
        env_kwargs=dict(entry.get("env_kwargs") or {}),
        dataset=entry.get("dataset"),
        raw=entry,
    )


def default_config_path(algo: str) -> pathlib.Path:
    """``zoo_configs/<algo>.yml`` beside the package (a source checkout) or under ``<prefix>/share`` (a wheel)."""
    for folder in (CONFIG_DIR, pathlib.Path(sys.prefix) / "share" / "sb3_nfhiql" / "zoo_configs"):
        candidate = folder / f"{algo}.yml"
        if candidate.exists():
            return candidate
    return CONFIG_DIR / f"{algo}.yml"


def config_path(algo: str, conf: str | pathlib.Path | None = None) -> pathlib.Path:
    """The zoo file of ``algo`` that ``-conf`` names: ``conf/<algo>.yml`` for a folder (a study's tuned entries,
    one file per algorithm), ``conf`` itself for a file, :func:`default_config_path` for None.

    :param algo: registry name
    :param conf: a folder of zoo files, one zoo file, or None
    """
    if conf is None:
        return default_config_path(algo)
    path = pathlib.Path(conf)
    return path / f"{algo}.yml" if path.is_dir() else path
