"""The algorithms by their command-line / zoo name, and loading a model zip by that name."""

from __future__ import annotations

import importlib
import pathlib
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

# name -> (module, class); imported on demand so that one broken optional dependency does not hide the others
ALGO_PATHS: dict[str, tuple[str, str]] = {
    "nfhiql": ("sb3_nfhiql.nfhiql", "NFHIQL"),
    "hiql": ("sb3_nfhiql.hiql", "HIQL"),
    "gciql": ("sb3_nfhiql.gciql", "GCIQL"),
    "nfgciql": ("sb3_nfhiql.nfgciql", "NFGCIQL"),
    "gcbc": ("sb3_nfhiql.gcbc", "GCBC"),
    "gcivl": ("sb3_nfhiql.gcivl", "GCIVL"),
    "nfgcbc": ("sb3_nfhiql.nfgcbc", "NFGCBC"),
}


def display_name(name: str) -> str:
    """How tables and plots name a registered algorithm: its class name, a flow variant hyphenated as the papers
    write it (``NFHIQL`` -> ``NF-HIQL``)."""
    key = name.lower()
    if key not in ALGO_PATHS:
        raise ValueError(f"algo: expected one of {sorted(ALGO_PATHS)}, found {name!r}")
    cls = ALGO_PATHS[key][1]
    return f"NF-{cls[2:]}" if cls.startswith("NF") and cls[2:3].isupper() else cls


def get_algo(name: str) -> type[BaseAlgorithm]:
    """The class registered under ``name`` (case-insensitive); a clear error naming the known ones otherwise."""
    key = name.lower()
    if key not in ALGO_PATHS:
        raise ValueError(f"algo: expected one of {sorted(ALGO_PATHS)}, found {name!r}")
    module, cls = ALGO_PATHS[key]
    return getattr(importlib.import_module(module), cls)


def algo_name_of_zip(path: pathlib.Path) -> str | None:
    """The registry name (``nfhiql``, ...) of the algorithm whose manifest a zip holds; None when it has none."""
    import zipfile

    from sb3_nfhiql.common.checkpoints import save_util

    try:
        with zipfile.ZipFile(path) as zf:
            manifest = save_util.read_manifest(zf)
    except (OSError, ValueError, zipfile.BadZipFile):
        return None
    by_class = {cls: name for name, (_, cls) in ALGO_PATHS.items()}
    return by_class.get((manifest or {}).get("algorithm"))


def load_model(algo: str, path: pathlib.Path, device: str = "auto", allow_pickle: bool = False) -> Any:
    """Load a model zip with the algorithm ``algo``; a zip of another registered algorithm names the ``--algo``
    that loads it.

    :param algo: registry name of the algorithm
    :param path: the zip
    :param device: torch device
    :param allow_pickle: load a zip without a manifest by unpickling it
    """
    from sb3_nfhiql.common.utils import CheckpointError

    algo_cls = get_algo(algo)
    if not path.is_file():
        raise FileNotFoundError(f"--model: expected a model zip, found {'a folder' if path.is_dir() else 'no file'} "
                                f"at {str(path)!r}")
    try:
        return algo_cls.load(path, device=device, allow_pickle=allow_pickle)
    except CheckpointError as exc:
        other = algo_name_of_zip(path)
        if other is not None and other != algo.lower():
            raise CheckpointError(f"{exc} (on the command line: --algo {other})") from exc
        raise
