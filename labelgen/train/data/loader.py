"""DataLoader helpers: per-worker seeding and memory settings, a collate with a clear error, and make_loader."""
from __future__ import annotations

import ctypes
import random

import numpy as np
import torch
from torch.utils.data import DataLoader, default_collate

from ...errors import ShapeError

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3     # glibc <malloc.h> mallopt parameters
MMAP_THRESHOLD = 32 << 20                        # glibc's largest (DEFAULT_MMAP_THRESHOLD_MAX on 64-bit)
TRIM_THRESHOLD = 512 << 20


def keep_freed_memory() -> bool:
    """Let glibc's malloc reuse freed blocks instead of handing them back to the kernel. A loader item allocates
    and frees some 20 MB of maps per pair; with glibc's defaults much of it is returned (trimmed or unmapped)
    and faulted in again, zeroed, on the next item: about 6000 page faults and a third of the CPU time per
    400 x 400 pair (benchmarks/pair_loading.py). Blocks up to 32 MB now come from the heap, which keeps up to
    512 MB free. Returns False where the C library has no mallopt (not glibc): nothing to tune there."""
    mallopt = getattr(ctypes.CDLL(None), "mallopt", None)
    if mallopt is None:
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))


def seed_worker(worker_id: int) -> None:
    """worker_init_fn: seed numpy and random from torch's per-worker seed (the datasets' own draws depend
    on the index only) and keep_freed_memory(). It does not touch OpenCV's thread pool: cv2.setNumThreads
    in a forked worker deadlocks once the parent has used the pool."""
    seed = torch.initial_seed() % 2**32
    np.random.seed(seed)
    random.seed(seed)
    keep_freed_memory()


def collate(items: list[dict]) -> dict:
    """Stack items (nested dicts of tensors, names as lists); items of unequal shape raise ShapeError."""
    try:
        return default_collate(items)
    except RuntimeError as err:
        raise ShapeError(f"cannot batch items of different shapes: {err}",
                         hint="give the dataset a fixed crop=(H, W), or use batch_size=1") from err


def make_loader(dataset, batch_size: int = 8, num_workers: int = 0, seed: int = 0, *, shuffle: bool = True,
                drop_last: bool = True, pin_memory: bool = False, **kwargs) -> DataLoader:
    """A DataLoader over ShardDataset / PairDataset: seeded shuffling, seed_worker, collate, and
    persistent workers (each keeps its own open HDF5 files), except for a dataset with set_epoch: persistent
    workers hold their own copy of it, so a set_epoch in the main process would never reach them.
    Extra kwargs go to DataLoader."""
    generator = torch.Generator().manual_seed(int(seed))
    persistent = num_workers > 0 and not hasattr(dataset, "set_epoch")
    return DataLoader(dataset, batch_size=batch_size, shuffle=shuffle, num_workers=num_workers,
                      collate_fn=collate, worker_init_fn=seed_worker, generator=generator,
                      drop_last=drop_last, pin_memory=pin_memory, persistent_workers=persistent, **kwargs)
