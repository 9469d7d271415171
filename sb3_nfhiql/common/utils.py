"""Small pieces the offline algorithms share: argument checks, errors, the float32 matmul precision scope,
the stand-in env of a model trained from data alone, and the progress bar of gradient steps."""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import ProgressBarCallback

# torch.set_float32_matmul_precision's levels. "medium" lets float32 matmuls run in bfloat16 inside (AMX or
# AVX512-BF16 CPUs, CUDA), "high" in TF32 (CUDA): weights and activations stay float32, as with TF32 on a GPU.
MATMUL_PRECISIONS = ("highest", "high", "medium")

#: a batch this large would not fit any machine: a typo (or a hostile file), refused before anything is allocated
MAX_BATCH_SIZE = 2**24


def check_matmul_precision(matmul_precision: str | None) -> None:
    if matmul_precision is not None and not (
        isinstance(matmul_precision, str) and matmul_precision in MATMUL_PRECISIONS
    ):
        raise ValueError(f"matmul_precision: expected None or one of {MATMUL_PRECISIONS}, found {matmul_precision!r}")


@contextmanager
def float32_matmul_precision(precision: str | None) -> Iterator[None]:
    """Run a block with torch's float32 matmul precision set to ``precision`` (None: leave it), then restore it,
    so that a model's setting never leaks into the user's other torch code."""
    if precision is None:
        yield
        return
    previous = th.get_float32_matmul_precision()
    th.set_float32_matmul_precision(precision)
    try:
        yield
    finally:
        th.set_float32_matmul_precision(previous)


def is_integer(value: Any) -> bool:
    """An integer (not a bool): what a count or a size may be."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def is_real(value: Any) -> bool:
    """A real number (not a bool, a string or a container): what a float hyperparameter may be."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def check_open_unit(**values: float) -> None:
    """A ValueError naming the first argument that is not a number in (0, 1)."""
    for name, value in values.items():
        if not (is_real(value) and 0.0 < value < 1.0):
            raise ValueError(f"{name}: expected a value in (0, 1), found {value!r}")


def check_non_negative(**values: float) -> None:
    """A ValueError naming the first argument that is not a number in [0, 1e9] (a larger temperature or weight is
    a typo, and beyond 2**63 not even a number torch can take)."""
    for name, value in values.items():
        if not (is_real(value) and 0.0 <= value <= 1e9):
            raise ValueError(f"{name}: expected a value in [0, 1e9], found {value!r}")


def check_algorithm_arguments(
    learning_rate: Any,
    batch_size: Any,
    max_grad_norm: Any,
    compile_losses: Any,
    keep_freed_memory: Any,
    tensorboard_log: Any,
    policy_kwargs: Any,
    verbose: Any,
    seed: Any,
) -> None:
    """The checks of the arguments every offline algorithm takes. A loaded zip's values go through the same ones
    (:mod:`sb3_nfhiql.common.checkpoints.checks`), so each needs its type checked, not only its range."""
    checks = (
        # 0 is what rl-zoo3's enjoy loads a model with (nothing is trained)
        ("learning_rate", learning_rate, callable(learning_rate) or (
            is_real(learning_rate) and 0 <= learning_rate < math.inf), "a value >= 0 or a schedule"),
        ("batch_size", batch_size, is_integer(batch_size) and 1 <= batch_size <= MAX_BATCH_SIZE,
         f"an integer in [1, {MAX_BATCH_SIZE}]"),
        ("max_grad_norm", max_grad_norm, max_grad_norm is None or (is_real(max_grad_norm) and max_grad_norm > 0),
         "None or a value > 0"),
        ("compile_losses", compile_losses, compile_losses is None or isinstance(compile_losses, bool),
         "None, True or False"),
        ("keep_freed_memory", keep_freed_memory, isinstance(keep_freed_memory, bool), "True or False"),
        ("tensorboard_log", tensorboard_log, tensorboard_log is None or isinstance(tensorboard_log, (str, os.PathLike)),
         "None or a folder"),
        ("policy_kwargs", policy_kwargs, policy_kwargs is None or isinstance(policy_kwargs, dict),
         "None or a dict of policy arguments"),
        ("verbose", verbose, is_integer(verbose) and 0 <= verbose <= 2, "0, 1 or 2"),
        ("seed", seed, seed is None or (is_integer(seed) and 0 <= seed < 2**32), "None or an integer in [0, 2**32)"),
    )
    for name, value, ok, expected in checks:
        if not ok:
            raise ValueError(f"{name}: expected {expected}, found {value!r}")


class NonFiniteError(FloatingPointError):
    """A loss or a parameter became NaN or inf during training."""


class CheckpointError(ValueError):
    """A saved model that cannot be read (truncated, corrupted or not a model zip)."""


class GradientStepProgressBar(ProgressBarCallback):
    """SB3's progress bar, counting one gradient step per call (its own counts ``n_envs`` env steps)."""

    def _on_step(self) -> bool:
        self.pbar.update(1)
        return True


class DatasetOnlyEnv(gym.Env):
    """Stands in for the missing simulator: it has the model's spaces and refuses to be stepped.

    SB3's callbacks (EvalCallback, StopTrainingOnMaxEpisodes, ...) read ``model.get_env()`` for its type and
    ``num_envs``; an offline model trained from a dataset alone hands them this, wrapped in a DummyVecEnv.
    """

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        raise RuntimeError("this model trains from a dataset and has no environment: pass env=... or use set_env()")

    def step(self, action: Any) -> Any:
        return self.reset()
