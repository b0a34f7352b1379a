"""The malloc settings of a worker that runs teacher forwards on its CPU (set by worker_setup.py, applied by
labelgen/process_memory.py): large blocks from the heap rather than mmap, and neither the heap's top trimmed nor a
thread arena's emptied heaps unmapped; each shard task of such a worker hands its free pages back when it ends
(after_shard_task, stages/pack.py), so the worker keeps its shard's peak no longer than the shard.

Why: with glibc's defaults every forward pages its activations in again, zeroed. A worker thread allocates from
an arena of its own, whose 64 MiB heaps are unmapped as soon as they empty, and a block over 32 MiB (the mmap
threshold's ceiling) is mmap'd and unmapped on every call: 4 MoGe-2 ViT-L forwards at 160x120 made 737,543 minor
page faults in a worker thread against 7 in the main thread, the forward +10 to +18 % (benchmarks/NOTES.md).
Set at run time, so for every kind of worker alike; a block over 64 MiB in a thread's arena is still mmap'd.
Not for the CPU label and keypoint path, nor GPU workers (whose activations are not malloc's): a single arena,
the other cure, made the keypoint command 6 % slower.
"""
from __future__ import annotations

import contextlib

from ..process_memory import (
    M_MMAP_MAX,
    M_TOP_PAD,
    M_TRIM_THRESHOLD,
    apply_malloc_settings,
    releasing_free_memory,
)

KEEP_ALL = 2**31 - 1   # bytes: glibc trims a heap only beyond this much free at its top, and keeps this much pad
SETTINGS = ((M_MMAP_MAX, 0), (M_TRIM_THRESHOLD, KEEP_ALL), (M_TOP_PAD, KEEP_ALL))
_tuned = False   # whether tune_malloc ran in this process


def tune_malloc() -> bool:
    """Apply SETTINGS to this process, for every arena at once (idempotent); whether its C library is glibc."""
    global _tuned
    _tuned = apply_malloc_settings(SETTINGS)
    return _tuned


def after_shard_task():
    """A context around a shard task: in a tuned process the heap's free pages go back to the OS when it ends."""
    return releasing_free_memory() if _tuned else contextlib.nullcontext()
