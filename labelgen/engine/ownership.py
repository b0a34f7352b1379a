"""Which run owns an output folder now, as its shard tasks see it from any worker.

`labelgen run` writes OUT/.run-id (a fresh id per invocation) under its lock and removes it when it ends. A shard
task checks it before it writes anything into OUT and again just before it renames a file into place, so
- a worker that does not see OUT (another machine without the shared file system) stops the run at once with
  `output_not_visible`, instead of writing its shard somewhere else;
- a task of an earlier run that is still running on an external cluster after its client died (or was
  interrupted) drops its output instead of writing over the current run's files.
"""
from __future__ import annotations

import uuid
from pathlib import Path

from ..errors import OutputError
from ..files.atomic import TMP_MARK, atomic_write
from ..output_layout import OWNER_FILE, RUN_FILE, SHARDS_DIR


def new_run_id() -> str:
    return uuid.uuid4().hex[:12]


def claim(out_dir: Path, run_id: str) -> None:
    """Make run_id the folder's owner (call under the folder's lock)."""
    atomic_write(out_dir / OWNER_FILE, run_id, tag=run_id)


def release(out_dir: Path, run_id: str) -> None:
    """The run has ended: its tasks that are still running anywhere write nothing more."""
    owner = out_dir / OWNER_FILE
    try:
        if owner.read_text() == run_id:
            owner.unlink()
    except OSError:
        pass  # already gone (or never written: the run stopped before it claimed the folder)


class Superseded(OutputError):
    """A task of a run that has ended: its output is dropped."""

    default_kind = "superseded"


def check_owner(out_dir, run_id: str) -> None:
    """Raise OutputError(output_not_visible) when this machine does not see the run's output folder, and
    Superseded when the run that started this task has ended. A task built outside `labelgen run` (no run id)
    is not checked."""
    if not run_id:
        return
    out_dir = Path(out_dir)
    if not (out_dir / RUN_FILE).is_file():
        raise OutputError(f"this worker does not see the run's output folder (its {RUN_FILE} is not there)",
                          path=out_dir, kind="output_not_visible",
                          hint="every worker must see the output folder at the same absolute path: put --out on a "
                               "file system shared by all nodes")
    try:
        owner = (out_dir / OWNER_FILE).read_text()
    except OSError:
        owner = None
    if owner != run_id:
        raise Superseded(f"run {run_id} has ended (the folder's run is {owner}); this task's output is dropped",
                         path=out_dir, hint=f"only one `labelgen run` may write a folder: {OWNER_FILE} names the "
                                            "one that does; if that is not this run, rerun once it has ended")


def taken_over(out_dir: Path, run_id: str) -> OutputError:
    """The error of a live run whose tasks found OUT/.run-id naming another run (Superseded from the run's side:
    this run has not ended, its folder was taken over)."""
    owner_file = Path(out_dir) / OWNER_FILE
    try:
        owner = owner_file.read_text()[:40] or "nothing"
    except OSError:
        owner = "nothing (it is gone)"
    return OutputError(f"{OWNER_FILE} was overwritten while this run ({run_id}) was writing the folder; it names "
                       f"{owner}, so this run stops: only one `labelgen run` may write a folder", path=owner_file,
                       kind="folder_taken_over",
                       hint="another run that does not see this one's lock (another machine), or a person, wrote "
                            "it; rerun once that run has ended (a rerun resumes)")


def temp_files(out_dir: Path) -> list[Path]:
    """Every temp file labelgen writes in OUT and OUT/shards."""
    return [*out_dir.glob(f"*{TMP_MARK}*"), *(out_dir / SHARDS_DIR).glob(f"*{TMP_MARK}*")]


def remove_temp_files(out_dir: Path) -> int:
    """Remove them all (no task of a live run owns any: call once the run's workers are done); returns how many."""
    removed = 0
    for path in temp_files(out_dir):
        try:
            path.unlink()
            removed += 1
        except FileNotFoundError:
            pass
    return removed
