"""HIQL's search space (collected by :mod:`sb3_nfhiql.tune.spaces`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sb3_nfhiql.common.algorithm.search import REFERENCE, Ranges, hierarchy, layers

if TYPE_CHECKING:
    import optuna


def sample(trial: optuna.Trial, ranges: Ranges = REFERENCE) -> dict[str, Any]:
    """Optimiser, expectile, both AWR temperatures and the subgoal horizon; where ``ranges`` searches them (the
    ``"cpu"`` space) also the value network and the actors (one size for both levels).

    :param trial: the Optuna trial
    :param ranges: the space's ranges (:data:`sb3_nfhiql.common.algorithm.search.SPACES`)
    :return: constructor keyword arguments
    """
    kwargs = hierarchy(trial, ranges)
    policy_kwargs = kwargs.pop("policy_kwargs")
    if ranges.actor_widths is not None:
        hidden = layers(trial, "actor_", ranges.actor_widths, ranges.actor_depths)
        policy_kwargs.update(high_actor_kwargs={"hidden": hidden}, low_actor_kwargs={"hidden": hidden})
    if policy_kwargs:
        kwargs["policy_kwargs"] = policy_kwargs
    return kwargs
