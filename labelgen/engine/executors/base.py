"""What an executor (where a run's shard tasks run) tells and gives the run; executors/__init__.py picks one."""
from __future__ import annotations

import abc
import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from ..engine_section import EngineConfig

if TYPE_CHECKING:  # its tqdm import would delay the CLI's first step, the local fork server's start
    from ..worker_watch import MissingWorkers


class Executor(abc.ABC):
    """Where one run's shard tasks run. engine: the recipe's engine section; out_dir: the run's output folder
    (absolute)."""

    runs_here = False   # workers on this machine, sharing its numba cache (the CLI notes a first compile)

    def __init__(self, engine: EngineConfig, out_dir: Path):
        self.engine, self.out_dir = engine, out_dir

    @abc.abstractmethod
    def describe(self) -> str:
        """The workers in the run's first line: "2 workers (processes)", "the dask cluster at tcp://..."."""

    @abc.abstractmethod
    def slots(self, client) -> int:
        """How many tasks can run at once: the worker threads the shard plan is made for."""

    @abc.abstractmethod
    def open_client(self) -> contextlib.AbstractContextManager:
        """A context manager giving the run's dask Client; closes what it started."""

    def worker_device(self) -> str:
        """The device the shard tasks carry: here the configured name, resolved on each worker
        (worker_device.worker_device), whose GPUs this machine cannot see."""
        return self.engine.device

    def gpu_tasks(self) -> bool:
        """Whether shard tasks must go to workers declaring the GPU resource."""
        return self.worker_device().startswith("cuda")

    def workers_log_to_console(self) -> bool:
        """Whether the workers are processes of this machine whose stderr is the console (their dask lines then
        go to OUT/run.log)."""
        return False

    def startup_wait(self) -> str | None:
        """What the run's start waits on that may not be there, and for how long (the CLI says it at once: an
        absent scheduler or controller is otherwise seconds of silence); None when the run starts its workers."""
        return None

    def missing_workers(self) -> MissingWorkers | None:
        """What notes a time without any connected worker; None where the run's own workers are awaited."""
        return None

    def import_backend(self) -> None:
        """Import what the executor needs that must be imported in the main thread (called there)."""

    def prestart_workers(self) -> None:
        """Start what the workers are started from ahead of open_client, so their start overlaps the caller's
        work. Safe to call again."""


@contextlib.contextmanager
def in_process_scheduler(engine: EngineConfig, start_cluster: Callable, settings: dict | None = None) -> Iterator:
    """A Client of the cluster start_cluster() gives, whose scheduler runs in this process: a worker that dies
    mid-task makes it resubmit the task elsewhere, up to engine.retries times (an external scheduler keeps its
    own setting). settings: more dask config for the cluster's start."""
    import dask
    from distributed import Client

    with dask.config.set({"distributed.scheduler.allowed-failures": engine.retries, **(settings or {})}):
        cluster = start_cluster()
    with cluster, Client(cluster) as client:
        yield client
