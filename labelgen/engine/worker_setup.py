"""What every worker of a run does once when it joins, before its first shard: load the shard task's kernels
and the run's teacher models (on the worker's device), and, on the embedded cluster's worker processes, log
dask's lines into OUT/run.log. A dask WorkerPlugin, so workers that join later (SLURM jobs that start late or
replace others) get it too; the run submits its shards once the workers up have set up."""
from __future__ import annotations

import asyncio
import logging
import time
from concurrent.futures import ThreadPoolExecutor

from distributed.diagnostics.plugin import WorkerPlugin

from ..teachers.stage import TeacherStage

log = logging.getLogger("labelgen.engine")
LOAD_THREAD = "labelgen-teacher-load"


class WorkerSetup(WorkerPlugin):
    name = "labelgen-worker-setup"

    def __init__(self, keypoints: bool, log_file: str | None = None, teachers: TeacherStage | None = None,
                 device: str = "cpu"):
        self.keypoints = keypoints
        self.log_file = log_file        # set for local worker processes only (their stderr is the console)
        self.teachers = teachers or TeacherStage()
        self.device = device            # the shard tasks' device, resolved on the worker as they resolve it

    async def setup(self, worker) -> None:
        from .run_log import worker_logs_into
        from .stages.pack import warm_up

        if self.log_file:
            worker_logs_into(self.log_file)
        warm_up(self.keypoints)
        if self.teachers.teachers:  # off the worker's event loop: a large checkpoint takes a while to load
            with ThreadPoolExecutor(1, thread_name_prefix=LOAD_THREAD) as thread:
                await asyncio.get_running_loop().run_in_executor(thread, self.load_teachers, str(worker.name))

    def load_teachers(self, worker_name: str) -> None:
        """Each teacher's model, loaded into this process's registry (labelgen.teachers.registry) for the
        shard tasks to find; a load that fails is kept there and reported by them."""
        from ..teachers.registry import preload_teacher
        from .worker_device import worker_device

        device = worker_device(self.device, worker_name)
        for teacher in self.teachers.teachers:
            start = time.perf_counter()
            ok = preload_teacher(teacher, device)
            log.info("teacher %s (%s) %s on %s in %.1f s", teacher.role, teacher.config.model,
                     "loaded" if ok else "failed to load", device, time.perf_counter() - start)
