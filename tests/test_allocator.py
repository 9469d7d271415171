"""glibc allocator settings: freed blocks are reused instead of page-faulting fresh memory every step."""

from __future__ import annotations

import sys

import pytest
import torch as th

from sb3_nfhiql import NFHIQL
from sb3_nfhiql.common.algorithm import allocator

resource = pytest.importorskip("resource")  # POSIX only

glibc = pytest.mark.skipif(
    not sys.platform.startswith("linux") or not allocator.keep_freed_memory(), reason="needs glibc's mallopt"
)


def _minor_faults() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


@glibc
def test_large_temporaries_reuse_freed_memory() -> None:
    assert allocator.keep_freed_memory()  # idempotent
    size = 3 * 1024 * 1024  # 12 MiB of float32, the size of a default-size activation

    def step() -> None:  # a step's pattern: several large temporaries alive at once, then all freed
        temporaries = [th.empty(size).fill_(1.0) for _ in range(4)]
        del temporaries

    for _ in range(3):  # the heap grows to its working size
        step()
    before = _minor_faults()
    for _ in range(10):
        step()
    # glibc's defaults give the 48 MiB back to the OS after each round and fault all 12,288 pages in again:
    # ~120k faults in all.
    assert _minor_faults() - before < 12_000


@pytest.mark.parametrize("keep", [True, False])
def test_train_step_applies_the_setting_only_when_asked(
    keep: bool, small_point_dataset, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[bool] = []
    monkeypatch.setattr(allocator, "keep_freed_memory", lambda: calls.append(True) or True)
    model = NFHIQL(dataset=small_point_dataset, batch_size=8, keep_freed_memory=keep, device="cpu",
                   policy_kwargs=dict(value_hidden=(16,)), seed=0)
    model.learn(2)
    assert bool(calls) == keep
