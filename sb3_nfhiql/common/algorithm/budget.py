"""Training for a wall-clock budget instead of a step count: the callback that stops ``learn`` when the budget is
spent, and the GEMM rate that says how fast the machine was.

A budget in seconds means something only on the machine and thread count it ran on. The GEMM rate is recorded
beside it so that two machines can be compared (a step's cost scales with it to first order: the step is mostly
matrix products), e.g. a 15-minute budget at 100 GFLOP/s is about 7.5 minutes at 200.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback


class StopTrainingOnTimeBudget(BaseCallback):
    """Stop training once ``seconds`` of training have passed since ``learn`` started.

    Evaluations are not training: the time spent in the ``exclude`` callbacks' evaluations (their
    ``eval_seconds``, as :class:`~sb3_nfhiql.evaluation.GoalEvalCallback` keeps it) is not counted, so a
    policy whose evaluation episodes run long does not lose training steps for it. Put this callback after them in
    the list, so that an evaluation in the same step is already subtracted.

    :param seconds: the training budget (> 0)
    :param exclude: callbacks whose ``eval_seconds`` is not training time
    :param verbose: 1: one line when the budget stops training
    """

    def __init__(self, seconds: float, exclude: Sequence[Any] = (), verbose: int = 0) -> None:
        super().__init__(verbose)
        if not seconds > 0:
            raise ValueError(f"time budget: expected a number of seconds > 0, found {seconds!r}")
        self.seconds = float(seconds)
        self.exclude = list(exclude)
        self.started: float | None = None
        self.stopped_at: int | None = None

    def _on_training_start(self) -> None:
        self.started = time.perf_counter()

    def training_seconds(self) -> float:
        """Seconds of training so far (0 before ``learn`` starts)."""
        if self.started is None:
            return 0.0
        evaluating = sum(getattr(c, "eval_seconds", 0.0) for c in self.exclude)
        return time.perf_counter() - self.started - evaluating

    def _on_step(self) -> bool:
        if self.training_seconds() < self.seconds:
            return True
        self.stopped_at = self.num_timesteps
        if self.verbose >= 1:
            print(f"Time budget of {self.seconds:.0f} s spent at step {self.num_timesteps}: training stops")
        return False


def gemm_gflops(size: int = 256, repeats: int = 200) -> float:
    """float32 GFLOP/s of a ``size`` x ``size`` x ``size`` matrix product on torch's current threads: the shape of a
    @cpu-sized hidden layer on a batch of 256, so the rate a small-batch training step can expect."""
    import torch as th

    a, b = th.randn(size, size), th.randn(size, size)
    for _ in range(10):
        a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * size**3 * repeats / (time.perf_counter() - start) / 1e9
