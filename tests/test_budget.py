"""Training for a wall-clock budget: the callback stops ``learn`` when the budget is spent, and evaluations do not
count against it (a clock that ticks one second per reading, so the steps are exact)."""

from __future__ import annotations

import pytest

import sb3_nfhiql.common.algorithm.budget as budget
from sb3_nfhiql.algos import get_algo
from sb3_nfhiql.common.algorithm.budget import StopTrainingOnTimeBudget, gemm_gflops

from conftest import small_algo_model


class Ticking:
    """``perf_counter`` that advances one second per call."""

    def __init__(self) -> None:
        self.now = 0.0

    def perf_counter(self) -> float:
        self.now += 1.0
        return self.now


class Evaluating:
    """Stands for an evaluation callback that spends ``seconds`` evaluating from step ``at`` on."""

    def __init__(self, at: int, seconds: float) -> None:
        self.at, self.seconds, self.eval_seconds = at, seconds, 0.0


def _learn(small_point_dataset, monkeypatch, seconds: float, exclude=()) -> tuple[object, StopTrainingOnTimeBudget]:
    monkeypatch.setattr(budget, "time", Ticking())
    model = small_algo_model(get_algo("gcbc"), small_point_dataset)
    stop = StopTrainingOnTimeBudget(seconds, exclude=exclude)
    callbacks = [stop]
    for c in exclude:
        from stable_baselines3.common.callbacks import BaseCallback

        class Spend(BaseCallback):
            def _on_step(self, c=c) -> bool:
                if self.num_timesteps >= c.at:
                    c.eval_seconds = c.seconds
                return True

        callbacks.insert(0, Spend())
    model.learn(1000, callback=callbacks)
    return model, stop


def test_training_stops_when_the_budget_is_spent(small_point_dataset, monkeypatch) -> None:
    model, stop = _learn(small_point_dataset, monkeypatch, 5)
    # one second per step: the fifth step reads 5 s of training
    assert model.num_timesteps == 5 and stop.stopped_at == 5


def test_evaluation_time_is_not_training_time(small_point_dataset, monkeypatch) -> None:
    model, stop = _learn(small_point_dataset, monkeypatch, 5, exclude=[Evaluating(at=2, seconds=3)])
    assert model.num_timesteps == 8 and stop.stopped_at == 8


def test_a_budget_is_positive_and_the_gemm_rate_is_measured() -> None:
    for bad in (0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="time budget: expected a number of seconds > 0"):
            StopTrainingOnTimeBudget(bad)
    assert 0.01 < gemm_gflops(size=64, repeats=20) < 1e5
