"""Reading one HDF5 array of a dataset file without letting the file choose what is read or how much memory it takes.

An HDF5 file can point elsewhere (external links, external storage, virtual datasets map other files' data into
the training set) and can declare a dataset it never wrote (a 2 kB file asking for 15 GiB of fill values). Each
array is checked on its metadata before ``node[()]`` reads it: a regular dataset of this file, a numeric dtype, at
most ``SB3_NFHIQL_MAX_ARCHIVE_BYTES`` declared (16 GiB by default, as for zip archives), and storage that backs
what it declares (written, and compressed by at most deflate's bound).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_nfhiql.common.archives import MAX_ARCHIVE_BYTES_ENV, MAX_DEFLATE_RATIO, max_archive_bytes
from sb3_nfhiql.common.data.dataset import DatasetError


def read_array(parent: Any, key: str, where: str) -> np.ndarray:
    """``parent[key]`` as a NumPy array, after the checks of the module docstring; :class:`DatasetError` otherwise.

    :param parent: an open h5py File or Group
    :param key: the member's name
    :param where: the file (and episode), for the message
    """
    return np.asarray(checked_dataset(parent, key, where)[()])


def check_file(path: Any) -> None:
    """Every array of an HDF5 file checked as :func:`read_array` checks it, none read, and at most the archive
    bound declared in all: for a file another library reads afterwards (minari), which checks nothing.

    :param path: the HDF5 file
    """
    import h5py

    total = 0

    def visit(group: Any, where: str) -> None:
        nonlocal total
        for key in group.keys():
            link = group.get(key, getlink=True)
            if isinstance(link, h5py.HardLink) and isinstance(group[key], h5py.Group):
                episode = key.removeprefix("episode_")  # Minari's groups, named as its readers name them
                visit(group[key], f"{where}: episode {episode}" if episode.isdigit() else f"{where}/{key}")
                continue
            node = checked_dataset(group, key, where)
            total += int(node.size) * node.dtype.itemsize
            if total > max_archive_bytes():
                raise DatasetError(f"{path}: expected at most {max_archive_bytes()} bytes in all "
                                   f"({MAX_ARCHIVE_BYTES_ENV} raises the bound), found more declared")

    with h5py.File(path, "r") as file:
        visit(file, str(path))


def checked_dataset(parent: Any, key: str, where: str) -> Any:
    """The h5py dataset ``parent[key]``, checked on its metadata (nothing read)."""
    import h5py

    field = f"{where}: dataset field {key!r}"
    link = parent.get(key, getlink=True)
    if isinstance(link, h5py.ExternalLink):
        raise DatasetError(f"{field}: expected data of this file, found an external link to {link.filename!r}")
    node = parent[key]
    if not isinstance(node, h5py.Dataset):
        raise DatasetError(f"{field}: expected an array, found an HDF5 {type(node).__name__}")
    if node.external or node.is_virtual:
        raise DatasetError(f"{field}: expected data stored in this file, found "
                           f"{'external storage' if node.external else 'a virtual dataset'} (data of other files)")
    if node.dtype.kind not in "biuf":
        raise DatasetError(f"{field}: expected a numeric array, found dtype {node.dtype}")
    declared = int(node.size) * node.dtype.itemsize
    if declared > max_archive_bytes():
        raise DatasetError(f"{field}: expected at most {max_archive_bytes()} bytes ({MAX_ARCHIVE_BYTES_ENV} raises "
                           f"the bound), found {declared} declared")
    stored = node.id.get_storage_size()
    bound = declared if node.compression is None else declared / MAX_DEFLATE_RATIO
    if declared and stored < bound:
        raise DatasetError(f"{field}: expected storage that holds its {declared} declared bytes, found {stored} "
                           "written (a dataset declared but never written)")
    return node
