"""What a search space is made of: the ranges it searches and the suggestions every algorithm's space shares.

Each algorithm package holds its own space (``<algo>/search.py``: ``sample(trial, ranges)`` from an
``optuna.Trial`` to constructor keyword arguments), registered with the algorithm in :mod:`sb3_nfhiql.algos`;
:mod:`sb3_nfhiql.tune.spaces` collects them. Nothing here imports optuna: a trial is anything with its
``suggest_*`` methods.

The ranges bracket the reference settings (``zoo_configs/``): learning rate 3e-4, expectile 0.7, AWR
temperatures 3 (GCIVL's 10 in a range of its own), subgoal steps 25 (mazes) or 10 (manipulation), batch 1024,
flows of 4 couplings of 2x256 with ``noise_std`` 0.05 on the high level, and the paper authors' (expectile 0.9,
temperatures 0.3, 6 couplings, 40 subgoal steps). That is the ``"reference"`` space. The ``"cpu"`` space is for a
one- or two-core machine: no batch of 1024 or 512-wide flows (a trial there costs 5-10x one at the ``@cpu``
sizes), and the network sizes it does search (value, actors, couplings) are searched for every method alike, so
that HIQL and NF-HIQL get the same kind of freedom. Low-level target noise is searched too: up to 27% of maze
action coordinates sit at exactly +-1, a point mass a density model can chase.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Callable  # noqa: UP035 - Space below stays a typing.Callable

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
def optimiser(trial: optuna.Trial, r: Ranges) -> dict[str, Any]:
    return {
        "learning_rate": trial.suggest_float("learning_rate", *r.learning_rate, log=True),
        "batch_size": trial.suggest_categorical("batch_size", list(r.batch_sizes)),
    }


def expectile(trial: optuna.Trial) -> dict[str, Any]:
    # Rounded: a stepped float comes back as 0.7000000000000001, which would land in best.yml as such.
    return {"expectile": round(trial.suggest_float("expectile", 0.6, 0.95, step=0.05), 4)}


def temperature(trial: optuna.Trial, name: str, r: Ranges) -> dict[str, Any]:
    # AWR weights are exp(alpha * A): the scale matters, so a log range.
    return {name: trial.suggest_float(name, *r.temperature, log=True)}


def layers(trial: optuna.Trial, prefix: str, widths: tuple[int, ...], depths: tuple[int, ...] | None,
            default_depth: int = 2) -> tuple[int, ...]:
    width = trial.suggest_categorical(f"{prefix}width", list(widths))
    depth = trial.suggest_categorical(f"{prefix}depth", list(depths)) if depths else default_depth
    return (width,) * depth


def flow_head(trial: optuna.Trial, prefix: str, r: Ranges, noise_std: float | None) -> dict[str, Any]:
    head = {
        "n_couplings": trial.suggest_int(f"{prefix}n_couplings", *r.couplings[:2], step=r.couplings[2]),
        "hidden": layers(trial, prefix, r.flow_widths, r.flow_depths),
    }
    if noise_std is not None:
        head["noise_std"] = round(trial.suggest_float(f"{prefix}noise_std", 0.0, noise_std), 4)
    return head


def value_net(trial: optuna.Trial, r: Ranges) -> dict[str, Any]:
    if r.value_widths is None:
        return {}
    return {"value_hidden": layers(trial, "value_", r.value_widths, r.value_depths)}


# ---- what several algorithms' spaces share ----------------------------------------------------------------
def value_learning(trial: optuna.Trial, r: Ranges, alpha: str = "alpha") -> dict[str, Any]:
    """A flat value-learning method's space (GCIQL, GCIVL, their flow variants): optimiser, expectile, the AWR
    temperature ``alpha``, and the value network where ``r`` searches it (``policy_kwargs``)."""
    kwargs = {**optimiser(trial, r), **expectile(trial), **temperature(trial, alpha, r)}
    if r.value_widths is not None:
        kwargs["policy_kwargs"] = value_net(trial, r)
    return kwargs


def hierarchy(trial: optuna.Trial, r: Ranges) -> dict[str, Any]:
    """HIQL's and NF-HIQL's shared space: optimiser, expectile, both AWR temperatures, the subgoal horizon and
    the value network where ``r`` searches it (``policy_kwargs``, empty otherwise)."""
    return {
        **optimiser(trial, r),
        **expectile(trial),
        **temperature(trial, "high_alpha", r),
        **temperature(trial, "low_alpha", r),
        "subgoal_steps": trial.suggest_int("subgoal_steps", *r.subgoal_steps[:2], step=r.subgoal_steps[2]),
        "policy_kwargs": value_net(trial, r),
    }
