"""Readers from the offline dataset formats users have (SPEC 6) to a validated :class:`GoalDataset`.

Supported sources, chosen by :func:`load_dataset`:

- an OGBench ``.npz`` file (``observations``, ``actions``, ``terminals``; other keys are ignored);
- a Minari dataset: a local directory in Minari's layout (``data/main_data.hdf5`` + ``data/metadata.json``)
  or the id of a dataset already installed under Minari's local datasets path (never downloaded);
- a D4RL-style flat HDF5 file (``observations``, ``actions``, ``terminals`` and/or ``timeouts``);
- the name of a dataset built into ``sb3_nfhiql.datasets``;
- a :class:`GoalDataset` (only subsampled).

Row conventions (one row per state, ``terminals`` True on each episode's last row):

- OGBench rows are used as stored; goals are states (``achieved_goals is observations``).
- A Minari episode with T actions and T + 1 observations becomes T + 1 rows; the last row gets a zero action (never a
  training target). ``observation`` is the state and ``achieved_goal`` the goal space; a Box observation space means
  goals are states; ``desired_goal`` is not used (goals are relabelled in hindsight).
- A D4RL row ``i`` is ``(s_i, a_i)`` with no next-observation row: a row flagged by ``terminals`` or ``timeouts`` is
  the last row of its episode, and so is the file's last row. ``achieved_goals`` (or ``observations/achieved_goal``)
  gives the goal space when present; stored desired goals (``infos/goal``, ``goals``) are not used.

Every malformed input raises :class:`DatasetError` (a ``ValueError``) naming the file, the field, what was
expected and what was found, so that bad data fails before any training starts.
"""

from __future__ import annotations

import importlib
import json
import os
import re
import warnings
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np

from sb3_nfhiql.common.dataset import DatasetError, GoalDataset, check_fraction, check_num_episodes

PathLike = Union[str, "os.PathLike[str]"]
GoalIndices = Union[Sequence[int], slice, np.ndarray, None]

SPLITS = ("train", "val")
#: Max ``|difference|`` between an episode's last observation and the next one's first for them to be joined.
CONTIGUITY_ATOL = 1e-6
#: Action excursions beyond [-1, 1] up to this much are float round-off and are clipped silently.
ACTION_ROUNDOFF = 1e-5

__all__ = ["load_dataset", "save_npz", "minari_datasets_root", "minari_local_dataset_dir", "SPLITS"]

_NPZ_KEYS = ("observations", "actions", "terminals")
_COMMON_KWARGS = ("goal_indices", "clip_actions")
_FORMAT_KWARGS = {
    "npz": _COMMON_KWARGS,
    "hdf5": _COMMON_KWARGS,
    "minari": (*_COMMON_KWARGS, "join_contiguous_episodes"),
}
_FORMAT_NAMES = {"npz": "OGBench .npz", "hdf5": "D4RL-style HDF5", "minari": "Minari"}
_EPISODE_GROUP = re.compile(r"^episode_(\d+)$")


def load_dataset(
    source: Union[GoalDataset, PathLike],
    fraction: Optional[float] = None,
    num_episodes: Optional[int] = None,
    seed: int = 0,
    split: str = "train",
    **kwargs: Any,
) -> GoalDataset:
    """Load an offline goal dataset, validate it and optionally keep a random subset of its episodes.

    ``source`` is resolved in this order: a :class:`GoalDataset`; an existing path (``.npz`` -> OGBench,
    ``.hdf5``/``.h5`` -> D4RL-style flat file or a bare Minari ``main_data.hdf5``, directory -> Minari); the name
    of a built-in dataset (``sb3_nfhiql.datasets.BUILTIN_DATASETS``); the id of a locally installed Minari dataset.
    Anything else raises ``FileNotFoundError``.

    Observations and actions are cast to float32 (float64 and integer arrays are accepted), terminals to bool.
    Actions must lie in [-1, 1]: values further out raise :class:`DatasetError` unless ``clip_actions=True``, which
    clips them and warns with the number of clipped entries (round-off up to ``1e-5`` is always clipped silently).

    :param source: a dataset, a path or a dataset name
    :param fraction: share of the training episodes to keep, in (0, 1]; whole episodes, drawn uniformly by ``seed``
        (the paper's "50% of the data" regime). Ignored with ``split="val"``: the validation split is never reduced.
    :param num_episodes: number of episodes to keep (the first ones when ``fraction`` is None, else an upper bound).
        Ignored with ``split="val"``.
    :param seed: seed of the episode choice
    :param split: ``"train"`` or ``"val"``. For a file ``foo.npz`` (or ``foo.hdf5``) the validation split is the file
        ``foo-val.npz`` beside it; built-in datasets provide their own; Minari datasets have none.
    :param kwargs: format options. ``goal_indices`` (all formats): indices or a slice of the observation that form
        the goal space (e.g. ``slice(0, 2)`` for the xy position) instead of the stored/default one.
        ``clip_actions`` (all formats, default False): see above. ``join_contiguous_episodes`` (Minari, default
        False): rejoin episodes recorded without resets (SPEC 7, D4RL-style Minari mazes): an episode is joined
        with the next when the next one's first observation (and achieved goal) equals this one's last within
        ``1e-6``; the duplicated row (this episode's last, whose action is a dummy) is dropped. For built-in names,
        other keyword arguments go to ``sb3_nfhiql.datasets.builtin_dataset_path``.
    :return: the validated dataset
    """
    # Argument errors come before any (possibly slow) loading.
    check_fraction(fraction)
    check_num_episodes(num_episodes)
    if split not in SPLITS:
        raise ValueError(f"split: expected one of {SPLITS}, found {split!r}")

    if isinstance(source, GoalDataset):
        if kwargs:
            raise TypeError(
                f"load_dataset got unexpected keyword argument {sorted(kwargs)[0]!r} for a GoalDataset source "
                "(format options apply to files only)"
            )
        if split != "train":
            raise ValueError("split='val' needs a file or dataset name: a GoalDataset source is already one split")
        dataset = source
    elif isinstance(source, (str, os.PathLike)):
        dataset = _load_source(source, split, kwargs)
    else:
        raise TypeError(f"source: expected a GoalDataset, a path or a dataset name, found {type(source).__name__}")

    if split == "val":
        return dataset
    return dataset.subsample(fraction=fraction, num_episodes=num_episodes, seed=seed)


def save_npz(dataset: GoalDataset, path: PathLike) -> Path:
    """Write a dataset in OGBench's ``.npz`` format (``observations``, ``actions``, ``terminals``).

    When the goal space is not the state, ``achieved_goals`` is written too, and :func:`load_dataset` reads it back
    (OGBench files never contain that key).

    :param dataset: the dataset to write
    :param path: target file; ``.npz`` is appended when missing
    :return: the path written
    """
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {"observations": dataset.observations, "actions": dataset.actions, "terminals": dataset.terminals}
    if not dataset.goals_are_states:
        arrays["achieved_goals"] = dataset.achieved_goals
    np.savez_compressed(path, **arrays)
    return path


# ----------------------------------------------------------------------------------------------------------------
# Source resolution


def _load_source(source: PathLike, split: str, kwargs: dict[str, Any]) -> GoalDataset:
    text = os.fspath(source)
    if not text:
        raise FileNotFoundError("dataset source '': expected a path or a dataset name, found an empty string")
    path = Path(text).expanduser()
    if path.exists():
        return _load_path(path, split, kwargs)

    builtin, builtin_names, import_error = _builtin_datasets()
    if builtin is not None and text in builtin_names:
        loader_kwargs = {k: kwargs.pop(k) for k in _COMMON_KWARGS if k in kwargs}
        npz_path = Path(builtin.builtin_dataset_path(text, split=split, **kwargs))
        return _load_npz(npz_path, name=npz_path.stem, **loader_kwargs)

    minari_dir = minari_local_dataset_dir(text)
    if minari_dir is not None:
        return _load_minari_dir(minari_dir, split, kwargs, name=text)

    if builtin is not None:
        known = f"known built-in dataset names: {', '.join(sorted(builtin_names)) or '(none)'}"
    else:
        known = f"the built-in dataset names could not be listed: importing sb3_nfhiql.datasets failed ({import_error})"
    raise FileNotFoundError(
        f"dataset source {text!r}: the path does not exist, and it is neither a built-in dataset name nor a Minari "
        f"dataset installed under {minari_datasets_root()}; {known}"
    )


def _builtin_datasets() -> tuple[Any, set[str], Optional[str]]:
    """``(module, names, None)``, or ``(None, empty set, why)`` when the built-in datasets are unavailable."""
    # Imported lazily: generating data may need simulators, and only dataset names need this module.
    try:
        module = importlib.import_module("sb3_nfhiql.datasets")
        names = set(module.BUILTIN_DATASETS)
        if not callable(getattr(module, "builtin_dataset_path", None)):
            raise AttributeError("it has no function builtin_dataset_path")
    except Exception as exc:  # noqa: BLE001  (a broken module must not hide the path error)
        return None, set(), f"{type(exc).__name__}: {exc}"
    return module, names, None


def minari_datasets_root() -> Path:
    """Minari's local datasets directory (``MINARI_DATASETS_PATH``, else ``~/.minari/datasets``).

    Mirrors ``minari.storage.get_dataset_path`` without its side effect of creating the directory.
    """
    root = os.environ.get("MINARI_DATASETS_PATH")
    return Path(root) if root is not None else Path.home() / ".minari" / "datasets"


def minari_local_dataset_dir(dataset_id: str) -> Optional[Path]:
    """The directory of a locally installed Minari dataset, or None when there is none (nothing is downloaded).

    :param dataset_id: a Minari id such as ``"D4RL/pointmaze/large-v2"``
    """
    if not dataset_id or os.path.isabs(dataset_id) or ".." in Path(dataset_id).parts:
        return None
    directory = minari_datasets_root() / dataset_id
    return directory if _minari_data_dir(directory) is not None else None


def _minari_data_dir(directory: Path) -> Optional[Path]:
    """The folder holding ``main_data.hdf5`` and ``metadata.json``: ``directory/data`` or ``directory`` itself."""
    for candidate in (directory / "data", directory):
        if (candidate / "metadata.json").is_file():
            return candidate
    return None


def _load_path(path: Path, split: str, kwargs: dict[str, Any]) -> GoalDataset:
    if path.is_dir():
        return _load_minari_dir(path, split, kwargs, name=path.name)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        _check_kwargs("npz", kwargs)
        path = _split_path(path, split)
        return _load_npz(path, name=path.stem, **kwargs)
    if suffix in (".hdf5", ".h5"):
        if _is_minari_episode_file(path):
            if (path.parent / "metadata.json").is_file():
                return _load_minari_dir(path.parent, split, kwargs, name=path.parent.parent.name)
            _check_kwargs("minari", kwargs)
            _no_minari_split(split, path)
            return _episodes_to_dataset(_read_minari_h5py(path), name=path.stem, source=str(path), **kwargs)
        _check_kwargs("hdf5", kwargs)
        path = _split_path(path, split)
        return _load_d4rl_hdf5(path, name=path.stem, **kwargs)
    raise DatasetError(
        f"dataset source {str(path)!r}: expected a .npz (OGBench), .hdf5/.h5 (D4RL-style or Minari) file or a Minari "
        f"dataset directory, found the unknown extension {path.suffix!r}"
    )


def _split_path(path: Path, split: str) -> Path:
    if split == "train":
        return path
    val = path.with_name(f"{path.stem}-val{path.suffix}")
    if not val.is_file():
        raise FileNotFoundError(f"split='val': the validation file {str(val)!r} does not exist beside {str(path)!r}")
    return val


def _no_minari_split(split: str, where: object) -> None:
    if split != "train":
        raise ValueError(f"split={split!r}: Minari datasets have no validation split ({where}); load one explicitly")


def _check_kwargs(fmt: str, kwargs: dict[str, Any]) -> None:
    allowed = _FORMAT_KWARGS[fmt]
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise TypeError(
            f"load_dataset got unexpected keyword argument {unknown[0]!r} for a source in {_FORMAT_NAMES[fmt]} format "
            f"(accepted: {', '.join(allowed)})"
        )


# ----------------------------------------------------------------------------------------------------------------
# OGBench .npz


def _load_npz(
    path: Path, *, name: Optional[str] = None, goal_indices: GoalIndices = None, clip_actions: bool = False
) -> GoalDataset:
    where = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"dataset file {where!r} does not exist")
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise DatasetError(f"{where}: expected a readable .npz archive (np.savez_compressed), found: {exc}") from exc
    if not hasattr(data, "files"):
        raise DatasetError(f"{where}: expected a .npz archive of named arrays, found a single {type(data).__name__}")
    with data:
        _require_keys(where, data.files, _NPZ_KEYS)
        arrays = {key: data[key] for key in _NPZ_KEYS}
        goals = data["achieved_goals"] if "achieved_goals" in data.files else None
    return _build(
        where,
        name or path.stem,
        arrays["observations"],
        arrays["actions"],
        arrays["terminals"],
        goals,
        goal_indices=goal_indices,
        clip_actions=clip_actions,
    )


# ----------------------------------------------------------------------------------------------------------------
# D4RL-style flat HDF5


def _load_d4rl_hdf5(
    path: Path, *, name: Optional[str] = None, goal_indices: GoalIndices = None, clip_actions: bool = False
) -> GoalDataset:
    import h5py

    where = str(path)
    try:
        file = h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(f"{where}: expected a readable HDF5 file, found: {exc}") from exc
    with file:
        _require_keys(where, list(file.keys()), ("observations", "actions"))
        if "terminals" not in file and "timeouts" not in file:
            raise DatasetError(
                f"{where}: missing key 'terminals' (or 'timeouts'): expected at least one of them to mark episode "
                "ends, "
                f"found keys {sorted(file.keys())}"
            )
        goals = None
        node = file["observations"]
        if isinstance(node, h5py.Group):  # Dict observations, Minari-style sub-keys
            _require_keys(f"{where}:observations", list(node.keys()), ("observation",))
            observations = _read_h5_dataset(node, "observation", where)
            if "achieved_goal" in node:
                goals = _read_h5_dataset(node, "achieved_goal", where)
        else:
            observations = _read_h5_dataset(file, "observations", where)
        actions = _read_h5_dataset(file, "actions", where)
        if "achieved_goals" in file:
            goals = _read_h5_dataset(file, "achieved_goals", where)
        ends = None
        for key in ("terminals", "timeouts"):
            if key in file:
                flags = _as_bool_flags(key, _read_h5_dataset(file, key, where), where)
                ends = flags if ends is None else _or_flags(ends, flags, where)
        has_desired = "goals" in file or ("infos" in file and "goal" in file["infos"])

    if goals is None and goal_indices is None and has_desired:
        warnings.warn(
            f"{where}: the file stores desired goals but no achieved goals; the goal space is the full observation. "
            "Pass goal_indices (e.g. slice(0, 2) for an xy goal) to use a sub-space.",
            stacklevel=3,
        )
    terminals = ends
    if terminals.ndim == 1 and len(terminals):
        # D4RL has no next-observation row: the flagged row is its episode's last, and the file's last row ends one.
        terminals = terminals.copy()
        terminals[-1] = True
    return _build(where, name or path.stem, observations, actions, terminals, goals, goal_indices, clip_actions)


def _read_h5_dataset(group: Any, key: str, where: str) -> np.ndarray:
    import h5py

    node = group[key]
    if not isinstance(node, h5py.Dataset):
        raise DatasetError(f"{where}: dataset field {key!r}: expected an array, found an HDF5 {type(node).__name__}")
    return np.asarray(node[()])


def _or_flags(a: np.ndarray, b: np.ndarray, where: str) -> np.ndarray:
    if a.shape != b.shape:
        raise DatasetError(
            f"{where}: dataset field 'timeouts': expected shape {a.shape} (as 'terminals'), found {b.shape}"
        )
    return a | b


# ----------------------------------------------------------------------------------------------------------------
# Minari


def _load_minari_dir(directory: Path, split: str, kwargs: dict[str, Any], name: str) -> GoalDataset:
    _check_kwargs("minari", kwargs)
    _no_minari_split(split, directory)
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
    if minari is not None:
        episodes = _read_minari_with_minari(minari, data_dir)
    else:
        fmt = metadata.get("data_format", "hdf5") if isinstance(metadata, dict) else None
        if fmt != "hdf5":
            raise DatasetError(
                f"{data_dir}: metadata 'data_format': expected 'hdf5' (readable without minari), found {fmt!r}; "
                "install minari to read it"
            )
        episodes = _read_minari_h5py(data_dir / "main_data.hdf5")
    return _episodes_to_dataset(episodes, name=name, source=str(data_dir), **kwargs)


def _read_minari_with_minari(minari: Any, data_dir: Path) -> list[tuple[str, Any, Any]]:
    try:
        dataset = minari.MinariDataset(data_dir)
    except (ValueError, OSError, KeyError, AssertionError, ImportError) as exc:
        raise DatasetError(f"{data_dir}: minari could not read the dataset: {exc!r}") from exc
    return [(f"{data_dir}: episode {ep.id}", ep.observations, ep.actions) for ep in dataset.iterate_episodes()]


def _is_minari_episode_file(path: Path) -> bool:
    import h5py

    try:
        with h5py.File(path, "r") as file:
            return any(_EPISODE_GROUP.match(key) for key in file.keys())
    except OSError as exc:
        raise DatasetError(f"{path}: expected a readable HDF5 file, found: {exc}") from exc


def _read_minari_h5py(path: Path) -> list[tuple[str, Any, Any]]:
    """Per-episode observations and actions of a Minari ``main_data.hdf5``, read with h5py only."""
    import h5py

    def read(node: Any, where: str) -> Any:
        if isinstance(node, h5py.Group):
            return {key: read(node[key], f"{where}/{key}") for key in node.keys()}
        return np.asarray(node[()])

    episodes = []
    with h5py.File(path, "r") as file:
        # Numeric order: "episode_10" sorts before "episode_2" as text.
        keys = sorted((int(m.group(1)), k) for k in file.keys() if (m := _EPISODE_GROUP.match(k)))
        for index, key in keys:
            group = file[key]
            where = f"{path}: episode {index}"
            _require_keys(where, list(group.keys()), ("observations", "actions"))
            episodes.append((where, read(group["observations"], where), read(group["actions"], where)))
    return episodes


def _split_observation(where: str, observations: Any) -> tuple[Any, Any]:
    """``(observation, achieved_goal or None)`` from an episode's (Dict or Box) observations."""
    if isinstance(observations, dict):
        if "observation" not in observations:
            raise DatasetError(
                f"{where}: missing observation key 'observation': expected a Dict observation with 'observation' "
                f"(and 'achieved_goal'), found keys {sorted(observations)}"
            )
        return observations["observation"], observations.get("achieved_goal")
    if isinstance(observations, (tuple, list)):
        raise DatasetError(f"{where}: observations: expected a Box or Dict observation space, found a Tuple space")
    return observations, None


def _minari_episode(where: str, observations: Any, actions: Any) -> tuple[np.ndarray, Optional[np.ndarray], np.ndarray]:
    """One episode's ``(observations [T+1, d], achieved goals [T+1, g] or None, actions [T, a])``, checked."""
    obs, goals = _split_observation(where, observations)
    obs = _as_float32("observations", obs, where)
    goals = None if goals is None else _as_float32("achieved_goal", goals, where)
    if isinstance(actions, (dict, tuple, list)):
        raise DatasetError(f"{where}: field 'actions': expected a Box action space, found {type(actions).__name__}")
    actions = _as_float32("actions", actions, where)
    for field, arr in (("observations", obs), ("achieved_goal", goals), ("actions", actions)):
        if arr is not None and arr.ndim != 2:
            raise DatasetError(f"{where}: field {field!r}: expected a 2-D array [steps, dim], found shape {arr.shape}")
    if len(actions) < 1:
        raise DatasetError(f"{where}: field 'actions': expected episodes of at least 1 step (2 rows), found 0 steps")
    if len(obs) != len(actions) + 1:
        raise DatasetError(
            f"{where}: field 'observations': expected {len(actions) + 1} rows (one more than the "
            f"{len(actions)} actions), found {len(obs)}"
        )
    if goals is not None and len(goals) != len(obs):
        raise DatasetError(
            f"{where}: field 'achieved_goal': expected {len(obs)} rows (as observations), found {len(goals)}"
        )
    return obs, goals, actions


def _episodes_to_dataset(
    episodes: list[tuple[str, Any, Any]],
    *,
    name: str,
    source: str,
    goal_indices: GoalIndices = None,
    clip_actions: bool = False,
    join_contiguous_episodes: bool = False,
) -> GoalDataset:
    """Stack Minari episodes (T actions, T + 1 observations each) into rows, one per observation."""
    if not episodes:
        raise DatasetError(f"{source}: expected at least one episode, found an empty dataset")
    pieces: list[tuple[np.ndarray, Optional[np.ndarray], np.ndarray]] = []
    continues: list[bool] = []  # piece k extends piece k - 1 into one trajectory
    for where, observations, actions in episodes:
        obs, goals, actions = _minari_episode(where, observations, actions)
        if pieces:
            fields = ("observations", "achieved_goal", "actions")
            for field, arr, first in zip(fields, (obs, goals, actions), pieces[0]):
                dim, expected = (None if a is None else a.shape[1] for a in (arr, first))
                if dim != expected:
                    raise DatasetError(
                        f"{where}: field {field!r}: expected dim {expected} as in the first episode, found {dim}"
                    )
        # The last observation has no action; a zero action fills its row and is never a training target.
        actions = np.concatenate([actions, np.zeros((1, actions.shape[1]), np.float32)])
        joined = join_contiguous_episodes and bool(pieces) and _contiguous(pieces[-1], obs, goals)
        if joined:
            # Drop the previous piece's last row (a duplicate with a dummy action); this piece's first row has the
            # real action. Slicing is a view: one concatenation at the end keeps long joins linear.
            prev_obs, prev_goals, prev_actions = pieces[-1]
            pieces[-1] = (prev_obs[:-1], None if prev_goals is None else prev_goals[:-1], prev_actions[:-1])
        pieces.append((obs, goals, actions))
        continues.append(joined)

    lengths = np.array([len(obs) for obs, _, _ in pieces])
    terminals = np.zeros(int(lengths.sum()), bool)
    ends_trajectory = np.append(~np.array(continues[1:], bool), True)
    terminals[(np.cumsum(lengths) - 1)[ends_trajectory]] = True
    goals_all = None if pieces[0][1] is None else np.concatenate([g for _, g, _ in pieces])  # type: ignore[misc]
    return _build(
        source,
        name,
        np.concatenate([obs for obs, _, _ in pieces]),
        np.concatenate([actions for _, _, actions in pieces]),
        terminals,
        goals_all,
        goal_indices,
        clip_actions,
    )


def _contiguous(
    previous: tuple[np.ndarray, Optional[np.ndarray], np.ndarray], obs: np.ndarray, goals: Optional[np.ndarray]
) -> bool:
    prev_obs, prev_goals, _ = previous
    if not np.all(np.abs(prev_obs[-1] - obs[0]) <= CONTIGUITY_ATOL):
        return False
    return goals is None or prev_goals is None or bool(np.all(np.abs(prev_goals[-1] - goals[0]) <= CONTIGUITY_ATOL))


# ----------------------------------------------------------------------------------------------------------------
# Conversion and validation shared by every format


def _require_keys(where: str, found: Sequence[str], required: Sequence[str]) -> None:
    for key in required:
        if key not in found:
            raise DatasetError(
                f"{where}: missing key {key!r}: expected keys {', '.join(required)}, found keys {sorted(found)}"
            )


def _as_float32(field: str, arr: Any, where: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.dtype.kind not in "fiub":
        raise DatasetError(f"{where}: dataset field {field!r}: expected a real numeric array, found dtype {arr.dtype}")
    return arr.astype(np.float32, copy=False)


def _as_bool_flags(field: str, arr: Any, where: str) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.dtype == np.bool_:
        return arr
    if arr.dtype.kind not in "fiu":
        raise DatasetError(f"{where}: dataset field {field!r}: expected bool (or 0/1) flags, found dtype {arr.dtype}")
    bad = ~((arr == 0) | (arr == 1))
    if bad.any():
        index = np.unravel_index(int(np.flatnonzero(bad)[0]), arr.shape)
        raise DatasetError(
            f"{where}: dataset field {field!r}: expected 0/1 flags, found {arr[index]!r} "
            f"at index {tuple(map(int, index))}"
        )
    return arr.astype(bool)


def _goal_view(observations: np.ndarray, goal_indices: GoalIndices, where: str) -> np.ndarray:
    obs_dim = observations.shape[1]
    if isinstance(goal_indices, slice):
        columns = np.arange(obs_dim)[goal_indices]
    else:
        columns = np.asarray(goal_indices)
        if columns.ndim != 1 or columns.dtype.kind not in "iu":
            raise ValueError(f"goal_indices: expected a slice or a 1-D sequence of ints, found {goal_indices!r}")
    if len(columns) == 0 or columns.min() < -obs_dim or columns.max() >= obs_dim:
        raise ValueError(
            f"goal_indices: expected at least one index into the {obs_dim} observation dims of {where}, "
            f"found {goal_indices!r}"
        )
    return np.ascontiguousarray(observations[:, columns])


def _build(
    where: str,
    name: str,
    observations: Any,
    actions: Any,
    terminals: Any,
    achieved_goals: Any,
    goal_indices: GoalIndices = None,
    clip_actions: bool = False,
) -> GoalDataset:
    """Cast to the canonical dtypes, apply the goal space and action policy, and validate."""
    observations = _as_float32("observations", observations, where)
    actions = _as_float32("actions", actions, where)
    terminals = _as_bool_flags("terminals", terminals, where)
    if goal_indices is not None and observations.ndim == 2 and observations.shape[1] > 0:
        goals = _goal_view(observations, goal_indices, where)
    elif achieved_goals is None:
        goals = observations  # goals are states: the same array, no copy
    else:
        goals = _as_float32("achieved_goals", achieved_goals, where)

    if actions.ndim == 2 and actions.size:  # other ranks: GoalDataset names the rank error
        # Non-finite entries are left for GoalDataset's finiteness error: clipping inf would hide corrupt data.
        outside = np.isfinite(actions) & (np.abs(actions) > 1.0)
        if outside.any():
            excess = float(np.abs(actions[outside]).max())
            if excess > 1.0 + ACTION_ROUNDOFF and not clip_actions:
                row = int(np.flatnonzero(outside.any(axis=1))[0])
                raise DatasetError(
                    f"{where}: dataset field 'actions': expected values in the action bounds [-1, 1], found "
                    f"max |a| = {excess:.4g} ({int(outside.sum())} entries outside, first at row {row}); "
                    "rescale the actions or pass clip_actions=True to clip them"
                )
            if excess > 1.0 + ACTION_ROUNDOFF:
                warnings.warn(
                    f"{where}: clipped {int(outside.sum())} of {actions.size} action entries to [-1, 1] "
                    f"(max |a| was {excess:.4g})",
                    stacklevel=4,
                )
            actions = np.where(outside, np.clip(actions, -1.0, 1.0), actions)

    try:
        return GoalDataset(
            observations=observations, actions=actions, achieved_goals=goals, terminals=terminals, name=name
        )
    except DatasetError as exc:
        raise DatasetError(f"{where}: {exc}") from None
