"""Search spaces: each registered algorithm's ``sample(trial, ranges)`` (its package's ``search`` module), from an
``optuna.Trial`` to constructor keyword arguments, with the ranges of :mod:`sb3_nfhiql.common.algorithm.search`.

A space returns only what it tunes; :func:`merge_hyperparams` lays that over the YAML entry's arguments (nested
``policy_kwargs`` dicts are merged key by key, so an entry's value network or flow options it does not tune stay
as written). A space is a pure function of the trial, so ``space(optuna.trial.FixedTrial(trial.params))``
rebuilds a finished trial's arguments: that is how ``best.yml`` and rl-zoo3's ``--trial-id`` get them.
"""

from __future__ import annotations

import functools
import importlib
import pathlib
import sys
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import yaml

from sb3_nfhiql.common.algorithm.search import CPU, REFERENCE, SPACES, Ranges, Space

if TYPE_CHECKING:  # optuna is optional: imported where a trial is made
    import optuna


def _samplers() -> dict[str, Space]:
    """Each registered algorithm's space: ``sample`` of its package's ``search`` module."""
    from sb3_nfhiql.algos import ALGO_PATHS

    return {name: importlib.import_module(f"{module}.search").sample for name, (module, _) in ALGO_PATHS.items()}


SAMPLERS: dict[str, Space] = _samplers()


def get_space(algo: str, space: str = "reference") -> Space:
    """The search space of ``algo`` with the ranges :data:`SPACES` names ``space``; a clear error naming the
    known ones otherwise.

    :param algo: algorithm name
    :param space: ``"reference"`` (the reference settings' ranges) or ``"cpu"``
    """
    if algo.lower() not in SAMPLERS:
        raise ValueError(f"algo: expected one of {sorted(SAMPLERS)} (the algorithms with a search space), "
                         f"found {algo!r}")
    if space not in SPACES:
        raise ValueError(f"space: expected one of {sorted(SPACES)}, found {space!r}")
    sampler = SAMPLERS[algo.lower()]
    return sampler if space == "reference" else functools.partial(sampler, ranges=SPACES[space])


# ---- merging and writing -----------------------------------------------------------------------------------
def merge_hyperparams(base: Mapping[str, Any], sampled: Mapping[str, Any]) -> dict[str, Any]:
    """``sampled`` laid over ``base``; where both hold a dict (``policy_kwargs``, ``high_actor_kwargs``, ...) the
    two are merged key by key, so what the space does not tune keeps the entry's value.

    :param base: the entry's constructor arguments (``policy_kwargs`` evaluated)
    :param sampled: what a space returned
    :return: a new dict
    """
    out = dict(base)
    for key, value in sampled.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge_hyperparams(out[key], value)
        else:
            out[key] = value
    return out


def _class_names() -> dict[type, str]:
    from sb3_nfhiql.common.checkpoints.save_util import ALLOWED_CLASSES

    # "th.optim.AdamW", "th.nn.ReLU": names that hyperparams.safe_literal_eval reads back.
    return {cls: "th." + path[len("torch."):] for path, cls in ALLOWED_CLASSES.items()}


def to_source(value: Any) -> str:
    """``value`` as the Python expression a YAML ``policy_kwargs`` string holds (``dict(hidden=(256, 256))``),
    which :func:`sb3_nfhiql.hyperparams.eval_policy_kwargs` reads back.

    :param value: literals, tuples, lists, dicts and allow-listed classes
    """
    if isinstance(value, Mapping):
        if all(isinstance(k, str) and k.isidentifier() for k in value):
            return "dict(" + ", ".join(f"{k}={to_source(v)}" for k, v in value.items()) + ")"
        return "{" + ", ".join(f"{to_source(k)}: {to_source(v)}" for k, v in value.items()) + "}"
    if isinstance(value, tuple):
        inner = ", ".join(to_source(v) for v in value)
        return f"({inner},)" if len(value) == 1 else f"({inner})"
    if isinstance(value, list):
        return "[" + ", ".join(to_source(v) for v in value) + "]"
    if isinstance(value, type):
        names = _class_names()
        if value not in names:
            raise ValueError(f"policy_kwargs: expected allow-listed classes only, found {value!r}")
        return names[value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return repr(value)
    raise ValueError(f"policy_kwargs: expected literals, found a {type(value).__name__} ({value!r})")


def tuned_entry(raw: Mapping[str, Any], sampled: Mapping[str, Any]) -> dict[str, Any]:
    """A zoo_configs entry: the resolved entry as written (``Hyperparams.raw``) with the sampled values in;
    ``policy_kwargs`` merged and written back as a string.

    :param raw: the resolved entry (``default`` / ``ENV`` / ``ENV@PRESET`` merged)
    :param sampled: what a space returned
    :return: the entry, plain YAML types only
    """
    from sb3_nfhiql.hyperparams import eval_policy_kwargs

    entry = dict(raw)
    for key, value in sampled.items():
        if key == "policy_kwargs":
            base = eval_policy_kwargs(raw.get("policy_kwargs") or {})
            entry[key] = to_source(merge_hyperparams(base, value))
        else:
            entry[key] = list(value) if isinstance(value, tuple) else value
    return entry


# ---- rl-zoo3 -----------------------------------------------------------------------------------------------
def _zoo_entry_policy_kwargs() -> dict[str, Any]:
    """``policy_kwargs`` of the entry rl-zoo3 is running, read from its own command line (``-conf``, ``--env``):
    the zoo hands a sampler only the trial, and would otherwise replace the entry's ``policy_kwargs`` (its value
    network, flow options) with the few keys a space tunes."""
    from sb3_nfhiql.hyperparams import eval_policy_kwargs

    argv = sys.argv[1:]

    def flag(*names: str) -> str | None:
        for i, arg in enumerate(argv[:-1]):
            if arg in names:
                return argv[i + 1]
        return None

    conf, env_id = flag("-conf", "--conf-file"), flag("--env")
    if conf is None or not pathlib.Path(conf).is_file() or not conf.endswith((".yml", ".yaml")):
        return {}
    data = yaml.safe_load(pathlib.Path(conf).read_text()) or {}
    entry = data.get(env_id) or data.get("default") or {}
    return dict(eval_policy_kwargs(entry.get("policy_kwargs") or {}))


class ZooSampler:
    """One algorithm's space with rl-zoo3's sampler signature ``(trial, n_actions, n_envs, additional_args)``.

    The zoo does ``kwargs.update(sampled)``, so ``policy_kwargs`` is returned whole: the sampled keys merged over
    the entry's (``base_policy_kwargs``, else read from the zoo's command line when the trial runs).

    :param algo: algorithm name
    :param base_policy_kwargs: the entry's ``policy_kwargs`` (None: read from the zoo's ``-conf`` / ``--env``)
    """

    def __init__(self, algo: str, base_policy_kwargs: Mapping[str, Any] | None = None) -> None:
        self.algo = algo
        self.space = get_space(algo)
        self.base_policy_kwargs = base_policy_kwargs

    def _merged(self, sampled: dict[str, Any]) -> dict[str, Any]:
        if "policy_kwargs" in sampled:
            base = self.base_policy_kwargs if self.base_policy_kwargs is not None else _zoo_entry_policy_kwargs()
            sampled["policy_kwargs"] = merge_hyperparams(base, sampled["policy_kwargs"])
        return sampled

    def __call__(self, trial: optuna.Trial, n_actions: int = 0, n_envs: int = 1,
                 additional_args: dict | None = None) -> dict[str, Any]:
        return self._merged(self.space(trial))

    def convert(self, params: dict[str, Any]) -> dict[str, Any]:
        """rl-zoo3's converter (``--trial-id`` loading): a finished trial's ``params`` back to arguments.

        :param params: ``FrozenTrial.params``
        """
        import optuna

        return self._merged(self.space(optuna.trial.FixedTrial(params)))


def register_zoo_samplers(base_policy_kwargs: Mapping[str, Any] | None = None) -> None:
    """Put the spaces into ``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` (and ``HYPERPARAMS_CONVERTER``, which
    ``--trial-id`` uses) so that ``python -m sb3_nfhiql.zoo train -optimize`` works. The zoo's objective is its
    ``TrialEvalCallback``: the mean episode return of ``--eval-episodes`` episodes, which is the success rate on
    OGBench's navigation envs (reward 1 on the success step, which ends the episode).

    :param base_policy_kwargs: the entry's ``policy_kwargs`` to merge the sampled ones over (None: read from the
        zoo's command line when a trial runs)
    """
    from rl_zoo3 import hyperparams_opt

    for name in SAMPLERS:
        sampler = ZooSampler(name, base_policy_kwargs)
        # exp_manager imported these very dicts by name, so updating them in place reaches it.
        hyperparams_opt.HYPERPARAMS_SAMPLER[name] = sampler
        hyperparams_opt.HYPERPARAMS_CONVERTER[name] = sampler.convert


__all__ = [
    "CPU", "REFERENCE", "Ranges", "SAMPLERS", "SPACES", "Space", "ZooSampler", "get_space", "merge_hyperparams",
    "register_zoo_samplers", "to_source", "tuned_entry",
]
