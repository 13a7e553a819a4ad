"""Giving freed memory back to the operating system between the big steps of a job.

glibc keeps the heap pages a process freed for its next allocations, so a job's resident size
only ever grows: the preview's encoder and OpenGL buffers, freed, would still count while the
report is computed, and a worker would carry its largest job's peak into every later one.
`malloc_trim` hands those pages back; it costs a few milliseconds.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from functools import lru_cache


@lru_cache(maxsize=1)
def _libc():
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
    except OSError:
        return None
    return libc if libc is not None and hasattr(libc, "malloc_trim") else None


def release_freed_memory() -> bool:
    """Return the heap's free pages to the OS (glibc); False where there is no malloc_trim."""
    libc = _libc()
    if libc is None:
        return False
    libc.malloc_trim(0)
    return True
