"""GCBC's search space (collected by :mod:`sb3_nfhiql.tune.spaces`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sb3_nfhiql.common.algorithm.search import REFERENCE, Ranges, optimiser

if TYPE_CHECKING:
    import optuna


def sample(trial: optuna.Trial, ranges: Ranges = REFERENCE) -> dict[str, Any]:
    """The optimiser only (GCBC has no value function and no temperature).

    :param trial: the Optuna trial
    :param ranges: the space's ranges (:data:`sb3_nfhiql.common.algorithm.search.SPACES`)
    :return: constructor keyword arguments
    """
    return optimiser(trial, ranges)
