"""DataLoader helpers: per-worker seeding and memory settings, a collate with a clear error, and make_loader,
the one DataLoader factory of training (resumable passes, persistent workers)."""
from __future__ import annotations

import random

import numpy as np
import torch
from torch.utils.data import DataLoader, default_collate

from ...errors import ShapeError
from ...process_memory import M_MMAP_THRESHOLD, M_TRIM_THRESHOLD, MMAP_THRESHOLD_MAX, apply_malloc_settings

TRIM_THRESHOLD = 512 << 20


def keep_freed_memory() -> bool:
    """Let glibc's malloc reuse freed blocks instead of handing them back to the kernel. A loader item allocates
    and frees maps of tens of MB per pair; with glibc's defaults much of it is returned (trimmed or unmapped)
    and faulted in again, zeroed, on the next item (benchmarks/pair_loading.py; benchmarks/NOTES.md). Blocks up to
    glibc's largest mmap threshold (32 MiB) now come from the heap, which keeps up to TRIM_THRESHOLD free. Returns
    False where the C library is not glibc: nothing to tune there."""
    return apply_malloc_settings(((M_MMAP_THRESHOLD, MMAP_THRESHOLD_MAX), (M_TRIM_THRESHOLD, TRIM_THRESHOLD)))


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


class EpochItems(torch.utils.data.Dataset):
    """dataset[(epoch, index)] = dataset[index] at that epoch: the epoch travels with the index, so a persistent
    worker's own copy of a dataset with set_epoch (PairDataset) draws the epoch the main process asked for."""

    def __init__(self, dataset):
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, key):
        epoch, index = key
        if epoch is not None and getattr(self.dataset, "epoch", None) != epoch:
            self.dataset.set_epoch(epoch)
        return self.dataset[index]


class EpochBatchSampler(torch.utils.data.Sampler):
    """Batches of (epoch, index) keys for EpochItems over one pass: a permutation seeded by seed + epoch (or
    in order), full batches only when drop_last, starting at batch `start` (a resumed run loads none of the
    skipped items). set_position(epoch, start) picks the pass; it also calls the dataset's set_epoch.
    Data-parallel: batch_size is the global batch, and rank r of `world` ranks gets its r-th of `world` equal
    slices of every batch (disjoint, the epoch covered once, whatever the world size)."""

    def __init__(self, dataset, batch_size: int, seed: int, *, shuffle: bool, drop_last: bool, rank: int = 0,
                 world: int = 1):
        super().__init__()
        self.dataset, self.batch_size, self.seed = dataset, batch_size, seed
        self.shuffle, self.drop_last = shuffle, drop_last
        self.epoch = self.start = 0
        self.rank, self.world = rank, world

    def set_position(self, epoch: int, start: int = 0) -> None:
        self.epoch, self.start = epoch, start
        if hasattr(self.dataset, "set_epoch"):
            self.dataset.set_epoch(epoch)

    def batches_per_epoch(self) -> int:
        n, b = len(self.dataset), self.batch_size
        return n // b if self.drop_last else -(-n // b)

    def __len__(self) -> int:
        return max(self.batches_per_epoch() - self.start, 0)

    def __iter__(self):
        n = len(self.dataset)
        order = (torch.randperm(n, generator=torch.Generator().manual_seed(self.seed + self.epoch))
                 if self.shuffle else torch.arange(n)).tolist()
        item_epoch = getattr(self.dataset, "epoch", None)  # the dataset's own (set_epoch), else none to pass on
        share = self.batch_size // self.world
        for k in range(self.start, self.batches_per_epoch()):
            first = k * self.batch_size + self.rank * share
            yield [(item_epoch, index) for index in order[first:first + share]]


def make_loader(dataset, batch_size: int = 8, num_workers: int = 0, seed: int = 0, *, shuffle: bool = True,
                drop_last: bool = True, pin_memory: bool = False, rank: int = 0, world: int = 1,
                **kwargs) -> DataLoader:
    """The DataLoader over ShardDataset / PairDataset (and any map-style dataset): a permutation per epoch
    seeded by seed + epoch, seed_worker, collate, and persistent workers across epochs (each keeps its own
    open HDF5 files; the epoch reaches their copy of the dataset with every index, see EpochItems).
    `loader.batch_sampler.set_position(epoch, start)` chooses the pass the next iteration gives. rank, world:
    this rank's slices of global batches of batch_size (EpochBatchSampler). Extra kwargs go to DataLoader."""
    sampler = EpochBatchSampler(dataset, batch_size, int(seed), shuffle=shuffle, drop_last=drop_last, rank=rank,
                                world=world)
    return DataLoader(EpochItems(dataset), batch_sampler=sampler, num_workers=num_workers, collate_fn=collate,
                      worker_init_fn=seed_worker, generator=torch.Generator().manual_seed(int(seed)),
                      pin_memory=pin_memory, persistent_workers=num_workers > 0, **kwargs)
