"""Keep freed memory in the process on glibc, so that a training step's large temporaries stop page-faulting.

PyTorch's CPU tensors come from ``malloc``. glibc serves blocks above its mmap threshold with a fresh ``mmap``
and gives freed memory at the top of the heap back to the OS once more than the trim threshold is free. A HIQL
step at the default sizes allocates and frees ~100 MB of 12-17 MB activations, so every step touched fresh
pages: 25,000-34,000 minor page faults per HIQL / NF-HIQL step, each a few microseconds in a VM. With the
thresholds raised the freed blocks are reused (7-320 faults per step), and a float32 step runs 7-15% faster
(benchmarks/studies/speed/history.md; `python benchmarks/ops.py --only faults` shows the effect on its own).
The cost: the process keeps its peak heap instead of shrinking after training, as PyTorch's CUDA caching
allocator does on GPUs.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

# mallopt parameters of glibc's <malloc.h>.
_M_TRIM_THRESHOLD = -1
_M_TOP_PAD = -2
_M_MMAP_THRESHOLD = -3
# glibc accepts an mmap threshold up to HEAP_MAX_SIZE / 2 (32 MiB on 64-bit systems); blocks above it still use
# mmap, which for them is a small share of the work.
MMAP_THRESHOLD = 32 * 1024 * 1024
TRIM_THRESHOLD = 1024 * 1024 * 1024
TOP_PAD = 64 * 1024 * 1024

_applied = False


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process (idempotent).

    :return: whether the settings are in place: False where the C library is not glibc (macOS, Windows, musl),
        or if glibc refused a value
    """
    global _applied
    if _applied:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
        if not hasattr(libc, "gnu_get_libc_version"):  # musl has no mallopt thresholds to speak of
            return False
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    # mallopt returns 1 on success; setting any threshold also turns off glibc's own adjustment of them.
    _applied = all(
        mallopt(param, value) == 1
        for param, value in (
            (_M_MMAP_THRESHOLD, MMAP_THRESHOLD), (_M_TRIM_THRESHOLD, TRIM_THRESHOLD), (_M_TOP_PAD, TOP_PAD)
        )
    )
    return _applied
