"""Dataset loaders: round trips through each real format, subsampling, and a clear error for every bad input."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sb3_nfhiql.common.data.dataset import DatasetError, GoalDataset
from sb3_nfhiql.common.data.episodes import training_warnings
from sb3_nfhiql.datasets import load_dataset, loading
from sb3_nfhiql.formats import save_npz

# ---------------------------------------------------------------------------------------------------------------
# Helpers


def make_episodes(rng: np.random.Generator, lengths, obs_dim=3, act_dim=2, dtype=np.float32):
    """Flat OGBench-style arrays for episodes of the given row counts."""
    n = int(sum(lengths))
    obs = rng.normal(size=(n, obs_dim)).astype(dtype)
    act = rng.uniform(-1, 1, size=(n, act_dim)).astype(dtype)
    term = np.zeros(n, bool)
    term[np.cumsum(lengths) - 1] = True
    return obs, act, term


def write_ogbench(path: Path, obs, act, term, **extra) -> Path:
    # OGBench files carry simulator state too; the loader must ignore it.
    n = len(term)
    extra.setdefault("qpos", np.arange(n * 3, dtype=np.float32).reshape(n, 3))
    extra.setdefault("qvel", np.zeros((n, 2), np.float32))
    np.savez_compressed(path, observations=obs, actions=act, terminals=term, **extra)
    return path


def episodes_of(ds: GoalDataset) -> list[tuple[np.ndarray, np.ndarray]]:
    return [
        (ds.observations[s : e + 1], ds.actions[s : e + 1]) for s, e in zip(ds.episode_starts, ds.episode_ends)
    ]


@pytest.fixture
def npz_file(tmp_path: Path):
    rng = np.random.default_rng(0)
    lengths = [5, 7, 3, 6, 4, 8, 2, 5, 6, 4]
    obs, act, term = make_episodes(rng, lengths)
    return write_ogbench(tmp_path / "maze-navigate-v0.npz", obs, act, term), (obs, act, term)


# ---------------------------------------------------------------------------------------------------------------
# OGBench .npz


def test_npz_round_trip(npz_file):
    path, (obs, act, term) = npz_file
    ds = load_dataset(path)
    np.testing.assert_array_equal(ds.observations, obs)
    np.testing.assert_array_equal(ds.actions, act)
    np.testing.assert_array_equal(ds.terminals, term)
    assert ds.achieved_goals is ds.observations  # goals are states, no copy
    assert ds.num_episodes == 10 and ds.name == "maze-navigate-v0"
    assert ds.observations.dtype == np.float32 and ds.terminals.dtype == np.bool_


def test_npz_float64_and_uint8_terminals_are_cast(tmp_path):
    obs, act, term = make_episodes(np.random.default_rng(1), [4, 5], dtype=np.float64)
    ds = load_dataset(write_ogbench(tmp_path / "d.npz", obs, act, term.astype(np.uint8)))
    assert ds.observations.dtype == np.float32 and ds.actions.dtype == np.float32 and ds.terminals.dtype == np.bool_
    np.testing.assert_allclose(ds.observations, obs, rtol=1e-6)
    np.testing.assert_array_equal(ds.terminals, term)


def test_npz_goal_indices(npz_file):
    path, (obs, _, _) = npz_file
    ds = load_dataset(path, goal_indices=slice(0, 2))
    np.testing.assert_array_equal(ds.achieved_goals, obs[:, :2])
    assert ds.goal_dim == 2
    np.testing.assert_array_equal(load_dataset(path, goal_indices=[2, 0]).achieved_goals, obs[:, [2, 0]])
    with pytest.raises(ValueError, match="goal_indices"):
        load_dataset(path, goal_indices=[5])


def test_save_npz_round_trip(tmp_path):
    obs, act, term = make_episodes(np.random.default_rng(2), [3, 4])
    states = GoalDataset(obs, act, obs, term)
    back = load_dataset(save_npz(states, tmp_path / "states"))
    assert back.achieved_goals is back.observations
    np.testing.assert_array_equal(back.actions, act)
    with np.load(tmp_path / "states.npz") as f:
        assert sorted(f.files) == ["actions", "observations", "terminals"]
    goals = np.ascontiguousarray(obs[:, :1] * 2)
    back = load_dataset(save_npz(GoalDataset(obs, act, goals, term), tmp_path / "goals.npz"))
    np.testing.assert_array_equal(back.achieved_goals, goals)


def test_val_split_is_the_sibling_file_and_never_subsampled(tmp_path):
    rng = np.random.default_rng(3)
    train = make_episodes(rng, [4] * 10)
    val = make_episodes(rng, [5] * 6)
    path = write_ogbench(tmp_path / "task.npz", *train)
    write_ogbench(tmp_path / "task-val.npz", *val)
    full_val = load_dataset(path, split="val")
    np.testing.assert_array_equal(full_val.observations, val[0])
    assert full_val.name == "task-val"
    # The same arguments a training script passes for its training split leave validation whole.
    reduced_val = load_dataset(path, fraction=0.5, num_episodes=2, seed=4, split="val")
    np.testing.assert_array_equal(reduced_val.observations, val[0])
    assert load_dataset(path, fraction=0.5, seed=4).num_episodes == 5
    np.testing.assert_array_equal(load_dataset(path, split="val").observations, val[0])
    (tmp_path / "task-val.npz").unlink()
    with pytest.raises(FileNotFoundError, match="task-val.npz"):
        load_dataset(path, split="val")
    with pytest.raises(ValueError, match="split"):
        load_dataset(path, split="test")


# ---------------------------------------------------------------------------------------------------------------
# fraction / num_episodes


@pytest.mark.parametrize("fraction", [0.5, 0.3, 1.0])
def test_fraction_keeps_whole_episodes(npz_file, fraction):
    path, _ = npz_file
    full = load_dataset(path)
    originals = episodes_of(full)
    part = load_dataset(path, fraction=fraction, seed=7)
    assert part.num_episodes == max(1, round(fraction * full.num_episodes))
    kept = episodes_of(part)
    for obs, act in kept:
        assert any(np.array_equal(obs, o) and np.array_equal(act, a) for o, a in originals)
    # Whole episodes, none twice.
    assert len({obs.tobytes() for obs, _ in kept}) == len(kept)
    again = load_dataset(path, fraction=fraction, seed=7)
    np.testing.assert_array_equal(again.observations, part.observations)


def test_fraction_seed_changes_the_choice(npz_file):
    path, _ = npz_file
    picks = {load_dataset(path, fraction=0.5, seed=s).observations.tobytes() for s in range(6)}
    assert len(picks) > 1


def test_fraction_on_a_goal_dataset_and_num_episodes(npz_file):
    path, _ = npz_file
    full = load_dataset(path)
    assert load_dataset(full) is full
    assert load_dataset(full, fraction=0.5, seed=1).num_episodes == 5
    first3 = load_dataset(full, num_episodes=3)
    np.testing.assert_array_equal(first3.observations, full.observations[: full.episode_ends[2] + 1])
    assert load_dataset(full, fraction=0.5, num_episodes=2).num_episodes == 2
    with pytest.raises(TypeError, match="clip_actions"):
        load_dataset(full, clip_actions=True)


def test_num_episodes_is_at_most_the_episodes_held(npz_file):
    path, _ = npz_file
    assert load_dataset(path, num_episodes=10).num_episodes == 10  # all of them: allowed
    for kwargs in ({"num_episodes": 11}, {"num_episodes": 11, "fraction": 0.5}):
        with pytest.raises(ValueError, match=r"num_episodes: expected at most 10 \(the episodes of maze-navigate-v0\), "
                                             r"found 11"):
            load_dataset(path, **kwargs)
    with pytest.raises(ValueError, match="expected at most 10"):
        load_dataset(path).subsample(num_episodes=11)  # the same bound on a dataset in memory


@pytest.mark.parametrize(
    "lengths, batch_size, subgoal_steps, expected",
    [
        ([6, 6], 10, None, []),  # 10 transitions: one batch without repeats
        ([6, 6], 11, None, ["batch_size=11 is larger than the 10 transitions"]),
        ([6, 4], 2, 5, ["subgoal_steps=5 reaches the end of every episode .*longest has 6 rows, 5 steps.*< 5"]),
        ([6, 4], 2, 4, []),  # row 0 of the first episode still has a subgoal short of its end
        ([2, 2], 4, 1, ["batch_size=4 is larger than the 2", "longest has 2 rows, 1 step\\).*use longer episodes"]),
    ],
)
def test_training_warnings_state_the_numbers(lengths, batch_size, subgoal_steps, expected):
    obs, act, term = make_episodes(np.random.default_rng(1), lengths)
    messages = training_warnings(GoalDataset(obs, act, obs, term), batch_size, subgoal_steps)
    assert len(messages) == len(expected)
    for message, pattern in zip(messages, expected):
        assert re.search(pattern, message), message


@pytest.mark.parametrize("fraction", [0.0, -0.1, 1.5, float("nan"), True, "0.5"])
def test_bad_fraction_fails_before_loading(fraction):
    with pytest.raises(ValueError, match="fraction"):
        load_dataset("/no/such/file.npz", fraction=fraction)


@pytest.mark.parametrize("num_episodes", [0, -2, 2.5, "3"])
def test_bad_num_episodes_fails_before_loading(num_episodes):
    with pytest.raises(ValueError, match="num_episodes"):
        load_dataset("/no/such/file.npz", num_episodes=num_episodes)


# ---------------------------------------------------------------------------------------------------------------
# Bad inputs: each names the field


def _corrupt(name: str, obs, act, term):
    obs, act, term = obs.copy(), act.copy(), term.copy()
    if name == "nan":
        obs[3, 1] = np.nan
    elif name == "inf":
        act[2, 0] = -np.inf
    elif name == "mismatch":
        act = act[:-1]
    elif name == "short_episode":
        term[0] = True
    elif name == "no_final_terminal":
        term[-1] = False
    elif name == "obs_1d":
        obs = obs[:, 0]
    elif name == "act_1d":
        act = act[:, 0]
    elif name == "empty":
        obs, act, term = obs[:0], act[:0], term[:0]
    elif name == "oob":
        act[4, 1] = 1.5
    elif name == "terminals_2":
        term = term.astype(np.int64)
        term[0] = 2
    return obs, act, term


@pytest.mark.parametrize(
    "corruption, match",
    [
        ("nan", "'observations'.*finite.*row 3"),
        ("inf", "'actions'.*finite.*row 2"),
        ("mismatch", "'actions'.*40 rows.*39 rows"),
        ("short_episode", "'terminals'.*at least 2 rows.*episode 0"),
        ("no_final_terminal", "'terminals'.*last row"),
        ("obs_1d", "'observations'.*2-D"),
        ("act_1d", "'actions'.*2-D"),
        ("empty", "'observations'.*at least one row"),
        ("oob", "'actions'.*\\[-1, 1\\].*1.5.*clip_actions=True"),
        ("terminals_2", "'terminals'.*0/1.*2"),
    ],
)
def test_bad_npz_raises_dataset_error(tmp_path, corruption, match):
    arrays = _corrupt(corruption, *make_episodes(np.random.default_rng(5), [10] * 4))
    path = write_ogbench(tmp_path / "bad.npz", *arrays, qpos=np.zeros(1), qvel=np.zeros(1))
    with pytest.raises(DatasetError, match=match) as info:
        load_dataset(path)
    assert "bad.npz" in str(info.value)


def test_missing_npz_key_names_the_file_and_key(tmp_path):
    obs, act, term = make_episodes(np.random.default_rng(6), [3, 3])
    np.savez_compressed(tmp_path / "nokey.npz", observations=obs, terminals=term)
    with pytest.raises(DatasetError, match="nokey.npz.*missing key 'actions'"):
        load_dataset(tmp_path / "nokey.npz")


def test_not_an_npz_archive(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"not a zip archive")
    with pytest.raises(DatasetError, match="junk.npz"):
        load_dataset(tmp_path / "junk.npz")


def test_clip_actions_clips_and_counts(tmp_path):
    obs, act, term = make_episodes(np.random.default_rng(7), [5, 5])
    act[1, 0], act[3, 1], act[6, 0] = 1.7, -3.0, 1.0 + 1e-7
    path = write_ogbench(tmp_path / "oob.npz", obs, act, term)
    with pytest.warns(UserWarning, match="clipped 3 of 20 action entries"):
        ds = load_dataset(path, clip_actions=True)
    assert ds.actions[1, 0] == 1.0 and ds.actions[3, 1] == -1.0 and np.abs(ds.actions).max() <= 1.0
    np.testing.assert_array_equal(ds.actions[act.__abs__() <= 1], act[act.__abs__() <= 1])
    # Float round-off past the bound is clipped without a warning or an error.
    act[1, 0], act[3, 1] = 0.5, 1.0 + 1e-6
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_dataset(write_ogbench(tmp_path / "roundoff.npz", obs, act, term)).actions.max() <= 1.0


def test_unknown_extension_and_missing_path(tmp_path):
    (tmp_path / "data.csv").write_text("1,2,3")
    with pytest.raises(DatasetError, match="extension '.csv'"):
        load_dataset(tmp_path / "data.csv")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_dataset(tmp_path / "missing.npz")
    assert issubclass(FileNotFoundError, OSError)


def test_unknown_kwarg_is_a_type_error(npz_file):
    path, _ = npz_file
    with pytest.raises(TypeError, match="join_contiguous_episodes"):
        load_dataset(path, join_contiguous_episodes=True)
    with pytest.raises(TypeError, match="'bogus'"):
        load_dataset(path, bogus=1)


# ---------------------------------------------------------------------------------------------------------------
# D4RL-style flat HDF5


def write_d4rl(path: Path, obs, act, terminals, timeouts, **extra) -> Path:
    with h5py.File(path, "w") as f:
        f["observations"], f["actions"] = obs, act
        if terminals is not None:
            f["terminals"] = terminals
        if timeouts is not None:
            f["timeouts"] = timeouts
        f["rewards"] = np.zeros(len(obs), np.float32)
        for key, value in extra.items():
            f[key] = value
    return path


def test_d4rl_hdf5_episode_boundaries(tmp_path):
    rng = np.random.default_rng(8)
    n = 20
    obs = rng.normal(size=(n, 4))  # float64, as D4RL stores
    act = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    terminals = np.zeros(n, bool)
    timeouts = np.zeros(n, bool)
    timeouts[[4, 11]] = True
    terminals[7] = True  # the last row (19) is flagged by neither: it still ends an episode
    ds = load_dataset(write_d4rl(tmp_path / "maze2d.hdf5", obs, act, terminals, timeouts))
    np.testing.assert_array_equal(ds.episode_ends, [4, 7, 11, 19])
    np.testing.assert_allclose(ds.observations, obs.astype(np.float32))
    np.testing.assert_array_equal(ds.actions, act)  # every row keeps its own action: no shifting
    assert ds.goals_are_states and ds.observations.dtype == np.float32
    # timeouts alone are enough, as in D4RL antmaze files
    only = load_dataset(write_d4rl(tmp_path / "t.h5", obs, act, None, timeouts.astype(np.float32)))
    np.testing.assert_array_equal(only.episode_ends, [4, 11, 19])


def test_d4rl_hdf5_goals_and_dict_observations(tmp_path):
    rng = np.random.default_rng(9)
    obs = rng.normal(size=(10, 4)).astype(np.float32)
    act = rng.uniform(-1, 1, (10, 2)).astype(np.float32)
    timeouts = np.zeros(10, bool)
    timeouts[4] = True
    achieved = obs[:, :2] + 1
    ds = load_dataset(write_d4rl(tmp_path / "g.hdf5", obs, act, None, timeouts, achieved_goals=achieved))
    np.testing.assert_array_equal(ds.achieved_goals, achieved)
    with pytest.warns(UserWarning, match="goal_indices"):
        ds = load_dataset(write_d4rl(tmp_path / "desired.hdf5", obs, act, None, timeouts, **{"infos/goal": achieved}))
    assert ds.goals_are_states
    with h5py.File(tmp_path / "dict.hdf5", "w") as f:
        f["observations/observation"], f["observations/achieved_goal"] = obs, achieved
        f["actions"], f["timeouts"] = act, timeouts
    ds = load_dataset(tmp_path / "dict.hdf5")
    np.testing.assert_array_equal(ds.observations, obs)
    np.testing.assert_array_equal(ds.achieved_goals, achieved)


def test_d4rl_hdf5_bad_inputs(tmp_path):
    obs = np.zeros((6, 2), np.float32)
    act = np.zeros((6, 2), np.float32)
    flags = np.zeros(6, bool)
    with pytest.raises(DatasetError, match="nokey.hdf5.*missing key 'actions'"):
        with h5py.File(tmp_path / "nokey.hdf5", "w") as f:
            f["observations"], f["terminals"] = obs, flags
        load_dataset(tmp_path / "nokey.hdf5")
    with pytest.raises(DatasetError, match="'terminals' \\(or 'timeouts'\\)"):
        load_dataset(write_d4rl(tmp_path / "noends.hdf5", obs, act, None, None))
    with pytest.raises(DatasetError, match="'actions'.*6 rows.*5 rows"):
        load_dataset(write_d4rl(tmp_path / "short.hdf5", obs, act[:5], flags, flags))
    ones = flags.copy()
    ones[[2, 3]] = True  # row 3 alone is a 1-row episode
    with pytest.raises(DatasetError, match="'terminals'.*at least 2 rows"):
        load_dataset(write_d4rl(tmp_path / "one.hdf5", obs, act, ones, flags))
    with pytest.raises(DatasetError, match="'timeouts'.*shape"):
        load_dataset(write_d4rl(tmp_path / "shape.hdf5", obs, act, flags, flags[:5]))
    (tmp_path / "broken.hdf5").write_bytes(b"garbage")
    with pytest.raises(DatasetError, match="broken.hdf5"):
        load_dataset(tmp_path / "broken.hdf5")
    with pytest.raises(TypeError, match="join_contiguous_episodes"):
        load_dataset(write_d4rl(tmp_path / "ok.hdf5", obs, act, flags, flags), join_contiguous_episodes=True)


# ---------------------------------------------------------------------------------------------------------------
# Built-in names


def test_builtin_names(tmp_path, monkeypatch, npz_file):
    path, (obs, _, _) = npz_file
    calls = []

    def builtin_dataset_path(name, split="train", **kwargs):
        calls.append((name, split, kwargs))
        return str(path)

    # The resolver imports the built-in datasets directly: the fakes replace the names it looks up.
    monkeypatch.setattr(loading, "BUILTIN_DATASETS", ("pointmaze-tiny-navigate-v0",))
    monkeypatch.setattr(loading, "builtin_dataset_path", builtin_dataset_path)
    monkeypatch.chdir(tmp_path)
    ds = load_dataset("pointmaze-tiny-navigate-v0", split="val", goal_indices=[0, 1], size=100)
    assert calls == [("pointmaze-tiny-navigate-v0", "val", {"size": 100})]
    np.testing.assert_array_equal(ds.achieved_goals, obs[:, :2])
    with pytest.raises(FileNotFoundError, match="does not exist.*pointmaze-tiny-navigate-v0"):
        load_dataset("pointmaze-unknown-v0")


def test_bad_source_type():
    with pytest.raises(TypeError, match="source"):
        load_dataset(42)


# ---------------------------------------------------------------------------------------------------------------
# Property-based: malformed arrays always raise DatasetError, well-formed ones always load

CORRUPTIONS = (
    "obs_1d", "obs_3d", "act_1d", "terminals_2d", "nan", "inf", "empty", "mismatch", "no_final_terminal",
    "one_row_episode", "oob", "obs_wrong_dtype",
)


@st.composite
def well_formed(draw):
    lengths = draw(st.lists(st.integers(2, 6), min_size=1, max_size=5))
    obs_dim, act_dim = draw(st.integers(1, 4)), draw(st.integers(1, 3))
    seed = draw(st.integers(0, 2**16))
    dtype = draw(st.sampled_from([np.float32, np.float64]))
    obs, act, term = make_episodes(np.random.default_rng(seed), lengths, obs_dim, act_dim, dtype)
    return obs, act, term, draw(st.integers(0, 2**16))


def malform(kind: str, obs, act, term, seed: int):
    rng = np.random.default_rng(seed)
    obs, act, term = obs.astype(np.float32), act.astype(np.float32), term.copy()
    n = len(term)
    if kind == "obs_1d":
        obs = obs[:, 0]
    elif kind == "obs_3d":
        obs = obs[:, :, None]
    elif kind == "act_1d":
        act = act[:, 0]
    elif kind == "terminals_2d":
        term = term[:, None]
    elif kind in ("nan", "inf"):
        target = obs if rng.random() < 0.5 else act
        target[rng.integers(n), rng.integers(target.shape[1])] = np.nan if kind == "nan" else -np.inf
    elif kind == "empty":
        obs, act, term = obs[:0], act[:0], term[:0]
    elif kind == "mismatch":
        which = rng.integers(3)
        obs, act, term = [x[:-1] if i == which else x for i, x in enumerate((obs, act, term))]
    elif kind == "no_final_terminal":
        term[-1] = False
    elif kind == "one_row_episode":
        at = int(rng.choice(np.concatenate([[0], np.flatnonzero(term) + 1])))  # an episode start
        obs, act = np.insert(obs, at, obs[0], axis=0), np.insert(act, at, act[0], axis=0)
        term = np.insert(term, at, True)
    elif kind == "oob":
        act[rng.integers(n), rng.integers(act.shape[1])] = rng.choice([-1, 1]) * rng.uniform(1.01, 10)
    elif kind == "obs_wrong_dtype":
        obs = obs.astype(np.float64)
    return obs, act, term


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("hypothesis")


@settings(max_examples=50, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(arrays=well_formed(), kind=st.sampled_from(CORRUPTIONS))
def test_property_malformed_arrays_raise(scratch, arrays, kind):
    obs, act, term, seed = arrays
    bad = malform(kind, obs, act, term, seed)
    with pytest.raises(DatasetError):
        GoalDataset(bad[0], bad[1], bad[0], bad[2])
    if kind == "obs_wrong_dtype":
        return  # the loader casts float64 on purpose
    path = scratch / "bad.npz"
    np.savez_compressed(path, observations=bad[0], actions=bad[1], terminals=bad[2])
    with pytest.raises(DatasetError):
        load_dataset(path)


@settings(max_examples=50, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(arrays=well_formed(), fraction=st.floats(0.01, 1.0))
def test_property_well_formed_arrays_load(scratch, arrays, fraction):
    obs, act, term, seed = arrays
    path = scratch / "good.npz"
    write_ogbench(path, obs, act, term.astype(np.uint8) if seed % 2 else term)
    ds = load_dataset(path)
    np.testing.assert_array_equal(ds.observations, obs.astype(np.float32))
    np.testing.assert_array_equal(ds.actions, act.astype(np.float32))
    np.testing.assert_array_equal(ds.terminals, term)
    part = load_dataset(path, fraction=fraction, seed=seed)
    assert part.num_episodes == max(1, round(fraction * ds.num_episodes))
