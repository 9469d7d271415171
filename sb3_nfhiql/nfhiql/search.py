"""NF-HIQL's search space (collected by :mod:`sb3_nfhiql.tune.spaces`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sb3_nfhiql.common.algorithm.search import REFERENCE, Ranges, flow_head, hierarchy

if TYPE_CHECKING:
    import optuna


def sample(trial: optuna.Trial, ranges: Ranges = REFERENCE) -> dict[str, Any]:
    """HIQL's space without the Gaussian actors and, for each level's flow, couplings, width (and depth) and
    target noise.

    :param trial: the Optuna trial
    :param ranges: the space's ranges (:data:`sb3_nfhiql.common.algorithm.search.SPACES`)
    :return: constructor keyword arguments
    """
    kwargs = hierarchy(trial, ranges)
    kwargs["policy_kwargs"] = {
        **kwargs["policy_kwargs"],
        "high_actor_kwargs": flow_head(trial, "high_", ranges, ranges.noise_std),
        "low_actor_kwargs": flow_head(trial, "low_", ranges, ranges.low_noise_std),
    }
    return kwargs
