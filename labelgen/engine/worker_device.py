"""On a dask worker: which device it labels on (one GPU per worker rank) and the resource GPU workers declare."""
from __future__ import annotations

import os
import re

from ..device import resolve_device

GPU_RESOURCE = "GPU"
PROCESSES_PER_JOB_ENV = "LABELGEN_WORKER_PROCESSES"   # exported by labelgen's SLURM job script


def worker_device(name: str, worker_name: str | None = None) -> str:
    """resolve_device on a dask worker: plain 'cuda' on a multi-GPU node becomes cuda:<worker rank>.
    worker_name: the worker's dask name, where get_worker() does not know it (outside a task)."""
    return resolve_device(name, _worker_rank(worker_name))


def _worker_rank(worker_name: str | None = None) -> int:
    """This worker process's index among the dask workers sharing its GPUs: LocalCluster names workers 0..N-1;
    a dask-jobqueue job of N > 1 processes names them JOB-0..JOB-(N-1) (`dask worker --nworkers N` appends the
    index), and a job of one process is rank 0 whatever its job number (the job script exports
    PROCESSES_PER_JOB_ENV). 0 outside a worker."""
    if os.environ.get(PROCESSES_PER_JOB_ENV) == "1":
        return 0
    if worker_name is None:
        try:
            from distributed import get_worker

            worker_name = str(get_worker().name)
        except ValueError:  # not running on a dask worker
            return 0
    digits = re.search(r"(\d+)$", worker_name)
    return int(digits.group(1)) if digits else 0
