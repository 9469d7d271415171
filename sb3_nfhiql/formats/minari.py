"""Minari datasets: a directory in Minari's layout (``data/main_data.hdf5`` + ``data/metadata.json``), its ``data``
folder, or a bare ``main_data.hdf5``; and the lookup of datasets already installed under Minari's local datasets path
(never downloaded).

With the ``minari`` package installed, a directory whose ``metadata.json`` states both spaces is read through it;
every other one is read with h5py alone (``hdf5`` data format only). Minari is never handed metadata without its
spaces: it would then build the env named by ``env_spec``, and ``gym.make`` imports and calls whatever
``module:callable`` the file names. A bare ``main_data.hdf5`` is always read with h5py: it is recognised by its
``episode_<n>`` groups, read in numeric order.

A Minari episode with T actions and T + 1 observations becomes T + 1 rows; the last row gets a zero action (never a
training target). ``observation`` is the state and ``achieved_goal`` the goal space; a Box observation space means
goals are states; ``desired_goal`` is not used (goals are relabelled in hindsight). The dataset is named after the
metadata's ``dataset_id``. Minari datasets have no validation split. Episode ends come from the file's episode groups,
so every episode ends (the flat formats refuse a file that marks no end); a file without episodes is refused.

``join_contiguous_episodes=True`` rejoins episodes recorded without resets (the D4RL-style Minari mazes, where each
episode starts where the previous one stopped): an episode is joined with the next when the next one's first
observation (and achieved goal) equals this one's last within ``CONTIGUITY_ATOL``; the duplicated row (this
episode's last, whose action is a dummy) is dropped.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

from sb3_nfhiql.common.data.dataset import READER_KWARGS, DatasetError, GoalDataset, GoalIndices
from sb3_nfhiql.formats.conversion import episodes_to_dataset, require_keys
from sb3_nfhiql.formats.hdf5_arrays import check_file, read_array

NAME = "Minari"
KWARGS = (*READER_KWARGS, "join_contiguous_episodes")
_SUFFIXES = (".hdf5", ".h5")
_EPISODE_GROUP = re.compile(r"^episode_(\d+)$")

__all__ = ["NAME", "KWARGS", "can_read", "read", "read_directory", "minari_datasets_root", "minari_local_dataset_dir"]


def can_read(path: Path) -> bool:
    """Whether ``path`` is a directory (Minari's layout is checked when read) or an HDF5 file of ``episode_<n>`` groups.

    Every directory is claimed, so that a directory that is not a Minari dataset gets Minari's error; a format for
    other directories must come before this one in the registry.

    :param path: an existing path
    """
    if path.is_dir():
        return True
    if path.suffix.lower() not in _SUFFIXES:
        return False
    import h5py

    try:
        with h5py.File(path, "r") as file:
            return any(_EPISODE_GROUP.match(key) for key in file.keys())
    except OSError:
        return False  # not readable as HDF5: the D4RL reader names the file and the error


def read(
    path: Path,
    split: str = "train",
    *,
    goal_indices: GoalIndices = None,
    clip_actions: bool = False,
    join_contiguous_episodes: bool = False,
) -> GoalDataset:
    """Read a Minari dataset directory, its ``data`` folder or a ``main_data.hdf5`` file.

    :param path: the directory or file
    :param split: must be ``"train"``: Minari datasets have no validation split
    :param goal_indices: columns of the observation forming the goal space
    :param clip_actions: clip out-of-bounds actions instead of raising
    :param join_contiguous_episodes: rejoin episodes recorded without resets (see the module docstring)
    :return: the validated dataset
    """
    options: dict[str, Any] = dict(
        goal_indices=goal_indices, clip_actions=clip_actions, join_contiguous_episodes=join_contiguous_episodes
    )
    if path.is_dir():
        return read_directory(path, split, name=path.name, **options)
    if (path.parent / "metadata.json").is_file():
        return read_directory(path.parent, split, name=path.parent.parent.name, **options)
    _no_split(split, path)
    return episodes_to_dataset(_read_h5py(path), name=path.stem, source=str(path), **options)


def read_directory(
    directory: Path,
    split: str = "train",
    name: str | None = None,
    *,
    goal_indices: GoalIndices = None,
    clip_actions: bool = False,
    join_contiguous_episodes: bool = False,
) -> GoalDataset:
    """Read a Minari dataset directory (or its ``data`` folder).

    :param directory: the dataset directory
    :param split: must be ``"train"``: Minari datasets have no validation split
    :param name: the dataset's name when the metadata has no ``dataset_id`` (default: the directory's name)
    :param goal_indices: columns of the observation forming the goal space
    :param clip_actions: clip out-of-bounds actions instead of raising
    :param join_contiguous_episodes: rejoin episodes recorded without resets (see the module docstring)
    :return: the validated dataset
    """
    _no_split(split, directory)
    data_dir = _minari_data_dir(directory)
    if data_dir is None:
        raise DatasetError(
            f"{directory}: expected a Minari dataset directory (data/main_data.hdf5 and data/metadata.json), "
            f"found no metadata.json; contents: {sorted(p.name for p in directory.iterdir())[:20]}"
        )
    try:
        metadata = json.loads((data_dir / "metadata.json").read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{data_dir}: metadata.json: expected a JSON object, found: {exc}") from exc
    if isinstance(metadata, dict) and isinstance(metadata.get("dataset_id"), str):
        name = metadata["dataset_id"]
    try:
        import minari
    except ImportError:
        minari = None
    # minari builds the env from metadata['env_spec'] when the spaces are missing (gym.make imports and calls any
    # `module:callable` the file names): only metadata that states both spaces ever reaches minari.
    spaces_known = isinstance(metadata, dict) and {"observation_space", "action_space"} <= set(metadata)
    if spaces_known:
        check_vector_space(metadata["observation_space"], f"{data_dir}: metadata.json: observation_space")
    check_file(data_dir / "main_data.hdf5")  # minari reads what it is given: our checks first
    if minari is not None and spaces_known:
        episodes = _read_with_minari(minari, data_dir)
    else:
        fmt = metadata.get("data_format", "hdf5") if isinstance(metadata, dict) else None
        if fmt != "hdf5":
            found = f"keys {sorted(metadata)}" if isinstance(metadata, dict) else type(metadata).__name__
            why = ("install minari to read it" if minari is None else
                   "minari reads it only with 'observation_space' and 'action_space' in metadata.json (from an "
                   f"'env_spec' alone it would build the env, running code the file names), found {found}")
            raise DatasetError(f"{data_dir}: metadata 'data_format': expected 'hdf5' (read without minari), found "
                               f"{fmt!r}; {why}")
        episodes = _read_h5py(data_dir / "main_data.hdf5")
    return episodes_to_dataset(
        episodes,
        name=name or directory.name,
        source=str(data_dir),
        goal_indices=goal_indices,
        clip_actions=clip_actions,
        join_contiguous_episodes=join_contiguous_episodes,
    )


#: more observation columns than any state-based task has; a larger space is a typo or a hostile file
MAX_OBSERVATION_COLUMNS = 100_000


def check_vector_space(space: Any, where: str) -> None:
    """Refuse, before any data is read, an observation space that is not vectors: the package learns from state
    vectors, and an image space would be read whole (gigabytes from a small, well-compressed file) only to be
    refused afterwards.

    :param space: the space as Minari's metadata writes it (a JSON string or its object: Box or Dict of them)
    :param where: the file and key, for the message
    """
    try:
        space = json.loads(space) if isinstance(space, str) else space
    except ValueError as exc:
        raise DatasetError(f"{where}: expected a JSON space description, found text that is not ({exc})") from None
    columns = 0

    def visit(node: Any, path: str) -> None:
        nonlocal columns
        kind = node.get("type") if isinstance(node, dict) else None
        if kind == "Dict" and isinstance(node.get("subspaces"), dict):
            for key, sub in node["subspaces"].items():
                visit(sub, f"{path}.{key}" if path else key)
            return
        shape = node.get("shape") if kind == "Box" else None
        if not (isinstance(shape, list) and len(shape) <= 1 and all(isinstance(n, int) and n >= 0 for n in shape)):
            found = f"a Box of shape {shape}" if kind == "Box" else f"a {kind!r} space" if kind else f"{node!r:.80}"
            raise DatasetError(f"{where}: expected vector observations (Box spaces of one dimension) at "
                               f"{path or 'the top'}, found {found}; image observations are not supported")
        columns += shape[0] if shape else 1
        if columns > MAX_OBSERVATION_COLUMNS:
            raise DatasetError(f"{where}: expected at most {MAX_OBSERVATION_COLUMNS} observation columns, found more")

    visit(space, "")


def minari_datasets_root() -> Path:
    """Minari's local datasets directory (``MINARI_DATASETS_PATH``, else ``~/.minari/datasets``).

    Mirrors ``minari.storage.get_dataset_path`` without its side effect of creating the directory.
    """
    root = os.environ.get("MINARI_DATASETS_PATH")
    return Path(root) if root is not None else Path.home() / ".minari" / "datasets"


def minari_local_dataset_dir(dataset_id: str) -> Path | None:
    """The directory of a locally installed Minari dataset, or None when there is none (nothing is downloaded).

    :param dataset_id: a Minari id such as ``"D4RL/pointmaze/large-v2"``
    """
    if not dataset_id or os.path.isabs(dataset_id) or ".." in Path(dataset_id).parts:
        return None
    directory = minari_datasets_root() / dataset_id
    return directory if _minari_data_dir(directory) is not None else None


def _minari_data_dir(directory: Path) -> Path | None:
    """The folder holding ``main_data.hdf5`` and ``metadata.json``: ``directory/data`` or ``directory`` itself."""
    for candidate in (directory / "data", directory):
        if (candidate / "metadata.json").is_file():
            return candidate
    return None


def _no_split(split: str, where: object) -> None:
    if split != "train":
        raise ValueError(f"split={split!r}: Minari datasets have no validation split ({where}); load one explicitly")


def _read_with_minari(minari: Any, data_dir: Path) -> list[tuple[str, Any, Any]]:
    try:
        dataset = minari.MinariDataset(data_dir)
    except (ValueError, OSError, KeyError, AssertionError, ImportError) as exc:
        raise DatasetError(f"{data_dir}: minari could not read the dataset: {exc!r}") from exc
    return [(f"{data_dir}: episode {ep.id}", ep.observations, ep.actions) for ep in dataset.iterate_episodes()]


def _read_h5py(path: Path) -> list[tuple[str, Any, Any]]:
    """Per-episode observations and actions of a Minari ``main_data.hdf5``, read with h5py only."""
    import h5py

    def read_node(parent: Any, key: str, where: str) -> Any:
        if isinstance(parent.get(key, getlink=True), h5py.HardLink) and isinstance(parent[key], h5py.Group):
            group = parent[key]
            return {k: read_node(group, k, f"{where}/{key}") for k in group.keys()}
        return read_array(parent, key, where)

    episodes = []
    with h5py.File(path, "r") as file:
        # Numeric order: "episode_10" sorts before "episode_2" as text.
        keys = sorted((int(m.group(1)), k) for k in file.keys() if (m := _EPISODE_GROUP.match(k)))
        for index, key in keys:
            group = file[key]
            where = f"{path}: episode {index}"
            require_keys(where, list(group.keys()), ("observations", "actions"))
            episodes.append((where, read_node(group, "observations", where), read_node(group, "actions", where)))
    return episodes


def write_example(dataset: GoalDataset, folder: Path, dataset_id: str = "example/point-v0") -> Path:
    """A small dataset folder of this format holding ``dataset`` (for the format contract test), written with
    h5py in Minari's layout: ``data/main_data.hdf5`` with, per episode, its T + 1 observations and the T actions
    between them (the reader gives an episode's last row a zero action), and ``data/metadata.json``.

    :param dataset: what the folder holds
    :param folder: where to write it
    :param dataset_id: the id in the metadata
    :return: the folder :func:`can_read` claims
    """
    import h5py

    directory = Path(folder) / "example-minari"
    (directory / "data").mkdir(parents=True, exist_ok=True)
    with h5py.File(directory / "data" / "main_data.hdf5", "w") as f:
        for k, (start, end) in enumerate(zip(dataset.episode_starts, dataset.episode_ends)):
            f[f"episode_{k}/observations"] = dataset.observations[start : end + 1]
            f[f"episode_{k}/actions"] = dataset.actions[start:end]
    (directory / "data" / "metadata.json").write_text(json.dumps({"dataset_id": dataset_id, "data_format": "hdf5"}))
    return directory
