"""sb3-nfhiql: offline hierarchical goal-conditioned RL with normalizing-flow policies, for Stable-Baselines3."""

from __future__ import annotations

import importlib
from typing import Any

from sb3_nfhiql.version import __version__

try:
    import torch  # noqa: F401
except ImportError:  # a deployment board with NumPy only: sb3_nfhiql.deploy.NumpyPolicy still works
    _TORCH = False
else:
    _TORCH = True

if _TORCH:
    from sb3_nfhiql.algos import ALGO_PATHS
    from sb3_nfhiql.common.data import sources
    from sb3_nfhiql.common.data.dataset import DatasetError, GoalDataset
    from sb3_nfhiql.common.nn.flows import ConditionalRealNVP
    from sb3_nfhiql.common.nn.heads import DiagGaussianHead
    from sb3_nfhiql.datasets import load_dataset

    # The composition root: common/ resolves env ids and dataset names through what is installed here, so that it
    # imports nothing above itself (docs/DESIGN.md, "Layers").
    sources.install(dataset_loader="sb3_nfhiql.datasets:load_dataset", env_maker="sb3_nfhiql.envs:make_goal_env")

    # Every registered algorithm is importable from the root (``from sb3_nfhiql import NFHIQL``).
    for _module, _cls in ALGO_PATHS.values():
        globals()[_cls] = getattr(importlib.import_module(_module), _cls)
    ALGORITHMS: tuple[str, ...] = tuple(cls for _, cls in ALGO_PATHS.values())
else:
    ALGORITHMS = ()

# Environment code imports MuJoCo and OGBench: loaded on first use so that training alone stays light.
_LAZY = {
    "make_goal_env": "sb3_nfhiql.envs",
    "evaluate_goal_reaching": "sb3_nfhiql.evaluation",
    "GoalEvalCallback": "sb3_nfhiql.evaluation",
    "builtin_dataset_path": "sb3_nfhiql.datasets",
    "BUILTIN_DATASETS": "sb3_nfhiql.datasets",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'sb3_nfhiql' has no attribute {name!r}")


__all__ = [
    *ALGORITHMS,
    "GoalDataset",
    "DatasetError",
    "load_dataset",
    "ConditionalRealNVP",
    "DiagGaussianHead",
    "__version__",
    *_LAZY,
]
