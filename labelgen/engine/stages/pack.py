"""Stage 3, pack: one shard end to end (load -> label -> encode -> write), as one scheduler task.

A sample that fails is recorded and the shard completes. The shard's marker (shards/shard-N.json, written
after the atomic rename of the .h5) records checksum, names, failures and statistics; a task whose marker,
file and checksum are in place returns the marker without redoing the work (resume).
"""
from __future__ import annotations

import json
import logging
import sys
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ...errors import RETRIED_KINDS, LabelgenError, TeacherError
from ...files.atomic import write_json_atomic
from ...files.digest import file_sha256
from ...io.manifest import SampleRecord
from ...io.policy import InputPolicy
from ...io.sample import load_sample
from ...shards.index import shard_filename
from ...shards.writer import ShardWriter
from ...teachers.stage import TeacherReport, TeacherStage, run_teachers
from ..ownership import Superseded, check_owner
from ..stats import ShardStats
from .labels import LabelStageConfig, label_samples

log = logging.getLogger("labelgen.engine")


@dataclass(frozen=True)
class PackConfig:
    jpeg_quality: int = 95
    compression: str = "zstd"
    taxonomy_tables: tuple[str, ...] = ()


@dataclass(frozen=True)
class ShardTask:
    """Everything one shard needs; picklable so it travels to any dask worker, and small (its COLMAP points,
    when MoGe-2's depth is checked, take 12 bytes per observation)."""

    shard_no: int
    records: tuple[dict, ...]      # manifest lines
    root: str
    out_dir: str
    meta: dict                     # dataset_meta(): versions, spec, config, taxonomy hash
    fingerprint: str
    labels: LabelStageConfig
    pack: PackConfig
    policy: InputPolicy = field(default_factory=InputPolicy)   # which input files may be read (root, pixels)
    run_id: str = ""               # the invocation that submitted it (ownership.check_owner)
    teachers: TeacherStage = field(default_factory=TeacherStage)  # models computing normals / segmentations
    sfm_points: dict = field(default_factory=dict)  # name -> COLMAP points it sees (io.sfm_scale): MoGe's depth check


def marker_path(out_dir, shard_no: int) -> Path:
    return Path(out_dir) / shard_filename(shard_no).replace(".h5", ".json")


def written_marker(task: ShardTask) -> dict | None:
    """The marker of a shard an earlier run wrote for this task: it records the task's configuration and sample
    names, and its file is in place with the recorded size (not checksummed: a --limit run keeps such shards
    beyond its limit without reading them). None when absent, damaged or of another plan."""
    try:
        marker = json.loads(marker_path(task.out_dir, task.shard_no).read_text())
    except (OSError, ValueError, RecursionError):  # absent or damaged: the shard is built again
        return None
    if not isinstance(marker, dict):
        return None
    shard_file = Path(task.out_dir) / str(marker.get("file", ""))
    names = [r["name"] for r in task.records]
    if (marker.get("fingerprint") != task.fingerprint or marker.get("names") != names or not shard_file.is_file()
            or shard_file.stat().st_size != marker.get("bytes")):
        return None
    return marker


def completed_marker(task: ShardTask) -> dict | None:
    """The shard's marker if its file is in place with the recorded checksum and configuration, and no
    sample of it failed for a reason other than its input (those shards are redone by a rerun)."""
    marker = written_marker(task)
    if marker is None or marker.get("retry") or file_sha256(Path(task.out_dir) / marker["file"]) != marker.get("sha256"):
        return None
    return marker


def _failure(error: Exception, record: dict, shard_no: int) -> dict:
    if isinstance(error, LabelgenError):
        entry = error.to_record()
    else:
        log.error("unexpected error on %s:\n%s", record["name"], traceback.format_exc())
        entry = {"kind": "internal_error", "error": type(error).__name__, "message": str(error), "path": None,
                 "hint": "a labelgen bug or an unforeseen input; see run.log for the traceback"}
    entry.setdefault("path", None)
    if entry["path"] is None:
        entry["path"] = str(Path(record.get("image", "")))
    return {**entry, "name": record["name"], "shard": shard_no}


def _label_isolating(raws, task: ShardTask, failures: list) -> list[dict]:
    """Label a batch; if it fails as a whole, label one by one so only the bad sample is lost."""
    try:
        return label_samples(raws, task.labels)
    except Exception:  # noqa: BLE001 - narrowed below, sample by sample
        samples = []
        for raw in raws:
            try:
                samples.extend(label_samples([raw], task.labels))
            except Exception as err:  # noqa: BLE001 - recorded in the report
                failures.append(_failure(err, {"name": raw.name, "image": raw.sources.get("image", "")},
                                         task.shard_no))
        return samples


def _one_thread_per_task(device: str) -> None:
    """Each dask worker thread runs one shard; nested OpenCV/torch thread pools would oversubscribe.
    (A CPU run of the label ops does not import torch; nor does this unless something else did.)"""
    import cv2

    cv2.setNumThreads(1)
    if device != "cpu" or "torch" in sys.modules:
        import torch

        torch.set_num_threads(1)


# the modules of the numba kernels warm_up compiles (without and with the keypoint stage)
KERNEL_MODULES = ("labelgen.ops.cpu_kernels", "labelgen.shards.encoding", "labelgen.engine.stats")
KEYPOINT_KERNEL_MODULES = ("labelgen.ops.keypoint_kernels",)


def warm_up(keypoints: bool = False) -> None:
    """Load (or compile, the first time on a machine) the numba kernels a shard uses, so a worker's first
    shard is not charged them (the first numba call of a process loads them); run once per worker.
    keypoints: also those of the keypoint stage (compiled once per machine, loaded once per process)."""
    import tempfile

    from ...fields import stored_label_names
    from ...labels import compute_labels_batch

    if keypoints:
        from ...ops.keypoints import KeypointConfig, detect_keypoints

        board = np.repeat(np.kron(np.indices((4, 4)).sum(axis=0) % 2 * 200, np.ones((6, 6))), 3).reshape(24, 24, 3)
        detect_keypoints(board.astype(np.uint8), KeypointConfig(num_homographies=2))

    depth, K = np.full((1, 8, 8), 2.0, np.float32), np.array([[[8.0, 0, 4], [0, 8.0, 4], [0, 0, 1]]])
    labels = {key: value[0] for key, value in compute_labels_batch(
        depth, K, classes=np.zeros((1, 8, 8), np.uint8), keys=stored_label_names()).items()}
    sample = {"name": "warm-up", "image": np.zeros((8, 8, 3), np.uint8), "depth": depth[0], "K": K[0], **labels}
    with ShardWriter(Path(tempfile.gettempdir()) / "labelgen-warm-up.h5", {}) as writer:  # in memory only
        writer.add(sample)  # every codec's encoder
        writer.abort()
    ShardStats().add({**labels, "unmapped": {}})


def _on_worker(task: ShardTask) -> ShardTask:
    """The task with its device resolved on this worker, thread pools set to one thread."""
    from ..worker_device import worker_device

    task = replace(task, labels=replace(task.labels, device=worker_device(task.labels.device)))
    _one_thread_per_task(task.labels.device)
    return task


def _load_batch(lines, task: ShardTask, taxonomy) -> tuple[list, list, float, TeacherReport, dict]:
    """(raw samples, failures, seconds, teacher report, depth scales) of reading manifest lines and running the
    teachers on them (in the reader thread: a batch's forward overlaps the labelling and writing of the one
    before); depth scales: name -> io.sfm_scale.depth_scale of each sample given the teacher's depth that has
    COLMAP points."""
    start = time.perf_counter()
    raws, failures = [], []
    for line in lines:
        try:
            record = task.teachers.without_teacher_inputs(SampleRecord.from_json(line))
            raws.append(load_sample(record, Path(task.root), taxonomy=taxonomy, spec=task.labels.spec,
                                    policy=task.policy, depth_optional=task.teachers.depth is not None))
        except Exception as err:  # noqa: BLE001 - recorded in the report, the shard goes on
            failures.append(_failure(err, line, task.shard_no))
    load_s = time.perf_counter() - start
    if not task.teachers.teachers:
        return raws, failures, load_s, TeacherReport(), {}
    from ...files.writing import writing_into

    given_depth = {raw.name for raw in raws if raw.depth is None}  # the teacher's depth, or none
    with writing_into(task.teachers.cache_dir, "writing a teacher's outputs into it", option="--teacher-cache",
                      what="the teacher cache"):
        raws, report = run_teachers(
            raws, task.teachers, task.labels.device, taxonomy=taxonomy,
            unknown_class=task.labels.spec.unknown_class,
            fail=lambda err, raw: failures.append(_failure(err, {"name": raw.name, "image": raw.sources["image"]},
                                                           task.shard_no)))
    return raws, failures, load_s, report, _depth_scales(raws, given_depth, task.sfm_points)


def _depth_scales(raws, given_depth: set[str], sfm_points: dict) -> dict:
    from ...io.sfm_scale import depth_scale

    scales = {}
    for raw in raws:
        if raw.name in given_depth and raw.name in sfm_points and raw.depth is not None:
            scale = depth_scale(raw.depth, sfm_points[raw.name])
            if scale is not None:
                scales[raw.name] = scale
    return scales


def _label_into(writer: ShardWriter, task: ShardTask, records) -> dict:
    """Load, label and add `records` to `writer`; returns the part of a marker they make: samples (names
    written), failures, statistics and stage timings. The next batch is read in a helper thread while this one
    is labelled and written (decoding and numba kernels release the GIL), so load_s overlaps the others."""
    from ...taxonomy import load_taxonomy

    taxonomy = load_taxonomy(task.pack.taxonomy_tables)
    failures, names, stats, teachers, scales = [], [], ShardStats(), TeacherReport(), {}
    timings = {"load_s": 0.0, "teacher_s": 0.0, "label_s": 0.0, "write_s": 0.0}
    size = task.labels.batch_size if task.labels.device != "cpu" else 1  # the CPU labels one at a time
    size = max(size, task.teachers.batch_size)
    batches = [records[start:start + size] for start in range(0, len(records), size)]
    with ThreadPoolExecutor(1, thread_name_prefix="labelgen-read") as reader:
        ahead = [reader.submit(_load_batch, batch, task, taxonomy) for batch in batches[:1]]
        for k in range(len(batches)):
            raws, failed, load_s, taught, scaled = ahead.pop().result()
            teachers.merge(taught)
            scales.update(scaled)
            timings["teacher_s"] += taught.seconds
            if k + 1 < len(batches):
                ahead.append(reader.submit(_load_batch, batches[k + 1], task, taxonomy))
            failures.extend(failed)
            t1 = time.perf_counter()
            samples = _label_isolating(raws, task, failures)
            t2 = time.perf_counter()
            for sample in samples:
                writer.add(sample)
                stats.add(sample)
                names.append(sample["name"])
            timings["load_s"] += load_s
            timings["label_s"] += t2 - t1
            timings["write_s"] += time.perf_counter() - t2
    return {"samples": names, "failures": failures, **stats.to_marker(), "timings": timings,
            "teachers": teachers.counts, "depth_scale": {name: scales[name] for name in names if name in scales}}


def _writer(task: ShardTask, path) -> ShardWriter:
    return ShardWriter(path, task.meta, compression=task.pack.compression, jpeg_quality=task.pack.jpeg_quality,
                       run_id=task.run_id)


# errors about the output folder that no retry can fix: the task returns them, so dask does not retry it, and
# the run stops at once with the one line (every shard complete so far stays: a rerun resumes)
FINAL_OUTPUT_KINDS = ("disk_full", "output_not_writable", "output_not_visible")


def _output_errors_are_final(task_function):
    """Run a shard task; an OSError writing OUT becomes an OutputError naming the folder, and one of the
    FINAL_OUTPUT_KINDS or a TeacherError (no sample can get that teacher's outputs) is returned as
    {"final": record} instead of raised (dask would retry it), and so is
    Superseded: an ended run's orphaned task writes nothing, and a live run whose folder another run took over
    stops with it."""
    import functools

    @functools.wraps(task_function)
    def task_with_final_errors(task: ShardTask, *args):
        from ...files.writing import writing_into

        try:
            with writing_into(task.out_dir, f"writing shard {task.shard_no}"):
                return task_function(task, *args)
        except Superseded as err:
            log.warning("%s", err)
            return {"final": err.to_record(), "resumed": False}
        except LabelgenError as err:
            if err.kind in FINAL_OUTPUT_KINDS or isinstance(err, TeacherError):  # a teacher that cannot load
                return {"final": err.to_record(), "resumed": False}
            raise
    return task_with_final_errors


def _commit(task: ShardTask, writer: ShardWriter, built: dict) -> dict:
    """Commit the shard file, write its marker (after the rename: the marker vouches for the file)."""
    t0 = time.perf_counter()
    digest = writer.commit(before_rename=lambda: check_owner(task.out_dir, task.run_id))
    built["timings"]["write_s"] += time.perf_counter() - t0
    marker = {"shard": task.shard_no, "file": shard_filename(task.shard_no), "sha256": digest,
              "bytes": writer.path.stat().st_size, "names": [r["name"] for r in task.records],
              "fingerprint": task.fingerprint, **built, "semantic_pixels": writer.semantic_pixels,
              "device": task.labels.device,
              # an error that is not the input's fault (OOM, I/O, a bug) may pass: let a rerun redo the shard
              "retry": any(f["kind"] in RETRIED_KINDS for f in built["failures"])}
    write_json_atomic(marker_path(task.out_dir, task.shard_no), marker)
    return {**marker, "resumed": False}


@_output_errors_are_final
def pack_shard(task: ShardTask) -> dict:
    """Build (or confirm) one shard; return its marker dict."""
    check_owner(task.out_dir, task.run_id)
    done = completed_marker(task)
    if done is not None:
        return {**done, "resumed": True}
    task = _on_worker(task)
    with _writer(task, Path(task.out_dir) / shard_filename(task.shard_no)) as writer:
        return _commit(task, writer, {**_label_into(writer, task, task.records), "parts": 1})


def part_records(records: tuple, index: int, count: int) -> tuple:
    """Part `index` of `count` contiguous, near-equal parts of a shard's records (in order)."""
    size, extra = divmod(len(records), count)
    start = index * size + min(index, extra)
    return records[start:start + size + (index < extra)]


@_output_errors_are_final
def pack_part(task: ShardTask, index: int, count: int) -> dict:
    """Label part `index` of `count` of a shard into a file of its own (a detached temp file next to the
    shard), so that parts of one shard run on several workers; merge_parts then writes the shard.
    Returns the part's marker fields plus "file", or {"resumed": True} when the shard is already complete."""
    check_owner(task.out_dir, task.run_id)
    if completed_marker(task) is not None:
        return {"resumed": True}
    task = _on_worker(task)
    part_path = Path(task.out_dir) / shard_filename(task.shard_no).replace(".h5", f".part{index}.h5")
    with _writer(task, part_path) as writer:
        built = _label_into(writer, task, part_records(task.records, index, count))
        t0 = time.perf_counter()
        part = writer.detach()
    # checked after the file is complete: if the run still owns OUT now, its end-of-run sweep comes later and
    # removes the part should it never be merged; if not, the part is this task's to remove
    try:
        check_owner(task.out_dir, task.run_id)
    except Superseded:
        part.unlink(missing_ok=True)
        raise
    built["file"] = str(part)
    built["timings"]["write_s"] += time.perf_counter() - t0
    return {**built, "resumed": False}


@_output_errors_are_final
def merge_parts(task: ShardTask, *parts: dict) -> dict:
    """The shard's one writer: append the parts' samples in order (stored bytes copied as they are), commit,
    write the marker, then delete the part files (a failed merge leaves them for its retry; the next run
    removes leftovers). Returns the marker, like pack_shard."""
    for part in parts:
        if "final" in part:
            return part
    check_owner(task.out_dir, task.run_id)
    done = completed_marker(task)
    if done is not None:
        marker = {**done, "resumed": True}
    elif any(part["resumed"] for part in parts):
        raise RuntimeError(f"shard {task.shard_no}: some parts found it complete, but it is not; rerun to redo it")
    else:
        marker = _merge(_on_worker(task), parts)
    for part in parts:
        if "file" in part:
            Path(part["file"]).unlink(missing_ok=True)
    return marker


def _merge(task: ShardTask, parts) -> dict:
    stats, teachers = ShardStats(), TeacherReport()
    timings = {"load_s": 0.0, "teacher_s": 0.0, "label_s": 0.0, "write_s": 0.0}
    with _writer(task, Path(task.out_dir) / shard_filename(task.shard_no)) as writer:
        t0 = time.perf_counter()
        for part in parts:
            writer.copy_samples(part["file"])
            stats.merge(part)
            teachers.merge(TeacherReport(part["teachers"]))
            for key in timings:
                timings[key] += part["timings"][key]
        timings["write_s"] += time.perf_counter() - t0
        built = {"samples": [name for part in parts for name in part["samples"]],
                 "failures": [failure for part in parts for failure in part["failures"]],
                 **stats.to_marker(), "timings": timings, "teachers": teachers.counts, "parts": len(parts),
                 "depth_scale": {name: scale for part in parts for name, scale in part["depth_scale"].items()}}
        return _commit(task, writer, built)
