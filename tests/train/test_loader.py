"""Loader helpers: a worker's malloc keeps freed memory (no page faults per item)."""
import os
import platform
import subprocess
import sys

import pytest
import torch

from labelgen.train.data.loader import make_loader

CHURN = """
import resource
import numpy as np
from labelgen.train.data.loader import keep_freed_memory

def faults():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(10):
        maps = [np.ones((400 + 10 * (k % 3), 400, 3), np.float32) for k in range(8)]  # a loader item's maps
        del maps
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

faults()
default = faults()
applied = keep_freed_memory()
faults()
print(default, faults(), applied)
"""


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_keep_freed_memory_stops_page_faults_on_allocation_churn():
    env = {key: value for key, value in os.environ.items() if not key.startswith("MALLOC_")}  # glibc's defaults
    out = subprocess.run([sys.executable, "-c", CHURN], capture_output=True, text=True, check=True, env=env).stdout
    default, kept, applied = out.split()
    assert applied == "True" and int(default) > 1000 and int(kept) < int(default) / 100



class EpochProbe(torch.utils.data.Dataset):
    """Items (index, epoch, worker pid): what a loader worker's copy of the dataset saw."""

    def __init__(self):
        self.epoch = 0

    def set_epoch(self, epoch):
        self.epoch = epoch

    def __len__(self):
        return 4

    def __getitem__(self, index):
        return torch.tensor([index, self.epoch, os.getpid()])


def test_workers_persist_across_epochs_and_see_each_epoch():
    loader = make_loader(EpochProbe(), batch_size=2, num_workers=1, seed=0)
    seen = []
    for epoch in range(3):
        loader.batch_sampler.set_position(epoch, start=1 if epoch == 2 else 0)
        seen.append(torch.cat(list(loader)))
    assert [len(items) for items in seen] == [4, 4, 2]  # epoch 2 resumed at its second batch
    assert [set(items[:, 1].tolist()) for items in seen] == [{0}, {1}, {2}]
    pids = {pid for items in seen for pid in items[:, 2].tolist()}
    assert len(pids) == 1 and os.getpid() not in pids  # one worker process served every epoch
    assert sorted(seen[0][:, 0].tolist()) == [0, 1, 2, 3] and seen[0][:, 0].tolist() != seen[1][:, 0].tolist()
