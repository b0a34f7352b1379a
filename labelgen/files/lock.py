"""A folder's lock, FOLDER/.lock: one labelgen command at a time writes into a folder (labelgen run's OUT,
labelgen train's RUN_DIR, labelgen eval's --out)."""
from __future__ import annotations

import contextlib
import fcntl
import os
import re
from pathlib import Path

from ..errors import ConfigError, OutputError
from .writing import writing_into

LOCK_FILE = ".lock"
HOLDER = re.compile(r"labelgen [a-z-]+ \(pid \d+\)")   # what a lock holder writes into OUT/.lock


def _refuse_a_file(out_dir: Path, option: str) -> None:
    """OutputError when out_dir, or the nearest of its folders that exists, is a file (mkdir would say only
    "File exists" or "Not a directory")."""
    existing = next((path for path in (out_dir, *out_dir.parents) if os.path.lexists(path)), None)
    if existing is not None and not existing.is_dir():
        where = "is a file" if existing == out_dir else f"lies under {existing}, which is a file"
        raise OutputError(f"the output folder {where}, not a folder", path=out_dir, kind="output_not_a_folder",
                          hint=f"give {option} a folder (new or one labelgen wrote), not a file")


@contextlib.contextmanager
def exclusive(out_dir: Path, command: str = "labelgen run", option: str = "--out"):
    """Hold OUT/.lock: a second `command` (labelgen run, eval, train) into the same folder fails at once
    instead of deleting or overwriting our temp files. The kernel drops the lock when the process dies, kill -9
    included. option: the command's folder option, for the message."""
    _refuse_a_file(out_dir, option)
    with contextlib.ExitStack() as stack:
        with writing_into(out_dir, "creating it and its lock file", option):
            out_dir.mkdir(parents=True, exist_ok=True)
            handle = stack.enter_context(open(out_dir / LOCK_FILE, "a+"))  # not "w": it names the holder
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ConfigError(f"another {_holder(handle)} is writing into this folder", path=out_dir,
                              hint=f"wait for it to finish, or choose another {option}") from None
        with writing_into(out_dir, "writing its lock file", option):
            handle.truncate(0)
            handle.write(f"{command} (pid {os.getpid()})\n")
            handle.flush()
        yield


def _holder(handle) -> str:
    """The command holding a lock file, as it wrote there ("labelgen run (pid 123)"), else "labelgen command"."""
    try:
        handle.seek(0)
        text = handle.read(100).strip()
    except (OSError, ValueError):  # unreadable or not text: the holder is then named generically
        text = ""
    return text if HOLDER.fullmatch(text) else "labelgen command"
