"""The algorithms by their command-line / zoo name."""

from __future__ import annotations

import importlib

from stable_baselines3.common.base_class import BaseAlgorithm

# name -> (module, class); imported on demand so that one broken optional dependency does not hide the others
ALGO_PATHS: dict[str, tuple[str, str]] = {
    "nfhiql": ("sb3_nfhiql.nfhiql", "NFHIQL"),
    "hiql": ("sb3_nfhiql.hiql", "HIQL"),
    "gciql": ("sb3_nfhiql.gciql", "GCIQL"),
    "nfgciql": ("sb3_nfhiql.nfgciql", "NFGCIQL"),
    "gcbc": ("sb3_nfhiql.gcbc", "GCBC"),
}


def get_algo(name: str) -> type[BaseAlgorithm]:
    """The class registered under ``name`` (case-insensitive); a clear error naming the known ones otherwise."""
    key = name.lower()
    if key not in ALGO_PATHS:
        raise ValueError(f"algo: expected one of {sorted(ALGO_PATHS)}, found {name!r}")
    module, cls = ALGO_PATHS[key]
    return getattr(importlib.import_module(module), cls)
