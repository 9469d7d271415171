"""A model zip's bytes and its plain JSON entries, read without unpickling anything: the first step of every load
(:mod:`sb3_nfhiql.common.checkpoints.save_util`), and what an error message says about who wrote a file."""

from __future__ import annotations

import io
import json
import os
import pathlib
import zipfile
from typing import Any

from sb3_nfhiql.common.archives import check_zip_members
from sb3_nfhiql.common.utils import CheckpointError


def load_source(path: Any) -> tuple[str, io.BytesIO]:
    """``(label, bytes)`` of a model zip given by path or file object; clear errors for a missing or broken file."""
    if not isinstance(path, (str, os.PathLike)):
        return "<file object>", io.BytesIO(path.read())
    p = pathlib.Path(path)
    if not p.exists() and p.with_suffix(".zip").exists():
        p = p.with_suffix(".zip")
    if not p.exists():
        raise FileNotFoundError(f"path: expected an existing model zip, found no file at {os.fspath(path)!r}")
    source = io.BytesIO(p.read_bytes())
    try:
        with zipfile.ZipFile(source) as zf:
            check_zip_members(zf, f"path {str(p)!r}", CheckpointError)  # before testzip decompresses anything
            broken = zf.testzip()
            names = set(zf.namelist())
    except zipfile.BadZipFile as e:
        raise CheckpointError(
            f"path {str(p)!r}: expected an SB3 model zip, found a truncated or corrupted file ({e})"
        ) from e
    if broken is not None or not {"data", "policy.pth"} <= names:
        raise CheckpointError(
            f"path {str(p)!r}: expected an SB3 model zip with 'data' and 'policy.pth', found "
            f"{'a corrupted member ' + repr(broken) if broken else sorted(names)}"
        )
    source.seek(0)
    return str(p), source


def plain_data(zf: zipfile.ZipFile) -> dict[str, Any]:
    """SB3's ``data`` entry as JSON (``{}`` when missing or not an object); its pickled values stay strings."""
    try:
        data = json.loads(zf.read("data"))
    except (KeyError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def written_by(zf: zipfile.ZipFile) -> str:
    """Who wrote a model zip, read from its plain JSON (nothing unpickled)."""
    version = plain_data(zf).get("package_version")
    if isinstance(version, str):
        return f"written by sb3-nfhiql {version}"
    foreign = foreign_library(zf)
    if foreign:
        return f"written by another library: {foreign}"
    return "written by sb3-nfhiql 0.1.0 or earlier, or by another library"


def foreign_library(zf: zipfile.ZipFile) -> str | None:
    """The module of the saved policy class when it is not this package's (SB3 writes it as plain JSON beside the
    pickled class), else None."""
    entry = plain_data(zf).get("policy_class")
    module = entry.get("__module__") if isinstance(entry, dict) else None
    if isinstance(module, str) and module.split(".")[0] != "sb3_nfhiql":
        return module
    return None
