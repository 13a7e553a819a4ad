"""Freed heap pages go back to the OS between a job's steps."""

import ctypes
import ctypes.util
import sys

import pytest

from pipeline.memory import release_freed_memory


def _rss_mib() -> float:
    with open("/proc/self/statm") as fh:
        import os
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")
def test_release_returns_freed_heap_pages():
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    libc.malloc.restype = ctypes.c_void_p
    libc.free.argtypes = [ctypes.c_void_p]
    libc.memset.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t]
    # 120 MiB in 2 KiB blocks: below the mmap threshold, so they live on the heap.
    blocks = [libc.malloc(2048) for _ in range(60_000)]
    for b in blocks:
        libc.memset(b, 1, 2048)
    before_free = _rss_mib()
    for b in blocks[:-1]:                 # the last block pins the top of the heap
        libc.free(b)
    kept = _rss_mib()
    assert kept > before_free - 20         # freed, yet still resident
    assert release_freed_memory() is True
    released = _rss_mib()
    libc.free(blocks[-1])
    assert kept - released > 80, (before_free, kept, released)
