"""An OSError met while writing into a folder (a read-only one, a full disk) as one OutputError naming the
file and what to do, instead of a traceback."""
from __future__ import annotations

import contextlib
import errno

from ..errors import OutputError


def output_error(err: OSError, out_dir, doing: str, option: str = "--out",
                 rerun: str = "rerun (a rerun resumes)", what: str = "the output folder") -> OutputError:
    """An OSError met while `doing` something in out_dir as one OutputError naming the file and what to do.
    option: the command's folder option; rerun: how the command continues, for the hints; what: the folder
    in words (the teacher cache is one of its own, --teacher-cache)."""
    if err.errno in (errno.ENOSPC, errno.EDQUOT):
        kind, hint = "disk_full", f"free space on the disk holding {out_dir}, then {rerun}"
    elif err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        kind, hint = "output_not_writable", f"make {out_dir} writable, or choose another {option}"
    else:
        kind, hint = "output_error", f"check {out_dir}, or choose another {option}"
    return OutputError(f"cannot write {what} while {doing}: {err.strerror or err}",
                       path=err.filename or out_dir, kind=kind, hint=hint)


@contextlib.contextmanager
def writing_into(out_dir, doing: str, option: str = "--out", rerun: str = "rerun (a rerun resumes)",
                 what: str = "the output folder"):
    """Turn an OSError raised inside the block into output_error(err, out_dir, doing, option, rerun, what)."""
    try:
        yield
    except OSError as err:
        raise output_error(err, out_dir, doing, option, rerun, what) from None
