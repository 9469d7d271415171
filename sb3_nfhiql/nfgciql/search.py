"""NF-GCIQL's search space (collected by :mod:`sb3_nfhiql.tune.spaces`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sb3_nfhiql.common.algorithm.search import REFERENCE, Ranges, flow_head, value_learning

if TYPE_CHECKING:
    import optuna


def sample(trial: optuna.Trial, ranges: Ranges = REFERENCE) -> dict[str, Any]:
    """GCIQL's space and the actor flow's couplings, width and target noise.

    :param trial: the Optuna trial
    :param ranges: the space's ranges (:data:`sb3_nfhiql.common.algorithm.search.SPACES`)
    :return: constructor keyword arguments
    """
    kwargs = value_learning(trial, ranges)
    kwargs["policy_kwargs"] = {**kwargs.get("policy_kwargs", {}),
                               "actor_kwargs": flow_head(trial, "actor_", ranges, ranges.noise_std)}
    return kwargs
