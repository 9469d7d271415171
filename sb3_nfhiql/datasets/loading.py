"""Resolve a dataset source (a dataset, a path or a name) to a validated :class:`GoalDataset`, and subsample it.

``source`` is resolved in this order:

- a :class:`GoalDataset` (only subsampled);
- an existing path, read by the first format of ``sb3_nfhiql.formats.FORMATS`` that can read it (OGBench ``.npz``,
  Minari directory or ``main_data.hdf5``, D4RL-style flat HDF5);
- the name of a dataset built into ``sb3_nfhiql.datasets`` (:data:`BUILTIN_DATASETS`), generated into the cache on
  first use and read as OGBench ``.npz``;
- the id of a Minari dataset already installed under Minari's local datasets path (never downloaded).

Anything else raises ``FileNotFoundError``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from sb3_nfhiql.common.data.dataset import (
    READER_KWARGS,
    SPLITS,
    GoalDataset,
    PathLike,
    check_fraction,
    check_num_episodes,
)
from sb3_nfhiql.datasets.cache import BUILTIN_DATASETS, builtin_dataset_path
from sb3_nfhiql.formats import check_kwargs, read_path
from sb3_nfhiql.formats import minari as minari_format
from sb3_nfhiql.formats import npz as npz_format

__all__ = ["load_dataset"]


def load_dataset(
    source: GoalDataset | PathLike,
    fraction: float | None = None,
    num_episodes: int | None = None,
    seed: int = 0,
    split: str = "train",
    **kwargs: Any,
) -> GoalDataset:
    """Load an offline goal dataset, validate it and optionally keep a random subset of its episodes.

    ``source`` is resolved in this order: a :class:`GoalDataset`; an existing path (``.npz`` -> OGBench,
    ``.hdf5``/``.h5`` -> a bare Minari ``main_data.hdf5`` or else a D4RL-style flat file, directory -> Minari); the
    name of a built-in dataset (``sb3_nfhiql.datasets.BUILTIN_DATASETS``); the id of a locally installed Minari
    dataset. Anything else raises ``FileNotFoundError``.

    Observations and actions are cast to float32 (float64 and integer arrays are accepted), terminals to bool.
    Actions must lie in [-1, 1]: values further out raise :class:`DatasetError` unless ``clip_actions=True``, which
    clips them and warns with the number of clipped entries (round-off up to ``1e-5`` is always clipped silently).

    :param source: a dataset, a path or a dataset name
    :param fraction: share of the training episodes to keep, in (0, 1]; whole episodes, drawn uniformly by ``seed``
        (the paper's "50% of the data" regime). Ignored with ``split="val"``: the validation split is never reduced.
    :param num_episodes: number of episodes to keep (the first ones when ``fraction`` is None, else an upper bound);
        more than the source holds raises ``ValueError`` with both counts. Ignored with ``split="val"``.
    :param seed: seed of the episode choice
    :param split: ``"train"`` or ``"val"``. For a file ``foo.npz`` (or ``foo.hdf5``) the validation split is the file
        ``foo-val.npz`` beside it; built-in datasets provide their own; Minari datasets have none.
    :param kwargs: format options. ``goal_indices`` (all formats): indices or a slice of the observation that form
        the goal space (e.g. ``slice(0, 2)`` for the xy position) instead of the stored/default one.
        ``clip_actions`` (all formats, default False): see above. ``join_contiguous_episodes`` (Minari, default
        False): rejoin episodes recorded without resets (the D4RL-style Minari mazes, where each episode starts where
        the previous one stopped): an episode is joined with the next when the next one's first observation (and
        achieved goal) equals this one's last within ``1e-6``; the duplicated row (this episode's last, whose action
        is a dummy) is dropped. For built-in names, other keyword arguments go to
        :func:`sb3_nfhiql.datasets.builtin_dataset_path`.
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


def _load_source(source: PathLike, split: str, kwargs: dict[str, Any]) -> GoalDataset:
    text = os.fspath(source)
    if not text:
        raise FileNotFoundError("dataset source '': expected a path or a dataset name, found an empty string")
    path = Path(text).expanduser()
    if path.exists():
        return read_path(path, split, **kwargs)

    if text in BUILTIN_DATASETS:
        reader_kwargs = {key: kwargs.pop(key) for key in READER_KWARGS if key in kwargs}
        npz_path = Path(builtin_dataset_path(text, split=split, **kwargs))
        return npz_format.read_file(npz_path, name=npz_path.stem, **reader_kwargs)

    minari_dir = minari_format.minari_local_dataset_dir(text)
    if minari_dir is not None:
        check_kwargs(minari_format, kwargs)
        return minari_format.read_directory(minari_dir, split, name=text, **kwargs)

    known = f"known built-in dataset names: {', '.join(sorted(BUILTIN_DATASETS)) or '(none)'}"
    raise FileNotFoundError(
        f"dataset source {text!r}: the path does not exist, and it is neither a built-in dataset name nor a Minari "
        f"dataset installed under {minari_format.minari_datasets_root()}; {known}"
    )
