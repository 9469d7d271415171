"""Minari datasets: read by directory and by id, with and without the minari package, episode order and joins,
Box observations as goals, and the edges that must be refused."""

from __future__ import annotations

import sys
import warnings

import gymnasium as gym
import h5py
import numpy as np
import pytest

from sb3_nfhiql.common.data.dataset import DatasetError, GoalDataset
from sb3_nfhiql.datasets import load_dataset


class TinyGoalEnv(gym.Env):
    """A point mass with gymnasium-robotics' Dict observations; float64, like the maze envs.

    ``keep_state=True`` makes ``reset`` continue from where the last episode stopped, as in D4RL-style collection.
    """

    def __init__(self, keep_state: bool = False):
        box = lambda n: gym.spaces.Box(-np.inf, np.inf, (n,), np.float64)  # noqa: E731
        self.observation_space = gym.spaces.Dict(
            {"observation": box(4), "achieved_goal": box(2), "desired_goal": box(2)}
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.keep_state = keep_state
        self.state = None

    def _obs(self):
        state = self.state.copy()
        return {"observation": state, "achieved_goal": state[:2].copy(), "desired_goal": self.goal.copy()}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if self.state is None or not self.keep_state:
            self.state = np.concatenate([self.np_random.uniform(-3, 3, 2), np.zeros(2)])
        self.goal = self.np_random.uniform(-3, 3, 2)
        return self._obs(), {}

    def step(self, action):
        self.state[2:] = 0.9 * self.state[2:] + 0.1 * action
        self.state[:2] += self.state[2:]
        return self._obs(), 0.0, False, False, {}


def rollout(env: gym.Env, lengths, seed: int, resets=(), stops=()):
    """Episode buffers from real env steps.

    Episodes listed in ``resets`` start from a fresh random state, those in ``stops`` at the last position but at
    rest (the same achieved goal, a different observation).
    """
    from minari.data_collector import EpisodeBuffer

    rng = np.random.default_rng(seed)
    buffers, raw = [], []
    env.reset(seed=seed)
    for k, length in enumerate(lengths):
        if k in resets:
            env.state = None
        if k in stops:
            env.state[2:] = 0.0
        first, _ = env.reset()
        observations = [first]
        actions = rng.uniform(-1, 1, (length, 2)).astype(np.float32)
        for a in actions:
            observations.append(env.step(a)[0])
        obs = {key: np.stack([o[key] for o in observations]) for key in first}
        raw.append((obs, actions))
        buffers.append(
            EpisodeBuffer(
                id=k,
                observations=obs,
                actions=actions,
                rewards=[0.0] * length,
                terminations=[False] * length,
                truncations=[False] * (length - 1) + [True],
            )
        )
    return buffers, raw


def create_minari(dataset_id: str, env: gym.Env, buffers):
    import minari

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # minari warns about metadata a test dataset does not need
        minari.create_dataset_from_buffers(
            dataset_id, buffers, env=env, algorithm_name="random", author="tests", author_email="t@t",
            code_permalink="none", description="tiny",
        )


@pytest.fixture
def minari_root(tmp_path, monkeypatch):
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return root


@pytest.fixture
def tiny_minari(minari_root):
    lengths = [6, 3, 9, 1, 4]
    buffers, raw = rollout(TinyGoalEnv(), lengths, seed=0)
    create_minari("tiny/random-v0", TinyGoalEnv(), buffers)
    return "tiny/random-v0", minari_root / "tiny" / "random-v0", raw


def check_minari_rows(ds: GoalDataset, raw):
    lengths = [len(a) for _, a in raw]
    assert ds.num_rows == sum(lengths) + len(lengths) and ds.num_episodes == len(lengths)
    np.testing.assert_array_equal(ds.episode_ends, np.cumsum(np.add(lengths, 1)) - 1)
    for (obs, actions), start, end in zip(raw, ds.episode_starts, ds.episode_ends):
        np.testing.assert_array_equal(ds.observations[start : end + 1], obs["observation"].astype(np.float32))
        np.testing.assert_array_equal(ds.achieved_goals[start : end + 1], obs["achieved_goal"].astype(np.float32))
        np.testing.assert_array_equal(ds.actions[start:end], actions)
        np.testing.assert_array_equal(ds.actions[end], 0.0)  # dummy action on the last row
    assert ds.goal_dim == 2 and ds.obs_dim == 4 and not ds.goals_are_states


def test_minari_by_directory_and_by_id(tiny_minari):
    dataset_id, directory, raw = tiny_minari
    by_id = load_dataset(dataset_id)
    check_minari_rows(by_id, raw)
    by_dir = load_dataset(directory)
    check_minari_rows(by_dir, raw)
    check_minari_rows(load_dataset(directory / "data"), raw)
    assert by_id.name == by_dir.name == dataset_id
    assert load_dataset(dataset_id, fraction=0.4, seed=0).num_episodes == 2


def test_minari_h5py_fallback_matches(tiny_minari, monkeypatch):
    dataset_id, directory, raw = tiny_minari
    with_minari = load_dataset(dataset_id)
    monkeypatch.setitem(sys.modules, "minari", None)  # "import minari" now raises ImportError
    without = load_dataset(directory)
    check_minari_rows(without, raw)
    for field in ("observations", "actions", "achieved_goals", "terminals"):
        np.testing.assert_array_equal(getattr(without, field), getattr(with_minari, field))
    check_minari_rows(load_dataset(directory / "data" / "main_data.hdf5"), raw)


def test_minari_many_episodes_keep_numeric_order(minari_root, monkeypatch):
    buffers, raw = rollout(TinyGoalEnv(), [2] * 12, seed=1)
    create_minari("tiny/many-v0", TinyGoalEnv(), buffers)
    monkeypatch.setitem(sys.modules, "minari", None)
    check_minari_rows(load_dataset("tiny/many-v0"), raw)  # episode_10 must not come before episode_2


def test_minari_join_contiguous_episodes(minari_root):
    lengths = [5, 3, 4, 6, 2, 3]
    buffers, raw = rollout(TinyGoalEnv(keep_state=True), lengths, seed=2, resets={3}, stops={1})
    create_minari("tiny/contiguous-v0", TinyGoalEnv(), buffers)
    plain = load_dataset("tiny/contiguous-v0")
    check_minari_rows(plain, raw)
    joined = load_dataset("tiny/contiguous-v0", join_contiguous_episodes=True)
    # Trajectories: [0], [1, 2], [3, 4, 5]: 3 joins, each dropping one duplicated row.
    assert joined.num_episodes == 3
    assert joined.num_rows == plain.num_rows - 3
    np.testing.assert_array_equal(joined.episode_lengths, [5 + 1, 3 + 4 + 1, 6 + 2 + 3 + 1])
    np.testing.assert_array_equal(joined.observations[:6], plain.observations[:6])
    second = np.concatenate([raw[1][0]["observation"], raw[2][0]["observation"][1:]])
    np.testing.assert_array_equal(joined.observations[6:14], second.astype(np.float32))
    # The junction row keeps the next episode's real action, not the dummy one.
    np.testing.assert_array_equal(joined.actions[6:13], np.concatenate([raw[1][1], raw[2][1]]))
    np.testing.assert_array_equal(joined.actions[13], 0.0)
    np.testing.assert_array_equal(joined.achieved_goals, joined.observations[:, :2])
    assert load_dataset("tiny/contiguous-v0", join_contiguous_episodes=True, fraction=0.5).num_episodes == 2


def test_minari_box_observations_are_goals(minari_root):
    from minari.data_collector import EpisodeBuffer

    rng = np.random.default_rng(5)
    raw = [(rng.normal(size=(n + 1, 3)), rng.uniform(-1, 1, (n, 1)).astype(np.float32)) for n in (4, 2)]
    buffers = [
        EpisodeBuffer(id=k, observations=o, actions=a, rewards=[0.0] * len(a), terminations=[False] * len(a),
                      truncations=[True] * len(a))
        for k, (o, a) in enumerate(raw)
    ]
    import minari

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        minari.create_dataset_from_buffers(
            "tiny/box-v0", buffers, observation_space=gym.spaces.Box(-np.inf, np.inf, (3,), np.float64),
            action_space=gym.spaces.Box(-1, 1, (1,), np.float32),
        )
    ds = load_dataset("tiny/box-v0")
    assert ds.achieved_goals is ds.observations
    np.testing.assert_array_equal(ds.observations, np.concatenate([o for o, _ in raw]).astype(np.float32))
    np.testing.assert_array_equal(ds.episode_ends, [4, 7])


def test_minari_edges(tiny_minari, minari_root):
    dataset_id, directory, _ = tiny_minari
    with pytest.raises(ValueError, match="validation split"):
        load_dataset(dataset_id, split="val")
    with pytest.raises(TypeError, match="'timeouts'"):
        load_dataset(directory, timeouts=True)
    with pytest.raises(FileNotFoundError, match="tiny/absent-v0.*does not exist"):
        load_dataset("tiny/absent-v0")
    (minari_root / "empty").mkdir()
    with pytest.raises(DatasetError, match="metadata.json"):
        load_dataset(minari_root / "empty")
    buffers, _ = rollout(TinyGoalEnv(), [3, 2], seed=3)
    create_minari("tiny/zero-v0", TinyGoalEnv(), buffers)
    # minari cannot write a 0-step episode; a truncated file can still hold one.
    with h5py.File(minari_root / "tiny" / "zero-v0" / "data" / "main_data.hdf5", "a") as f:
        episode = f["episode_1"]
        for key in list(episode["observations"]):
            first = episode["observations"][key][:1]
            del episode["observations"][key]
            episode["observations"][key] = first
        del episode["actions"]
        episode["actions"] = np.zeros((0, 2), np.float32)
    with pytest.raises(DatasetError, match="episode 1.*'actions'.*at least 1 step"):
        load_dataset("tiny/zero-v0")


def test_minari_out_of_bounds_actions(minari_root):
    buffers, _ = rollout(TinyGoalEnv(), [3, 4], seed=4)
    buffers[1].actions[2, 0] = 2.0
    create_minari("tiny/oob-v0", TinyGoalEnv(), buffers)
    with pytest.raises(DatasetError, match="'actions'.*\\[-1, 1\\]"):
        load_dataset("tiny/oob-v0")
    with pytest.warns(UserWarning, match="clipped 1 of"):
        assert load_dataset("tiny/oob-v0", clip_actions=True).actions.max() == 1.0
