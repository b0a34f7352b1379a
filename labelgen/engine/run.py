"""`labelgen run`: index -> shard tasks (labels + pack) on dask -> finalize. Resumable and atomic."""
from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

from .._version import __version__
from ..errors import OutputError
from ..files.atomic import write_json_atomic
from ..files.lock import exclusive
from ..files.writing import writing_into
from ..io.sfm_scale import model_points
from ..output_layout import LOG_FILE, MARKER_GLOB, REPORT_FILE, SHARDS_DIR, shard_filename
from ..progress import progress_bar
from ..shards.index import dataset_meta
from ..shards.schema import SCHEMA_VERSION
from ..teachers.stage import TeacherStage, teacher_stage
from .executors import Executor, executor_for
from .interrupts import RunInterrupted
from .output_folder import check_teacher_cache, prepare_output
from .ownership import Superseded, claim, new_run_id, release, remove_temp_files, taken_over
from .records import Failure, FinalError, Marker
from .run_log import logging_into
from .run_recipe import RunConfig
from .stages.finalize import build_report, finalize, misplaced_shards, samples_per_second
from .stages.index import index_inputs
from .stages.labels import LabelStageConfig, images_per_call
from .stages.markers import read_marker, written_marker
from .stages.pack import merge_parts, pack_part, pack_shard, part_records
from .stages.task import PackConfig, ShardTask
from .startup import loading_for_good
from .worker_device import GPU_RESOURCE
from .worker_watch import noting_missing_workers

log = logging.getLogger("labelgen.engine")


@dataclass
class RunResult:
    out_dir: Path
    report: dict
    complete: bool      # every shard written and index.json in place
    finalize_s: float = 0.0  # index.json, report.json, report.html and the workers' shutdown (after wall_s)
    beyond_limit: tuple[int, int] | None = None   # (samples, shards) of earlier shards a --limit run kept


@dataclass(frozen=True)
class RunStart:
    """What a run is about to do, known once the input is indexed (before any worker starts)."""

    samples: int
    shards: int
    workers: str        # e.g. "2 worker processes", "the dask cluster at tcp://..."
    device: str
    out_dir: Path
    pairs: int = 0
    duplicate_pairs: int = 0   # entries of the input's pair list dropped as repeats

    def line(self) -> str:
        n = self.duplicate_pairs
        duplicates = f" and {self.pairs} pairs ({n} duplicate{'s' * (n != 1)} dropped)" if n else ""
        return (f"labelgen run: starting {self.samples} samples{duplicates} in {self.shards} shard(s) on "
                f"{self.workers}, device {self.device} -> {self.out_dir}")


def _tasks(config: RunConfig, indexed, out_dir: Path, meta: dict, device: str, fingerprint: str, run_id: str,
           teachers: TeacherStage):
    """The shard tasks of every indexed record (see limited_plan for --limit)."""
    records = [r.to_json() for r in indexed.result.records]
    labels = LabelStageConfig(spec=config.spec, long_side=config.output.long_side, keypoints=config.keypoints,
                              device=device, batch_size=config.engine.batch_size)
    # every path a task carries is absolute: a worker of an external scheduler has another working directory
    pack = PackConfig(jpeg_quality=config.output.jpeg_quality, compression=config.output.compression,
                      taxonomy_tables=tuple(str(Path(table).absolute()) for table in config.semantics.tables))
    size = config.output.shard_size
    points = model_points(indexed.root, records) if teachers.depth else {}  # to check MoGe's depth against

    def task(k: int, shard: list[dict]) -> ShardTask:
        return ShardTask(shard_no=k, records=tuple(shard), root=str(indexed.root), out_dir=str(out_dir.absolute()),
                         meta=shard_meta(meta), fingerprint=fingerprint, labels=labels, pack=pack,
                         policy=config.input.policy(), run_id=run_id, teachers=teachers,
                         sfm_points={r["name"]: points[r["name"]] for r in shard if r["name"] in points})
    return [task(k, records[start:start + size]) for k, start in enumerate(range(0, len(records), size))]


def limited_plan(tasks: list[ShardTask], limit: int | None) -> tuple[list[ShardTask], list[Marker]]:
    """--limit N: (the tasks to run, markers kept). The tasks cover the first N samples, the last one cut at N;
    a shard beyond the limit (or the one it cuts) that an earlier run wrote in full is kept as it is, its marker
    marked resumed, so a limited rerun never shrinks a dataset's index nor rewrites a shard smaller."""
    if not limit:
        return tasks, []
    planned, kept, start = [], [], 0
    for task in tasks:
        take = max(0, min(len(task.records), limit - start))
        start += len(task.records)
        if take == len(task.records):
            planned.append(task)
            continue
        written = written_marker(task)
        if written is not None:
            kept.append(replace(written, resumed=True))
        elif take:
            planned.append(replace(task, records=task.records[:take]))
    return planned, kept


def shard_meta(meta: dict) -> dict:
    """What a shard records of how it was made: the dataset's meta less the engine section (where it ran), so
    the same recipe gives the same shard bytes on any scheduler; index.json and run.json keep all of it."""
    return {**meta, "config": {key: value for key, value in meta["config"].items() if key != "engine"}}


# when shards are fewer than this many per worker thread, each is labelled in parts on several workers
TASKS_PER_SLOT = 2


def parts_per_shard(n_shards: int, slots: int, shard_len: int, min_part: int = 1) -> int:
    """How many parts each shard is split into: enough for about TASKS_PER_SLOT tasks per worker thread,
    parts of at least min_part samples (a GPU batch), 1 when the shards alone keep the workers busy."""
    if n_shards == 0:
        return 1
    wanted = -(-TASKS_PER_SLOT * slots // n_shards)
    return max(1, min(wanted, shard_len // max(1, min_part)))


def _submit(client, tasks: list[ShardTask], config: RunConfig, executor: Executor) -> dict:
    """Submit every shard, split into part tasks plus a merge when shards are few (for the executor's slots:
    from the config where it says, so the same command splits shards the same way, and so writes the same shard
    bytes, however many workers are up at submission); returns future -> (task, kind, samples it covers) with
    kind "shard" (whole shard or merge: gives the marker) or "part"."""
    gpu = executor.gpu_tasks()
    options = {"retries": config.engine.retries, "pure": False, "resources": {GPU_RESOURCE: 1} if gpu else None}
    run_id = tasks[0].run_id if tasks else ""
    slots = executor.slots(client)
    futures = {}
    for task in tasks:
        # a GPU batch ("auto" on a remote CPU worker is 1), and the teachers' batch, which a part would cut short
        min_part = max(images_per_call(task.labels.batch_size, gpu=gpu), task.teachers.batch_size)
        count = parts_per_shard(len(tasks), slots, len(task.records), min_part)
        key = f"labelgen-shard-{task.shard_no:05d}-{run_id}"
        if count == 1:
            futures[client.submit(pack_shard, task, key=key, **options)] = (task, "shard", len(task.records))
            continue
        parts = [client.submit(pack_part, task, k, count, key=f"labelgen-part-{task.shard_no:05d}-{k}-{run_id}",
                               **options) for k in range(count)]
        for k, part in enumerate(parts):
            futures[part] = (task, "part", len(part_records(task.records, k, count)))
        futures[client.submit(merge_parts, task, *parts, key=key, **options)] = (task, "shard", 0)
    return futures


@dataclass
class _Progress:
    """What an interrupted run reports: shards in the plan, and which of them are complete."""

    total: int | None = None
    complete: set = field(default_factory=set)


def _final_error(final: FinalError, task: ShardTask) -> OutputError:
    """The run's error from a task's final error; a task superseded under this live run: its folder taken over."""
    if final.kind == Superseded.default_kind:
        return taken_over(Path(task.out_dir), task.run_id)
    return OutputError(final.message, path=final.path, kind=final.kind, hint=final.hint)


def _schedule(client, tasks: list[ShardTask], config: RunConfig, executor: Executor, progress: bool,
              done: _Progress):
    """Run the shard tasks; return (markers in shard order, shard errors, labelling wall time in s).

    The labelling time runs from the first submission to the last result; the bar shows the same
    samples/s as the summary and the report: samples written by this run (not resumed) per second of it.
    An output error no retry can fix (pack.FINAL_OUTPUT_KINDS) cancels the rest and is raised. On an external
    scheduler, a time without any worker is noted once a minute (worker_watch.py)."""
    from distributed import as_completed

    markers, errors, written = {}, [], 0
    total = sum(len(t.records) for t in tasks)
    bar_format = "{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}{postfix}]"
    missing = executor.missing_workers()
    watch = noting_missing_workers(client, missing, lambda: len(tasks) - len(markers)) \
        if missing is not None else contextlib.nullcontext()
    with progress_bar(total=total, unit="sample", desc="labelgen run", disable=not progress,
                      bar_format=bar_format) as bar, watch:
        start = time.perf_counter()
        futures = _submit(client, tasks, config, executor)
        for future in as_completed(futures):
            task, kind, covered = futures.pop(future)  # released: a worker holding no result can retire
            try:
                result = future.result()
            except Exception as err:  # noqa: BLE001 - a shard that failed all its retries is reported
                if kind == "shard":
                    log.error("shard %d failed after %d retries: %r", task.shard_no, config.engine.retries, err)
                    errors.append(Failure(kind="shard_failed", error=type(err).__name__, message=str(err),
                                          path=shard_filename(task.shard_no), hint="rerun to retry it", name=None,
                                          shard=task.shard_no))
                continue
            if isinstance(result, FinalError):
                client.cancel(list(futures))
                raise _final_error(result, task)
            if kind == "shard":
                markers[task.shard_no] = result
                done.complete.add(task.shard_no)
                log.info("shard %d: %d samples, %d failures%s", task.shard_no, len(result.labelled.samples),
                         len(result.labelled.failures), " (already complete)" if result.resumed else "")
            if covered and not result.resumed:
                written += len(result.labelled.samples)
            bar.set_postfix_str(_rate(written, time.perf_counter() - start), refresh=False)
            bar.update(covered)
        labelling_s = time.perf_counter() - start
        fresh = sum(len(m.labelled.samples) for m in markers.values() if not m.resumed)
        bar.set_postfix_str(_rate(fresh, labelling_s), refresh=False)
    return [markers[k] for k in sorted(markers)], errors, labelling_s


def _rate(written: int, seconds: float) -> str:
    return f"{samples_per_second(written, seconds):.2f} samples/s"


def run(config: RunConfig, out_dir, *, overwrite: bool = False, progress: bool = True, verbose: bool = False,
        on_start: Callable[[RunStart], None] | None = None) -> RunResult:
    """Run a recipe into out_dir; a rerun of the same command resumes. on_start is called once the input is
    indexed, before workers start (the CLI prints RunStart.line()). verbose: dask's log lines on the console too
    (always in OUT/run.log). A RunInterrupted (labelgen.engine.interrupts) leaves with its shard counts filled in,
    after the workers and SLURM jobs are stopped and the run's temp files removed."""
    from ..taxonomy import load_taxonomy

    out_dir = Path(out_dir).absolute()  # workers of an external scheduler have another working directory
    executor = executor_for(config.engine, out_dir)
    executor.import_backend()   # in this (main) thread: see its docstring
    meta = dataset_meta(config.spec, config.to_dict(), load_taxonomy(config.semantics.tables).hash())
    provenance = {"taxonomy_hash": meta["taxonomy_hash"], "labelgen": __version__,
                  "spec_version": config.spec.version, "shard_schema": SCHEMA_VERSION}
    teachers = teacher_stage(config.teachers, out_dir)
    if teachers.teachers:  # another checkpoint or setting refuses resume like another spec
        meta["teachers"] = provenance["teachers"] = teachers.provenance()
    fingerprint = config.output_fingerprint(provenance)
    run_id, done = new_run_id(), _Progress()
    with exclusive(out_dir), contextlib.ExitStack() as stack:
        prepare_output(out_dir, config, fingerprint, provenance, overwrite)
        if teachers.teachers:   # before any worker: a cache that is a file or read-only is one line naming it
            check_teacher_cache(teachers.cache_dir)
        with writing_into(out_dir, f"opening {LOG_FILE}"):
            route_dask_logs = stack.enter_context(logging_into(out_dir, verbose))
            stack.callback(_end_of_run, out_dir, run_id)
            claim(out_dir, run_id)
        try:
            return _run(config, executor, meta, fingerprint, run_id, progress, verbose, on_start, done, teachers,
                        route_dask_logs)
        except RunInterrupted as stop:
            stop.shards_total = done.total
            stop.shards_done = len(done.complete | _markers_on_disk(out_dir, fingerprint)) if done.total else 0
            log.warning("interrupted by %s: %s", stop, stop.line())
            raise


def _markers_on_disk(out_dir: Path, fingerprint: str) -> set[int]:
    """Shards whose marker of this configuration and file are in OUT (also those whose result the run had not
    received yet when it stopped; cheap: no checksum is computed). An unreadable marker's shard is not complete
    (a rerun rebuilds it)."""
    markers = (read_marker(path) for path in (out_dir / SHARDS_DIR).glob(MARKER_GLOB))
    return {marker.shard for marker in markers
            if marker is not None and marker.fingerprint == fingerprint and (out_dir / marker.file).is_file()}


def _end_of_run(out_dir: Path, run_id: str) -> None:
    """Once the workers are down: the run's tasks still running elsewhere drop their output, and no temp file
    in OUT belongs to anyone now."""
    release(out_dir, run_id)
    try:
        log.info("removed %d temp file(s)", remove_temp_files(out_dir))
    except OSError as err:
        log.warning("could not remove the temp files: %r", err)


WORKER_POLL_S = 1.0   # how often a run waiting for its first worker looks whether it was stopped


class _StoppedBeforeWorkers(Exception):
    """The run ended while it still waited for its first worker."""


class _Workers:
    """The run's dask client, opened and closed in one helper thread: the workers start (seconds: processes,
    imports) while the caller indexes, and shut down while it writes the report. Both ends run in the same
    thread because dask keeps the current client in a context variable of the thread that entered it."""

    def __init__(self, executor: Executor, start: float, route_dask_logs, setup: dict):
        """setup: the keywords of the WorkerSetup every worker runs (worker_setup.py)."""
        self._thread = ThreadPoolExecutor(1, thread_name_prefix="labelgen-workers")
        self._stack = contextlib.ExitStack()
        self._stopping = threading.Event()
        self._starting = self._thread.submit(self._start, executor, start, route_dask_logs, setup)
        self._closing = None

    def _start(self, executor: Executor, start: float, route_dask_logs, setup: dict):
        route_dask_logs()  # imports distributed here, alongside the indexing
        from .worker_setup import WorkerSetup

        client = self._stack.enter_context(executor.open_client())
        self._wait_for_a_worker(client, executor)
        log.info("first worker ready: %s", next(iter(client.scheduler_info()["workers"].values()))["name"])
        client.register_plugin(WorkerSetup(**setup))  # teachers loaded too
        return client, time.perf_counter() - start

    def _wait_for_a_worker(self, client, executor: Executor) -> None:
        """Until the first worker is up: a SLURM job may wait in the queue for hours. A run stopped meanwhile
        (Ctrl-C, a failed index) stops waiting, so its jobs are cancelled at once rather than never. An external
        scheduler without workers is noted once a minute."""
        missing = executor.missing_workers()
        while not self._stopping.is_set():
            try:
                client.wait_for_workers(1, timeout=WORKER_POLL_S)
            except TimeoutError:
                if missing is not None:
                    missing.update(0, "the run starts when one connects")
                continue
            if missing is not None:
                missing.update(1, "")
            return
        raise _StoppedBeforeWorkers()

    def ready(self):
        """(client, seconds from the run's start until the first worker was ready); waits for it."""
        return self._starting.result()

    def close(self):
        """Start shutting the workers down (after their start, in the helper thread); returns its future."""
        self._stopping.set()
        if self._closing is None:
            self._closing = self._thread.submit(self._stack.close)
        return self._closing

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        error = self.close().exception()  # waits for the start, then for the shutdown
        self._thread.shutdown()
        started = self._starting.exception()
        if started is not None and exc is not None and started is not exc \
                and not isinstance(started, _StoppedBeforeWorkers):
            log.error("starting the workers failed too: %r", started)
        if error is not None and exc_type is None:
            raise error
        if error is not None:
            log.error("shutting the workers down failed too: %r", error)
        return False


def _run(config: RunConfig, executor: Executor, meta: dict, fingerprint: str, run_id: str, progress: bool,
         verbose: bool, on_start, done: _Progress, teachers: TeacherStage, route_dask_logs) -> RunResult:
    start = time.perf_counter()
    out_dir, device = executor.out_dir, executor.worker_device()
    # OUT/run.log for the dask lines of local worker processes (whose stderr is the console)
    log_file = str(out_dir / LOG_FILE) if executor.workers_log_to_console() and not verbose else None
    setup = {"keypoints": config.keypoints.enabled, "log_file": log_file, "teachers": teachers, "device": device}
    with _Workers(executor, start, route_dask_logs, setup) as workers:
        indexed = index_inputs(config.input, out_dir)
        index_s = time.perf_counter() - start
        log.info("indexed %d samples, %d pairs, %d problems", len(indexed.result.records),
                 len(indexed.result.pairs), len(indexed.result.problems))
        # the records live to the end of the run: collections walking them again and again made the plan superlinear
        with loading_for_good():
            tasks, kept = limited_plan(_tasks(config, indexed, out_dir, meta, device, fingerprint, run_id, teachers),
                                       config.engine.limit)
        plan_s = time.perf_counter() - start - index_s
        done.total = len(tasks)
        plan = RunStart(samples=sum(len(t.records) for t in tasks), shards=len(tasks),
                        workers=executor.describe(), device=device, out_dir=out_dir,
                        pairs=len(indexed.result.pairs), duplicate_pairs=indexed.duplicate_pairs)
        log.info(plan.line())
        if on_start is not None:
            on_start(plan)
        client, start_up_s = workers.ready()
        markers, shard_errors, labelling_s = _schedule(client, tasks, config, executor, progress, done)
        markers = sorted(markers + kept, key=lambda marker: marker.shard)
        kept_samples = sum(len(marker.labelled.samples) + len(marker.labelled.failures) for marker in kept)

        def rows_on_the_workers(indices: list[int]) -> list:
            """The report's preview rows, drawn where the reader's kernels are loaded; then the workers go."""
            from ..report.sheet import read_sheet_row

            try:
                rows = client.gather(client.map(read_sheet_row, [str(out_dir)] * len(indices), indices, pure=False))
            except Exception as err:  # noqa: BLE001 - workers gone (retired SLURM jobs): drawn here instead
                log.warning("the report's preview rows could not be drawn on the workers (%r); drawing them here",
                            err)
                rows = None
            workers.close()
            return rows if rows is not None else [read_sheet_row(str(out_dir), i) for i in indices]
        missing = misplaced_shards(out_dir, markers)
        if missing:  # the summary counts what is in OUT
            gone = {error.shard for error in missing}
            markers = [m for m in markers if m.shard not in gone]
            done.complete -= gone
        shard_errors += missing
        timings = {"index_s": index_s, "plan_s": plan_s, "start_up_s": start_up_s, "labelling_s": labelling_s,
                   "wall_s": time.perf_counter() - start}
        report = build_report(markers, indexed.result.problems, samples_total=plan.samples + kept_samples,
                              timings=timings,
                              meta=meta, scheduler=config.engine.scheduler, shard_errors=shard_errors,
                              data_root=str(indexed.root))
        finishing = time.perf_counter()
        with writing_into(out_dir, "writing the index and the report"):
            if shard_errors:
                from ..report.html import write_report

                workers.close()
                write_json_atomic(out_dir / REPORT_FILE, report)
                write_report(out_dir)
            else:
                finalize(out_dir, markers, indexed.result.pairs, meta, report, row_reader=rows_on_the_workers)
    return RunResult(out_dir, report, complete=not shard_errors, finalize_s=time.perf_counter() - finishing,
                     beyond_limit=(kept_samples, len(kept)) if kept else None)
