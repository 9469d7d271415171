"""Deployment without PyTorch: export a trained policy to one ``.npz`` and run it with NumPy alone.

Robotics users run the policy on small boards, one observation at a time. There, eager PyTorch spends most of
each call on per-operator overhead (an exact GELU on one row of 256 costs ~24 us; the whole NF-HIQL action
~2 ms); the same arithmetic in NumPy takes a fraction of that (benchmarks/studies/speed/history.md). The export is the
deterministic action (``u = 0`` through each flow, the mean of a Gaussian head) of the trained model;
``tests/test_deploy.py`` checks it against the PyTorch policy.

    from sb3_nfhiql.deploy import export_numpy, NumpyPolicy
    export_numpy(model, "policy.npz")          # on the training machine
    policy = NumpyPolicy("policy.npz")         # on the robot: numpy only
    action, state = policy.predict(obs, state, episode_start)

This module is the public face of two others: each policy writes its own spec
(``GoalConditionedPolicy.numpy_spec``, assembled from every layer's ``export``), and
:mod:`sb3_nfhiql.common.export.runtime` runs it. Importing it imports no torch.
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from sb3_nfhiql.common.export.runtime import (
    FORMAT_VERSION,
    READABLE_VERSIONS,
    NumpyPolicy,
    _normal_cdf,  # noqa: F401  (benchmarks/ops.py times it from here)
    acting_policy,
)

__all__ = ["FORMAT_VERSION", "READABLE_VERSIONS", "NumpyPolicy", "export_numpy", "policy_spec"]


def policy_spec(model: Any, copy: bool = True) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The deterministic policy of a model (or policy) as a JSON-able spec and its arrays: its ``numpy_spec``.

    :param model: a trained algorithm or its policy
    :param copy: copy the weights (an export), or view them (CPU only: the arrays follow in-place updates)
    :raises ValueError: naming the policy class and the parts that have no NumPy pass
    """
    policy = acting_policy(model)  # a model trained with ema_decay exports its averaged weights
    numpy_spec = getattr(policy, "numpy_spec", None)
    if numpy_spec is None:
        found = type(model).__name__ + (f" with a {type(policy).__name__} policy" if policy is not model else "")
        raise ValueError(
            "model: expected a model of an sb3_nfhiql algorithm (sb3_nfhiql.algos.ALGO_PATHS) or its policy, found "
            f"{found}, which has no numpy_spec: not a policy of sb3_nfhiql"
        )
    missing: list[str] = []
    exported = numpy_spec(copy, missing=missing)
    if exported is None:
        parts = "; ".join(missing) or "its numpy_spec returned None"
        raise ValueError(
            f"{type(policy).__name__} cannot be exported to NumPy: no NumPy pass for {parts} "
            "(its predict runs with PyTorch)"
        )
    return exported


def export_numpy(model: Any, path: str | os.PathLike) -> str:
    """Write the deterministic policy of a model of any registered algorithm (or its policy) to ``path``.

    :param model: a trained algorithm or its policy
    :param path: the ``.npz`` file (written to a temporary file, then renamed)
    :return: the path written
    :raises ValueError: for a policy with a part that has no NumPy pass (e.g. a ``"best_of_n"`` head)
    """
    spec, arrays = policy_spec(model)
    arrays["__spec__"] = np.frombuffer(json.dumps(spec).encode(), dtype=np.uint8)
    path = os.fspath(path)
    if not path.endswith(".npz"):
        path += ".npz"
    tmp = path + ".tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, path)
    return path
