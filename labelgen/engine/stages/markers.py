"""A shard's marker on disk, OUT/shards/shard-N.json (records.Marker): written after the shard's file is renamed
into place, so it vouches for that file; read back, it lets a task (or a --limit run) resume instead of
redoing the shard."""
from __future__ import annotations

import json
from pathlib import Path

from ...files.atomic import write_json_atomic
from ...files.digest import file_sha256
from ...output_layout import marker_filename
from ..records import Marker
from .task import ShardTask


def marker_path(out_dir, shard_no: int) -> Path:
    return Path(out_dir) / marker_filename(shard_no)


def write_marker(out_dir, marker: Marker) -> None:
    write_json_atomic(marker_path(out_dir, marker.shard), marker.to_json())


def read_marker(path: Path) -> Marker | None:
    """The marker in a marker file; None when it is absent or damaged (its shard is then built again)."""
    try:
        return Marker.from_json(json.loads(path.read_text()))
    except (OSError, ValueError, RecursionError):
        return None


def written_marker(task: ShardTask) -> Marker | None:
    """The marker of a shard an earlier run wrote for this task: it records the task's configuration and sample
    names, and its file is in place with the recorded size (not checksummed: a --limit run keeps such shards
    beyond its limit without reading them). None when absent, damaged or of another plan."""
    marker = read_marker(marker_path(task.out_dir, task.shard_no))
    if marker is None:
        return None
    shard_file = Path(task.out_dir) / str(marker.file)
    names = tuple(r["name"] for r in task.records)
    if (marker.fingerprint != task.fingerprint or marker.names != names or not shard_file.is_file()
            or shard_file.stat().st_size != marker.bytes):
        return None
    return marker


def completed_marker(task: ShardTask) -> Marker | None:
    """The shard's marker if its file is in place with the recorded checksum and configuration, and no
    sample of it failed for a reason other than its input (those shards are redone by a rerun)."""
    marker = written_marker(task)
    if marker is None or marker.labelled.retry or file_sha256(Path(task.out_dir) / marker.file) != marker.sha256:
        return None
    return marker
