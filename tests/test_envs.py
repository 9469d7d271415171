"""Goal-env adapters on real OGBench and gymnasium-robotics envs."""

from __future__ import annotations

import functools
import pathlib
import pickle
import traceback
import types
import warnings

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env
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
    registered_goal_env_ids,
    robotics_maze_tasks,
)
from sb3_nfhiql.envs.goal_rewards import ogbench_success_rule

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


# ---- compute_reward, SB3's check_env and HER


def _family(env_id: str) -> str:
    """OGBench's env family (cube, antmaze, ...); for gymnasium-robotics, robot, reward type and version."""
    if "_" in env_id.split("-")[0]:
        robot, version = env_id.split("_")[0], env_id.rsplit("-", 1)[1]
        return f"{robot}-{'dense' if 'Dense' in env_id else 'sparse'}-{version}"
    return env_id.split("-")[0]


ALL_IDS = registered_goal_env_ids()
# One id per family for the default run: the whole registry (136 ids, test_sb3_check_env_whole_registry) took 50 to
# 75 s on a shared 2-core CPU, 85% of it building the manipulation scenes, and each family has one rule and layout.
FAMILY_IDS = list({_family(env_id): env_id for env_id in reversed(ALL_IDS)}.values())[::-1]
PACKAGE = pathlib.Path(__file__).resolve().parent.parent / "sb3_nfhiql"


def _build_or_skip(env_id: str) -> gym.Env:
    """Make the env; skip when the simulator itself cannot be built here, fail when our code raised."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return make_goal_env(env_id)
    except Exception as e:  # noqa: BLE001 (any simulator error is a reason to skip)
        frame = traceback.extract_tb(e.__traceback__)[-1]
        if pathlib.Path(frame.filename).resolve().is_relative_to(PACKAGE):
            raise
        pytest.skip(f"{env_id}: the simulator cannot be built here ({type(e).__name__}: {str(e).splitlines()[0]})")


def _check_env(env_id: str) -> None:
    env = _build_or_skip(env_id)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # unbounded observation boxes and the "GoalEnv detected" notice
            check_env(env)
    finally:
        env.close()


def test_family_ids_cover_every_family() -> None:
    assert {_family(i) for i in FAMILY_IDS} == {_family(i) for i in ALL_IDS}
    some = {"cube", "scene", "puzzle", "antsoccer", "PointMaze-dense-v3", "AntMaze-sparse-v5"}
    assert some <= set(map(_family, FAMILY_IDS))


@pytest.mark.parametrize("env_id", FAMILY_IDS)
def test_sb3_check_env_one_id_per_family(env_id: str) -> None:
    _check_env(env_id)


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ALL_IDS)
def test_sb3_check_env_whole_registry(env_id: str) -> None:
    _check_env(env_id)


@functools.cache
def _cached_env(env_id: str, **kwargs) -> gym.Env:
    return make_goal_env(env_id, **kwargs)


def _assert_batch_matches(env: gym.Env, achieved: np.ndarray, desired: np.ndarray, infos: list) -> np.ndarray:
    batch = env.compute_reward(np.stack(achieved), np.stack(desired), np.array(infos))
    single = [env.compute_reward(a, d, i) for a, d, i in zip(achieved, desired, infos)]
    assert isinstance(batch, np.ndarray) and batch.shape == (len(achieved),)
    assert all(isinstance(r, float) for r in single)
    np.testing.assert_array_equal(batch, single)
    return batch


@pytest.mark.parametrize("env_id, controller", [(POINTMAZE, None), ("PointMaze_UMaze-v3", "pd"),
                                                ("PointMaze_UMazeDense-v3", "pd")])
def test_compute_reward_matches_step_reward_up_to_success(env_id: str, controller) -> None:
    env = make_goal_env(env_id, task_id=2)
    obs, _ = env.reset(seed=0)
    oracle = MazeOracle.from_ogbench_env(env) if controller is None else MazeOracle.from_robotics_env(env)
    pol = MazeOraclePolicy(oracle, **({} if controller is None else {"controller": controller}))
    achieved, desired, infos, rewards = [], [], [], []
    for _ in range(1000):
        obs, reward, terminated, truncated, info = env.step(pol.predict({k: v[None] for k, v in obs.items()})[0][0])
        assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        achieved.append(obs["achieved_goal"]), desired.append(obs["desired_goal"]), infos.append(info)
        rewards.append(reward)
        if terminated or truncated:
            break
    assert terminated and info["is_success"], "the oracle should reach the goal"
    if "Dense" not in env_id:
        assert rewards[-1] == 1.0 and set(rewards[:-1]) == {0.0}
    np.testing.assert_array_equal(_assert_batch_matches(env, achieved, desired, infos), rewards)


@pytest.mark.parametrize("env_id", ["cube-double-play-v0", "scene-play-v0", "puzzle-3x3-play-v0",
                                    "antsoccer-arena-navigate-v0", "antmaze-medium-navigate-singletask-task1-v0"])
def test_compute_reward_matches_step_reward_on_random_steps(env_id: str) -> None:
    env = _cached_env(env_id)
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(0)
    achieved, desired, infos, rewards = [], [], [], []
    for _ in range(20):
        obs, reward, *_, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        achieved.append(obs["achieved_goal"]), desired.append(obs["desired_goal"]), infos.append(info)
        rewards.append(reward)
    np.testing.assert_array_equal(_assert_batch_matches(env, achieved, desired, infos), rewards)
    # A goal reached is worth OGBench's success reward: 1 (0 in single-task mode).
    goal = obs["desired_goal"]
    assert env.compute_reward(goal, goal, {}) == (0.0 if "singletask" in env_id else 1.0)


def test_manipulation_rules_use_ogbench_tolerances() -> None:
    cube = _cached_env("cube-double-play-v0")
    goal, _ = cube.reset(seed=0)
    goal = goal["desired_goal"]
    # Cube 1's xyz sits at 28..30, scaled by 10: 3 cm off is a success, 5 cm is not (tolerance 4 cm), and every cube
    # must be on target.
    moved = np.stack([goal + np.eye(37)[28] * 0.3, goal + np.eye(37)[28] * 0.5, goal + np.eye(37)[19] * 0.5])
    np.testing.assert_array_equal(cube.compute_reward(moved, np.stack([goal] * 3), None), [1.0, 0.0, 0.0])
    scene = _cached_env("scene-play-v0")
    goal = scene.reset(seed=0)[0]["desired_goal"]
    flipped = goal.copy()
    flipped[28:30] = flipped[28:30][::-1]  # button 0's one-hot state
    drawer = goal + np.eye(40)[36] * 18 * 0.05  # drawer 5 cm off (tolerance 4 cm)
    window = goal + np.eye(40)[38] * 15 * 0.03  # window 3 cm off: still a success
    velocity = goal + np.eye(40)[37] * 5.0  # velocities play no part
    rewards = scene.compute_reward(np.stack([flipped, drawer, window, velocity]), goal[None], None)
    np.testing.assert_array_equal(rewards, [0.0, 0.0, 1.0, 1.0])
    parts = [p.name for p in scene.success_rule.parts]
    assert parts == ["cube_0_xyz", "button_0_state", "button_1_state", "drawer", "window"]


def test_goal_vector_matches_simulator_targets() -> None:
    """The slices the rules read hold what OGBench's success reads, to under 2e-4 m (goal_rewards' claim).

    The window alone gets 1e-2 m: OGBench takes the goal after two random-action steps, which can let the arm brush
    it (up to 4.5e-3 m over 500 resets). The action space is seeded so that a run does not depend on test order.
    """
    for env_id in ("cube-double-play-v0", "scene-play-v0", "puzzle-3x3-play-v0"):
        env = _cached_env(env_id)
        u = env.unwrapped
        for task in range(1, 6):
            u.action_space.seed(task)
            obs, _ = env.reset(seed=task, options=dict(task_id=task))
            rule, goal, ob = env.success_rule, obs["desired_goal"].astype(np.float64), obs["observation"]
            for i in range(getattr(u, "_num_cubes", 0)):
                part = rule.parts[i]
                target = u._data.mocap_pos[u._cube_target_mocap_ids[i]]
                assert np.linalg.norm(goal[part.start : part.stop] / 10 + [0.425, 0, 0] - target) < 2e-4
                np.testing.assert_allclose(ob[part.start : part.stop] / 10 + [0.425, 0, 0],
                                           u._data.joint(f"object_joint_{i}").qpos[:3], atol=1e-6)
            buttons = [p for p in rule.parts if p.tol is None]
            if buttons:
                assert [int(np.argmax(goal[p.start : p.stop])) for p in buttons] == list(u._target_button_states)
                assert [int(np.argmax(ob[p.start : p.stop])) for p in buttons] == list(u._cur_button_states)
            if env_id == "scene-play-v0":
                assert abs(goal[36] / 18 - u._target_drawer_pos) < 2e-4
                assert abs(goal[38] / 15 - u._target_window_pos) < 1e-2
    for env_id in ("antsoccer-arena-navigate-v0", "humanoidmaze-medium-navigate-v0"):
        env = _cached_env(env_id)
        obs, _ = env.reset(seed=0)
        part, u = env.success_rule.parts[0], env.unwrapped
        xy = u.get_agent_ball_xy()[1] if part.name == "ball_xy" else u.get_xy()
        np.testing.assert_allclose(obs["observation"][part.start : part.stop], xy, atol=1e-5)
        np.testing.assert_allclose(obs["desired_goal"][part.start : part.stop], u.cur_goal_xy, atol=1e-5)


def test_success_rule_refuses_what_it_cannot_read() -> None:
    with pytest.raises(ValueError, match="no goal-vector success rule"):
        ogbench_success_rule(types.SimpleNamespace(), 10)
    fake_cubes = type("CubeEnv", (), {"_num_cubes": 2, "_mode": "task"})()
    with pytest.raises(ValueError, match="expected an observation of 37 values for 2 objects.*found 28"):
        ogbench_success_rule(fake_cubes, 28)
    with pytest.raises(ValueError, match=r"achieved_goal: expected shape \[\.\.\., 28\].*found \(3, 27\)"):
        _cached_env("cube-single-play-v0").compute_reward(np.zeros((3, 27)), np.zeros((3, 28)), None)


def test_her_replay_buffer_on_a_goal_env() -> None:
    from stable_baselines3 import SAC, HerReplayBuffer

    vec = make_goal_vec_env(POINTMAZE, n_envs=1, seed=0, max_episode_steps=10)
    model = SAC("MultiInputPolicy", vec, replay_buffer_class=HerReplayBuffer, learning_starts=20, batch_size=16,
                replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"), buffer_size=1000,
                policy_kwargs=dict(net_arch=[16, 16]), seed=0, device="cpu")
    model.learn(60)
    batch = model.replay_buffer.sample(64)
    # Relabelled rewards come from compute_reward on the stored goals; OGBench pays 1 on success, else 0.
    expected = vec.envs[0].compute_reward(batch.next_observations["achieved_goal"].numpy(),
                                          batch.observations["desired_goal"].numpy(), None)
    np.testing.assert_array_equal(batch.rewards.numpy().ravel(), expected)
    assert set(expected) == {0.0, 1.0}
    vec.close()
