"""The contract every registered algorithm keeps (after d3rlpy's ``algo_tester``): one parametrised run over
``sb3_nfhiql.algos.ALGO_PATHS`` and, where the policy takes ``actor_head``, over every head. An algorithm gets
the whole contract by being registered; nothing here names one.

1. it trains from a dataset alone: spaces from the data, ``learn(n)`` counts n gradient steps, finite losses;
2. save / load round-trips the weights and the deterministic actions;
3. ``predict`` takes one observation or a batch, stays within the bounds, and the per-env state goes back in;
4. the NumPy export (and the NumPy pass of deterministic CPU predict) gives PyTorch's actions, also with torch
   missing;
5. load + ``learn(reset_num_timesteps=False)`` continues bit for bit;
6. bad input is refused with the field named;
7. SB3's ``evaluate_policy`` and callbacks work with it.

Small sizes come from the policy's constructor (:func:`conftest.small_policy_kwargs`), not from a table.
"""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import KVWriter, Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_nfhiql import ConditionalRealNVP, DiagGaussianHead
from sb3_nfhiql.algos import ALGO_PATHS, get_algo
from sb3_nfhiql.deploy import NumpyPolicy, export_numpy

from conftest import (
    PointGoalEnv,
    actor_heads,
    goal_obs,
    perturbed,
    policy_parameters,
    run_without_torch,
    small_algo_model,
    wide_goal_env,
    widened,
)

ALGOS = sorted(ALGO_PATHS)
CASES = [
    pytest.param(name, head, id=name if head is None else f"{name}-{head}")
    for name in ALGOS
    for head in actor_heads(get_algo(name))
]
HEAD_CLASSES = {"flow": ConditionalRealNVP, "gaussian": DiagGaussianHead}
N_ENVS = 4


def build(name, dataset, head=None, **kwargs):
    return small_algo_model(get_algo(name), dataset, head, **kwargs)


def heads_of(policy) -> list:
    return [m for m in policy.modules() if isinstance(m, tuple(HEAD_CLASSES.values()))]


def assert_same_parameters(a, b) -> None:
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    assert list(sa) == list(sb)
    for key in sa:
        assert th.equal(sa[key], sb[key]), key


def replan_kwargs(name) -> dict:
    """Hold subgoals for 2 steps where the policy has subgoals: the state then carries something."""
    return dict(subgoal_update_interval=2) if "subgoal_update_interval" in policy_parameters(get_algo(name)) else {}


class _Capture(KVWriter):
    def __init__(self) -> None:
        self.rows: list[tuple[int, dict]] = []

    def write(self, key_values, key_excluded, step=0) -> None:
        self.rows.append((step, dict(key_values)))

    def close(self) -> None:
        pass


# ---- 1. training from a dataset alone -------------------------------------------------------------------
@pytest.mark.parametrize("name, head", CASES)
def test_learns_from_a_dataset_alone(name, head, small_point_dataset) -> None:
    ds = small_point_dataset
    model = build(name, ds, head)
    assert model.env is None
    assert model.observation_space == ds.observation_space and model.action_space == ds.action_space
    if head is not None:  # the head asked for, everywhere
        heads = heads_of(model.policy)
        assert heads and all(isinstance(h, HEAD_CLASSES[head]) for h in heads), f"actor_head={head!r} built {heads}"
    capture = _Capture()
    model.set_logger(Logger(None, [capture]))
    assert model.learn(6, log_interval=2) is model
    assert model.num_timesteps == 6
    assert [step for step, _ in capture.rows] == [2, 4, 6]
    for step, values in capture.rows:
        losses = {k: v for k, v in values.items() if k.startswith("train/") and k.endswith("loss")}
        assert losses, f"no loss logged at step {step}: {sorted(values)}"
        assert all(np.isfinite(v) for v in losses.values()), losses
    assert not model.policy.training, "learn leaves the policy in eval mode"


@pytest.mark.parametrize("name", ALGOS)
def test_default_actor_head_is_the_declared_one(name, small_point_dataset) -> None:
    """Without ``actor_head`` the policy builds the head its constructor's signature names as the default."""
    params = policy_parameters(get_algo(name))
    if "actor_head" not in params:
        pytest.skip("one head only")
    heads = heads_of(build(name, small_point_dataset).policy)
    expected = HEAD_CLASSES[params["actor_head"].default]
    assert heads and all(isinstance(h, expected) for h in heads), heads


# ---- 2. save / load -------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, head", CASES)
def test_save_load_round_trip(name, head, small_point_dataset, tmp_path) -> None:
    ds = small_point_dataset
    model = perturbed(build(name, ds, head).learn(3))
    obs = goal_obs(ds, np.arange(5), np.arange(40, 45))
    before, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "model.zip")
    with zipfile.ZipFile(tmp_path / "model.zip") as zf:
        assert {"data", "policy.pth"} <= set(zf.namelist())
    loaded = get_algo(name).load(tmp_path / "model.zip", device="cpu")
    assert type(loaded) is type(model) and type(loaded.policy) is type(model.policy)
    assert [type(h) for h in heads_of(loaded.policy)] == [type(h) for h in heads_of(model.policy)]
    assert loaded.dataset is None, "the dataset must not travel in the zip"
    assert loaded.num_timesteps == 3
    assert_same_parameters(model, loaded)
    after, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(before, after)
    # Prediction needed no dataset; training on needs one, attached afterwards.
    loaded.set_dataset(ds)
    loaded.learn(2, reset_num_timesteps=False)
    assert loaded.num_timesteps == 5


# ---- 3. predict -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, head", CASES)
def test_predict_single_and_batched(name, head, small_point_dataset) -> None:
    ds = small_point_dataset
    model = perturbed(build(name, ds, head))
    space = model.action_space
    batch = goal_obs(ds, np.arange(N_ENVS), np.arange(60, 60 + N_ENVS))
    singles = [{k: v[i].astype(np.float64) for k, v in batch.items()} for i in range(N_ENVS)]  # float64 in

    def check(actions, shape) -> None:
        assert actions.shape == shape and actions.dtype == np.float32
        assert np.all(actions >= space.low) and np.all(actions <= space.high)

    for numpy_predict in (True, False):  # the NumPy pass of deterministic CPU predict, and PyTorch's
        model.policy.numpy_predict = numpy_predict
        actions, state = model.predict(batch, deterministic=True)
        check(actions, (N_ENVS, *space.shape))
        again, _ = model.predict(batch, deterministic=True)
        np.testing.assert_array_equal(again, actions)
        for i, single in enumerate(singles):
            one, one_state = model.predict(single, deterministic=True)
            check(one, space.shape)
            np.testing.assert_allclose(one, actions[i], atol=1e-5, rtol=0)
            if one_state is not None:
                assert all(len(x) == 1 for x in one_state), "one env, one row of state"
                check(model.predict(single, state=one_state, deterministic=True)[0], space.shape)
        stochastic, _ = model.predict(batch, deterministic=False)
        check(stochastic, (N_ENVS, *space.shape))
        if state is None:  # stateless: whatever state comes in goes back out
            assert model.predict(batch, state="untouched", deterministic=True)[1] == "untouched"
            assert model.predict(singles[0], state="untouched", deterministic=False)[1] == "untouched"
        else:  # hierarchical: one row per env, and the state goes back in
            assert all(len(x) == N_ENVS for x in state)
            start = np.array([True] + [False] * (N_ENVS - 1))
            for deterministic in (True, False):
                actions, next_state = model.predict(batch, state, episode_start=start, deterministic=deterministic)
                check(actions, (N_ENVS, *space.shape))
                assert all(len(x) == N_ENVS for x in next_state)


# ---- 4. the NumPy export --------------------------------------------------------------------------------
def _steps(ds, t: int) -> tuple[dict, np.ndarray]:
    """Observation and episode starts at step ``t`` of the export comparisons: moving states, env 2 restarting."""
    start = np.zeros(N_ENVS, bool)
    start[:2], start[2] = t == 0, t == 3
    return goal_obs(ds, np.arange(N_ENVS) + 10 * t, np.arange(50, 50 + N_ENVS)), start


@pytest.mark.parametrize("name, head", CASES)
def test_export_matches_torch(name, head, small_point_dataset, tmp_path) -> None:
    ds = small_point_dataset
    model = perturbed(build(name, ds, head, policy_kwargs=replan_kwargs(name)))
    model.policy.numpy_predict = False  # the reference: PyTorch's forward pass
    policy = NumpyPolicy(export_numpy(model, tmp_path / "policy"))
    torch_state = numpy_state = None
    for t in range(5):
        obs, start = _steps(ds, t)
        expected, torch_state = model.predict(obs, torch_state, start, deterministic=True)
        actions, numpy_state = policy.predict(obs, numpy_state, start)
        np.testing.assert_allclose(actions, expected, atol=2e-5, rtol=1e-4)
        assert (torch_state is None) == (numpy_state is None)
        if torch_state is not None:
            for a, b in zip(torch_state, numpy_state):
                np.testing.assert_allclose(a, b, atol=2e-5, rtol=1e-4)
    single = {k: v[0] for k, v in goal_obs(ds, [0], [9]).items()}
    one, _ = policy.predict(single)
    assert one.shape == model.action_space.shape
    np.testing.assert_allclose(one, model.predict(single, deterministic=True)[0], atol=2e-5, rtol=1e-4)


@pytest.mark.parametrize("name, head", CASES)
def test_numpy_predict_matches_torch(name, head, small_point_dataset, monkeypatch) -> None:
    """Deterministic CPU predict runs the NumPy pass on views of the weights: PyTorch's actions, also after
    training has changed the weights in place."""
    ds = small_point_dataset
    model = perturbed(build(name, ds, head, policy_kwargs=replan_kwargs(name)))
    calls = []
    numpy_predict = NumpyPolicy.predict

    def counting(self, *args, **kwargs):
        calls.append(1)
        return numpy_predict(self, *args, **kwargs)

    monkeypatch.setattr(NumpyPolicy, "predict", counting)

    def both(obs, state, start):
        model.policy.numpy_predict = False
        expected = model.predict(obs, state, start, deterministic=True)
        model.policy.numpy_predict = True
        del calls[:]
        got = model.predict(obs, state, start, deterministic=True)
        assert calls, "deterministic CPU predict must run the NumPy pass"
        np.testing.assert_allclose(got[0], expected[0], atol=2e-5, rtol=1e-4)
        assert (got[1] is None) == (expected[1] is None)
        for a, b in zip(got[1] or (), expected[1] or ()):
            np.testing.assert_allclose(a, b, atol=2e-5, rtol=1e-4)
        return got

    state = None
    for t in range(3):
        obs, start = _steps(ds, t)
        _, state = both(obs, state, start)
    before, _ = both(obs, None, None)
    model.policy.numpy_predict = True
    del calls[:]
    model.predict(obs, deterministic=False)
    assert not calls, "stochastic actions stay with PyTorch"
    model.learn(3)  # in-place updates (fused Adam, LU factors): the next predict must see the new weights
    after, _ = both(obs, None, None)
    assert not np.allclose(after, before)


def test_exported_policies_run_without_torch(small_point_dataset, tmp_path) -> None:
    """Every algorithm and head (flat and hierarchical among them), exported, then run over 3 steps with the
    state carried in one Python that cannot import torch (a deployment board): PyTorch's actions."""
    ds = small_point_dataset
    steps = {}
    for t in range(3):
        obs, start = _steps(ds, t)
        steps.update({f"obs{t}": obs["observation"], f"goal{t}": obs["desired_goal"], f"start{t}": start})
    np.savez(tmp_path / "steps.npz", **steps)
    expected, kinds = {}, set()
    for param in CASES:
        name, head = param.values
        model = perturbed(build(name, ds, head, policy_kwargs=replan_kwargs(name)))
        model.policy.numpy_predict = False
        export_numpy(model, tmp_path / f"{param.id}.npz")
        state, actions = None, []
        for t in range(3):
            obs = {"observation": steps[f"obs{t}"], "desired_goal": steps[f"goal{t}"]}
            a, state = model.predict(obs, state, steps[f"start{t}"], deterministic=True)
            actions.append(a)
        kinds.add("flat" if state is None else "hierarchical")
        expected[param.id] = np.stack(actions)
    assert kinds == {"flat", "hierarchical"}, kinds
    run_without_torch(f"""
        import numpy as np
        from sb3_nfhiql.deploy import NumpyPolicy
        steps, out = np.load({str(tmp_path / "steps.npz")!r}), {{}}
        for key in {sorted(expected)!r}:
            policy, state, actions = NumpyPolicy({str(tmp_path)!r} + "/" + key + ".npz"), None, []
            for t in range(3):
                obs = {{"observation": steps[f"obs{{t}}"], "desired_goal": steps[f"goal{{t}}"]}}
                a, state = policy.predict(obs, state, steps[f"start{{t}}"])
                actions.append(a)
            out[key] = np.stack(actions)
        np.savez({str(tmp_path / "out.npz")!r}, **out)
    """)
    with np.load(tmp_path / "out.npz") as out:
        assert sorted(out.files) == sorted(expected)
        for key, actions in expected.items():
            np.testing.assert_allclose(out[key], actions, atol=2e-5, rtol=1e-4, err_msg=key)


# ---- 5. resuming ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, head", CASES)
def test_resume_is_bit_identical(name, head, small_point_dataset, tmp_path) -> None:
    ds = small_point_dataset
    n, m = 4, 3
    straight = build(name, ds, head).learn(n + m)
    first = build(name, ds, head).learn(n)
    first.save(tmp_path / "half.zip")
    resumed = get_algo(name).load(tmp_path / "half.zip", dataset=ds, device="cpu")
    assert resumed.num_timesteps == n
    resumed.learn(m, reset_num_timesteps=False)
    assert resumed.num_timesteps == n + m
    assert_same_parameters(straight, resumed)
    opt_a, opt_b = straight.policy.optimizer.state_dict()["state"], resumed.policy.optimizer.state_dict()["state"]
    assert list(opt_a) == list(opt_b)
    for sa, sb in zip(opt_a.values(), opt_b.values()):
        assert all(th.equal(sa[k], sb[k]) for k in sa)
    obs = goal_obs(ds, np.arange(3), np.arange(70, 73))
    np.testing.assert_array_equal(
        straight.predict(obs, deterministic=True)[0], resumed.predict(obs, deterministic=True)[0]
    )


# ---- 6. bad input ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ALGOS)
def test_refuses_a_dataset_that_does_not_fit_the_env(name, small_point_dataset) -> None:
    ds = small_point_dataset
    for field in ("observations", "achieved_goals", "actions"):
        with pytest.raises(ValueError, match=rf"dataset field '{field}': expected width 2 .*found 3"):
            build(name, widened(ds, field), env=PointGoalEnv())
    model = build(name, ds, env=PointGoalEnv())
    with pytest.raises(ValueError, match=r"dataset field 'observations': expected width 2 .*found 3"):
        model.set_dataset(widened(ds, "observations"))
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        model.set_env(wide_goal_env())


@pytest.mark.parametrize("name", ALGOS)
def test_refuses_bad_batch_size_and_timesteps(name, small_point_dataset) -> None:
    with pytest.raises(ValueError, match=r"batch_size: expected an integer in \[1, 16777216\], found 0"):
        build(name, small_point_dataset, batch_size=0)
    model = build(name, small_point_dataset)
    with pytest.raises(ValueError, match="total_timesteps: expected an integer >= 0, found -1"):
        model.learn(-1)
    assert model.num_timesteps == 0
    without_data = build(name, None, env=PointGoalEnv())
    with pytest.raises(ValueError, match="dataset: expected a dataset to train on"):
        without_data.learn(1)


@pytest.mark.parametrize("name", ALGOS)
def test_refuses_bad_observations(name, small_point_dataset) -> None:
    model = build(name, small_point_dataset)
    two = np.zeros(2, np.float32)
    for deterministic in (True, False):  # the NumPy pass and PyTorch's
        with pytest.raises(ValueError, match="observation: expected a dict"):
            model.predict(np.zeros(4, np.float32), deterministic=deterministic)
        with pytest.raises(ValueError, match=r"observation\['observation'\]: expected shape \(2,\).*found \(3,\)"):
            model.predict({"observation": np.zeros(3, np.float32), "desired_goal": two}, deterministic=deterministic)
        with pytest.raises(ValueError, match="expected key 'desired_goal'"):
            model.predict({"observation": two}, deterministic=deterministic)
        with pytest.raises(ValueError, match=r"observation\['desired_goal'\]: expected 2 rows, found 3"):
            model.predict({"observation": np.zeros((2, 2), np.float32), "desired_goal": np.zeros((3, 2), np.float32)},
                          deterministic=deterministic)


# ---- 7. SB3 compatibility -------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ALGOS)
def test_evaluate_policy_on_a_goal_env(name, small_point_dataset, tmp_path) -> None:
    build(name, small_point_dataset).learn(2).save(tmp_path / "m.zip")
    model = get_algo(name).load(tmp_path / "m.zip")  # prediction needs no dataset
    env = DummyVecEnv([lambda: Monitor(PointGoalEnv(max_steps=10)) for _ in range(2)])
    rewards, lengths = evaluate_policy(model, env, n_eval_episodes=2, deterministic=True, return_episode_rewards=True)
    assert len(rewards) == 2 and all(1 <= n <= 10 for n in lengths)


@pytest.mark.parametrize("name", ALGOS)
def test_callback_runs_once_per_gradient_step(name, small_point_dataset) -> None:
    model = build(name, small_point_dataset)
    events = []
    train_step = model.train_step

    def recording_step():
        events.append("step")
        return train_step()

    class Recorder(BaseCallback):
        def _on_training_start(self) -> None:
            events.append("start")

        def _on_step(self) -> bool:
            events.append(self.num_timesteps)
            return True

        def _on_training_end(self) -> None:
            events.append("end")

    model.train_step = recording_step  # type: ignore[method-assign]
    model.learn(3, callback=Recorder())
    assert events == ["start", "step", 1, "step", 2, "step", 3, "end"]

    class StopAtTwo(BaseCallback):
        def _on_step(self) -> bool:
            return self.num_timesteps < 2

    del events[:]
    model.learn(5, callback=StopAtTwo())
    assert model.num_timesteps == 2 and events == ["step", "step"], "a callback returning False stops training"
