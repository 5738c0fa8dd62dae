"""Give freed heap memory back to the operating system.

CasADi, IPOPT and numba allocate through the C heap. When a large object (a built
NLP of thousands of intervals, a solver's workspace) is freed, glibc keeps most of
its pages mapped for reuse, so the process's resident size stays at its high-water
mark. :func:`release` collects Python's garbage and asks glibc to return the free
pages (``malloc_trim``). Elsewhere (no glibc) it only collects garbage.

It changes no number, only how much memory a process holds; call it after freeing
something large (the open-loop problem once its solution is cached, a sweep task).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import sys
from functools import lru_cache


@lru_cache(maxsize=1)
def _malloc_trim():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim  # glibc only (musl has none)
    except (OSError, AttributeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return trim


def release() -> bool:
    """Collect garbage, then return free heap pages to the OS; True if ``malloc_trim`` ran."""
    gc.collect()
    trim = _malloc_trim()
    if trim is None:
        return False
    trim(0)
    return True
