"""Loader helpers: a worker's malloc keeps freed memory (no page faults per item)."""
import platform
import subprocess
import sys

import pytest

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
    out = subprocess.run([sys.executable, "-c", CHURN], capture_output=True, text=True, check=True).stdout
    default, kept, applied = out.split()
    assert applied == "True" and int(default) > 1000 and int(kept) < int(default) / 100

