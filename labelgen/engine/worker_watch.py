"""While a run's shard tasks wait on an external dask scheduler (`--scheduler tcp://...`): when no worker is
connected there, say so once a minute. The scheduler keeps the tasks and runs them when workers come back (the
run resumes by itself), so without a word the run would only seem to hang."""
from __future__ import annotations

import contextlib
import logging
import sys
import threading
import time
from collections.abc import Callable

from tqdm import tqdm

log = logging.getLogger("labelgen.engine")

NO_WORKER_NOTE_S = 60.0   # a note per this many seconds without a connected worker
POLL_S = 2.0              # how often the scheduler is asked


def _say(line: str) -> None:
    log.warning("%s", line)
    tqdm.write(line, file=sys.stderr)


class MissingWorkers:
    """update(connected, waiting) with the count of connected workers, as often as it is known: says once a
    minute while it is 0 (`waiting`: what waits for a worker) and once when a worker is back."""

    def __init__(self, address: str):
        self.address, self.gone_since, self.notes = address, None, 0

    def update(self, connected: int, waiting: str) -> None:
        now = time.monotonic()
        if connected:
            if self.notes:
                _say(f"labelgen run: {connected} dask worker(s) connected to {self.address} now; the run goes on")
            self.gone_since, self.notes = None, 0
        elif self.gone_since is None:
            self.gone_since = now
        elif now - self.gone_since >= (self.notes + 1) * NO_WORKER_NOTE_S:
            self.notes += 1
            _say(f"labelgen run: no dask worker connected to {self.address} for "
                 f"{(now - self.gone_since) / 60:.0f} min; {waiting} (start workers with `dask worker {self.address}`)")


@contextlib.contextmanager
def noting_missing_workers(client, missing: MissingWorkers, shards_left: Callable[[], int]):
    """Watch `client`'s workers (in a thread of its own) for the duration of the block, telling `missing`."""
    stop = threading.Event()
    thread = threading.Thread(target=_watch, args=(client, missing, shards_left, stop), daemon=True,
                              name="labelgen-worker-watch")
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def _watch(client, missing: MissingWorkers, shards_left: Callable[[], int], stop: threading.Event) -> None:
    while not stop.wait(POLL_S):
        try:
            connected = len(client.nthreads())
        except Exception as err:  # noqa: BLE001 - the scheduler unreachable for a moment: the run reports that
            log.info("could not ask the scheduler for its workers: %r", err)
            continue
        missing.update(connected, f"{shards_left()} shard(s) wait for one")
