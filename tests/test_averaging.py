"""Averaged policy weights (``ema_decay``), for every registered algorithm: the average follows its formula, it is
what acts (predict, export), it travels in the zip and resumes bit for bit, and bad values are refused."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_nfhiql.algos import ALGO_PATHS, get_algo
from sb3_nfhiql.common.algorithm.averaging import decay_at
from sb3_nfhiql.deploy import policy_spec

from conftest import goal_obs, small_algo_model

ALGOS = sorted(ALGO_PATHS)


class RecordWeights(BaseCallback):
    """The trained weights after every gradient step."""

    def __init__(self) -> None:
        super().__init__()
        self.steps: list[list[th.Tensor]] = []

    def _on_step(self) -> bool:
        self.steps.append([p.detach().clone() for p in self.model.policy.parameters()])
        return True


def flat(module: th.nn.Module) -> th.Tensor:
    return th.cat([p.detach().flatten() for p in module.parameters()])


def test_the_decay_warms_up() -> None:
    assert decay_at(0.999, 1) == pytest.approx(2 / 11)
    assert decay_at(0.999, 80) == pytest.approx(0.9)
    assert decay_at(0.999, 100_000) == 0.999


@pytest.mark.parametrize("name", ALGOS)
def test_the_average_follows_its_formula_and_acts(name, small_point_dataset) -> None:
    ds = small_point_dataset
    model = small_algo_model(get_algo(name), ds, ema_decay=0.6)
    initial = [p.detach().clone() for p in model.policy.parameters()]
    record = RecordWeights()
    model.learn(6, callback=record)
    expected = initial
    for t, trained in enumerate(record.steps, start=1):
        d = decay_at(0.6, t)
        expected = [d * e + (1 - d) * w for e, w in zip(expected, trained)]
    for mine, theirs in zip(model.averaged_policy.parameters(), expected):
        th.testing.assert_close(mine, theirs, rtol=1e-5, atol=1e-6)
    assert not th.equal(flat(model.averaged_policy), flat(model.policy)), "the average must lag the trained weights"
    assert not any(p.requires_grad for p in model.averaged_policy.parameters())
    assert model.acting_policy is model.averaged_policy
    obs = goal_obs(ds, np.arange(4), np.arange(40, 44))
    acted, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(acted, model.averaged_policy.predict(obs, deterministic=True)[0])
    assert not np.allclose(acted, model.policy.predict(obs, deterministic=True)[0])
    _, arrays = policy_spec(model)
    _, averaged = policy_spec(model.averaged_policy)
    assert arrays.keys() == averaged.keys()
    assert all(np.array_equal(arrays[k], averaged[k]) for k in arrays)


@pytest.mark.parametrize("name", ALGOS)
def test_the_average_travels_and_resumes_bit_for_bit(name, small_point_dataset, tmp_path) -> None:
    ds = small_point_dataset
    cls = get_algo(name)
    straight = small_algo_model(cls, ds, ema_decay=0.9).learn(7)
    first = small_algo_model(cls, ds, ema_decay=0.9).learn(4)
    first.save(tmp_path / "half.zip")
    with zipfile.ZipFile(tmp_path / "half.zip") as zf:
        assert any(n.startswith("averaged_policy") for n in zf.namelist())
    resumed = cls.load(tmp_path / "half.zip", dataset=ds, device="cpu")
    assert resumed.ema_decay == 0.9
    assert th.equal(flat(resumed.averaged_policy), flat(first.averaged_policy))
    resumed.learn(3, reset_num_timesteps=False)
    assert th.equal(flat(resumed.averaged_policy), flat(straight.averaged_policy))
    assert th.equal(flat(resumed.policy), flat(straight.policy))


def test_without_a_decay_the_trained_weights_act(small_point_dataset, tmp_path) -> None:
    model = small_algo_model(get_algo("nfhiql"), small_point_dataset).learn(2)
    assert model.averaged_policy is None and model.acting_policy is model.policy
    model.save(tmp_path / "m.zip")
    with zipfile.ZipFile(tmp_path / "m.zip") as zf:
        assert not any(n.startswith("averaged_policy") for n in zf.namelist())


def test_a_fresh_run_restarts_the_average_from_the_trained_weights(small_point_dataset) -> None:
    model = small_algo_model(get_algo("gcbc"), small_point_dataset, ema_decay=0.99).learn(3)
    start = flat(model.policy)
    model.learn(1)  # reset_num_timesteps=True: step 1 again, the average starts over from the weights
    d = decay_at(0.99, 1)
    th.testing.assert_close(flat(model.averaged_policy), d * start + (1 - d) * flat(model.policy))


@pytest.mark.parametrize("bad", [0, 1, 1.5, -0.1, True, "0.99", float("nan")])
def test_bad_decays_are_refused_by_name(bad, small_point_dataset) -> None:
    with pytest.raises(ValueError, match=r"ema_decay: expected None or a number in \(0, 1\), found"):
        small_algo_model(get_algo("nfhiql"), small_point_dataset, ema_decay=bad)
