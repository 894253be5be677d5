"""The C heap's free memory handed back (``twistcap.native.release_free_memory``)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from twistcap.native import _malloc_trim, release_free_memory


def _rss_mb() -> float:
    return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


@pytest.mark.skipif(_malloc_trim() is None or not Path("/proc/self/statm").is_file(),
                    reason="needs glibc's malloc_trim and Linux's /proc")  # fmt: skip
def test_freed_heap_memory_goes_back_to_the_system():
    # arrays under glibc's mmap threshold come from the heap; one kept at its top stops free()
    # from shrinking the heap by itself, as a long run's later allocations do
    arrays = [np.ones(12_000) for _ in range(2_000)]  # 96 kB each, about 190 MB
    kept = np.ones(12_000)
    del arrays
    before = _rss_mb()
    release_free_memory()
    after = _rss_mb()
    assert kept.sum() == 12_000
    assert before - after > 100, (before, after)
