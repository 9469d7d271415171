"""Limits on the zip archives the package reads from files (model zips, OGBench ``.npz`` datasets), checked on the
archive's directory before any member is decompressed.

A small hostile archive can otherwise take the machine: a member compressed with a method nothing here writes
(bzip2, lzma: CPython decompresses such a member in one call, 2.2 GB from a 78 kB file), or members that declare
more bytes than memory holds. Model zips and ``.npz`` files are written stored or deflated, and deflate cannot
expand more than about 1032:1, so a larger declared ratio is a forged header. The total may be raised for a real
dataset larger than the default: ``SB3_NFHIQL_MAX_ARCHIVE_BYTES``.
"""

from __future__ import annotations

import os
import zipfile

#: what NumPy's savez(_compressed), torch.save and SB3 write
COMPRESSION_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflated"}
#: deflate's own bound is ~1032:1; a little headroom for tiny members and headers
MAX_DEFLATE_RATIO = 1100
#: the default bound of an archive's declared uncompressed bytes (16 GiB)
DEFAULT_MAX_ARCHIVE_BYTES = 16 << 30
MAX_ARCHIVE_BYTES_ENV = "SB3_NFHIQL_MAX_ARCHIVE_BYTES"


def max_archive_bytes() -> int:
    """The bound on an archive's declared uncompressed bytes: ``SB3_NFHIQL_MAX_ARCHIVE_BYTES`` if set, else 16 GiB."""
    value = os.environ.get(MAX_ARCHIVE_BYTES_ENV)
    if value is None:
        return DEFAULT_MAX_ARCHIVE_BYTES
    try:
        limit = int(value)
    except ValueError:
        limit = 0
    if limit < 1:
        raise ValueError(f"{MAX_ARCHIVE_BYTES_ENV}: expected a number of bytes >= 1, found {value!r}")
    return limit


def check_zip_members(zf: zipfile.ZipFile, label: str, error: type[Exception] = ValueError) -> None:
    """Refuse an archive whose members use another compression method, declare an impossible deflate ratio, or
    add up to more than :func:`max_archive_bytes`; nothing is decompressed.

    :param zf: the open archive
    :param label: the file, for the message
    :param error: the exception class to raise (the caller's: checkpoint or dataset error)
    """
    total, limit = 0, max_archive_bytes()
    for info in zf.infolist():
        method = info.compress_type
        if method not in COMPRESSION_METHODS:
            raise error(f"{label}: member {info.filename!r}: expected stored or deflated data, found compression "
                        f"method {method}; refusing to decompress it")
        if method == zipfile.ZIP_DEFLATED and info.file_size > MAX_DEFLATE_RATIO * max(info.compress_size, 1):
            raise error(f"{label}: member {info.filename!r}: expected at most {MAX_DEFLATE_RATIO}x deflate expansion, "
                        f"found {info.file_size} bytes declared from {info.compress_size} (a forged header)")
        total += info.file_size
    if total > limit:
        raise error(f"{label}: expected at most {limit} uncompressed bytes ({MAX_ARCHIVE_BYTES_ENV} raises the "
                    f"bound), found {total} declared")
