"""NF-GCBC's search space (collected by :mod:`sb3_nfhiql.tune.spaces`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sb3_nfhiql.common.algorithm.search import REFERENCE, Ranges, flow_head, optimiser

if TYPE_CHECKING:
    import optuna


def sample(trial: optuna.Trial, ranges: Ranges = REFERENCE) -> dict[str, Any]:
    """The optimiser and the flow's couplings, width (and depth) and target noise; the context encoder, the
    LayerNorm and the LU mixing stay as the entry has them.

    :param trial: the Optuna trial
    :param ranges: the space's ranges (:data:`sb3_nfhiql.common.algorithm.search.SPACES`)
    :return: constructor keyword arguments
    """
    return {**optimiser(trial, ranges),
            "policy_kwargs": {"actor_kwargs": flow_head(trial, "actor_", ranges, ranges.noise_std)}}
