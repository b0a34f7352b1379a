"""Stage 3, pack: one shard end to end (load -> label -> encode -> write), as scheduler tasks.

A shard is one task, pack_shard; or, when shards are fewer than the workers (engine/run.py parts_per_shard),
a pack_part task per part, each labelling its samples into a file of its own, then one merge_parts task that
writes the shard from them. A task, in order:

1. checks that its run still owns OUT (ownership.check_owner);
2. returns the shard's marker if an earlier run completed the shard (stages/markers.py: resume);
3. takes this worker's device, and the images one labelling call takes there (worker_setup.py);
4. loads, labels and writes the samples (stages/loading.py): a sample that fails is recorded, the shard goes on;
5. commits the shard file (an atomic rename), then writes its marker (records.Marker), which vouches for it;
   a worker whose malloc is tuned for CPU forwards hands its free pages back (worker_memory.py).

An error about OUT that no retry can fix, a teacher that cannot load, or a run superseded, is returned as a
records.FinalError instead of raised (dask would retry it): the run stops with it.
"""
from __future__ import annotations

import functools
import logging
import time
from dataclasses import replace
from pathlib import Path

from ...errors import LabelgenError, TeacherError
from ...files.writing import writing_into
from ...output_layout import part_filename, shard_filename
from ...shards.writer import ShardWriter
from ...teachers.stage import TeacherReport
from ..ownership import Superseded, check_owner
from ..records import FinalError, Labelled, Marker, PartResult, StageTimings
from ..stats import ShardStats
from ..worker_device import one_thread_per_task, worker_process_device
from ..worker_memory import after_shard_task
from .loading import label_into
from .markers import completed_marker, write_marker
from .task import ShardTask

log = logging.getLogger("labelgen.engine")


# errors about the output folder that no retry can fix: the task returns them, so dask does not retry it, and
# the run stops at once with the one line (every shard complete so far stays: a rerun resumes)
FINAL_OUTPUT_KINDS = ("disk_full", "output_not_writable", "output_not_visible")


def _output_errors_are_final(task_function):
    """Run a shard task; an OSError writing OUT becomes an OutputError naming the folder, and one of the
    FINAL_OUTPUT_KINDS or a TeacherError (no sample can get that teacher's outputs) is returned as a
    FinalError instead of raised (dask would retry it), and so is
    Superseded: an ended run's orphaned task writes nothing, and a live run whose folder another run took over
    stops with it."""

    @functools.wraps(task_function)
    def task_with_final_errors(task: ShardTask, *args):
        try:
            with writing_into(task.out_dir, f"writing shard {task.shard_no}"):
                return task_function(task, *args)
        except Superseded as err:
            log.warning("%s", err)
            return FinalError.of(err)
        except LabelgenError as err:
            if err.kind in FINAL_OUTPUT_KINDS or isinstance(err, TeacherError):  # a teacher that cannot load
                return FinalError.of(err)
            raise
    return task_with_final_errors


@_output_errors_are_final
def pack_shard(task: ShardTask) -> Marker | FinalError:
    """Build (or confirm) one shard; return its marker."""
    check_owner(task.out_dir, task.run_id)
    done = completed_marker(task)
    if done is not None:
        return replace(done, resumed=True)
    task = _on_worker(task)
    with after_shard_task(), _writer(task, Path(task.out_dir) / shard_filename(task.shard_no)) as writer:
        return _commit(task, writer, label_into(writer, task, task.records), parts=1)


def part_records(records: tuple, index: int, count: int) -> tuple:
    """Part `index` of `count` contiguous, near-equal parts of a shard's records (in order)."""
    size, extra = divmod(len(records), count)
    start = index * size + min(index, extra)
    return records[start:start + size + (index < extra)]


@_output_errors_are_final
def pack_part(task: ShardTask, index: int, count: int) -> PartResult | FinalError:
    """Label part `index` of `count` of a shard into a file of its own (a detached temp file next to the
    shard), so that parts of one shard run on several workers; merge_parts then writes the shard.
    A resumed PartResult (no file) when the shard is already complete."""
    check_owner(task.out_dir, task.run_id)
    if completed_marker(task) is not None:
        return PartResult(resumed=True)
    task = _on_worker(task)
    with after_shard_task(), _writer(task, Path(task.out_dir) / part_filename(task.shard_no, index)) as writer:
        labelled = label_into(writer, task, part_records(task.records, index, count))
        t0 = time.perf_counter()
        part = writer.detach()
    # checked after the file is complete: if the run still owns OUT now, its end-of-run sweep comes later and
    # removes the part should it never be merged; if not, the part is this task's to remove
    try:
        check_owner(task.out_dir, task.run_id)
    except Superseded:
        part.unlink(missing_ok=True)
        raise
    return PartResult(replace(labelled, timings=labelled.timings.writing(time.perf_counter() - t0)), str(part))


@_output_errors_are_final
def merge_parts(task: ShardTask, *parts: PartResult | FinalError) -> Marker | FinalError:
    """The shard's one writer: append the parts' samples in order (stored bytes copied as they are), commit,
    write the marker, then delete the part files (a failed merge leaves them for its retry; the next run
    removes leftovers). Returns the marker, like pack_shard."""
    for part in parts:
        if isinstance(part, FinalError):
            return part
    check_owner(task.out_dir, task.run_id)
    done = completed_marker(task)
    if done is not None:
        marker = replace(done, resumed=True)
    elif any(part.resumed for part in parts):
        raise RuntimeError(f"shard {task.shard_no}: some parts found it complete, but it is not; rerun to redo it")
    else:
        marker = _merge(_on_worker(task), parts)
    for part in parts:
        if part.file is not None:
            Path(part.file).unlink(missing_ok=True)
    return marker


def _merge(task: ShardTask, parts: tuple[PartResult, ...]) -> Marker:
    stats, teachers, timings = ShardStats(), TeacherReport(), StageTimings()
    with after_shard_task(), _writer(task, Path(task.out_dir) / shard_filename(task.shard_no)) as writer:
        t0 = time.perf_counter()
        for part in parts:
            writer.copy_samples(part.file)
            stats.merge(part.labelled)
            teachers.merge(TeacherReport(part.labelled.teachers))
            timings += part.labelled.timings
        labelled = Labelled(samples=tuple(name for part in parts for name in part.labelled.samples),
                            failures=tuple(failure for part in parts for failure in part.labelled.failures),
                            **stats.to_marker(), timings=timings.writing(time.perf_counter() - t0),
                            teachers=teachers.counts,
                            depth_scale={name: scale for part in parts
                                         for name, scale in part.labelled.depth_scale.items()})
        return _commit(task, writer, labelled, parts=len(parts))


def _on_worker(task: ShardTask) -> ShardTask:
    """The task as this worker runs it: on the device the worker labels on (decided once per worker process),
    labelling as many images per call as that device takes, thread pools of one thread."""
    device = worker_process_device(task.labels.device)
    one_thread_per_task(device)
    return replace(task, labels=task.labels.on_device(device))


def _writer(task: ShardTask, path) -> ShardWriter:
    return ShardWriter(path, task.meta, compression=task.pack.compression, jpeg_quality=task.pack.jpeg_quality,
                       run_id=task.run_id)


def _commit(task: ShardTask, writer: ShardWriter, labelled: Labelled, parts: int) -> Marker:
    """Commit the shard file, write its marker (after the rename: the marker vouches for the file)."""
    t0 = time.perf_counter()
    digest = writer.commit(before_rename=lambda: check_owner(task.out_dir, task.run_id))
    labelled = replace(labelled, timings=labelled.timings.writing(time.perf_counter() - t0))
    marker = Marker(shard=task.shard_no, file=shard_filename(task.shard_no), sha256=digest,
                    bytes=writer.path.stat().st_size, names=tuple(r["name"] for r in task.records),
                    fingerprint=task.fingerprint, labelled=labelled, parts=parts,
                    semantic_pixels=writer.semantic_pixels, device=task.labels.device)
    write_marker(task.out_dir, marker)
    return marker
