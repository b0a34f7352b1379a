"""The embedded local dask cluster (engine.scheduler threads | processes), the default: its worker processes are
forked from a fork server with the shard task's modules loaded."""
from __future__ import annotations

import contextlib
import functools
import logging
import multiprocessing

from ...device import resolve_device
from ...errors import LabelgenError
from ..run_log import LOG_FILE
from ..worker_device import GPU_RESOURCE
from .base import Executor, in_process_scheduler

log = logging.getLogger("labelgen.engine")


class EmbeddedCluster(Executor):
    """engine.workers worker processes (scheduler processes) or threads of one worker (threads) on this
    machine, with the scheduler in this process."""

    runs_here = True

    def describe(self) -> str:
        workers = self.engine.workers
        return f"{workers} worker{'s' * (workers != 1)} ({self.engine.scheduler})"

    def slots(self, client) -> int:
        return self.engine.workers

    def worker_device(self) -> str:
        """The device resolved here: the workers share this machine's GPUs."""
        return self._device

    @functools.cached_property
    def _device(self) -> str:
        return resolve_device(self.engine.device)

    def workers_log_to_console(self) -> bool:
        return self.engine.scheduler == "processes"

    @contextlib.contextmanager
    def open_client(self):
        """The client of a fresh local cluster; one that failed to start (its fork server killed, say) is tried
        once more, then its failure is one LabelgenError."""
        with contextlib.ExitStack() as stack:
            try:
                client = stack.enter_context(self._client())
            except LabelgenError:
                raise
            except Exception as err:  # noqa: BLE001 - logged, and the start is tried once more
                log.warning("the local workers failed to start (%r); starting them again", err)
                client = self._client_again(stack)
            yield client

    def _client_again(self, stack: contextlib.ExitStack):
        self.prestart_workers()  # a fresh fork server if the old one is gone
        try:
            return stack.enter_context(self._client())
        except Exception as err:
            log.exception("the local workers failed to start again")
            raise LabelgenError(f"the local dask workers could not start: {err}", kind="workers_failed",
                                hint=f"see {LOG_FILE} in the output folder; rerun the same command") from None

    def _client(self):
        settings = {}
        if self._forks_workers():
            self.prestart_workers()  # a no-op when the caller started it earlier
            settings["distributed.worker.multiprocessing-method"] = "forkserver"
        return in_process_scheduler(self.engine, self._start_cluster, settings)

    def _start_cluster(self):
        from distributed import LocalCluster

        threads, workers = self.engine.scheduler == "threads", self.engine.workers
        return LocalCluster(n_workers=1 if threads else workers, threads_per_worker=workers if threads else 1,
                            processes=not threads, dashboard_address=None,
                            resources={GPU_RESOURCE: 1} if self.gpu_tasks() else None,
                            silence_logs=logging.WARNING,
                            # no dashboard, and the scheduler's bare HTTP server on any free port (by
                            # default it tries 8787 and warns when another cluster holds it)
                            scheduler_kwargs={"dashboard_address": ":0"})

    def _forks_workers(self) -> bool:
        return self.engine.scheduler == "processes" and "forkserver" in multiprocessing.get_all_start_methods()

    def prestart_workers(self) -> None:
        """Start the fork server that local worker processes are forked from, with the shard task's modules and
        kernels preloaded (engine/worker_preload.py): its imports then overlap the caller's own work, and are
        paid once rather than once per worker. Only for worker processes; a worker that dies is restarted the
        dask default way (spawned)."""
        if not self._forks_workers():
            return
        import multiprocessing.forkserver

        multiprocessing.get_context("forkserver").set_forkserver_preload(["labelgen.engine.worker_preload"])
        multiprocessing.forkserver.ensure_running()
