"""An existing dask.distributed scheduler (engine.scheduler tcp://HOST:PORT) and the workers connected to it."""
from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING

from ...errors import ConfigError
from .base import Executor

if TYPE_CHECKING:
    from ..worker_watch import MissingWorkers

ADDRESS_PREFIX = "tcp://"
SCHEDULER_CONNECT_S = 30   # how long a run waits for an external dask scheduler to answer


class ExternalScheduler(Executor):
    """Workers someone else started; tasks run in the worker threads connected when they are planned."""

    @property
    def address(self) -> str:
        return self.engine.scheduler

    def describe(self) -> str:
        return f"the dask cluster at {self.address}"

    def slots(self, client) -> int:
        return max(1, sum(client.nthreads().values()))

    def startup_wait(self) -> str:
        return (f"connecting to the dask scheduler at {self.address} (waits up to {SCHEDULER_CONNECT_S} s for it "
                "to answer)")

    def missing_workers(self) -> MissingWorkers:
        from ..worker_watch import MissingWorkers  # tqdm: not on the CLI's early path (see base.py)

        return MissingWorkers(self.address)

    @contextlib.contextmanager
    def open_client(self):
        from distributed import Client

        try:
            client = Client(self.address, timeout=f"{SCHEDULER_CONNECT_S}s")
        except OSError as err:
            raise ConfigError(f"cannot reach the dask scheduler at {self.address}: {err}",
                              hint="start it with `dask scheduler` and workers with `dask worker ADDRESS`, on a GPU "
                                   "node `dask worker ADDRESS --resources GPU=1`") from None
        with client:
            yield client
