"""Search spaces: one small function per algorithm, from an ``optuna.Trial`` to constructor keyword arguments.

A space returns only what it tunes; :func:`merge_hyperparams` lays that over the YAML entry's arguments (nested
``policy_kwargs`` dicts are merged key by key, so an entry's value network or flow options it does not tune stay
as written). A space is a pure function of the trial, so ``space(optuna.trial.FixedTrial(trial.params))``
rebuilds a finished trial's arguments: that is how ``best.yml`` and rl-zoo3's ``--trial-id`` get them.

The ranges bracket the reference settings (``zoo_configs/``): learning rate 3e-4, expectile 0.7, AWR
temperatures 3 (GCIVL's 10 in a range of its own, :data:`GCIVL_TEMPERATURE`), subgoal steps 25 (mazes) or 10
(manipulation), batch 1024, flows of 4 couplings of 2x256 with
``noise_std`` 0.05 on the high level, and the paper authors' (expectile 0.9, temperatures 0.3, 6 couplings,
40 subgoal steps). That is the ``"reference"`` space. The ``"cpu"`` space is for a one- or two-core machine: no
batch of 1024 or 512-wide flows (a trial there costs 5-10x one at the ``@cpu`` sizes), and the network sizes it
does search (value, actors, couplings) are searched for both methods, so that HIQL and NF-HIQL get the same kind
of freedom. Low-level target noise is searched too: up to 27% of maze action coordinates sit at exactly +-1, a
point mass a density model can chase.
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib
import sys
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Callable  # noqa: UP035 - Space below stays a typing.Callable

import yaml

if TYPE_CHECKING:  # optuna is optional: imported where a trial is made
    import optuna

Space = Callable[["optuna.Trial"], dict[str, Any]]


@dataclasses.dataclass(frozen=True)
class Ranges:
    """What a space searches. ``None`` for a network field: that size is not searched (the entry's stays).

    :param learning_rate: log-uniform bounds
    :param batch_sizes: choices
    :param temperature: log-uniform bounds of each AWR temperature
    :param subgoal_steps: ``(low, high, step)``
    :param couplings: ``(low, high, step)`` of each flow's coupling count
    :param flow_widths: choices of a coupling net's width
    :param flow_depths: choices of a coupling net's hidden layer count (None: two)
    :param noise_std: upper bound of the high level's target noise
    :param low_noise_std: upper bound of the low level's target noise (None: not searched)
    :param value_widths: choices of the value / goal_rep width (None: not searched)
    :param value_depths: choices of their hidden layer count
    :param actor_widths: choices of a Gaussian actor's width, shared by both levels (None: not searched)
    :param actor_depths: choices of its hidden layer count
    """

    learning_rate: tuple[float, float] = (1e-4, 1e-3)
    batch_sizes: tuple[int, ...] = (256, 512, 1024)
    temperature: tuple[float, float] = (0.1, 10.0)
    subgoal_steps: tuple[int, int, int] = (5, 50, 5)
    couplings: tuple[int, int, int] = (2, 8, 2)
    flow_widths: tuple[int, ...] = (128, 256, 512)
    flow_depths: tuple[int, ...] | None = None
    noise_std: float = 0.2
    low_noise_std: float | None = 0.2
    value_widths: tuple[int, ...] | None = None
    value_depths: tuple[int, ...] = (2, 3)
    actor_widths: tuple[int, ...] | None = None
    actor_depths: tuple[int, ...] = (2, 3)


REFERENCE = Ranges()
CPU = Ranges(learning_rate=(1e-4, 2e-3), batch_sizes=(128, 256, 512), subgoal_steps=(10, 40, 5),
             couplings=(2, 6, 2), flow_widths=(64, 128, 256), flow_depths=(1, 2, 3), value_widths=(128, 256, 384),
             actor_widths=(128, 256, 384))
SPACES: dict[str, Ranges] = {"reference": REFERENCE, "cpu": CPU}


# ---- pieces ------------------------------------------------------------------------------------------------
def _optimiser(trial: optuna.Trial, r: Ranges) -> dict[str, Any]:
    return {
        "learning_rate": trial.suggest_float("learning_rate", *r.learning_rate, log=True),
        "batch_size": trial.suggest_categorical("batch_size", list(r.batch_sizes)),
    }


def _expectile(trial: optuna.Trial) -> dict[str, Any]:
    # Rounded: a stepped float comes back as 0.7000000000000001, which would land in best.yml as such.
    return {"expectile": round(trial.suggest_float("expectile", 0.6, 0.95, step=0.05), 4)}


def _temperature(trial: optuna.Trial, name: str, r: Ranges) -> dict[str, Any]:
    # AWR weights are exp(alpha * A): the scale matters, so a log range.
    return {name: trial.suggest_float(name, *r.temperature, log=True)}


def _layers(trial: optuna.Trial, prefix: str, widths: tuple[int, ...], depths: tuple[int, ...] | None,
            default_depth: int = 2) -> tuple[int, ...]:
    width = trial.suggest_categorical(f"{prefix}width", list(widths))
    depth = trial.suggest_categorical(f"{prefix}depth", list(depths)) if depths else default_depth
    return (width,) * depth


def _flow_head(trial: optuna.Trial, prefix: str, r: Ranges, noise_std: float | None) -> dict[str, Any]:
    head = {
        "n_couplings": trial.suggest_int(f"{prefix}n_couplings", *r.couplings[:2], step=r.couplings[2]),
        "hidden": _layers(trial, prefix, r.flow_widths, r.flow_depths),
    }
    if noise_std is not None:
        head["noise_std"] = round(trial.suggest_float(f"{prefix}noise_std", 0.0, noise_std), 4)
    return head


def _value_net(trial: optuna.Trial, r: Ranges) -> dict[str, Any]:
    if r.value_widths is None:
        return {}
    return {"value_hidden": _layers(trial, "value_", r.value_widths, r.value_depths)}


# ---- one space per algorithm -------------------------------------------------------------------------------
def sample_hiql(trial: optuna.Trial, ranges: Ranges = REFERENCE) -> dict[str, Any]:
    """HIQL: optimiser, expectile, both AWR temperatures and the subgoal horizon; in the ``"cpu"`` space also the
    value network and the actors' (one size for both levels).

    :param trial: the Optuna trial
    :param ranges: the space's ranges (:data:`SPACES`)
    :return: constructor keyword arguments
    """
    kwargs = {
        **_optimiser(trial, ranges),
        **_expectile(trial),
        **_temperature(trial, "high_alpha", ranges),
        **_temperature(trial, "low_alpha", ranges),
        "subgoal_steps": trial.suggest_int("subgoal_steps", *ranges.subgoal_steps[:2], step=ranges.subgoal_steps[2]),
    }
    policy_kwargs = _value_net(trial, ranges)
    if ranges.actor_widths is not None:
        hidden = _layers(trial, "actor_", ranges.actor_widths, ranges.actor_depths)
        policy_kwargs.update(high_actor_kwargs={"hidden": hidden}, low_actor_kwargs={"hidden": hidden})
    if policy_kwargs:
        kwargs["policy_kwargs"] = policy_kwargs
    return kwargs


def sample_nfhiql(trial: optuna.Trial, ranges: Ranges = REFERENCE) -> dict[str, Any]:
    """NF-HIQL: HIQL's space less the Gaussian actors and, for each level's flow, couplings, width (and depth)
    and target noise.

    :param trial: the Optuna trial
    :param ranges: the space's ranges (:data:`SPACES`)
    :return: constructor keyword arguments
    """
    kwargs = sample_hiql(trial, dataclasses.replace(ranges, actor_widths=None))
    kwargs["policy_kwargs"] = {
        **kwargs.get("policy_kwargs", {}),
        "high_actor_kwargs": _flow_head(trial, "high_", ranges, ranges.noise_std),
        "low_actor_kwargs": _flow_head(trial, "low_", ranges, ranges.low_noise_std),
    }
    return kwargs


def sample_gciql(trial: optuna.Trial, ranges: Ranges = REFERENCE) -> dict[str, Any]:
    """GCIQL: optimiser, expectile and the AWR temperature (and the value network in the ``"cpu"`` space).

    :param trial: the Optuna trial
    :param ranges: the space's ranges (:data:`SPACES`)
    :return: constructor keyword arguments
    """
    kwargs = {**_optimiser(trial, ranges), **_expectile(trial), **_temperature(trial, "alpha", ranges)}
    if ranges.value_widths is not None:
        kwargs["policy_kwargs"] = _value_net(trial, ranges)
    return kwargs


def sample_nfgciql(trial: optuna.Trial, ranges: Ranges = REFERENCE) -> dict[str, Any]:
    """NF-GCIQL: GCIQL's space and the actor flow's couplings, width and target noise.

    :param trial: the Optuna trial
    :param ranges: the space's ranges (:data:`SPACES`)
    :return: constructor keyword arguments
    """
    kwargs = sample_gciql(trial, ranges)
    kwargs["policy_kwargs"] = {**kwargs.get("policy_kwargs", {}),
                               "actor_kwargs": _flow_head(trial, "actor_", ranges, ranges.noise_std)}
    return kwargs


# GCIVL's reference temperature is OGBench's 10, the top of the shared range (0.1, 10): its own log range has 10
# inside, with the shared range's width of two decades.
GCIVL_TEMPERATURE = (1.0, 100.0)


def sample_gcivl(trial: optuna.Trial, ranges: Ranges = REFERENCE) -> dict[str, Any]:
    """GCIVL: optimiser, expectile and the AWR temperature over :data:`GCIVL_TEMPERATURE` (and the value heads in
    the ``"cpu"`` space), as GCIQL's space.

    :param trial: the Optuna trial
    :param ranges: the space's ranges (:data:`SPACES`)
    :return: constructor keyword arguments
    """
    temperature = dataclasses.replace(ranges, temperature=GCIVL_TEMPERATURE)
    kwargs = {**_optimiser(trial, ranges), **_expectile(trial), **_temperature(trial, "alpha", temperature)}
    if ranges.value_widths is not None:
        kwargs["policy_kwargs"] = _value_net(trial, ranges)
    return kwargs


def sample_gcbc(trial: optuna.Trial, ranges: Ranges = REFERENCE) -> dict[str, Any]:
    """GCBC: the optimiser only (it has no value function and no temperature).

    :param trial: the Optuna trial
    :param ranges: the space's ranges (:data:`SPACES`)
    :return: constructor keyword arguments
    """
    return _optimiser(trial, ranges)


SAMPLERS: dict[str, Space] = {
    "nfhiql": sample_nfhiql,
    "hiql": sample_hiql,
    "gciql": sample_gciql,
    "nfgciql": sample_nfgciql,
    "gcbc": sample_gcbc,
    "gcivl": sample_gcivl,
}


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
    from sb3_nfhiql.common.save_util import ALLOWED_CLASSES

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
    "CPU", "GCIVL_TEMPERATURE", "REFERENCE", "Ranges", "SAMPLERS", "SPACES", "Space", "ZooSampler", "get_space",
    "merge_hyperparams", "register_zoo_samplers", "sample_gcbc", "sample_gciql", "sample_gcivl", "sample_hiql",
    "sample_nfgciql", "sample_nfhiql", "to_source", "tuned_entry",
]
