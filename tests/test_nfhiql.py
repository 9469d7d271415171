"""NFHIQL / HIQL beyond the algorithm contract (tests/test_contract.py: training, save/load, predict shapes,
export, resume, bad input, SB3 compatibility of every registered algorithm): subgoal re-planning, callbacks
without an env, that the value learns, their arguments, compilation, matmul precision and training mode."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from scipy.stats import spearmanr
from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_nfhiql import NFHIQL
from sb3_nfhiql.common.nn.precision import bf16_unsupported

from conftest import SMALL, PointGoalEnv, goal_obs, point_dataset, small_model


def test_subgoal_held_for_interval_and_reset_on_episode_start(small_point_dataset) -> None:
    model = small_model(small_point_dataset, policy_kwargs=dict(subgoal_update_interval=3))
    obs = goal_obs(small_point_dataset, np.arange(2), np.arange(50, 52))
    state = None
    subgoals = []
    for t in range(7):
        # Move the state so that a re-plan would give a different subgoal.
        obs = dict(obs, observation=small_point_dataset.observations[t * 7 : t * 7 + 2])
        _, state = model.predict(obs, state=state, episode_start=np.array([t == 0, t == 0]), deterministic=False)
        subgoals.append(state[0].copy())
    assert state[0].shape == (2, model.policy.subgoal_dim)
    same = [np.array_equal(subgoals[t], subgoals[t - 1]) for t in range(1, 7)]
    # Planned at t = 0, 3, 6: held at t = 1, 2, 4, 5.
    assert same == [True, True, False, True, True, False]
    # episode_start for env 1 only re-plans env 1.
    _, new_state = model.predict(obs, state=state, episode_start=np.array([False, True]), deterministic=False)
    assert np.array_equal(new_state[0][0], state[0][0]) and not np.array_equal(new_state[0][1], state[0][1])
    assert new_state[1].tolist() == [2, 1]
    # A changed desired goal re-plans too.
    moved = dict(obs, desired_goal=obs["desired_goal"] + np.float32(0.1))
    _, moved_state = model.predict(moved, state=new_state, deterministic=False)
    assert moved_state[1].tolist() == [1, 1]


def test_callbacks_inside_learn_without_env(small_point_dataset, tmp_path) -> None:
    model = small_model(small_point_dataset)
    eval_env = DummyVecEnv([lambda: PointGoalEnv(max_steps=10)])
    eval_cb = EvalCallback(
        eval_env, eval_freq=10, n_eval_episodes=2, log_path=str(tmp_path), best_model_save_path=str(tmp_path),
        warn=False,
    )
    ckpt = CheckpointCallback(save_freq=15, save_path=str(tmp_path / "ckpt"))
    model.learn(30, callback=[eval_cb, ckpt], progress_bar=True)
    assert model.num_timesteps == 30
    assert (tmp_path / "evaluations.npz").exists() and (tmp_path / "best_model.zip").exists()
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == ["rl_model_15_steps.zip", "rl_model_30_steps.zip"]
    assert np.load(tmp_path / "evaluations.npz")["timesteps"].tolist() == [10, 20, 30]


@pytest.mark.parametrize("matmul_precision, precision", [(None, "fp32"), ("medium", "fp32"), (None, "bf16")])
def test_value_ranks_states_by_temporal_distance(matmul_precision, precision) -> None:
    """docs/DESIGN.md: the value must really learn (the paper authors' code trains a constant V), also with
    bfloat16 matmuls (on CPUs without them, "medium" runs in float32) and in mixed precision."""
    if precision == "bf16" and bf16_unsupported(th.device("cpu")):
        pytest.skip(bf16_unsupported(th.device("cpu")))
    th.manual_seed(0)
    ds = point_dataset(num_episodes=40, length=101, seed=1)
    model = NFHIQL(
        dataset=ds,
        batch_size=256,
        subgoal_steps=10,
        discount=0.95,
        matmul_precision=matmul_precision,
        precision=precision,
        seed=0,
        policy_kwargs=dict(value_hidden=(128, 128), **{k: v for k, v in SMALL.items() if k != "value_hidden"}),
    )
    model.learn(600)
    rng = np.random.default_rng(0)
    starts, lengths = ds.episode_starts, ds.episode_lengths
    e = rng.integers(ds.num_episodes, size=2000)
    t = rng.integers(0, lengths[e] - 1)
    # Within 20 steps the walker mostly heads straight for one waypoint, so temporal distance ~ shortest path.
    d = rng.integers(0, 20, size=2000)
    k = np.minimum(t + d, lengths[e] - 1)
    s = th.as_tensor(ds.observations[starts[e] + t])
    g = th.as_tensor(ds.observations[starts[e] + k])
    with th.no_grad():
        v = model.policy.values(s, model.policy.goal_rep(s, g)).mean(0).numpy()
    rho = spearmanr(v, -(k - t)).statistic
    assert rho > 0.5, f"Spearman of V with minus the temporal distance is {rho:.3f}"
    rho_euclid = spearmanr(v, -np.linalg.norm(s.numpy() - g.numpy(), axis=1)).statistic
    assert rho_euclid > 0.7, f"Spearman of V with minus the distance is {rho_euclid:.3f}"
    batch = model.sampler.sample(1024)
    _, info = model.compute_losses(batch)
    assert float(info["low_actor/adv_std"]) > 1e-3 and float(info["high_actor/adv_std"]) > 1e-2
    assert abs(float(info["low_actor/weight_mean"]) - 1.0) > 1e-3 or float(info["low_actor/ess"]) < 0.99


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(discount=1.5), "discount"),
        (dict(expectile=1.0), "expectile"),
        (dict(subgoal_steps=0), "subgoal_steps"),
        (dict(value_p_curgoal=0.5), "value_p_curgoal"),
        (dict(tau=0.0), "tau"),
        (dict(subgoal_space="pixels"), "subgoal_space"),
        (dict(policy_kwargs=dict(actor_head="diffusion")), "actor_head"),
    ],
)
def test_bad_arguments_are_named(kwargs, field, small_point_dataset) -> None:
    with pytest.raises(ValueError, match=field):
        NFHIQL(dataset=small_point_dataset, **kwargs)


def test_policy_save_load_on_its_own(small_point_dataset, tmp_path) -> None:
    """SB3's ``policy.save`` / ``Policy.load``, for deployment without the algorithm."""
    from sb3_nfhiql.nfhiql import NFHIQLPolicy

    model = small_model(small_point_dataset, policy_kwargs=dict(subgoal_update_interval=4))
    model.learn(10)
    model.policy.save(tmp_path / "policy.pth")
    policy = NFHIQLPolicy.load(tmp_path / "policy.pth")
    obs = goal_obs(small_point_dataset, np.arange(3), np.arange(60, 63))
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], policy.predict(obs, deterministic=True)[0])
    assert policy.subgoal_update_interval == 4


@pytest.mark.slow
def test_compiled_losses_match_eager(small_point_dataset) -> None:
    # Without target noise: compiled graphs draw random numbers differently.
    quiet = dict(high_actor_kwargs=dict(SMALL["high_actor_kwargs"], noise_std=0.0))
    eager = small_model(small_point_dataset, compile_losses=False, policy_kwargs=quiet)
    compiled = small_model(small_point_dataset, compile_losses=True, policy_kwargs=quiet)
    eager.learn(5)
    compiled.learn(5)
    for (name, a), b in zip(eager.policy.state_dict().items(), compiled.policy.state_dict().values()):
        th.testing.assert_close(a, b, rtol=1e-4, atol=1e-5, msg=name)


def test_compile_by_default_only_where_it_pays(small_point_dataset) -> None:
    from sb3_nfhiql.common.algorithm.update import COMPILE_MAX_CPU_ACTIVATION, COMPILE_MIN_STEPS

    small = small_model(small_point_dataset)  # batch 64, 64-wide layers: per-op overhead dominates
    assert small._compile_pays(COMPILE_MIN_STEPS) and not small._compile_pays(COMPILE_MIN_STEPS - 1)
    wide = small_model(small_point_dataset, policy_kwargs=dict(value_hidden=(512,)))
    wide.batch_size = 1024  # OGBench's sizes: inductor's CPU kernels lose to eager PyTorch there
    assert 1024 * 512 > COMPILE_MAX_CPU_ACTIVATION and not wide._compile_pays(10**6)
    wide._maybe_compile(10**6)
    assert wide._loss_fn is None
    forced = small_model(small_point_dataset, compile_losses=True, policy_kwargs=dict(value_hidden=(512,)))
    forced._maybe_compile(1)
    assert forced._loss_fn is not None


def test_an_eager_step_error_surfaces_once_as_itself(small_point_dataset, monkeypatch) -> None:
    """Only a compiled step falls back to eager mode; an eager step's error is raised as it is (it used to be
    reported as a compiler failure and retried until RecursionError)."""
    model = small_model(small_point_dataset, compile_losses=False)
    calls = []

    def broken(batch):
        calls.append(1)
        raise ValueError("a real error in the losses")

    monkeypatch.setattr(model, "compute_losses", broken)
    with pytest.raises(ValueError, match="a real error in the losses"):
        model.learn(3)
    assert len(calls) == 1
    model._loss_fn = broken  # a "compiled" step that fails falls back to eager, which then fails as itself
    with pytest.warns(UserWarning, match="torch.compile of the losses failed"), pytest.raises(ValueError):
        model._train_step()
    assert len(calls) == 3 and model._loss_fn is None


def test_get_and_set_parameters(small_point_dataset) -> None:
    trained = small_model(small_point_dataset).learn(20)
    fresh = small_model(small_point_dataset, seed=3)
    obs = goal_obs(small_point_dataset, np.arange(4), np.arange(70, 74))
    assert not np.array_equal(fresh.predict(obs, deterministic=True)[0], trained.predict(obs, deterministic=True)[0])
    fresh.set_parameters(trained.get_parameters())
    np.testing.assert_array_equal(
        fresh.predict(obs, deterministic=True)[0], trained.predict(obs, deterministic=True)[0]
    )


def test_matmul_precision_applies_to_the_step_only(small_point_dataset, tmp_path) -> None:
    model = small_model(small_point_dataset, matmul_precision="medium")
    seen = []
    compute_losses = model.compute_losses

    def recording(batch):
        seen.append(th.get_float32_matmul_precision())
        return compute_losses(batch)

    model.compute_losses = recording  # type: ignore[method-assign]
    before = th.get_float32_matmul_precision()
    model.learn(3)
    assert seen == ["medium"] * 3
    assert th.get_float32_matmul_precision() == before, "the model's precision must not leak out of learn"
    del model.compute_losses  # the class's method again: an instance attribute would be saved with the model
    model.save(tmp_path / "model.zip")
    assert NFHIQL.load(tmp_path / "model.zip").matmul_precision == "medium"


def test_bfloat16_matmuls_train_like_float32(small_point_dataset) -> None:
    # Where the CPU has no fast bfloat16 path the two runs are identical; with AMX they differ at bf16 rounding.
    full = small_model(small_point_dataset, matmul_precision="highest")
    reduced = small_model(small_point_dataset, matmul_precision="medium")
    for model in (full, reduced):
        model.policy.set_training_mode(True)
    full_info, reduced_info = full.train_step(), reduced.train_step()
    for name in ("value/value_loss", "high_actor/actor_loss", "low_actor/actor_loss"):
        th.testing.assert_close(reduced_info[name], full_info[name], rtol=2e-2, atol=1e-2, msg=name)


def test_bad_matmul_precision_is_refused(small_point_dataset) -> None:
    with pytest.raises(ValueError, match="matmul_precision: expected None or one of .*found 'bf16'"):
        small_model(small_point_dataset, matmul_precision="bf16")


def test_training_mode_returns_after_an_evaluation_callback(small_point_dataset) -> None:
    """predict() in a callback puts the policy in eval mode; the next gradient step must train in training mode
    (the high actor's target noise exists only there)."""
    from stable_baselines3.common.callbacks import BaseCallback

    model = small_model(small_point_dataset)
    modes = []
    compute_losses = model.compute_losses

    def recording(batch):
        modes.append(model.policy.training)
        return compute_losses(batch)

    class PredictEveryStep(BaseCallback):
        def _on_step(self) -> bool:
            self.model.predict(goal_obs(small_point_dataset, [0], [30]), deterministic=True)
            return True

    model.compute_losses = recording  # type: ignore[method-assign]
    model.learn(4, callback=PredictEveryStep())
    assert modes == [True] * 4
    assert not model.policy.training, "learn leaves the policy in eval mode"
