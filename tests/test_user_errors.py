"""Every user mistake is caught before work starts: one table row per bad input, each naming the exception (or the
warning) and a fragment of its message, which must name the thing, the expected and the found value.

Rows cover the Python API (construction, ``set_dataset``, ``dataset_kwargs``, export), the three dataset formats
(tiny files written in ``tmp_path``), ``load`` and ``predict`` on its three paths (the NumPy pass of deterministic
CPU predict, PyTorch's, and an exported file run by the NumPy runtime)."""

from __future__ import annotations

import json
import shutil
import sys
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple
from unittest import mock

import h5py
import numpy as np
import pytest

from sb3_nfhiql import GCBC, NFHIQL, DatasetError, load_dataset
from sb3_nfhiql.common.checkpoints.save_util import MANIFEST_NAME
from sb3_nfhiql.common.data.dataset import GoalDataset
from sb3_nfhiql.common.data.episodes import DatasetWarning
from sb3_nfhiql.common.utils import CheckpointError
from sb3_nfhiql.deploy import NumpyPolicy, export_numpy

from conftest import point_dataset, small_algo_model


class Row(NamedTuple):
    """One bad input: ``call(ctx)`` must raise (or warn with) ``expected``, with ``match`` found in the message."""

    name: str
    call: Callable[[Any], Any]
    expected: type
    match: str


# ---- tiny files of each format --------------------------------------------------------------------------------
def write_npz(path: Path, ds: GoalDataset, terminals: np.ndarray | None = None) -> Path:
    term = ds.terminals if terminals is None else terminals
    np.savez(path, observations=ds.observations, actions=ds.actions, terminals=term)
    return path


def write_d4rl(path: Path, ds: GoalDataset, **flags: np.ndarray) -> Path:
    with h5py.File(path, "w") as f:
        f["observations"], f["actions"] = ds.observations, ds.actions
        for key, value in (flags or {"terminals": ds.terminals}).items():
            f[key] = value
    return path


def write_minari(directory: Path, ds: GoalDataset, episodes: list[tuple[int, int]] | None = None) -> Path:
    """Minari's layout: per episode, T + 1 observations and the T actions taken between them."""
    (directory / "data").mkdir(parents=True)
    spans = list(zip(ds.episode_starts, ds.episode_ends)) if episodes is None else episodes
    with h5py.File(directory / "data" / "main_data.hdf5", "w") as f:
        for k, (start, end) in enumerate(spans):
            f[f"episode_{k}/observations"] = ds.observations[start : end + 1]
            f[f"episode_{k}/actions"] = ds.actions[start:end]
    (directory / "data" / "metadata.json").write_text(json.dumps({"dataset_id": "toy/point-v0", "data_format": "hdf5"}))
    return directory


def read_minari(path: Path, **kwargs: Any) -> GoalDataset:
    """``load_dataset(path)`` with the h5py reader, whether or not the minari package is installed (minari needs
    spaces in the metadata that hand-written files lack: see ``test_minari_metadata_without_spaces``)."""
    with mock.patch.dict(sys.modules, {"minari": None}):
        return load_dataset(path, **kwargs)


class Context:
    """What the rows act on: a 4-episode dataset, its files, small models and saved zips (built once per module)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.ds = point_dataset(num_episodes=4, length=12, seed=3)  # 44 transitions, 11 steps per episode
        no_end = np.zeros(self.ds.num_rows, bool)
        self.npz = write_npz(root / "point.npz", self.ds)
        self.npz_no_end = write_npz(root / "no_end.npz", self.ds, no_end)
        self.d4rl = write_d4rl(root / "point.hdf5", self.ds)
        self.d4rl_no_end = write_d4rl(root / "no_end.hdf5", self.ds, terminals=no_end)
        self.d4rl_no_flag = write_d4rl(root / "no_flag.hdf5", self.ds, terminals=no_end, timeouts=no_end)
        self.minari = write_minari(root / "minari", self.ds)
        self.minari_empty = write_minari(root / "minari_empty", self.ds, episodes=[])
        self.minari_zero_step = write_minari(root / "minari_zero", self.ds, episodes=[(0, 5), (6, 6)])
        self.model = _model(self)
        self.flat = small_algo_model(GCBC, self.ds, batch_size=8)
        self.zip = root / "nfhiql.zip"
        self.model.save(self.zip)
        self.truncated = root / "truncated.zip"
        self.truncated.write_bytes(self.zip.read_bytes()[: self.zip.stat().st_size // 2])
        self.no_manifest = root / "old.zip"  # as sb3-nfhiql 0.3.0 wrote them
        with zipfile.ZipFile(self.zip) as zin, zipfile.ZipFile(self.no_manifest, "w") as zout:
            for item in zin.infolist():
                if item.filename != MANIFEST_NAME:
                    zout.writestr(item, zin.read(item.filename))
        import stable_baselines3

        self.ppo = stable_baselines3.PPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=64, device="cpu")
        self.ppo_zip = root / "ppo.zip"
        self.ppo.save(self.ppo_zip)


@pytest.fixture(scope="module")
def ctx(tmp_path_factory) -> Context:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # SB3's PPO on the CPU, minari metadata: not what these tests check
        return Context(tmp_path_factory.mktemp("user_errors"))


def _model(ctx: Context, **kwargs: Any) -> Any:
    """A small NFHIQL on the context's dataset: batch 8, subgoals 5 steps ahead (both fit the data) unless given."""
    return small_algo_model(NFHIQL, ctx.ds, **{"batch_size": 8, "subgoal_steps": 5, **kwargs})


# ---- the Python API, datasets and load ------------------------------------------------------------------------
ROWS = [
    # Degenerate data: no episode end anywhere is an error in every flat format (Minari episodes end by layout).
    Row("npz_without_episode_end", lambda c: load_dataset(c.npz_no_end), DatasetError,
        r"no_end\.npz: dataset field 'terminals': expected True on the last row of each episode, found no episode end"),
    Row("d4rl_without_episode_end", lambda c: load_dataset(c.d4rl_no_end), DatasetError,
        r"no_end\.hdf5: dataset field 'terminals': expected True .*found no episode end in its 48 rows.*timeouts"),
    Row("d4rl_without_any_flag", lambda c: load_dataset(c.d4rl_no_flag), DatasetError,
        r"fields 'terminals' and 'timeouts': expected True .*no episode end"),
    Row("minari_without_episodes", lambda c: read_minari(c.minari_empty), DatasetError,
        r"expected at least one episode, found an empty dataset"),
    Row("minari_episode_of_zero_steps", lambda c: read_minari(c.minari_zero_step), DatasetError,
        r"episode 1: field 'actions': expected episodes of at least 1 step \(2 rows\), found 0 steps"),
    # More episodes than the source holds: an error naming both counts, whatever the source.
    Row("num_episodes_above_npz", lambda c: load_dataset(c.npz, num_episodes=9), ValueError,
        r"num_episodes: expected at most 4 \(the episodes of point\), found 9"),
    Row("num_episodes_above_d4rl", lambda c: load_dataset(c.d4rl, num_episodes=5, fraction=0.5), ValueError,
        r"num_episodes: expected at most 4 .*found 5"),
    Row("num_episodes_above_minari", lambda c: read_minari(c.minari, num_episodes=7), ValueError,
        r"num_episodes: expected at most 4 \(the episodes of toy/point-v0\), found 7"),
    Row("num_episodes_above_in_dataset_kwargs",
        lambda c: small_algo_model(GCBC, c.npz, batch_size=8, dataset_kwargs={"num_episodes": 6}), ValueError,
        r"num_episodes: expected at most 4 \(the episodes of point\), found 6"),
    Row("num_episodes_above_loaded", lambda c: c.ds.subsample(num_episodes=5), ValueError,
        r"num_episodes: expected at most 4 .*found 5"),
    # Valid data, degenerate for the model: a warning with the numbers.
    Row("batch_larger_than_data", lambda c: _model(c, batch_size=64), DatasetWarning,
        r"batch_size=64 is larger than the 44 transitions of 'point' \(4 episodes\)"),
    Row("batch_larger_than_new_data", lambda c: _model(c, batch_size=16).set_dataset(c.ds.subsample(num_episodes=1)),
        DatasetWarning, r"batch_size=16 is larger than the 11 transitions"),
    Row("subgoal_past_every_episode_end", lambda c: _model(c, subgoal_steps=11), DatasetWarning,
        r"subgoal_steps=11 reaches the end of every episode .*longest has 12 rows, 11 steps"),
    # Arguments never dropped silently.
    Row("format_option_on_loaded_dataset", lambda c: _model(c, dataset_kwargs={"goal_indices": [0]}), TypeError,
        r"dataset_kwargs: 'goal_indices' cannot be applied to an already loaded GoalDataset.*fraction, num_episodes"),
    Row("val_split_of_loaded_dataset", lambda c: _model(c, dataset_kwargs={"split": "val"}), ValueError,
        r"dataset_kwargs: split='val' needs a file or a dataset name"),
    Row("set_dataset_option_on_loaded", lambda c: c.flat.set_dataset(c.ds, clip_actions=True), TypeError,
        r"'clip_actions' cannot be applied to an already loaded GoalDataset"),
    Row("dataset_kwargs_not_a_dict", lambda c: _model(c, dataset_kwargs=["fraction", 0.5]), TypeError,
        r"dataset_kwargs: expected a dict of load_dataset arguments, found list"),
    Row("dataset_of_wrong_type", lambda c: NFHIQL(dataset=c.ds.observations), TypeError,
        r"dataset: expected a GoalDataset, a path or a dataset name, found ndarray"),
    Row("neither_dataset_nor_env", lambda c: NFHIQL("MultiInputPolicy", None, dataset=None), ValueError,
        r"NFHIQL: expected a dataset \(dataset=.*or an env \(env=\).*found dataset=None and env=None"),
    # Export of what has no NumPy pass.
    Row("export_foreign_model", lambda c: export_numpy(c.ppo, c.root / "ppo_policy.npz"), ValueError,
        r"model: expected a model of an sb3_nfhiql algorithm .*found PPO with a ActorCriticPolicy policy"
        r".*not a policy of"),
    Row("export_best_of_n_head",
        lambda c: export_numpy(_model(c, policy_kwargs=dict(low_actor_kwargs=dict(
            n_couplings=2, hidden=(32, 32), deterministic_strategy="best_of_n"))), c.root / "best.npz"),
        ValueError, r"cannot be exported to NumPy: no NumPy pass for low_actor .*best_of_n"),
    # load
    Row("load_with_wrong_class", lambda c: GCBC.load(c.zip), CheckpointError,
        r"holds a NFHIQL model; load it with NFHIQL\.load, not GCBC\.load"),
    Row("load_foreign_sb3_zip", lambda c: NFHIQL.load(c.ppo_zip), CheckpointError,
        r"ppo\.zip'?: this zip has no sb3-nfhiql manifest"),
    Row("load_foreign_sb3_zip_with_pickle", lambda c: NFHIQL.load(c.ppo_zip, allow_pickle=True), CheckpointError,
        r"holds a model of another library .*stable_baselines3"),
    Row("load_truncated_zip", lambda c: NFHIQL.load(c.truncated), CheckpointError,
        # Cut in half, the file may still hold the torch archive of one of its members: either message names it.
        r"truncated\.zip'?: expected an SB3 model zip(, found a truncated or corrupted file| with 'data')"),
    Row("load_missing_file", lambda c: NFHIQL.load(c.root / "missing.zip"), FileNotFoundError,
        r"path: expected an existing model zip, found no file at .*missing\.zip"),
    Row("load_zip_without_manifest", lambda c: NFHIQL.load(c.no_manifest), CheckpointError,
        r"old\.zip'?: this zip has no sb3-nfhiql manifest .*allow_pickle=True"),
    Row("load_npz_export_as_model", lambda c: NFHIQL.load(export_numpy(c.model, c.root / "export.npz")),
        CheckpointError, r"expected an SB3 model zip with 'data' and 'policy\.pth'"),
    Row("numpy_policy_from_model_zip", lambda c: NumpyPolicy(c.zip), ValueError,
        r"not an exported policy"),
]


def check(row: Row, ctx: Context) -> None:
    """``row.call(ctx)`` raises, or warns with, ``row.expected`` and ``row.match``."""
    if issubclass(row.expected, Warning):
        with pytest.warns(row.expected, match=row.match):
            row.call(ctx)
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # allow_pickle's own warning; the error is what counts
            with pytest.raises(row.expected, match=row.match):
                row.call(ctx)


@pytest.mark.parametrize("row", ROWS, ids=[row.name for row in ROWS])
def test_bad_input_is_refused_with_a_clear_message(row: Row, ctx: Context) -> None:
    check(row, ctx)


def test_minari_metadata_without_spaces_never_builds_its_env(ctx: Context, tmp_path, monkeypatch) -> None:
    """Given metadata without spaces, minari builds the env its ``env_spec`` names (``gym.make`` imports and calls
    any ``module:callable``): such a folder is read with h5py, and the callable never runs."""
    pytest.importorskip("minari")
    marker = tmp_path / "ran"
    (tmp_path / "hostile_env.py").write_text(
        f"import pathlib\ndef make(**kwargs):\n    pathlib.Path({str(marker)!r}).write_text('code ran')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    folder = tmp_path / "hostile"
    shutil.copytree(ctx.minari, folder)
    metadata_path = folder / "data" / "metadata.json"
    metadata = json.loads(metadata_path.read_text())
    spec = {"id": "Hostile-v0", "entry_point": "hostile_env:make", "reward_threshold": None, "nondeterministic": False,
            "max_episode_steps": None, "order_enforce": True, "disable_env_checker": True, "kwargs": {},
            "additional_wrappers": [], "vector_entry_point": None}
    metadata_path.write_text(json.dumps({**metadata, "env_spec": json.dumps(spec)}))
    ds = load_dataset(folder)
    assert not marker.exists()
    assert ds.num_rows == read_minari(ctx.minari).num_rows
    metadata_path.write_text(json.dumps({**metadata, "env_spec": json.dumps(spec), "data_format": "arrow"}))
    refusal = (r"metadata 'data_format': expected 'hdf5' \(read without minari\), found 'arrow'; minari reads it only "
               r"with 'observation_space' and 'action_space'")
    with pytest.raises(DatasetError, match=refusal):
        load_dataset(folder)
    assert not marker.exists()


def test_refusals_come_before_any_work(ctx: Context) -> None:
    """A refused export writes no file; a warned-about model still trains (sampling is with replacement)."""
    with pytest.raises(ValueError):
        export_numpy(ctx.ppo, ctx.root / "never.npz")
    assert not list(ctx.root.glob("never*"))
    with pytest.warns(DatasetWarning):
        model = _model(ctx, batch_size=64)
    assert model.learn(1).num_timesteps == 1


def test_dataset_kwargs_next_to_a_loaded_dataset_are_applied(ctx: Context) -> None:
    """What can be applied to data in memory is, exactly as load_dataset would (no silent drop)."""
    model = small_algo_model(GCBC, ctx.ds, batch_size=8, dataset_kwargs={"fraction": 0.5, "seed": 2})
    expected = load_dataset(ctx.ds, fraction=0.5, seed=2)
    assert model.dataset.num_episodes == 2
    np.testing.assert_array_equal(model.dataset.observations, expected.observations)
    assert small_algo_model(GCBC, ctx.ds, batch_size=8, dataset_kwargs={"num_episodes": 3}).dataset.num_episodes == 3
    model.set_dataset(ctx.ds, num_episodes=1)
    assert model.dataset.num_episodes == 1 and model.sampler.dataset is model.dataset
    model.set_dataset(ctx.ds)  # a dataset in memory without options is taken as it is
    assert model.dataset is ctx.ds


# ---- predict -----------------------------------------------------------------------------------------------
ONE = np.zeros(2, np.float32)
TWO = np.zeros((2, 2), np.float32)


def obs(observation: Any = TWO, desired_goal: Any = TWO) -> dict[str, Any]:
    return {"observation": observation, "desired_goal": desired_goal}


def with_value(x: np.ndarray, index: tuple[int, ...], value: float) -> np.ndarray:
    x = x.copy()
    x[index] = value
    return x


def state_of(policy: Any, edit: Callable[[tuple], Any]) -> Any:
    """A state ``policy`` returned for two envs, edited."""
    return edit(policy.predict(obs(), deterministic=True)[1])


class PredictRow(NamedTuple):
    """``predict(*args(policy), deterministic=True)`` must raise ``expected`` matching ``match``; ``hierarchical``:
    the row is about the hierarchical state (a flat policy returns ``state`` unchanged)."""

    name: str
    args: Callable[[Any], tuple]
    expected: type
    match: str
    hierarchical: bool = False


PREDICT_ROWS = [
    PredictRow("nan_observation", lambda p: (obs(with_value(ONE, (1,), np.nan), ONE),), ValueError,
               r"observation\['observation'\]: expected finite values, found nan at index 1"),
    PredictRow("inf_goal_in_row_1", lambda p: (obs(TWO, with_value(TWO, (1, 0), -np.inf)),), ValueError,
               r"observation\['desired_goal'\]: expected finite values, found -inf in row 1 \(env 1\), column 0"),
    PredictRow("reset_tuple_as_observation", lambda p: ((obs(ONE, ONE), {}),), ValueError,
               r"observation: expected a dict .*found a tuple \(obs, info\).*obs, _ = env\.reset\(\)"),
    PredictRow("text_observation", lambda p: (obs(np.array(["a", "b"]), ONE),), ValueError,
               r"observation\['observation'\]: expected an array of real numbers, found ndarray"),
    PredictRow("episode_start_too_long", lambda p: (obs(), None, np.ones(3, bool)), ValueError,
               r"episode_start: expected one entry per env \(2, the observation's rows\), found 3"),
    PredictRow("episode_start_for_one_env", lambda p: (obs(), None, np.array([True])), ValueError,
               r"episode_start: expected one entry per env \(2.*found 1"),
    PredictRow("state_of_wrong_type", lambda p: (obs(), "state"), TypeError,
               r"state: expected None or the \(subgoal, steps held, goal planned for\) tuple .*found str", True),
    PredictRow("state_of_two_parts", lambda p: (obs(), state_of(p, lambda s: s[:2])), TypeError,
               r"state: expected None or the .*found a tuple of 2 items", True),
    PredictRow("state_for_other_envs", lambda p: (obs(), state_of(p, lambda s: tuple(x[:1] for x in s))), ValueError,
               r"state\[0\] \(subgoal\): expected shape \(2, \d+\) \(one row per env of this call\), found \(1, \d+\)",
               True),
    PredictRow("state_subgoal_too_wide", lambda p: (obs(), state_of(p, lambda s: (s[0][:, :1], *s[1:]))), ValueError,
               r"state\[0\] \(subgoal\): expected shape \(2, \d+\) .*found \(2, 1\)", True),
    PredictRow("state_held_as_floats", lambda p: (obs(), state_of(p, lambda s: (s[0], s[1] * 1.0, s[2]))), TypeError,
               r"state\[1\] \(steps held\): expected an integer dtype, found float64", True),
    PredictRow("state_goal_as_list", lambda p: (obs(), state_of(p, lambda s: (s[0], s[1], s[2].tolist()))), TypeError,
               r"state\[2\] \(goal planned for\): expected a NumPy array from predict, found list", True),
]
PATHS = ("numpy", "torch", "export")


@pytest.fixture(scope="module")
def policies(ctx: Context, tmp_path_factory) -> dict[tuple[str, str], Any]:
    """Each model on each predict path: the NumPy pass, PyTorch's, an exported file."""
    root = tmp_path_factory.mktemp("exports")
    out = {}
    for kind, model in (("hierarchical", ctx.model), ("flat", ctx.flat)):
        out[kind, "export"] = NumpyPolicy(export_numpy(model, root / f"{kind}.npz"))
        out[kind, "model"] = model
    return out


PREDICT_CASES = [
    pytest.param(row, kind, path, id=f"{row.name}-{kind}-{path}")
    for row in PREDICT_ROWS
    for kind in ("hierarchical", "flat")
    for path in PATHS
    if kind == "hierarchical" or not row.hierarchical
]


@pytest.mark.parametrize("row, kind, path", PREDICT_CASES)
def test_bad_predict_input_is_refused_on_every_path(row: PredictRow, kind: str, path: str, policies) -> None:
    if path == "export":
        policy = policies[kind, "export"]
    else:
        model = policies[kind, "model"]
        model.policy.numpy_predict = path == "numpy"
        policy = model
    try:
        args = row.args(policy)
        with pytest.raises(row.expected, match=row.match):
            policy.predict(*args, deterministic=True)
    finally:
        if path != "export":
            model.policy.numpy_predict = True


def test_good_predict_input_still_passes(policies) -> None:
    """The checks refuse nothing predict returned or SB3 passes: scalar episode_start for one env, float64 input,
    the state of the previous call, and a state of a single env."""
    for kind in ("hierarchical", "flat"):
        for policy in (policies[kind, "model"], policies[kind, "export"]):
            _, state = policy.predict(obs(TWO.astype(np.float64)), deterministic=True)
            policy.predict(obs(), state, np.array([True, False]), deterministic=True)
            _, one = policy.predict(obs(ONE, ONE), None, True, deterministic=True)
            policy.predict(obs(ONE, ONE), one, np.array([False]), deterministic=True)
