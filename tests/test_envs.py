"""Goal-env adapters on real OGBench and gymnasium-robotics envs."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from sb3_nfhiql.envs import (
    GOAL_ENV_TIME_LIMITS,
    GoalEnvFactory,
    MazeOracle,
    MazeOraclePolicy,
    dataset_name_to_env_id,
    goal_env_time_limit,
    make_goal_env,
    make_goal_vec_env,
    robotics_maze_tasks,
)

POINTMAZE = "pointmaze-medium-navigate-v0"


def _check_dict_obs(env: gym.Env, obs: dict, obs_dim: int, goal_dim: int) -> None:
    space = env.observation_space
    assert isinstance(space, gym.spaces.Dict)
    assert set(space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    dims = {"observation": obs_dim, "achieved_goal": goal_dim, "desired_goal": goal_dim}
    for key, dim in dims.items():
        assert space[key].dtype == np.float32 and space[key].shape == (dim,)
        assert obs[key].dtype == np.float32 and obs[key].shape == (dim,)
        assert space[key].contains(obs[key])


def _run(env: gym.Env, policy, max_steps: int = 5000):
    """Run one episode from the current state; return (steps, last terminated, last truncated, last info)."""
    obs = env._last_obs  # type: ignore[attr-defined]
    for t in range(1, max_steps + 1):
        action, _ = policy(obs)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return t, terminated, truncated, info
    raise AssertionError("episode did not end")


def _reset(env: gym.Env, **kwargs):
    obs, info = env.reset(**kwargs)
    env._last_obs = obs  # type: ignore[attr-defined]
    return obs, info


def _oracle(env: gym.Env, **kwargs):
    pol = MazeOraclePolicy(MazeOracle.from_ogbench_env(env), **kwargs)
    return lambda obs: (pol.predict({k: v[None] for k, v in obs.items()})[0][0], None)


def _random(env: gym.Env, seed: int = 0):
    rng = np.random.default_rng(seed)
    shape = env.action_space.shape
    return lambda obs: (rng.uniform(-1, 1, shape).astype(np.float32), None)


def _task_goal_xy(env: gym.Env, task_id: int) -> np.ndarray:
    u = env.unwrapped
    return np.array(u.ij_to_xy(u.task_infos[task_id - 1]["goal_ij"]))


def _nearest_task(env: gym.Env, goal_xy: np.ndarray) -> int:
    dists = [np.linalg.norm(goal_xy[:2] - _task_goal_xy(env, t)) for t in range(1, 6)]
    return int(np.argmin(dists)) + 1


def test_dataset_name_mapping():
    assert dataset_name_to_env_id("pointmaze-medium-navigate-v0") == "pointmaze-medium-v0"
    assert dataset_name_to_env_id("antmaze-large-stitch-v0") == "antmaze-large-v0"
    assert dataset_name_to_env_id("antsoccer-arena-navigate-v0") == "antsoccer-arena-v0"
    assert dataset_name_to_env_id("cube-single-play-v0") == "cube-single-v0"
    assert dataset_name_to_env_id("scene-play-v0") == "scene-v0"
    assert dataset_name_to_env_id("puzzle-3x3-noisy-v0") == "puzzle-3x3-v0"
    assert dataset_name_to_env_id("pointmaze-medium-v0") == "pointmaze-medium-v0"
    assert dataset_name_to_env_id("sb3_nfhiql/scene-play-v0") == "scene-v0"
    assert dataset_name_to_env_id("antmaze-medium-navigate-singletask-task2-v0") == "antmaze-medium-singletask-task2-v0"
    with pytest.raises(ValueError, match="neither"):
        dataset_name_to_env_id("nomaze-medium-navigate-v0")
    with pytest.raises(ValueError, match="Unknown goal env"):
        make_goal_env("CartPole-v1")


def test_time_limits_table():
    assert GOAL_ENV_TIME_LIMITS["pointmaze-medium-v0"] == 1000
    assert GOAL_ENV_TIME_LIMITS["antmaze-medium-v0"] == 1000
    assert GOAL_ENV_TIME_LIMITS["antsoccer-arena-v0"] == 1000
    assert GOAL_ENV_TIME_LIMITS["cube-single-v0"] == 200
    assert GOAL_ENV_TIME_LIMITS["scene-v0"] == 750
    assert goal_env_time_limit("cube-single-play-v0") == 200
    assert goal_env_time_limit("PointMaze_UMaze-v3") == 300


def test_pointmaze_spaces_success_and_termination():
    env = make_goal_env(POINTMAZE, task_id=3)
    obs, info = _reset(env, seed=0)
    _check_dict_obs(env, obs, 2, 2)
    assert info["task_id"] == 3
    np.testing.assert_array_equal(obs["achieved_goal"], obs["observation"])
    np.testing.assert_allclose(obs["desired_goal"], info["goal"], rtol=1e-6)
    assert env.action_space.shape == (2,)
    steps, terminated, truncated, info = _run(env, _oracle(env))
    assert terminated and not truncated and info["is_success"] is True
    assert steps < 1000
    goal = obs["desired_goal"]
    assert np.linalg.norm(env.unwrapped.get_xy() - goal) <= 1.0 + 1e-5


def test_pointmaze_time_limit_truncation():
    env = make_goal_env(POINTMAZE, task_id=1)
    _reset(env, seed=0)
    steps, terminated, truncated, info = _run(env, _random(env))
    assert (steps, terminated, truncated, info["is_success"]) == (1000, False, True, False)
    env = make_goal_env(POINTMAZE, task_id=1, max_episode_steps=37)
    _reset(env, seed=0)
    steps, terminated, truncated, _ = _run(env, _random(env))
    assert (steps, truncated) == (37, True)


def test_success_without_termination_when_disabled():
    env = make_goal_env(
        POINTMAZE, task_id=3, terminate_at_goal=False, terminate_on_success=False, max_episode_steps=300
    )
    obs, _ = _reset(env, seed=1)
    policy = _oracle(env)
    successes = []
    for _ in range(300):
        obs, _, terminated, truncated, info = env.step(policy(obs)[0])
        successes.append(info["is_success"])
        if terminated or truncated:
            break
    assert truncated and not terminated and any(successes)


def test_goal_matches_ogbench_task():
    raw = gym.make("pointmaze-medium-v0")
    env = make_goal_env(POINTMAZE)
    for task in (1, 2, 5):
        np.random.seed(123)
        _, raw_info = raw.reset(seed=123, options=dict(task_id=task))
        obs, info = make_goal_env(POINTMAZE, task_id=task).reset(seed=123)
        np.testing.assert_allclose(obs["desired_goal"], raw_info["goal"].astype(np.float32))
        assert info["task_id"] == task
    # Without a task id OGBench draws one and the wrapper reports it.
    _, info = env.reset(seed=0)
    assert info["task_id"] in range(1, 6)


def test_task_survives_vec_env_auto_reset():
    vec = make_goal_vec_env(POINTMAZE, n_envs=2, task_id=4, seed=0, max_episode_steps=5)
    obs = vec.reset()
    assert obs["desired_goal"].dtype == np.float32 and obs["desired_goal"].shape == (2, 2)
    env = vec.envs[0]
    goals = [obs["desired_goal"]]
    for _ in range(3 * 5):
        obs, _, dones, infos = vec.step(np.zeros((2, 2), np.float32))
        goals.append(obs["desired_goal"])
        if dones.any():
            assert all("terminal_observation" in infos[i] for i in np.flatnonzero(dones))
    goals = np.concatenate(goals)
    assert {_nearest_task(env, g) for g in goals} == {4}
    # Goals are re-drawn (with OGBench's noise) at each auto-reset, always around task 4's goal cell.
    assert len({tuple(g) for g in goals}) > 2
    assert (np.abs(goals - _task_goal_xy(env, 4)) <= 1.0 + 1e-5).all()
    vec.close()


def test_task_cycling_and_set_task():
    env = make_goal_env(POINTMAZE, task_id=[2, 5])
    tasks = [env.reset(seed=i)[1]["task_id"] for i in range(4)]
    assert tasks == [2, 5, 2, 5]
    nearest = [_nearest_task(env, env.reset(seed=10 + i)[0]["desired_goal"]) for i in range(2)]
    assert nearest == [2, 5]
    env.set_task(1)
    assert env.reset()[1]["task_id"] == 1
    # An explicit task in the reset options wins over the schedule.
    assert env.reset(options=dict(task_id=3))[1]["task_id"] == 3
    with pytest.raises(ValueError, match="task_id"):
        make_goal_env(POINTMAZE, task_id=6)
    with pytest.raises(ValueError, match="task_id"):
        env.set_task([1, 0])


def test_factory_is_picklable_and_subproc_vec_env():
    factory = GoalEnvFactory(POINTMAZE, task_id=2, max_episode_steps=10)
    clone = pickle.loads(pickle.dumps(factory))
    assert clone().reset(seed=0)[1]["task_id"] == 2
    vec = SubprocVecEnv([factory, factory], start_method="fork")
    try:
        vec.seed(0)
        obs = vec.reset()
        for _ in range(12):
            obs, _, dones, infos = vec.step(np.zeros((2, 2), np.float32))
        assert obs["observation"].dtype == np.float32
        assert vec.get_attr("cur_task_id") == [2, 2]
    finally:
        vec.close()


def test_registered_gym_ids():
    import sb3_nfhiql.envs  # noqa: F401  (registers the ids)

    env = gym.make("sb3_nfhiql/pointmaze-medium-navigate-v0", task_id=2, time_limit=20)
    obs, info = env.reset(seed=0)
    assert info["task_id"] == 2 and obs["observation"].dtype == np.float32
    for t in range(1, 25):
        *_, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        if terminated or truncated:
            break
    assert truncated and t == 20
    assert "sb3_nfhiql/cube-single-play-v0" in gym.registry
    assert "sb3_nfhiql/PointMaze_UMaze-v3" in gym.registry
    vec = DummyVecEnv([lambda: gym.make("sb3_nfhiql/pointmaze-medium-v0", task_id=1)])
    assert vec.reset()["desired_goal"].shape == (1, 2)


def test_robotics_pointmaze():
    env = make_goal_env("PointMaze_UMaze-v3", task_id=2)
    assert env.unwrapped.continuing_task is False
    obs, info = _reset(env, seed=0)
    _check_dict_obs(env, obs, 4, 2)
    assert info["task_id"] == 2
    reset_cell, goal_cell = robotics_maze_tasks(env.unwrapped.maze.maze_map)[1]
    maze = env.unwrapped.maze
    np.testing.assert_allclose(obs["desired_goal"], maze.cell_rowcol_to_xy(np.array(goal_cell)), atol=0.25 + 1e-5)
    np.testing.assert_allclose(obs["achieved_goal"], maze.cell_rowcol_to_xy(np.array(reset_cell)), atol=0.25 + 1e-5)
    pol = MazeOraclePolicy(MazeOracle.from_robotics_env(env), controller="pd")
    def oracle(obs):
        return pol.predict({k: v[None] for k, v in obs.items()})[0][0], None

    steps, terminated, truncated, info = _run(env, oracle)
    assert terminated and info["is_success"] and steps < 300
    _reset(env, seed=1)
    steps, terminated, truncated, info = _run(env, lambda o: (np.zeros(2, np.float32), None))
    assert (steps, terminated, truncated, info["is_success"]) == (300, False, True, False)
    # The task survives auto-reset in a VecEnv too.
    vec = make_goal_vec_env("PointMaze_UMaze-v3", n_envs=1, task_id=2, seed=0, max_episode_steps=3)
    goals = [vec.reset()["desired_goal"][0]] + [vec.step(np.zeros((1, 2)))[0]["desired_goal"][0] for _ in range(7)]
    assert (np.abs(np.array(goals) - maze.cell_rowcol_to_xy(np.array(goal_cell))) <= 0.25 + 1e-5).all()


def test_cube_single_adapter():
    env = make_goal_env("cube-single-play-v0", task_id=2)
    obs, info = _reset(env, seed=0)
    _check_dict_obs(env, obs, 28, 28)
    assert env.action_space.shape == (5,)
    np.testing.assert_allclose(obs["desired_goal"], info["goal"].astype(np.float32))
    raw = gym.make("cube-single-v0")
    _, raw_info = raw.reset(seed=0, options=dict(task_id=2))
    # Task goals differ in the cube's position (block xyz sits at observation indices 19..21).
    np.testing.assert_allclose(obs["desired_goal"][19:22], raw_info["goal"][19:22], atol=1e-3)
    steps, terminated, truncated, info = _run(env, _random(env))
    assert (steps, truncated, info["is_success"]) == (200, True, False)
