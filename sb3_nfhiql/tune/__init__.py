"""Hyperparameter search on Optuna and sweeps on Ray, embedded on one machine by default, on a cluster by one flag.

- :mod:`sb3_nfhiql.tune.spaces`: the search space of each algorithm, and rl-zoo3's ``-optimize`` samplers;
- :mod:`sb3_nfhiql.tune.optimize`: ``sb3-nfhiql optimize``, an Optuna study whose objective is OGBench's success rate
  (``from sb3_nfhiql.tune.optimize import optimize``);
- :mod:`sb3_nfhiql.tune.sweep`: ``sb3-nfhiql sweep``, a grid of ``sb3-nfhiql train`` runs as Ray tasks
  (``from sb3_nfhiql.tune.sweep import sweep``).

Nothing here imports Optuna or Ray until it is used, so the package works without the ``sweep`` extra.
"""

from sb3_nfhiql.tune.engines import INSTALL_HINT, MissingEngineError, require

__all__ = ["INSTALL_HINT", "MissingEngineError", "require"]
