"""GCIVL's search space (collected by :mod:`sb3_nfhiql.tune.spaces`)."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from sb3_nfhiql.common.algorithm.search import REFERENCE, Ranges, value_learning

if TYPE_CHECKING:
    import optuna

#: GCIVL's reference temperature is OGBench's 10, the top of the shared range (0.1, 10): its own log range has 10
#: inside, with the shared range's width of two decades.
GCIVL_TEMPERATURE = (1.0, 100.0)


def sample(trial: optuna.Trial, ranges: Ranges = REFERENCE) -> dict[str, Any]:
    """GCIQL's space with the AWR temperature over :data:`GCIVL_TEMPERATURE`.

    :param trial: the Optuna trial
    :param ranges: the space's ranges (:data:`sb3_nfhiql.common.algorithm.search.SPACES`)
    :return: constructor keyword arguments
    """
    return value_learning(trial, dataclasses.replace(ranges, temperature=GCIVL_TEMPERATURE))
