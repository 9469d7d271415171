"""The format registry: the right reader for each kind of file, clear refusals, and a new format in one line."""

from __future__ import annotations

import ast
import json
import re
import sys
import types
from pathlib import Path

import h5py
import numpy as np
import pytest

from sb3_nfhiql import formats
from sb3_nfhiql.common.data.dataset import READER_KWARGS, DatasetError, GoalDataset
from sb3_nfhiql.datasets import load_dataset
from sb3_nfhiql.formats import d4rl, find_format, minari, npz, read_path, save_npz
from sb3_nfhiql.formats.conversion import build

from conftest import point_dataset

KNOWN = ("OGBench .npz", "Minari", "D4RL-style HDF5")


@pytest.fixture
def dataset() -> GoalDataset:
    return point_dataset(num_episodes=4, length=6, seed=3)


@pytest.fixture
def no_minari(monkeypatch):
    """Hand-written Minari files are read with h5py, whether or not the minari package is installed."""
    monkeypatch.setitem(sys.modules, "minari", None)


def write_d4rl(dataset: GoalDataset, path: Path) -> Path:
    """The D4RL format's own example writer, at ``path``."""
    return d4rl.write_example(dataset, path.parent).rename(path)


def write_minari_main_data(dataset: GoalDataset, path: Path) -> Path:
    """Minari's ``main_data.hdf5`` alone (no metadata beside it), from the format's own example writer."""
    folder = minari.write_example(dataset, path.parent / ".example")
    return (folder / "data" / "main_data.hdf5").rename(path)


def write_minari_dir(dataset: GoalDataset, directory: Path, dataset_id: str = "toy/point-v0") -> Path:
    """The Minari format's own example writer, as the folder ``directory``."""
    return minari.write_example(dataset, directory.parent, dataset_id).rename(directory)


def assert_same_rows(ds: GoalDataset, expected: GoalDataset, *, minari_layout: bool = False) -> None:
    np.testing.assert_array_equal(ds.observations, expected.observations)
    np.testing.assert_array_equal(ds.terminals, expected.terminals)
    assert ds.goals_are_states
    if minari_layout:  # the last row of each episode gets a zero action
        last = expected.terminals
        np.testing.assert_array_equal(ds.actions[~last], expected.actions[~last])
        np.testing.assert_array_equal(ds.actions[last], 0.0)
    else:
        np.testing.assert_array_equal(ds.actions, expected.actions)


# ---------------------------------------------------------------------------------------------------------------
# The contract every registered format keeps: its own example file is claimed by it and read back row for row


@pytest.mark.parametrize("fmt", formats.FORMATS, ids=lambda fmt: fmt.NAME)
def test_every_format_reads_its_own_example(fmt, dataset, tmp_path, no_minari):
    path = fmt.write_example(dataset, tmp_path)
    assert find_format(path) is fmt, "the registry must hand a format's file to that format"
    ds = load_dataset(path)
    np.testing.assert_array_equal(ds.observations, dataset.observations)
    np.testing.assert_array_equal(ds.terminals, dataset.terminals)
    inside = ~dataset.terminals  # an episode's last action is never a target (zero where the format has none)
    np.testing.assert_array_equal(ds.actions[inside], dataset.actions[inside])
    assert ds.goals_are_states and ds.num_episodes == dataset.num_episodes
    assert load_dataset(path, goal_indices=[1]).goal_dim == 1  # the shared reader arguments work for every format
    with pytest.raises(TypeError, match=f"'no_such_option' for a source in {fmt.NAME} format"):
        load_dataset(path, no_such_option=1)


# ---------------------------------------------------------------------------------------------------------------
# The registry picks the reader


def test_registry_order_and_interface():
    assert formats.FORMATS == (npz, minari, d4rl)
    assert tuple(fmt.NAME for fmt in formats.FORMATS) == KNOWN
    for fmt in formats.FORMATS:
        assert set(READER_KWARGS) <= set(fmt.KWARGS)
        assert callable(fmt.can_read) and callable(fmt.read)
    assert minari.KWARGS == (*READER_KWARGS, "join_contiguous_episodes")


def test_npz_is_read_by_the_npz_reader(dataset, tmp_path):
    path = save_npz(dataset, tmp_path / "point.npz")
    assert find_format(path) is npz
    assert_same_rows(read_path(path), dataset)
    assert_same_rows(load_dataset(path), dataset)


def test_flat_hdf5_is_read_by_the_d4rl_reader(dataset, tmp_path):
    for name in ("point.hdf5", "point.h5"):
        path = write_d4rl(dataset, tmp_path / name)
        assert find_format(path) is d4rl
        assert_same_rows(read_path(path), dataset)
        assert_same_rows(load_dataset(path), dataset)


def test_minari_directory_is_read_by_the_minari_reader(dataset, tmp_path, no_minari):
    directory = write_minari_dir(dataset, tmp_path / "point-v0")
    for path in (directory, directory / "data", directory / "data" / "main_data.hdf5"):
        assert find_format(path) is minari
        ds = read_path(path)
        assert_same_rows(ds, dataset, minari_layout=True)
        assert ds.name == "toy/point-v0"  # from the metadata
    assert_same_rows(load_dataset(directory), dataset, minari_layout=True)


def test_bare_minari_main_data_is_read_by_the_minari_reader(dataset, tmp_path, monkeypatch):
    path = write_minari_main_data(dataset, tmp_path / "main_data.hdf5")  # no metadata.json beside it
    assert find_format(path) is minari
    ds = load_dataset(path)
    assert_same_rows(ds, dataset, minari_layout=True)
    assert ds.name == "main_data"
    # First match wins: with D4RL first, the D4RL reader claims the file (and finds no flat arrays in it).
    monkeypatch.setattr(formats, "FORMATS", (npz, d4rl, minari))
    assert find_format(path) is d4rl
    with pytest.raises(DatasetError, match="missing key 'observations'"):
        load_dataset(path)


def test_unreadable_hdf5_is_left_to_the_d4rl_reader(tmp_path):
    path = tmp_path / "broken.hdf5"
    path.write_bytes(b"not an HDF5 file")
    assert not minari.can_read(path)
    assert find_format(path) is d4rl
    with pytest.raises(DatasetError, match="broken.hdf5.*expected a readable HDF5 file"):
        load_dataset(path)


# ---------------------------------------------------------------------------------------------------------------
# Refusals


@pytest.mark.parametrize("name, found", [("data.csv", "unknown extension '.csv'"), ("data", "no extension")])
def test_unreadable_path_lists_the_known_formats(tmp_path, name, found):
    path = tmp_path / name
    path.write_text("1,2,3")
    for call in (find_format, load_dataset):
        with pytest.raises(DatasetError) as info:
            call(path)
        message = str(info.value)
        assert str(path) in message and found in message
        assert f"known formats ({', '.join(KNOWN)})" in message


def test_reader_kwarg_of_another_format_is_refused(dataset, tmp_path, no_minari):
    npz_path = save_npz(dataset, tmp_path / "point.npz")
    h5_path = write_d4rl(dataset, tmp_path / "point.hdf5")
    for path, name in ((npz_path, "OGBench .npz"), (h5_path, "D4RL-style HDF5")):
        expected = (
            f"load_dataset got unexpected keyword argument 'join_contiguous_episodes' for a source in {name} format "
            "(accepted: goal_indices, clip_actions)"
        )
        for call in (read_path, load_dataset):
            with pytest.raises(TypeError) as info:
                call(path, join_contiguous_episodes=True)
            assert str(info.value) == expected
    # The format it belongs to takes it.
    directory = write_minari_dir(dataset, tmp_path / "point-v0")
    assert read_path(directory, join_contiguous_episodes=True).num_episodes == dataset.num_episodes
    with pytest.raises(TypeError, match="'timeouts' for a source in Minari format .*join_contiguous_episodes"):
        load_dataset(directory, timeouts=True)


# ---------------------------------------------------------------------------------------------------------------
# A new format: one module and one registry entry


def toy_csv_format() -> types.ModuleType:
    """A format module as a user would write it: rows ``obs..., act..., terminal`` in a headerless CSV file."""
    module = types.ModuleType("toy_csv")
    module.NAME = "toy CSV"
    module.KWARGS = (*READER_KWARGS, "obs_dim")

    def can_read(path: Path) -> bool:
        return path.suffix == ".csv" and path.is_file()

    def read(path: Path, split: str = "train", *, obs_dim: int = 2, **options) -> GoalDataset:
        if split != "train":
            raise ValueError("toy CSV files have no validation split")
        table = np.loadtxt(path, delimiter=",", ndmin=2)
        obs, act, term = table[:, :obs_dim], table[:, obs_dim:-1], table[:, -1]
        return build(str(path), path.stem, obs, act, term, None, **options)

    module.can_read, module.read = can_read, read
    return module


def write_csv(dataset: GoalDataset, path: Path) -> Path:
    table = np.column_stack([dataset.observations, dataset.actions, dataset.terminals.astype(np.float32)])
    np.savetxt(path, table, delimiter=",")
    return path


def test_a_format_appended_to_the_registry_is_found_by_load_dataset(dataset, tmp_path, monkeypatch):
    path = write_csv(dataset, tmp_path / "point.csv")
    with pytest.raises(DatasetError, match="unknown extension '.csv'"):
        load_dataset(path)
    toy = toy_csv_format()
    monkeypatch.setattr(formats, "FORMATS", (*formats.FORMATS, toy))
    assert find_format(path) is toy
    ds = load_dataset(path, obs_dim=2)
    assert_same_rows(ds, dataset)
    assert ds.name == "point"
    # The resolver's options apply as to any format: reader kwargs, subsampling, the goal space.
    assert load_dataset(path, fraction=0.5, seed=1).num_episodes == 2
    np.testing.assert_array_equal(load_dataset(path, goal_indices=[1]).achieved_goals, dataset.observations[:, [1]])
    with pytest.raises(TypeError, match="'join_contiguous_episodes' for a source in toy CSV format"):
        load_dataset(path, join_contiguous_episodes=True)
    other = tmp_path / "point.txt"
    other.write_text("")
    with pytest.raises(DatasetError, match="known formats \\(OGBench .npz, Minari, D4RL-style HDF5, toy CSV\\)"):
        load_dataset(other)


# ---------------------------------------------------------------------------------------------------------------
# Layering


def test_formats_import_only_common():
    """``sb3_nfhiql.formats`` (and the conversion in ``common/data/dataset.py``) import nothing above ``common``."""
    package = Path(formats.__file__).parent
    files = [*sorted(package.glob("*.py")), package.parent / "common" / "data" / "dataset.py"]
    for file in files:
        in_common = "common" in file.parts
        allowed = ("sb3_nfhiql.common",) if in_common else ("sb3_nfhiql.common", "sb3_nfhiql.formats")
        for node in ast.walk(ast.parse(file.read_text())):
            if isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            elif isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                continue
            for name in names:
                if name == "sb3_nfhiql" or name.startswith("sb3_nfhiql."):
                    assert name.startswith(allowed), f"{file.name} imports {name}"


def _d4rl_with(path: Path, dataset: GoalDataset, observations) -> Path:
    """A D4RL file whose ``observations`` is what ``observations(file)`` makes of it (a hostile node)."""
    with h5py.File(path, "w") as f:
        observations(f)
        f["actions"], f["terminals"] = dataset.actions, dataset.terminals
    return path


def test_hdf5_that_points_elsewhere_or_declares_unwritten_data_is_refused(dataset, tmp_path) -> None:
    """External links, external storage and virtual datasets bring other files' data into the training set; a
    dataset declared but never written asks for its whole size in fill values (2 kB file, 15 GiB): each refused on
    its metadata, before it is read."""
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["secret"] = dataset.observations
    raw = tmp_path / "raw.bin"
    raw.write_bytes(dataset.observations.tobytes())
    rows, width = dataset.observations.shape
    cases = {
        "external link": (lambda f: f.__setitem__("observations", h5py.ExternalLink(str(other), "/secret")),
                          "found an external link to"),
        "external storage": (lambda f: f.create_dataset("observations", shape=(rows, width), dtype="f4",
                                                        external=[(str(raw), 0, raw.stat().st_size)]),
                             "found external storage"),
        "virtual": (lambda f: f.create_virtual_dataset("observations", _virtual_layout(other, rows, width)),
                    "found a virtual dataset"),
        "declared, never written": (lambda f: f.create_dataset("observations", shape=(10**9, 4), dtype="f4"),
                                    "found 0 written (a dataset declared but never written)"),
        "too large": (lambda f: f.create_dataset("observations", shape=(10**10, 4), dtype="f4"),
                      "bytes (SB3_NFHIQL_MAX_ARCHIVE_BYTES raises the bound), found 160000000000 declared"),
        "strings": (lambda f: f.create_dataset("observations", data=np.array(["a"] * rows, dtype=object),
                                               dtype=h5py.string_dtype()), "expected a numeric array"),
    }
    for name, (make, message) in cases.items():
        path = _d4rl_with(tmp_path / f"{name}.h5", dataset, make)
        assert path.stat().st_size < 100_000, name
        with pytest.raises(DatasetError, match=rf"dataset field 'observations': .*{re.escape(message)}"):
            load_dataset(path)
    assert load_dataset(write_d4rl(dataset, tmp_path / "plain.h5")).num_rows == dataset.num_rows


def _virtual_layout(source: Path, rows: int, width: int):
    layout = h5py.VirtualLayout(shape=(rows, width), dtype="f4")
    layout[:] = h5py.VirtualSource(str(source), "secret", shape=(rows, width))
    return layout


def test_minari_episode_linking_to_another_file_is_refused(dataset, tmp_path, no_minari) -> None:
    directory = write_minari_dir(dataset, tmp_path / "ds")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["obs"] = dataset.observations[:3]
    with h5py.File(directory / "data" / "main_data.hdf5", "a") as f:
        del f["episode_0/observations"]
        f["episode_0/observations"] = h5py.ExternalLink(str(other), "/obs")
    with pytest.raises(DatasetError, match=r"episode 0: dataset field 'observations': expected data of this file, "
                                           r"found an external link"):
        load_dataset(directory)


def _with_spaces(directory: Path, observation_space: dict) -> Path:
    """A Minari folder whose metadata states its spaces (so that minari, when installed, would read it)."""
    path = directory / "data" / "metadata.json"
    metadata = json.loads(path.read_text())
    box = {"type": "Box", "dtype": "float32", "shape": [2], "low": [-1.0, -1.0], "high": [1.0, 1.0]}
    metadata.update(observation_space=json.dumps(observation_space), action_space=json.dumps(box))
    path.write_text(json.dumps(metadata))
    return directory


@pytest.mark.parametrize(("space", "message"), [
    ({"type": "Dict", "subspaces": {"pixels": {"type": "Box", "dtype": "uint8", "shape": [64, 64, 3]}}},
     r"at pixels, found a Box of shape \[64, 64, 3\]; image observations are not supported"),
    ({"type": "Discrete", "n": 4}, "at the top, found a 'Discrete' space"),
    ({"type": "Box", "dtype": "float32", "shape": [10**6]}, "at most 100000 observation columns"),
])
def test_minari_image_observations_are_refused_before_any_read(dataset, tmp_path, space, message) -> None:
    """An image space is refused from metadata.json alone: nothing of main_data.hdf5 is read (it would be read
    whole, gigabytes from a small well-compressed file, before the conversion refused it)."""
    directory = _with_spaces(write_minari_dir(dataset, tmp_path / "ds"), space)
    (directory / "data" / "main_data.hdf5").write_bytes(b"never read")  # a read would fail differently
    with pytest.raises(DatasetError, match=rf"metadata.json: observation_space: expected .*{message}"):
        load_dataset(directory)


def test_minari_folder_read_by_minari_gets_the_hdf5_checks_first(dataset, tmp_path) -> None:
    """minari checks nothing it reads: a folder it would read (spaces stated) gets our HDF5 checks before."""
    pytest.importorskip("minari")
    box = {"type": "Box", "dtype": "float32", "shape": [dataset.obs_dim], "low": [-1.0] * dataset.obs_dim,
           "high": [1.0] * dataset.obs_dim}
    directory = _with_spaces(write_minari_dir(dataset, tmp_path / "ds"), box)
    with h5py.File(directory / "data" / "main_data.hdf5", "a") as f:
        del f["episode_0/observations"]
        f.create_dataset("episode_0/observations", shape=(10**9, dataset.obs_dim), dtype="f4")
    assert (directory / "data" / "main_data.hdf5").stat().st_size < 100_000
    with pytest.raises(DatasetError, match=r"episode 0: dataset field 'observations': .*declared but never written"):
        load_dataset(directory)
