"""What every worker of a run does once when it joins, before its first shard: load the shard task's kernels
(warm_up) and the run's teacher models (on the device the worker labels on,
worker_device.worker_process_device), tune its malloc when it runs them on its CPU (worker_memory.py), and,
on the embedded cluster's worker processes, log dask's lines into OUT/run.log. A dask WorkerPlugin, so workers
that join later (SLURM jobs that start late or replace others) get it too; the run submits its shards once the
workers up have set up. Each shard task takes the same device and sets its thread pools (worker_device.py)."""
from __future__ import annotations

import asyncio
import logging
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from distributed.diagnostics.plugin import WorkerPlugin

from ..teachers.stage import TeacherStage
from .worker_device import worker_process_device
from .worker_memory import tune_malloc

log = logging.getLogger("labelgen.engine")
LOAD_THREAD = "labelgen-teacher-load"
def warm_up(keypoints: bool = False) -> None:
    """Import the shard task's modules and load (or compile, the first time on a machine) the numba kernels a
    shard uses (startup.KERNEL_MODULES), so a worker's first shard is not charged them (the first numba call of
    a process loads them); run once per worker. keypoints: also those of the keypoint stage (compiled once per
    machine, loaded once per process)."""
    import tempfile

    from ..fields import stored_label_names
    from ..labels import compute_labels_batch
    from ..shards.writer import ShardWriter
    from .stages import pack  # noqa: F401  (the shard task: its loading, teachers and markers too)
    from .stats import ShardStats

    if keypoints:
        from ..ops.keypoints import KeypointConfig, detect_keypoints

        board = np.repeat(np.kron(np.indices((4, 4)).sum(axis=0) % 2 * 200, np.ones((6, 6))), 3).reshape(24, 24, 3)
        detect_keypoints(board.astype(np.uint8), KeypointConfig(num_homographies=2))

    depth, K = np.full((1, 8, 8), 2.0, np.float32), np.array([[[8.0, 0, 4], [0, 8.0, 4], [0, 0, 1]]])
    labels = {key: value[0] for key, value in compute_labels_batch(
        depth, K, classes=np.zeros((1, 8, 8), np.uint8), keys=stored_label_names()).items()}
    sample = {"name": "warm-up", "image": np.zeros((8, 8, 3), np.uint8), "depth": depth[0], "K": K[0], **labels}
    with ShardWriter(Path(tempfile.gettempdir()) / "labelgen-warm-up.h5", {}) as writer:  # in memory only
        writer.add(sample)  # every codec's encoder
        writer.abort()
    ShardStats().add({**labels, "unmapped": {}})


class WorkerSetup(WorkerPlugin):
    name = "labelgen-worker-setup"

    def __init__(self, keypoints: bool, log_file: str | None = None, teachers: TeacherStage | None = None,
                 device: str = "cpu"):
        self.keypoints = keypoints
        self.log_file = log_file        # set for local worker processes only (their stderr is the console)
        self.teachers = teachers or TeacherStage()
        self.device = device            # the device the run asked for (worker_process_device decides it here)

    async def setup(self, worker) -> None:
        from .run_log import worker_logs_into

        if self.forwards_on_cpu(str(worker.name)):
            tune_malloc()
        if self.log_file:
            worker_logs_into(self.log_file)
        warm_up(self.keypoints)
        if self.teachers.teachers:  # off the worker's event loop: a large checkpoint takes a while to load
            with ThreadPoolExecutor(1, thread_name_prefix=LOAD_THREAD) as thread:
                await asyncio.get_running_loop().run_in_executor(thread, self.load_teachers, str(worker.name))

    def forwards_on_cpu(self, worker_name: str) -> bool:
        """Whether this worker runs teacher forwards on its CPU: what its malloc settings are for."""
        return bool(self.teachers.teachers) and worker_process_device(self.device, worker_name) == "cpu"

    def load_teachers(self, worker_name: str) -> None:
        """Each teacher's model, loaded into this process's registry (labelgen.teachers.registry) for the
        shard tasks to find; a load that fails is kept there and reported by them."""
        from ..teachers.registry import preload_teacher

        device = worker_process_device(self.device, worker_name)
        for teacher in self.teachers.teachers:
            start = time.perf_counter()
            ok = preload_teacher(teacher, device)
            log.info("teacher %s (%s) %s on %s in %.1f s", teacher.role, teacher.config.model,
                     "loaded" if ok else "failed to load", device, time.perf_counter() - start)
