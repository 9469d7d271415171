"""Writing a generated dataset to its file: atomically (readers never see half a file), and in resumable parts
(a generation that stops keeps the parts it finished; the next run makes only the rest)."""

from __future__ import annotations

import os
import pathlib
import time
from collections.abc import Callable
from typing import Union

import numpy as np

PathLike = Union[str, os.PathLike]  # noqa: UP007 - a runtime alias, kept as it was


def save_npz_atomic(path: PathLike, arrays: dict[str, np.ndarray]) -> pathlib.Path:
    """``np.savez_compressed`` to a temporary file beside ``path``, then ``os.replace``: readers never see half a file.

    :param path: destination (``.npz``)
    :param arrays: arrays to store
    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{time.time_ns()}.tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_in_parts(
    path: PathLike,
    num_episodes: int,
    part_size: int | None,
    tag: str,
    collect: Callable[[int, int], dict[str, np.ndarray]],
    progress: bool = True,
) -> pathlib.Path:
    """``collect(first, count)`` for every part of ``part_size`` episodes, each part written atomically into a
    ``.<name>.parts`` folder beside ``path`` and skipped when already there; then the parts concatenated into
    ``path`` and removed. With one part (``part_size`` None or >= ``num_episodes``) the file is written directly.

    :param path: the dataset file
    :param num_episodes: episodes in the file
    :param part_size: episodes per part (None: one part)
    :param tag: what the part names carry besides their episodes (every setting of the data)
    :param collect: the arrays of ``count`` episodes from index ``first`` on
    :param progress: print which part is being made
    :return: the written path
    """
    from sb3_nfhiql.common.utils import is_integer

    if part_size is None:
        part_size = num_episodes
    if not (is_integer(part_size) and part_size >= 1):
        raise ValueError(f"part_size: expected a positive integer, found {part_size!r}")
    path = pathlib.Path(path)
    if part_size >= num_episodes:
        return save_npz_atomic(path, collect(0, num_episodes))
    parts_dir = path.with_name(f".{path.name}.parts")
    parts = []
    for start in range(0, num_episodes, part_size):
        count = min(part_size, num_episodes - start)
        part = parts_dir / f"{tag}-{start:07d}+{count}.npz"
        if not part.is_file():
            if progress:
                print(f"{path.name}: episodes {start}-{start + count - 1} of {num_episodes}")
            save_npz_atomic(part, collect(start, count))
        parts.append(part)
    loaded = []
    for part in parts:
        with np.load(part) as f:
            loaded.append({k: f[k] for k in f.files})
    save_npz_atomic(path, {k: np.concatenate([p[k] for p in loaded]) for k in loaded[0]})
    for part in parts:
        part.unlink()
    try:
        parts_dir.rmdir()
    except OSError:  # a part of another size or seed is still there: not ours to delete
        pass
    return path
