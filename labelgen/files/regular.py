"""The regular-file check every reader makes before it opens a path: a FIFO, a device, a socket or a folder is
refused naming what it is (opening a FIFO would block forever)."""
from __future__ import annotations

import stat
from pathlib import Path

from ..errors import InputError


def _kind_of(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder")):
        if test(mode):
            return name
    return "not a regular file"


def regular_file(path, *, what: str, missing_kind: str, hint: str | None = None, folder: bool = False) -> Path:
    """`path` as a Path once it is known to be a regular file (a folder with folder=True), wherever it lies.

    InputError kinds: `missing_kind` ("{what} not found"), "not_a_file" (FIFO, device, socket, folder: opening
    a FIFO would block forever).
    """
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise InputError(f"{what} not found", path=path, kind=missing_kind, hint=hint) from None
    except OSError as err:
        raise InputError(f"cannot access {what}: {err.strerror}", path=path, kind="not_a_file") from None
    if not (stat.S_ISDIR(mode) if folder else stat.S_ISREG(mode)):
        wanted = "a folder" if folder else "a regular file"
        raise InputError(f"{what} is {_kind_of(mode)}, not {wanted}", path=path, kind="not_a_file",
                         hint="replace it with the real file")
    return path
