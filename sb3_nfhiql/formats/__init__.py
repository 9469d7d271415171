"""Readers from the offline dataset formats users have to a validated :class:`GoalDataset`, behind one registry.

Each format is one module exposing the same interface:

- ``NAME``: its human name, for messages (e.g. ``"OGBench .npz"``);
- ``KWARGS``: the reader keyword arguments it accepts (every format accepts ``goal_indices`` and ``clip_actions``);
- ``can_read(path) -> bool``: whether it claims an existing path (cheap: an extension, a directory, HDF5 keys);
- ``read(path, split, **kwargs) -> GoalDataset``: the dataset, or :class:`DatasetError` naming the file, the field,
  what was expected and what was found;
- ``write_example(dataset, folder) -> Path``: a small file (or folder) of the format holding ``dataset``, the one
  the format contract test (``tests/test_formats.py``) reads back.

:data:`FORMATS` lists them; the first whose ``can_read`` is True reads the path. Adding a format is one module and one
line in :data:`FORMATS`. This package sits above ``sb3_nfhiql.common`` and below ``sb3_nfhiql.datasets``, whose
``load_dataset`` also resolves dataset names.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

from sb3_nfhiql.common.data.dataset import DatasetError, GoalDataset
from sb3_nfhiql.formats import d4rl, minari, npz
from sb3_nfhiql.formats.npz import save_npz


class Format(Protocol):
    """The interface of a format module (see the package docstring); a module satisfies it by its attributes."""

    @property
    def NAME(self) -> str: ...  # a module constant: read-only here, so a plain str attribute matches

    @property
    def KWARGS(self) -> tuple[str, ...]: ...

    def can_read(self, path: Path, /) -> bool: ...

    @property
    def read(self) -> Callable[..., GoalDataset]:
        """``read(path, split, **kwargs) -> GoalDataset``, the keyword arguments being those named in ``KWARGS``."""
        ...

    def write_example(self, dataset: GoalDataset, folder: Path, /) -> Path: ...


#: The known formats, tried in order: the first that can read a path wins. Minari comes before D4RL because a Minari
#: ``main_data.hdf5`` is an HDF5 file as well (Minari claims it by its ``episode_<n>`` groups).
FORMATS: tuple[Format, ...] = (npz, minari, d4rl)

__all__ = ["FORMATS", "Format", "check_kwargs", "find_format", "read_path", "save_npz"]


def find_format(path: Path) -> Format:
    """The first format of :data:`FORMATS` that can read ``path``.

    :param path: an existing file or directory
    :return: the format module
    :raises DatasetError: when no known format can read it; the message lists the known formats
    """
    for fmt in FORMATS:
        if fmt.can_read(path):
            return fmt
    if path.is_dir():
        found = "a directory"
    elif path.suffix:
        found = f"the unknown extension {path.suffix!r}"
    else:
        found = "a file with no extension"
    raise DatasetError(
        f"dataset source {str(path)!r}: expected a path in one of the known formats "
        f"({', '.join(fmt.NAME for fmt in FORMATS)}), found {found}"
    )


def check_kwargs(fmt: Format, kwargs: dict[str, Any]) -> None:
    """Raise ``TypeError`` naming the first keyword argument ``fmt`` does not accept, the format and what it accepts.

    :param fmt: a format module
    :param kwargs: the reader keyword arguments given
    """
    unknown = sorted(set(kwargs) - set(fmt.KWARGS))
    if unknown:
        raise TypeError(
            f"load_dataset got unexpected keyword argument {unknown[0]!r} for a source in {fmt.NAME} format "
            f"(accepted: {', '.join(fmt.KWARGS)})"
        )


def read_path(path: Path, split: str = "train", **kwargs: Any) -> GoalDataset:
    """Read an existing file or directory with the first format that can read it.

    :param path: the file or directory
    :param split: ``"train"`` or ``"val"`` (a format without a validation split refuses ``"val"``)
    :param kwargs: reader keyword arguments, checked against the format's ``KWARGS``
    :return: the validated dataset
    """
    fmt = find_format(path)
    check_kwargs(fmt, kwargs)
    return fmt.read(path, split, **kwargs)
