"""GCIQL's search space (collected by :mod:`sb3_nfhiql.tune.spaces`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sb3_nfhiql.common.algorithm.search import REFERENCE, Ranges, value_learning

if TYPE_CHECKING:
    import optuna


def sample(trial: optuna.Trial, ranges: Ranges = REFERENCE) -> dict[str, Any]:
    """Optimiser, expectile and the AWR temperature (and the value network where ``ranges`` searches it).

    :param trial: the Optuna trial
    :param ranges: the space's ranges (:data:`sb3_nfhiql.common.algorithm.search.SPACES`)
    :return: constructor keyword arguments
    """
    return value_learning(trial, ranges)
