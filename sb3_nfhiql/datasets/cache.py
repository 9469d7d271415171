"""Built-in datasets: generated on first use into a cache folder, reused afterwards.

Cache folder, first match wins: the ``cache_dir`` argument, the ``SB3_NFHIQL_DATA_DIR`` environment variable,
``~/.cache/sb3_nfhiql/datasets``.

File names follow OGBench's for the default sizes (``pointmaze-medium-navigate-v0.npz`` with 1000 episodes,
``pointmaze-medium-navigate-v0-val.npz`` with 100, seed 0, 1001 rows each), so a folder of files downloaded with
``ogbench.download_datasets`` can serve as the cache too. Any other size or seed gets its own file,
``<name>-<episodes>x<rows>-s<seed>[-val].npz``, where the numbers describe that split's own file.
"""

from __future__ import annotations

import os
import pathlib
import time

from sb3_nfhiql.datasets.generators import DEFAULT_EPISODE_LENGTH, DEFAULT_NUM_EPISODES, SPLIT_CODES, generate_dataset

DATA_DIR_ENV_VAR = "SB3_NFHIQL_DATA_DIR"
DEFAULT_CACHE_DIR = pathlib.Path("~/.cache/sb3_nfhiql/datasets")
#: Processes that generate a built-in dataset on its first use by a run (train, sweep): one per core, at most 4.
FIRST_USE_WORKERS = min(os.cpu_count() or 1, 4)

#: Names :func:`builtin_dataset_path` can generate (OGBench dataset names).
BUILTIN_DATASETS: tuple[str, ...] = (
    "pointmaze-medium-navigate-v0",
    "pointmaze-large-navigate-v0",
    "pointmaze-giant-navigate-v0",
    "cube-single-play-v0",
    "scene-play-v0",
)


def default_cache_dir(cache_dir: str | os.PathLike | None = None) -> pathlib.Path:
    """The cache folder in use (see the module docstring); not created here.

    :param cache_dir: explicit folder, wins over the environment variable
    """
    if cache_dir is not None:
        return pathlib.Path(cache_dir).expanduser()
    env = os.environ.get(DATA_DIR_ENV_VAR)
    if env:
        return pathlib.Path(env).expanduser()
    return DEFAULT_CACHE_DIR.expanduser()


def _check_name(name: str) -> None:
    if name not in BUILTIN_DATASETS:
        raise ValueError(f"Unknown built-in dataset {name!r}; known: {', '.join(BUILTIN_DATASETS)}")


def builtin_dataset_filename(
    name: str,
    split: str = "train",
    num_episodes: int | None = None,
    episode_length: int | None = None,
    seed: int = 0,
) -> str:
    """The cache file name of a built-in dataset split (see the module docstring)."""
    _check_name(name)
    if split not in SPLIT_CODES:
        raise ValueError(f"split: expected one of {sorted(SPLIT_CODES)}, found {split!r}")
    n = DEFAULT_NUM_EPISODES[split] if num_episodes is None else int(num_episodes)
    length = DEFAULT_EPISODE_LENGTH if episode_length is None else int(episode_length)
    suffix = "-val" if split == "val" else ""
    if n == DEFAULT_NUM_EPISODES[split] and length == DEFAULT_EPISODE_LENGTH and seed == 0:
        return f"{name}{suffix}.npz"
    return f"{name}-{n}x{length}-s{seed}{suffix}.npz"


def _format_size(num_bytes: int) -> str:
    size = float(num_bytes)
    for unit in ("B", "KB", "MB", "GB"):
        if size < 1024 or unit == "GB":
            return f"{size:.1f} {unit}"
        size /= 1024
    return f"{size:.1f} GB"


def builtin_dataset_path(
    name: str,
    split: str = "train",
    num_episodes: int | None = None,
    episode_length: int | None = None,
    seed: int = 0,
    cache_dir: str | os.PathLike | None = None,
    n_workers: int = 1,
    verbose: int = 1,
    part_size: int | None = None,
) -> pathlib.Path:
    """Path of a built-in dataset file in OGBench's npz format, generating it on first use.

    :param name: one of :data:`BUILTIN_DATASETS`
    :param split: ``"train"`` or ``"val"``
    :param num_episodes: episodes in the file (default 1000 for train, 100 for val)
    :param episode_length: rows per episode (default 1001)
    :param seed: generation seed
    :param cache_dir: cache folder (default: ``$SB3_NFHIQL_DATA_DIR`` or ``~/.cache/sb3_nfhiql/datasets``)
    :param n_workers: processes used when generating
    :param verbose: 0 silent; 1 a message and a progress bar when generating
    :param part_size: episodes per resumable part (default: 100 for a manipulation dataset, whose 1000 episodes
        take about an hour on one core; one part for a point maze)
    :return: path of the ``.npz`` file
    """
    filename = builtin_dataset_filename(name, split, num_episodes, episode_length, seed)
    path = default_cache_dir(cache_dir) / filename
    if path.is_file():
        return path
    n = DEFAULT_NUM_EPISODES[split] if num_episodes is None else int(num_episodes)
    length = DEFAULT_EPISODE_LENGTH if episode_length is None else int(episode_length)
    if verbose >= 1:
        print(
            f"Generating built-in dataset {name} ({split} split: {n} episodes x {length} rows = {n * length:,} rows, "
            f"seed {seed}, {n_workers} worker(s)) into {path}"
        )
    start = time.perf_counter()
    generate_dataset(
        name,
        path,
        num_episodes=n,
        episode_length=length,
        seed=seed,
        split=split,
        n_workers=n_workers,
        progress_bar=verbose >= 1,
        part_size=part_size if part_size is not None else (None if name.startswith("pointmaze") else 100),
    )
    if verbose >= 1:
        elapsed = time.perf_counter() - start
        print(f"Generated {path.name} ({_format_size(path.stat().st_size)}) in {elapsed:.1f} s")
    return path
