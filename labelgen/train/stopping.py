"""Ctrl-C and SIGTERM (a cancelled or preempted SLURM job) during `labelgen train`: the first one is recorded,
the step under way finishes, checkpoints/last.pt is written at it and TrainingStopped is raised; a second one
raises TrainingStopped at once (the last checkpoint written stays). The CLI prints its one line and exits
128 + the signal number. A signal sent to every process (Ctrl-C, scancel) also ends the DataLoader's workers; the
step under way has its batch already, and the next batch is not awaited."""
from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator

HANDLED = (signal.SIGINT, signal.SIGTERM)


class TrainingStopped(KeyboardInterrupt):
    """A signal stopped training; step: the step checkpointed on the way out, None when it stopped at once."""

    def __init__(self, signum: int, step: int | None = None):
        super().__init__(signal.Signals(signum).name)
        self.signum, self.step = signum, step

    @property
    def exit_code(self) -> int:
        return 128 + self.signum

    def line(self) -> str:
        name = signal.Signals(self.signum).name
        if self.step is None:
            return f"stopped at once by {name}; --resume continues from the last checkpoint written"
        return f"stopped by {name} after step {self.step}, checkpointed in checkpoints/last.pt; rerun with --resume"


def _no_op(_signum, _frame) -> None:
    pass


class StopRequest:
    """signum: the first SIGINT / SIGTERM received within stop_requests(), else None."""

    def __init__(self):
        self.signum: int | None = None


@contextlib.contextmanager
def stop_requests() -> Iterator[StopRequest]:
    """Within the block, the first SIGINT or SIGTERM sets the request's signum (and says on stderr that training
    stops after this step); the next raises TrainingStopped. Off the main thread signals keep their handlers
    and signum stays None."""
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return
    previous = {signum: signal.getsignal(signum) for signum in (*HANDLED, signal.SIGCHLD)}
    main_pid = os.getpid()

    def record(signum, _frame):
        if request.signum is not None:
            raise TrainingStopped(signum)
        request.signum = signum
        # torch's DataLoader raises from its SIGCHLD handler when a worker dies: under the step being finished.
        # A Python no-op, not SIG_DFL: a SIGCHLD already pending would print an "ignored" traceback
        signal.signal(signal.SIGCHLD, _no_op)
        if os.getpid() == main_pid:  # not in a forked DataLoader worker; os.write is safe in a handler
            os.write(2, f"\nlabelgen train: {signal.Signals(signum).name}: stopping after this step, with a "
                        "checkpoint (again: stop at once)\n".encode())

    for signum in HANDLED:
        signal.signal(signum, record)
    try:
        yield request
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
