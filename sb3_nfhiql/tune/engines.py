"""The engines behind :mod:`sb3_nfhiql.tune` (Optuna, Ray), imported on demand with one clear error when missing."""

from __future__ import annotations

import importlib
import os
import pathlib
from types import ModuleType
from typing import Any

INSTALL_HINT = 'pip install "sb3-nfhiql[sweep]"'
_PACKAGES = {"optuna": "optuna>=3.5", "ray": "ray[default]>=2.9"}


class MissingEngineError(ImportError):
    """An engine (Optuna or Ray) that a command needs is not installed."""


def require(name: str, what: str = "this command") -> ModuleType:
    """Import ``name`` (``"optuna"`` or ``"ray"``) or raise a :class:`MissingEngineError` saying what to install.

    :param name: the module
    :param what: what needs it, for the message
    :return: the module
    """
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise MissingEngineError(
            f"{what} needs {_PACKAGES.get(name, name)!r}, which is not installed: {INSTALL_HINT}"
        ) from exc


def journal_storage(path: str | os.PathLike) -> Any:
    """An Optuna journal storage on one file, the storage that needs no server: every write is appended and
    flushed, so a killed process loses at most the trial it was running, and processes (also on several machines
    sharing the disk) may write to it together.

    :param path: the journal file (its folder is created)
    """
    optuna = require("optuna")
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        from optuna.storages.journal import JournalFileBackend as backend
    except ImportError:  # Optuna < 4.0 names it JournalFileStorage
        backend = optuna.storages.JournalFileStorage
    return optuna.storages.JournalStorage(backend(str(path)))


def is_journal_path(storage: str) -> bool:
    """Whether a ``--storage`` value names a journal file rather than an RDB URL (rl-zoo3's convention: ``.log``).

    :param storage: the value
    """
    return "://" not in storage and storage.endswith((".log", ".journal"))
