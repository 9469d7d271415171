"""D4RL-style flat HDF5 files (``.hdf5``/``.h5``): ``observations``, ``actions``, ``terminals`` and/or ``timeouts``.

Row ``i`` is ``(s_i, a_i)`` with no next-observation row: a row flagged by ``terminals`` or ``timeouts`` is the last
row of its episode, and so is the file's last row. A file that flags no row at all is refused rather than read as one
long episode (flag its last row if it really is one trajectory). Every row keeps its own action (no shifting).
``observations`` may be a group of Minari-style sub-keys (``observations/observation``, ``observations/achieved_goal``).
``achieved_goals`` (or ``observations/achieved_goal``) gives the goal space when present; stored desired goals
(``infos/goal``, ``goals``) are not used: goals are states then, with a warning suggesting ``goal_indices``. Other
keys (``rewards``, ...) are ignored. For a file ``foo.hdf5`` the validation split is the file ``foo-val.hdf5``
beside it.

A Minari ``main_data.hdf5`` is an HDF5 file too: :mod:`sb3_nfhiql.formats.minari` comes first in the registry and
claims it.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from sb3_nfhiql.common.data.dataset import READER_KWARGS, DatasetError, GoalDataset, GoalIndices
from sb3_nfhiql.formats.conversion import as_bool_flags, build, require_keys, split_file
from sb3_nfhiql.formats.hdf5_arrays import read_array

NAME = "D4RL-style HDF5"
KWARGS = READER_KWARGS
SUFFIXES = (".hdf5", ".h5")

__all__ = ["NAME", "KWARGS", "can_read", "read"]


def can_read(path: Path) -> bool:
    """Whether ``path`` names an HDF5 file (by its extension; the content is checked when read).

    :param path: an existing path
    """
    return path.suffix.lower() in SUFFIXES and not path.is_dir()


def read(
    path: Path, split: str = "train", *, goal_indices: GoalIndices = None, clip_actions: bool = False
) -> GoalDataset:
    """Read a D4RL-style flat HDF5 file, or the validation file beside it.

    :param path: the (training) file
    :param split: ``"train"`` or ``"val"`` (the sibling ``<stem>-val.hdf5``)
    :param goal_indices: columns of the observation forming the goal space
    :param clip_actions: clip out-of-bounds actions instead of raising
    :return: the validated dataset, named after the file read
    """
    path = split_file(path, split)
    return read_file(path, goal_indices=goal_indices, clip_actions=clip_actions)


def read_file(
    path: Path, *, name: str | None = None, goal_indices: GoalIndices = None, clip_actions: bool = False
) -> GoalDataset:
    """Read one D4RL-style file as it is (no split resolution).

    :param path: the file
    :param name: the dataset's name (default: the file's stem)
    :param goal_indices: columns of the observation forming the goal space
    :param clip_actions: clip out-of-bounds actions instead of raising
    :return: the validated dataset
    """
    import h5py

    where = str(path)
    try:
        file = h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(f"{where}: expected a readable HDF5 file, found: {exc}") from exc
    with file:
        require_keys(where, list(file.keys()), ("observations", "actions"))
        if "terminals" not in file and "timeouts" not in file:
            raise DatasetError(
                f"{where}: missing key 'terminals' (or 'timeouts'): expected at least one of them to mark episode "
                "ends, "
                f"found keys {sorted(file.keys())}"
            )
        goals = None
        node = file["observations"]
        if isinstance(node, h5py.Group):  # Dict observations, Minari-style sub-keys
            require_keys(f"{where}:observations", list(node.keys()), ("observation",))
            observations = _read_h5_dataset(node, "observation", where)
            if "achieved_goal" in node:
                goals = _read_h5_dataset(node, "achieved_goal", where)
        else:
            observations = _read_h5_dataset(file, "observations", where)
        actions = _read_h5_dataset(file, "actions", where)
        if "achieved_goals" in file:
            goals = _read_h5_dataset(file, "achieved_goals", where)
        ends: np.ndarray | None = None
        present = [key for key in ("terminals", "timeouts") if key in file]
        for key in present:
            flags = as_bool_flags(key, _read_h5_dataset(file, key, where), where)
            ends = flags if ends is None else _or_flags(ends, flags, where)
        has_desired = "goals" in file or ("infos" in file and "goal" in file["infos"])

    if goals is None and goal_indices is None and has_desired:
        warnings.warn(
            f"{where}: the file stores desired goals but no achieved goals; the goal space is the full observation. "
            "Pass goal_indices (e.g. slice(0, 2) for an xy goal) to use a sub-space.",
            stacklevel=3,
        )
    assert ends is not None  # 'terminals' or 'timeouts' exists (checked above)
    terminals = ends
    if terminals.ndim == 1 and len(terminals):
        # D4RL has no next-observation row: the flagged row is its episode's last, and the file's last row ends one.
        terminals = terminals.copy()
        terminals[-1] = True
    dataset = build(where, name or path.stem, observations, actions, terminals, goals, goal_indices, clip_actions)
    if not ends.any():
        # Checked once the fields are known to be well formed (their errors come first, as for an .npz). Without it
        # the forced last row above would make the whole file one episode, and relabelling would then draw goals
        # and subgoals across what are really separate runs; an .npz without any end is refused the same way. A
        # file that really is one trajectory says so by flagging its last row.
        flagged = f"field {present[0]!r}" if len(present) == 1 else "fields 'terminals' and 'timeouts'"
        raise DatasetError(
            f"{where}: dataset {flagged}: expected True on the last row of each episode, found no episode end "
            f"in its {len(ends)} rows; mark each episode's last row with 'terminals' (the episode ended) or "
            "'timeouts' (a time limit cut it), e.g. timeouts[-1] = True if the file holds a single trajectory"
        )
    return dataset


def _read_h5_dataset(group: Any, key: str, where: str) -> np.ndarray:
    return read_array(group, key, where)


def _or_flags(a: np.ndarray, b: np.ndarray, where: str) -> np.ndarray:
    if a.shape != b.shape:
        raise DatasetError(
            f"{where}: dataset field 'timeouts': expected shape {a.shape} (as 'terminals'), found {b.shape}"
        )
    return a | b


def write_example(dataset: GoalDataset, folder: Path) -> Path:
    """A small file of this format holding ``dataset`` (for the format contract test): flat ``observations``,
    ``actions`` and ``terminals`` arrays in one HDF5 file, as D4RL's files have them.

    :param dataset: what the file holds
    :param folder: where to write it
    :return: the path :func:`can_read` claims
    """
    import h5py

    path = Path(folder) / "example.hdf5"
    with h5py.File(path, "w") as f:
        f["observations"], f["actions"], f["terminals"] = dataset.observations, dataset.actions, dataset.terminals
    return path
