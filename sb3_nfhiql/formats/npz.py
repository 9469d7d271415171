"""OGBench ``.npz`` files: ``observations``, ``actions``, ``terminals`` (other keys, e.g. ``qpos``, are ignored).

Rows are used as stored, one per state, ``terminals`` True on each episode's last row. Goals are states
(``achieved_goals is observations``) unless the file holds ``achieved_goals``, which OGBench files never do but
:func:`save_npz` writes when the goal space is not the state. For a file ``foo.npz`` the validation split is the
file ``foo-val.npz`` beside it.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from sb3_nfhiql.common.archives import check_zip_members
from sb3_nfhiql.common.data.dataset import READER_KWARGS, DatasetError, GoalDataset, GoalIndices, PathLike
from sb3_nfhiql.formats.conversion import build, require_keys, split_file

NAME = "OGBench .npz"
KWARGS = READER_KWARGS
_KEYS = ("observations", "actions", "terminals")

__all__ = ["NAME", "KWARGS", "can_read", "read", "save_npz"]


def can_read(path: Path) -> bool:
    """Whether ``path`` names an ``.npz`` file (by its extension; the content is checked when read).

    :param path: an existing path
    """
    return path.suffix.lower() == ".npz" and not path.is_dir()


def read(
    path: Path, split: str = "train", *, goal_indices: GoalIndices = None, clip_actions: bool = False
) -> GoalDataset:
    """Read an OGBench ``.npz`` file, or the validation file beside it.

    :param path: the (training) file
    :param split: ``"train"`` or ``"val"`` (the sibling ``<stem>-val.npz``)
    :param goal_indices: columns of the observation forming the goal space
    :param clip_actions: clip out-of-bounds actions instead of raising
    :return: the validated dataset, named after the file read
    """
    return read_file(split_file(path, split), goal_indices=goal_indices, clip_actions=clip_actions)


def read_file(
    path: Path, *, name: str | None = None, goal_indices: GoalIndices = None, clip_actions: bool = False
) -> GoalDataset:
    """Read one ``.npz`` file as it is (no split resolution).

    :param path: the file
    :param name: the dataset's name (default: the file's stem)
    :param goal_indices: columns of the observation forming the goal space
    :param clip_actions: clip out-of-bounds actions instead of raising
    :return: the validated dataset
    """
    where = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"dataset file {where!r} does not exist")
    try:
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as zf:
                check_zip_members(zf, where, DatasetError)
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise DatasetError(f"{where}: expected a readable .npz archive (np.savez_compressed), found: {exc}") from exc
    if not hasattr(data, "files"):
        raise DatasetError(f"{where}: expected a .npz archive of named arrays, found a single {type(data).__name__}")
    with data:
        require_keys(where, data.files, _KEYS)
        arrays = {key: data[key] for key in _KEYS}
        goals = data["achieved_goals"] if "achieved_goals" in data.files else None
    return build(
        where,
        name or path.stem,
        arrays["observations"],
        arrays["actions"],
        arrays["terminals"],
        goals,
        goal_indices=goal_indices,
        clip_actions=clip_actions,
    )


def save_npz(dataset: GoalDataset, path: PathLike) -> Path:
    """Write a dataset in OGBench's ``.npz`` format (``observations``, ``actions``, ``terminals``).

    When the goal space is not the state, ``achieved_goals`` is written too, and :func:`read` reads it back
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


def write_example(dataset: GoalDataset, folder: Path) -> Path:
    """A small file of this format holding ``dataset`` (for the format contract test): :func:`save_npz`.

    :param dataset: what the file holds
    :param folder: where to write it
    :return: the path :func:`can_read` claims
    """
    return save_npz(dataset, Path(folder) / "example.npz")
