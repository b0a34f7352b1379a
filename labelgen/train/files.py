"""Files of a training run directory: its lock, atomic replacement with unique temp names, and OSErrors (a
full disk) as one OutputError naming the file instead of a traceback."""
from __future__ import annotations

import contextlib
from collections.abc import Callable
from pathlib import Path

from ..files.atomic import TMP_MARK, atomic_open
from ..files.lock import exclusive
from ..files.writing import writing_into

OPTION, RERUN = "--run-dir", "rerun (with --resume once checkpoints/last.pt exists)"   # hints of a refused write


def _writing(folder: Path, doing: str):
    """writing_into, with the hints of `labelgen train`."""
    return writing_into(folder, doing, OPTION, RERUN)


@contextlib.contextmanager
def locked_run_dir(run_dir: Path):
    """Hold RUN_DIR/.lock for the whole training: a second `labelgen train` into it fails at once. Temp files
    a killed run left (only a lock holder writes them) are removed first."""
    run_dir = Path(run_dir)
    with exclusive(run_dir, command="labelgen train", option=OPTION):
        with _writing(run_dir, "removing a killed run's temp files"):
            for stale in [*run_dir.glob(f"*{TMP_MARK}*"), *run_dir.glob(f"*/*{TMP_MARK}*")]:
                stale.unlink()
        yield


def replace_atomically(path: Path, write: Callable[[object], None], doing: str) -> None:
    """Call write(binary file) on a temp file beside `path`, then rename it over `path` (files.atomic).
    On any failure (a full disk: OutputError kind disk_full naming the file) the temp file is removed and
    `path` keeps its previous content."""
    path = Path(path)
    with _writing(path.parent, doing):
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(path) as handle:
            write(handle)


def append_or_nothing(path: Path, data: bytes, doing: str) -> None:
    """Append `data` to `path`; a failed write (a full disk) cuts the file back to its previous length, so
    it never ends in a partial line."""
    with _writing(path.parent, doing), open(path, "ab") as handle:
        start = handle.tell()
        try:
            handle.write(data)
            handle.flush()
        except OSError:
            handle.truncate(start)
            raise


def remove_file(path: Path, doing: str) -> None:
    """Unlink `path` (already gone is fine); a refused removal is one OutputError naming it."""
    path = Path(path)
    with _writing(path.parent, doing):
        path.unlink(missing_ok=True)
