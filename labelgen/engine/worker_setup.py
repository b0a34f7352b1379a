"""What every worker of a run does once when it joins, before its first shard: load the shard task's kernels
and, on the embedded cluster's worker processes, log dask's lines into OUT/run.log. A dask WorkerPlugin, so
workers that join later (SLURM jobs that start late or replace others) get it too."""
from __future__ import annotations

from distributed.diagnostics.plugin import WorkerPlugin


class WorkerSetup(WorkerPlugin):
    name = "labelgen-worker-setup"

    def __init__(self, keypoints: bool, log_file: str | None = None):
        self.keypoints = keypoints
        self.log_file = log_file        # set for local worker processes only (their stderr is the console)

    def setup(self, worker) -> None:
        from .run_log import worker_logs_into
        from .stages.pack import warm_up

        if self.log_file:
            worker_logs_into(self.log_file)
        warm_up(self.keypoints)
