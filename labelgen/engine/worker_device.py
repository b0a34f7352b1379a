"""On a dask worker: which device it labels on (one GPU per worker rank, decided once per worker process), its
thread pools, and the resource GPU workers declare."""
from __future__ import annotations

import os
import re
import sys

from ..device import resolve_device

GPU_RESOURCE = "GPU"
PROCESSES_PER_JOB_ENV = "LABELGEN_WORKER_PROCESSES"   # exported by labelgen's SLURM job script
_DEVICES: dict[str, str] = {}   # the device a run asked for -> the one this worker process labels on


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


def worker_process_device(requested: str, worker_name: str | None = None) -> str:
    """The device this worker process labels on for a run that asked for `requested` (worker_device:
    plain 'cuda' on a multi-GPU node is the GPU of the worker's rank). Decided once per process, at the worker's
    setup or else at its first task, so its teachers and every shard task of it use the same device.
    worker_name: the worker's dask name, where get_worker() does not know it (outside a task)."""
    if requested not in _DEVICES:
        _DEVICES[requested] = worker_device(requested, worker_name)
    return _DEVICES[requested]


def one_thread_per_task(device: str) -> None:
    """Each dask worker thread runs one shard; nested OpenCV/torch thread pools would oversubscribe. Called by
    every task: torch may have been imported since the last (a CPU run of the label ops does not import it;
    nor does this unless something else did)."""
    import cv2

    cv2.setNumThreads(1)
    if device != "cpu" or "torch" in sys.modules:
        import torch

        torch.set_num_threads(1)
