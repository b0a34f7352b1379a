"""TensorBoard logging of a run (RUN/tb) through torch.utils.tensorboard; tensorboard is the optional `train`
extra, and a run without it trains on with one warning line.

The SummaryWriter writes from a thread of its own; what that thread hits (a read-only RUN/tb, a full disk)
tensorboard re-raises at the writer's next call in the main loop. Here that is one line naming RUN/tb, never the
thread's traceback: at the start an OutputError (nothing trained yet), later a warning, after which RUN/tb gets
nothing more while training, its checkpoints and the loss log go on (a full disk then stops the run at the next
checkpoint, naming the checkpoint)."""
from __future__ import annotations

import os
import sys
import threading
from pathlib import Path

from tqdm import tqdm

from ..errors import OutputError
from ..files.writing import output_error

TB_DIR = "tb"
NO_BOARD = "--run-dir, or set train.tensorboard=false"


def _why(err: Exception) -> str:
    if isinstance(err, OSError) and err.strerror:
        return f"{err.strerror}: {os.fsdecode(err.filename)}" if err.filename else err.strerror  # tensorboard: bytes
    return str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__


def _quiet_writer_threads() -> None:
    """Keep Python from printing the traceback of a dying tensorboard writer thread: tensorboard keeps its error
    and re-raises it in the main thread, where Board reports it as one line."""
    from tensorboard.summary.writer.event_file_writer import _AsyncWriterThread

    previous = threading.excepthook
    if getattr(previous, "labelgen_board", False):
        return

    def hook(args):
        if not isinstance(args.thread, _AsyncWriterThread):
            previous(args)

    hook.labelgen_board = True
    threading.excepthook = hook


class Board:
    """A SummaryWriter's add_scalar / add_image / close; the first error writing RUN/tb (`folder`) is one
    warning line, and the calls after it do nothing."""

    def __init__(self, writer, folder: Path):
        self.writer, self.folder = writer, folder

    def _call(self, method: str, *args) -> None:
        if self.writer is None:
            return
        try:
            getattr(self.writer, method)(*args)
        except Exception as err:  # noqa: BLE001 - whatever the writer thread hit comes back here, any type
            writer, self.writer = self.writer, None
            tqdm.write(f"labelgen train: warning: cannot write {self.folder} ({_why(err)}); TensorBoard logging "
                       "stops here; training, its checkpoints and the loss log go on", file=sys.stderr)
            _close_after_failure(writer)

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        self._call("add_scalar", tag, value, step)

    def add_image(self, tag: str, image, step: int) -> None:
        self._call("add_image", tag, image, step)

    def close(self) -> None:
        """Flush (which raises what the writer thread hit since the last call), then close."""
        self._call("flush")
        self._call("close")


def _close_after_failure(writer) -> None:
    """Stop a failed writer's thread and file; its errors now are the failure already reported."""
    try:
        writer.close()
    except Exception:  # noqa: BLE001, S110 - the same failure, reported once by the caller
        pass


def open_board(run_dir: Path, enabled: bool, resumed_at: int | None = None) -> Board | None:
    """A Board on RUN/tb, or None when disabled or not installed. resumed_at: the checkpoint's step of a resumed
    run; events the interrupted run logged after it are purged (they are logged again). An RUN/tb that cannot be
    written is an OutputError naming it."""
    if not enabled:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        print("labelgen train: warning: tensorboard is not installed, so RUN/tb gets no logs "
              "(pip install 'labelgen[train]', or set train.tensorboard=false)", file=sys.stderr)
        return None
    _quiet_writer_threads()
    folder = Path(run_dir) / TB_DIR
    purge = None if resumed_at is None else resumed_at + 1
    try:
        writer = SummaryWriter(log_dir=str(folder), purge_step=purge)  # writes and flushes a first event
    except OSError as err:
        error = output_error(err, folder, "writing its first TensorBoard event", NO_BOARD, "rerun")
        raise OutputError(f"cannot write the TensorBoard folder ({_why(err)})", path=folder, kind=error.kind,
                          hint=error.hint) from None
    return Board(writer, folder)


def write_scalars(board, step: int, scalars: dict[str, float]) -> None:
    for tag, value in scalars.items():
        board.add_scalar(tag, value, step)
