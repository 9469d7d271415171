"""Where a model's names come from: ``NFHIQL(env="pointmaze-...", dataset="pointmaze-...")``.

``common/`` is the bottom layer and imports nothing above it, yet the algorithms built on it take env ids and
dataset names or paths. The two resolvers live in upper layers (``sb3_nfhiql.envs`` and ``sb3_nfhiql.datasets``);
the package root (``sb3_nfhiql/__init__.py``, the one place that knows every layer) installs them here, and
``common`` calls whatever was installed (docs/DESIGN.md, "Layers"). A user can install their own, e.g. a
loader that reads from a lab's data store.
"""

from __future__ import annotations

import importlib
import os
from typing import Any, Callable  # noqa: UP035 - the aliases below stay typing.Callable objects

import gymnasium as gym

from sb3_nfhiql.common.data.dataset import GoalDataset

DatasetLoader = Callable[..., GoalDataset]
EnvMaker = Callable[[str], gym.Env]

# "module:function" until first use, so that installing them imports nothing heavy (MuJoCo, OGBench).
_resolvers: dict[str, str | Callable[..., Any]] = {}


def install(
    dataset_loader: str | DatasetLoader | None = None, env_maker: str | EnvMaker | None = None
) -> None:
    """Install the dataset loader and/or the env maker, as callables or as ``"module:function"`` import paths.

    :param dataset_loader: ``(source, **dataset_kwargs) -> GoalDataset`` for a dataset given by name or path
    :param env_maker: ``(env_id) -> gym.Env`` for an env given by id
    """
    for role, resolver in (("dataset_loader", dataset_loader), ("env_maker", env_maker)):
        if resolver is not None:
            _resolvers[role] = resolver


def _resolver(role: str) -> Callable[..., Any]:
    resolver = _resolvers.get(role)
    if resolver is None:
        raise RuntimeError(
            f"no {role} is installed: import sb3_nfhiql (its root installs them) or call "
            f"sb3_nfhiql.common.data.sources.install({role}=...)"
        )
    if isinstance(resolver, str):
        module, _, name = resolver.partition(":")
        resolver = _resolvers[role] = getattr(importlib.import_module(module), name)
    return resolver


def load_dataset(source: str | os.PathLike, **kwargs: Any) -> GoalDataset:
    """The dataset named by ``source`` (a path or a name), read by the installed loader."""
    return _resolver("dataset_loader")(source, **kwargs)


def make_env(env_id: str) -> gym.Env:
    """The goal env ``env_id``, made by the installed env maker."""
    return _resolver("env_maker")(env_id)
