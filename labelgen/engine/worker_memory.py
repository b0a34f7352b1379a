"""glibc malloc settings for the processes that run shard tasks: one arena, large blocks from the heap rather
than mmap, no automatic trim; free memory goes back to the OS once per shard task (releasing_free_memory).

Why: with glibc's defaults every forward of a teacher pages its activations in afresh. A worker thread allocates
from an arena of its own, whose 64 MiB heaps are unmapped as soon as they empty, and any block over 32 MiB (the
mmap threshold's ceiling) is mmap'd and unmapped on every call: 4 MoGe-2 ViT-L forwards at 160x120 made 737,543
minor page faults in a worker thread and 7 in the main thread, +16 % of the forward's CPU time
(benchmarks/NOTES.md). dask's nanny also exports MALLOC_TRIM_THRESHOLD_=65536 to the workers it spawns, which
fixes the mmap threshold at 128 KiB. These settings change no computed value; they are a no-op where the C
library is not glibc.
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
import logging

log = logging.getLogger("labelgen.engine")

_M_TRIM_THRESHOLD, _M_MMAP_MAX, _M_ARENA_MAX = -1, -4, -8   # glibc's mallopt parameters (malloc.h)
NO_AUTOMATIC_TRIM = 2**31 - 1    # bytes free at the heap's top before glibc trims on its own (an int's maximum)
SETTINGS = ((_M_ARENA_MAX, 1), (_M_MMAP_MAX, 0), (_M_TRIM_THRESHOLD, NO_AUTOMATIC_TRIM))
# the same settings for a process about to start (glibc reads them at its start): SLURM jobs, spawned workers
ENVIRONMENT = {"MALLOC_ARENA_MAX": "1", "MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": str(NO_AUTOMATIC_TRIM)}


@functools.cache
def glibc():
    """glibc's handle, or None (musl, macOS: their malloc is left as it is)."""
    libc = ctypes.CDLL(ctypes.util.find_library("c") or None)
    if not hasattr(libc, "gnu_get_libc_version"):
        return None
    libc.mallopt.argtypes, libc.mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    libc.malloc_trim.argtypes, libc.malloc_trim.restype = [ctypes.c_size_t], ctypes.c_int
    return libc


def tune_malloc() -> bool:
    """Apply SETTINGS to this process (idempotent); whether it is glibc's. The arena limit binds threads that get
    an arena from now on: called before a worker's task threads start (a thread that already has an arena of its
    own keeps it)."""
    libc = glibc()
    if libc is None:
        return False
    for parameter, value in SETTINGS:
        if libc.mallopt(parameter, value) != 1:
            log.warning("mallopt(%d, %d) was refused; this worker keeps glibc's default for it", parameter, value)
    return True


@contextlib.contextmanager
def releasing_free_memory():
    """On leaving, give the heap's free pages back to the OS (malloc_trim): around each shard task, so a
    worker's memory between shards is what it holds, not its peak."""
    try:
        yield
    finally:
        libc = glibc()
        if libc is not None:
            libc.malloc_trim(0)
