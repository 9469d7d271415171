"""Built-in datasets: OGBench-format generators, a Minari PointMaze generator, the cache of generated files, and
:func:`load_dataset`, which resolves a dataset, a path or a name (through ``sb3_nfhiql.formats``)."""

from sb3_nfhiql.datasets.cache import (
    BUILTIN_DATASETS,
    DATA_DIR_ENV_VAR,
    builtin_dataset_filename,
    builtin_dataset_path,
    default_cache_dir,
)
from sb3_nfhiql.datasets.generators import (
    collect_episodes,
    generate_dataset,
    generate_manipspace_dataset,
    generate_pointmaze_dataset,
)
from sb3_nfhiql.datasets.loading import load_dataset
from sb3_nfhiql.datasets.minari_generator import default_minari_dataset_id, generate_minari_pointmaze
from sb3_nfhiql.datasets.writing import save_npz_atomic

__all__ = [
    "BUILTIN_DATASETS",
    "DATA_DIR_ENV_VAR",
    "builtin_dataset_filename",
    "builtin_dataset_path",
    "collect_episodes",
    "default_cache_dir",
    "default_minari_dataset_id",
    "generate_dataset",
    "generate_manipspace_dataset",
    "generate_minari_pointmaze",
    "generate_pointmaze_dataset",
    "load_dataset",
    "save_npz_atomic",
]
