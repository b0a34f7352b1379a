"""The samples of a shard task, loaded and labelled into its writer: manifest lines -> raw samples (io.sample)
-> the teachers' outputs (teachers.stage) -> labels (stages/labels.py) -> ShardWriter.add.

Three batches are in flight: a reader thread decodes one, a teacher thread runs the teachers on the one before
(so a forward never waits for a decode), and this thread labels and writes the one before that; decoding, the
teachers' forwards and the numba kernels release the GIL. At most three batches' raw samples are in memory. A sample that fails is recorded
(records.Failure) and the shard goes on; a batch whose labelling fails is labelled again one sample at a time,
so only the bad sample is lost.
"""
from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

from ...files.writing import writing_into
from ...io.manifest import SampleRecord
from ...io.sample import load_sample
from ...shards.writer import ShardWriter
from ...teachers.stage import TeacherReport, run_teachers
from ..records import Failure, Labelled, StageTimings
from ..stats import ShardStats
from .labels import label_samples
from .task import ShardTask


def label_into(writer: ShardWriter, task: ShardTask, records) -> Labelled:
    """Load, label and add `records` (manifest lines) to `writer`, in batches of the label stage's size (on
    the task's device) or the teachers' batch, whichever is larger; load_s overlaps the other stages."""
    from ...taxonomy import load_taxonomy

    taxonomy = load_taxonomy(task.pack.taxonomy_tables)
    failures, names, stats, teachers, scales = [], [], ShardStats(), TeacherReport(), {}
    timings = StageTimings()
    size = max(task.labels.batch_size, task.teachers.batch_size)
    batches = [records[start:start + size] for start in range(0, len(records), size)]
    with ThreadPoolExecutor(1, thread_name_prefix="labelgen-read") as reader, \
            ThreadPoolExecutor(1, thread_name_prefix="labelgen-teach") as teacher:
        reads = [reader.submit(_read_batch, batch, task, taxonomy) for batch in batches[:2]]
        taught = [teacher.submit(_teach_batch, read, task, taxonomy) for read in reads[:1]]
        for k in range(len(batches)):
            if k + 2 < len(batches):
                reads.append(reader.submit(_read_batch, batches[k + 2], task, taxonomy))
            if k + 1 < len(batches):
                taught.append(teacher.submit(_teach_batch, reads[k + 1], task, taxonomy))
            raws, failed, load_s, taught_report, scaled = taught[k].result()
            reads[k] = taught[k] = None   # this batch's samples are freed once written
            teachers.merge(taught_report)
            scales.update(scaled)
            failures.extend(failed)
            t1 = time.perf_counter()
            samples = _label_isolating(raws, task, failures)
            t2 = time.perf_counter()
            for sample in samples:
                writer.add(sample)
                stats.add(sample)
                names.append(sample["name"])
            timings += StageTimings(load_s=load_s, teacher_s=taught_report.seconds, label_s=t2 - t1,
                                    write_s=time.perf_counter() - t2)
    return Labelled(samples=tuple(names), failures=tuple(failures), **stats.to_marker(), timings=timings,
                    teachers=teachers.counts, depth_scale={name: scales[name] for name in names if name in scales})


def _read_batch(lines, task: ShardTask, taxonomy) -> tuple[list, list[Failure], float]:
    """(raw samples, failures, seconds) of reading manifest lines (in the reader thread)."""
    start = time.perf_counter()
    raws, failures = [], []
    for line in lines:
        try:
            record = task.teachers.without_teacher_inputs(SampleRecord.from_json(line))
            raws.append(load_sample(record, Path(task.root), taxonomy=taxonomy, spec=task.labels.spec,
                                    policy=task.policy, depth_optional=task.teachers.depth is not None))
        except Exception as err:  # noqa: BLE001 - recorded in the report, the shard goes on
            failures.append(Failure.of(err, line["name"], line.get("image", ""), task.shard_no))
    return raws, failures, time.perf_counter() - start


def _teach_batch(read: Future, task: ShardTask, taxonomy) -> tuple[list, list[Failure], float, TeacherReport, dict]:
    """(raw samples, failures, read seconds, teacher report, depth scales) of a read batch once the teachers ran
    on it (in the teacher thread: its forward overlaps the next batch's read and the labelling and writing of
    the one before); depth scales: name -> io.sfm_scale.depth_scale of each sample given the teacher's depth
    that has COLMAP points."""
    raws, failures, load_s = read.result()
    if not task.teachers.teachers:
        return raws, failures, load_s, TeacherReport(), {}
    given_depth = {raw.name for raw in raws if raw.depth is None}  # the teacher's depth, or none
    with writing_into(task.teachers.cache_dir, "writing a teacher's outputs into it", option="--teacher-cache",
                      what="the teacher cache"):
        raws, report = run_teachers(
            raws, task.teachers, task.labels.device, taxonomy=taxonomy,
            unknown_class=task.labels.spec.unknown_class,
            fail=lambda err, raw: failures.append(Failure.of(err, raw.name, raw.sources["image"], task.shard_no)))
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


def _label_isolating(raws, task: ShardTask, failures: list[Failure]) -> list[dict]:
    """Label a batch; if it fails as a whole, label one by one so only the bad sample is lost."""
    try:
        return label_samples(raws, task.labels)
    except Exception:  # noqa: BLE001 - narrowed below, sample by sample
        samples = []
        for raw in raws:
            try:
                samples.extend(label_samples([raw], task.labels))
            except Exception as err:  # noqa: BLE001 - recorded in the report
                failures.append(Failure.of(err, raw.name, raw.sources.get("image", ""), task.shard_no))
        return samples
