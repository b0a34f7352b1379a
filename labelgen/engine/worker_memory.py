"""The malloc settings of the processes that run shard tasks: one arena, large blocks from the heap rather than
mmap, no automatic trim (labelgen/process_memory.py applies them); each shard task hands the free pages back
when it ends (stages/pack.py).

Why: with glibc's defaults every forward of a teacher pages its activations in afresh. A worker thread allocates
from an arena of its own, whose 64 MiB heaps are unmapped as soon as they empty, and any block over 32 MiB (the
mmap threshold's ceiling) is mmap'd and unmapped on every call: 4 MoGe-2 ViT-L forwards at 160x120 made 737,543
minor page faults in a worker thread and 7 in the main thread, +16 % of the forward's CPU time
(benchmarks/NOTES.md). dask's nanny also exports MALLOC_TRIM_THRESHOLD_=65536 to the workers it spawns, which
fixes the mmap threshold at 128 KiB.
"""
from __future__ import annotations

from ..process_memory import M_ARENA_MAX, M_MMAP_MAX, M_TRIM_THRESHOLD, apply_malloc_settings

NO_AUTOMATIC_TRIM = 2**31 - 1    # bytes free at the heap's top before glibc trims on its own (an int's maximum)
SETTINGS = ((M_ARENA_MAX, 1), (M_MMAP_MAX, 0), (M_TRIM_THRESHOLD, NO_AUTOMATIC_TRIM))
# the same settings for processes about to start (glibc reads them at its start): a SLURM job's
ENVIRONMENT = {"MALLOC_ARENA_MAX": "1", "MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": str(NO_AUTOMATIC_TRIM)}


def tune_malloc() -> bool:
    """Apply SETTINGS to this process (idempotent); whether it is glibc's. The arena limit binds threads that get
    an arena from now on: called before a worker's task threads start (a thread that already has an arena of its
    own keeps it)."""
    return apply_malloc_settings(SETTINGS)
