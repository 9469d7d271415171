"""Built-in dataset generators (OGBench npz format, Minari) and the dataset cache."""

from __future__ import annotations

import os

import numpy as np
import pytest

from sb3_nfhiql.datasets import (
    BUILTIN_DATASETS,
    DATA_DIR_ENV_VAR,
    builtin_dataset_filename,
    builtin_dataset_path,
    collect_episodes,
    default_cache_dir,
    generate_manipspace_dataset,
    generate_minari_pointmaze,
    generate_pointmaze_dataset,
)
from sb3_nfhiql.datasets import cache as cache_module

POINTMAZE = "pointmaze-medium-navigate-v0"
OGBENCH_KEYS = {"observations", "actions", "terminals", "qpos", "qvel"}


@pytest.fixture(scope="module")
def small_pointmaze(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("data") / "pointmaze-medium-navigate-v0.npz"
    generate_pointmaze_dataset(path, "medium", num_episodes=3, episode_length=201, seed=0, progress_bar=False)
    return str(path)


def test_pointmaze_format(small_pointmaze):
    data = np.load(small_pointmaze)
    assert set(data.files) == OGBENCH_KEYS
    n = 3 * 201
    assert data["observations"].dtype == np.float32 and data["observations"].shape == (n, 2)
    assert data["actions"].dtype == np.float32 and data["actions"].shape == (n, 2)
    assert data["terminals"].dtype == np.bool_ and data["terminals"].shape == (n,)
    assert data["qpos"].shape == (n, 2) and data["qvel"].shape == (n, 2)
    np.testing.assert_array_equal(np.flatnonzero(data["terminals"]), [200, 401, 602])
    assert np.abs(data["actions"]).max() <= 1.0
    # Noisy actions: many entries sit exactly at the bounds, as in OGBench's data.
    assert 0.02 < np.mean(np.abs(data["actions"]) == 1.0) < 0.5
    # A point-maze observation is the position (qpos) before the row's action.
    np.testing.assert_array_equal(data["observations"], data["qpos"])


def test_pointmaze_rows_are_aligned(small_pointmaze):
    """Row t holds the state before action t: s_{t+1} = s_t + 0.2 a_t away from walls."""
    data = np.load(small_pointmaze)
    obs, act, term = data["observations"], data["actions"], data["terminals"]
    valid = ~term[:-1]
    step = obs[1:][valid] - obs[:-1][valid]
    err = np.linalg.norm(step - 0.2 * act[:-1][valid], axis=1)
    assert np.median(err) < 1e-3
    # Episodes do not continue across boundaries.
    jumps = np.linalg.norm(obs[1:] - obs[:-1], axis=1)
    assert jumps[valid].max() < 0.3


def test_loadable_by_ogbench(small_pointmaze):
    from ogbench.utils import load_dataset

    compact = load_dataset(small_pointmaze, compact_dataset=True)
    assert compact["observations"].shape == (603, 2) and compact["valids"].sum() == 600
    regular = load_dataset(small_pointmaze)
    assert regular["next_observations"].shape == (600, 2)


def test_goal_dataset_accepts_generated_data(small_pointmaze):
    from sb3_nfhiql.common.data.dataset import GoalDataset

    data = np.load(small_pointmaze)
    ds = GoalDataset(data["observations"], data["actions"], data["observations"], data["terminals"])
    assert ds.num_episodes == 3 and ds.num_transitions == 600


def test_pointmaze_determinism_and_splits():
    kw = dict(num_episodes=3, episode_length=60, progress_bar=False)
    a = collect_episodes(POINTMAZE, seed=5, **kw)
    b = collect_episodes(POINTMAZE, seed=5, **kw)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    c = collect_episodes(POINTMAZE, seed=6, **kw)
    assert not np.array_equal(a["observations"], c["observations"])
    val = collect_episodes(POINTMAZE, seed=5, split="val", **kw)
    assert not np.array_equal(a["observations"], val["observations"])
    # The first episodes do not depend on how many are generated, nor on the global numpy RNG.
    np.random.seed(0)
    state = np.random.get_state()[1].copy()
    d = collect_episodes(POINTMAZE, seed=5, num_episodes=1, episode_length=60, progress_bar=False)
    np.testing.assert_array_equal(d["observations"], a["observations"][:60])
    np.testing.assert_array_equal(np.random.get_state()[1], state)


def test_pointmaze_workers_give_the_same_data():
    kw = dict(num_episodes=4, episode_length=30, seed=1, progress_bar=False)
    one = collect_episodes(POINTMAZE, n_workers=1, **kw)
    two = collect_episodes(POINTMAZE, n_workers=2, chunk_size=1, **kw)
    for key in one:
        np.testing.assert_array_equal(one[key], two[key])


def test_pointmaze_goals_are_redrawn_in_episode():
    """navigate data: the agent keeps travelling (new goals once reached), it does not park at the first goal."""
    data = collect_episodes(POINTMAZE, num_episodes=1, episode_length=1001, seed=0, progress_bar=False)
    from sb3_nfhiql.envs import MazeOracle, make_goal_env

    oracle = MazeOracle.from_ogbench_env(make_goal_env(POINTMAZE))
    cells = {tuple(c) for c in oracle.cell_of(data["observations"])}
    assert len(cells) > 15  # medium maze has 29 free cells


def test_unsupported_generator():
    with pytest.raises(ValueError, match="expert"):
        collect_episodes("antmaze-medium-navigate-v0", num_episodes=1, progress_bar=False)


def test_cube_single_tiny(tmp_path):
    path = generate_manipspace_dataset(
        tmp_path / "cube.npz", "cube-single-play-v0", num_episodes=1, episode_length=40, progress_bar=False
    )
    data = np.load(path)
    assert set(data.files) == OGBENCH_KEYS
    assert data["observations"].shape == (40, 28) and data["observations"].dtype == np.float32
    assert data["actions"].shape == (40, 5) and np.abs(data["actions"]).max() <= 1.0
    assert data["terminals"].sum() == 1 and data["terminals"][-1]
    # The scripted oracle moves the arm (joint positions change).
    assert np.abs(np.diff(data["observations"][:, :6], axis=0)).max() > 1e-3


@pytest.mark.slow
def test_scene_tiny_and_deterministic(tmp_path):
    kw = dict(num_episodes=1, episode_length=60, seed=2, progress_bar=False)
    a = collect_episodes("scene-play-v0", **kw)
    b = collect_episodes("scene-play-v0", **kw)
    assert a["observations"].shape == (60, 40) and a["button_states"].dtype == np.int64
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


def test_minari_generator_roundtrip(tmp_path, monkeypatch):
    minari = pytest.importorskip("minari")
    root = tmp_path / "minari"
    path = generate_minari_pointmaze(
        root, "PointMaze_UMaze-v3", dataset_id="test/umaze-v0", num_episodes=2, episode_length=50, progress_bar=False
    )
    assert path == root / "test/umaze-v0" and (path / "data").is_dir()
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    ds = minari.load_dataset("test/umaze-v0")
    assert ds.total_episodes == 2 and ds.total_steps == 100
    assert set(ds.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    ep = ds[0]
    assert ep.observations["observation"].shape == (51, 4)
    assert ep.observations["achieved_goal"].shape == (51, 2)
    np.testing.assert_array_equal(ep.observations["achieved_goal"], ep.observations["observation"][:, :2])
    assert ep.actions.shape == (50, 2) and np.abs(ep.actions).max() <= 1.0
    assert ep.truncations[-1] and not ep.terminations.any()
    # The waypoint controller reaches goals in 50 steps of UMaze (sparse reward 1 within 0.45 of the goal).
    assert sum(e.rewards.sum() for e in ds) > 0
    with pytest.raises(FileExistsError):
        generate_minari_pointmaze(root, "PointMaze_UMaze-v3", dataset_id="test/umaze-v0", num_episodes=1)


def test_builtin_names():
    assert {"pointmaze-medium-navigate-v0", "cube-single-play-v0", "scene-play-v0"} <= set(BUILTIN_DATASETS)
    assert builtin_dataset_filename(POINTMAZE) == "pointmaze-medium-navigate-v0.npz"
    assert builtin_dataset_filename(POINTMAZE, split="val") == "pointmaze-medium-navigate-v0-val.npz"
    small = builtin_dataset_filename(POINTMAZE, num_episodes=10, episode_length=101)
    assert small == "pointmaze-medium-navigate-v0-10x101-s0.npz"
    assert builtin_dataset_filename(POINTMAZE, seed=3).endswith("-1000x1001-s3.npz")
    with pytest.raises(ValueError, match="pointmaze-medium-navigate-v0"):
        builtin_dataset_path("antmaze-medium-navigate-v0")


def test_cache_reuse_and_env_override(tmp_path, monkeypatch, capsys):
    kw = dict(num_episodes=2, episode_length=21)
    path = builtin_dataset_path(POINTMAZE, cache_dir=tmp_path, **kw)
    assert path.parent == tmp_path and path.is_file()
    out = capsys.readouterr().out
    assert "Generating" in out and "Generated" in out
    assert not [p for p in os.listdir(tmp_path) if "tmp" in p]
    mtime = path.stat().st_mtime_ns

    def fail(*args, **kwargs):
        raise AssertionError("regenerated a cached dataset")

    monkeypatch.setattr(cache_module, "generate_dataset", fail)
    assert builtin_dataset_path(POINTMAZE, cache_dir=tmp_path, **kw) == path
    assert path.stat().st_mtime_ns == mtime
    assert capsys.readouterr().out == ""
    monkeypatch.undo()

    other = tmp_path / "from_env"
    monkeypatch.setenv(DATA_DIR_ENV_VAR, str(other))
    assert default_cache_dir() == other
    val = builtin_dataset_path(POINTMAZE, split="val", verbose=0, **kw)
    assert val.parent == other and val.name.endswith("-val.npz")
    assert not np.array_equal(np.load(val)["observations"], np.load(path)["observations"])
    # cache_dir wins over the variable.
    assert builtin_dataset_path(POINTMAZE, cache_dir=tmp_path, verbose=0, **kw) == path
    monkeypatch.delenv(DATA_DIR_ENV_VAR)
    assert default_cache_dir() == default_cache_dir("~/.cache/sb3_nfhiql/datasets")


def test_minari_pointmaze_trains_with_a_goal_subspace(tmp_path):
    """Real Minari data end to end: goals live in the achieved_goal sub-space (xy of a 4-D state)."""
    pytest.importorskip("minari")
    from sb3_nfhiql import NFHIQL, evaluate_goal_reaching, load_dataset

    path = generate_minari_pointmaze(
        tmp_path, "PointMaze_UMaze-v3", dataset_id="test/umaze-v0", num_episodes=3, episode_length=60,
        progress_bar=False,
    )
    ds = load_dataset(path)
    assert (ds.obs_dim, ds.goal_dim, ds.num_episodes) == (4, 2, 3)
    np.testing.assert_array_equal(ds.achieved_goals, ds.observations[:, :2])
    model = NFHIQL(dataset=ds, batch_size=32, subgoal_steps=5, seed=0, policy_kwargs=dict(
        value_hidden=(32,), high_actor_kwargs=dict(n_couplings=2, hidden=(16,)),
        low_actor_kwargs=dict(n_couplings=2, hidden=(16,))))
    model.learn(20)
    assert model.policy.subgoal_dim == 10 and model.policy.goal_dim == 2
    result = evaluate_goal_reaching(model, "PointMaze_UMaze-v3", task_ids=(1,), episodes_per_task=1,
                                    env_kwargs=dict(max_episode_steps=10))
    assert result.successes.shape == (1, 1)


def test_generation_in_parts_resumes_and_gives_the_same_file(tmp_path, monkeypatch):
    """Parts concatenate to the one-run file; a stopped run (here: a part that fails) keeps the finished parts, and
    the next run generates only what is missing, then removes the parts."""
    from sb3_nfhiql.datasets import generators

    whole = generators.generate_dataset("pointmaze-medium-navigate-v0", tmp_path / "whole.npz", 7, 20,
                                        progress_bar=False)
    calls = []
    real = generators.collect_episodes

    def failing_third_part(*args, first_episode=0, **kwargs):
        calls.append(first_episode)
        if first_episode == 6 and len(calls) == 3:
            raise KeyboardInterrupt  # the session ends
        return real(*args, first_episode=first_episode, **kwargs)

    monkeypatch.setattr(generators, "collect_episodes", failing_third_part)
    target = tmp_path / "parts.npz"
    with pytest.raises(KeyboardInterrupt):
        generators.generate_dataset("pointmaze-medium-navigate-v0", target, 7, 20, progress_bar=False, part_size=3)
    assert not target.exists() and len(list((tmp_path / ".parts.npz.parts").iterdir())) == 2
    generators.generate_dataset("pointmaze-medium-navigate-v0", target, 7, 20, progress_bar=False, part_size=3)
    assert calls == [0, 3, 6, 6]  # the resumed run made only the missing part
    with np.load(whole) as a, np.load(target) as b:
        assert sorted(a.files) == sorted(b.files) and all(np.array_equal(a[k], b[k]) for k in a.files)
    assert not (tmp_path / ".parts.npz.parts").exists()


@pytest.mark.parametrize("part_size", [0, 2.5, True])
def test_part_size_is_checked(tmp_path, part_size):
    from sb3_nfhiql.datasets.generators import generate_dataset

    with pytest.raises(ValueError, match="part_size: expected a positive integer"):
        generate_dataset("pointmaze-medium-navigate-v0", tmp_path / "x.npz", 4, 20, progress_bar=False,
                         part_size=part_size)
