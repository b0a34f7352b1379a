"""Ctrl-C and SIGTERM (a cancelled or preempted SLURM job) during `labelgen run`: the first one raises
RunInterrupted in the main thread, so the run unwinds through its cleanup (workers and SLURM jobs stopped, temp
files removed, the lock released); signals after it are ignored until that is done. The CLI then prints one
line and exits 128 + the signal number."""
from __future__ import annotations

import contextlib
import signal
import threading

HANDLED = (signal.SIGINT, signal.SIGTERM)


class RunInterrupted(KeyboardInterrupt):
    """A signal stopped the run. A KeyboardInterrupt, so `except Exception` blocks let it pass."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.shards_done: int | None = None     # filled in by the run once its workers are down
        self.shards_total: int | None = None

    @property
    def exit_code(self) -> int:
        return 128 + self.signum

    def line(self) -> str:
        if self.shards_total is None:
            return "interrupted before labelling started; rerun the same command to start again"
        return (f"interrupted: {self.shards_done}/{self.shards_total} shards complete; rerun the same command to "
                "resume")


@contextlib.contextmanager
def signals_interrupt_the_run():
    """Within the block (main thread only; elsewhere a no-op), SIGINT and SIGTERM raise RunInterrupted once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.getsignal(signum) for signum in HANDLED}

    def interrupt(signum, _frame):
        for other in HANDLED:  # the cleanup that follows must not be cut short by the next Ctrl-C
            signal.signal(other, signal.SIG_IGN)
        raise RunInterrupted(signum)

    for signum in HANDLED:
        signal.signal(signum, interrupt)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def ignore_terminal_interrupts() -> None:
    """In a local worker process: Ctrl-C reaches the whole process group, but the run stops its workers
    itself (a worker that took it would print a KeyboardInterrupt traceback)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def keeping_signal_handlers():
    """Restore the SIGINT/SIGTERM handlers after the block: dask_jobqueue installs its own at import."""
    previous = {signum: signal.getsignal(signum) for signum in HANDLED}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
