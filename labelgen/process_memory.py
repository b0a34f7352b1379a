"""glibc malloc settings of this process (mallopt), and handing its free heap pages back to the OS (malloc_trim).
The settings themselves, and why, are their users': engine/worker_memory.py (shard tasks), train/data/loader.py
(loader workers). Nothing here changes a computed value; where the C library is not glibc (musl, macOS) it is a
no-op."""
from __future__ import annotations

import contextlib
import ctypes
import functools
import logging

log = logging.getLogger("labelgen")

# glibc's mallopt parameters (<malloc.h>)
M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD, M_MMAP_MAX = -1, -2, -3, -4
MMAP_THRESHOLD_MAX = 32 << 20    # the largest mmap threshold glibc takes (DEFAULT_MMAP_THRESHOLD_MAX, 64-bit)


@functools.cache
def glibc():
    """glibc's handle, or None (another C library: its malloc is left as it is)."""
    libc = ctypes.CDLL(None)   # the C library the interpreter runs on (find_library would spawn ldconfig)
    if not hasattr(libc, "gnu_get_libc_version"):
        return None
    libc.mallopt.argtypes, libc.mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    libc.malloc_trim.argtypes, libc.malloc_trim.restype = [ctypes.c_size_t], ctypes.c_int
    return libc


def apply_malloc_settings(settings: tuple[tuple[int, int], ...]) -> bool:
    """mallopt(parameter, value) for each pair (idempotent); whether this is glibc. A refused one is logged and
    left at glibc's default."""
    libc = glibc()
    if libc is None:
        return False
    for parameter, value in settings:
        if libc.mallopt(parameter, value) != 1:
            log.warning("mallopt(%d, %d) was refused; this process keeps glibc's default for it", parameter, value)
    return True


@contextlib.contextmanager
def releasing_free_memory():
    """On leaving, give the heap's free pages back to the OS (malloc_trim): after a unit of work whose peak
    the process need not keep."""
    try:
        yield
    finally:
        libc = glibc()
        if libc is not None:
            libc.malloc_trim(0)
