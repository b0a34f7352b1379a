"""`labelgen run`: index -> shard tasks (labels + pack) on dask -> finalize. Resumable and atomic."""
from __future__ import annotations

import hashlib
import logging
import time
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from .._version import __version__
from ..device import resolve_device
from ..report.html import write_report
from ..shards.index import SHARDS_DIR, dataset_meta
from ..shards.schema import SCHEMA_VERSION
from ..shards.writer import write_json_atomic
from .config import RunConfig
from .output_folder import exclusive, prepare_output, writing_into
from .scheduler import GPU_RESOURCE, open_client, wants_gpu
from .stages.finalize import REPORT_FILE, build_report, finalize, misplaced_shards
from .stages.index import index_inputs
from .stages.labels import LabelStageConfig
from .stages.pack import PackConfig, ShardTask, pack_shard, warm_up

log = logging.getLogger("labelgen.engine")
LOG_FILE = "run.log"


@dataclass
class RunResult:
    out_dir: Path
    report: dict
    complete: bool      # every shard written and index.json in place


def _attach_log(out_dir: Path) -> logging.Handler:
    handler = logging.FileHandler(out_dir / LOG_FILE)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logging.getLogger("labelgen").addHandler(handler)
    logging.getLogger("labelgen").setLevel(logging.INFO)
    return handler


def _tasks(config: RunConfig, indexed, out_dir: Path, meta: dict, device: str, fingerprint: str):
    records = [r.to_json() for r in indexed.result.records]
    if config.engine.limit:
        records = records[:config.engine.limit]
    labels = LabelStageConfig(spec=config.spec, long_side=config.output.long_side, keypoints=config.keypoints,
                              device=device, batch_size=config.engine.batch_size)
    # every path a task carries is absolute: a worker of an external scheduler has another working directory
    pack = PackConfig(jpeg_quality=config.output.jpeg_quality, compression=config.output.compression,
                      taxonomy_tables=tuple(str(Path(table).absolute()) for table in config.semantics.tables))
    size = config.output.shard_size
    return [ShardTask(shard_no=k, records=tuple(records[start:start + size]), root=str(indexed.root),
                      out_dir=str(out_dir.absolute()), meta=meta, fingerprint=fingerprint, labels=labels, pack=pack,
                      policy=config.input.policy())
            for k, start in enumerate(range(0, len(records), size))]


def _schedule(client, tasks: list[ShardTask], config: RunConfig, gpu: bool, progress: bool):
    """Run the shard tasks; return (markers in shard order, shard errors)."""
    from distributed import as_completed

    resources = {GPU_RESOURCE: 1} if gpu else None
    run_id = hashlib.sha256(f"{tasks[0].out_dir}|{tasks[0].fingerprint}".encode()).hexdigest()[:12] if tasks else ""
    futures = {client.submit(pack_shard, task, retries=config.engine.retries, pure=False, resources=resources,
                             key=f"labelgen-shard-{task.shard_no:05d}-{run_id}"): task
               for task in tasks}
    markers, errors = {}, []
    total = sum(len(t.records) for t in tasks)
    with tqdm(total=total, unit="sample", desc="labelgen run", disable=not progress, smoothing=0.1) as bar:
        for future in as_completed(futures):
            task = futures[future]
            try:
                marker = future.result()
            except Exception as err:  # noqa: BLE001 - a shard that failed all its retries is reported
                log.error("shard %d failed after %d retries: %r", task.shard_no, config.engine.retries, err)
                errors.append({"kind": "shard_failed", "error": type(err).__name__, "message": str(err),
                               "path": f"{SHARDS_DIR}/shard-{task.shard_no:05d}.h5", "hint": "rerun to retry it",
                               "name": None, "shard": task.shard_no})
                bar.update(len(task.records))
                continue
            markers[task.shard_no] = marker
            log.info("shard %d: %d samples, %d failures%s", task.shard_no, len(marker["samples"]),
                     len(marker["failures"]), " (already complete)" if marker["resumed"] else "")
            bar.update(len(task.records))
    return [markers[k] for k in sorted(markers)], errors


def run(config: RunConfig, out_dir, *, overwrite: bool = False, progress: bool = True) -> RunResult:
    """Run a recipe into out_dir; a rerun of the same command resumes."""
    from ..taxonomy import load_taxonomy

    out_dir = Path(out_dir).absolute()  # workers of an external scheduler have another working directory
    meta = dataset_meta(config.spec, config.to_dict(), load_taxonomy(config.semantics.tables).hash())
    provenance = {"taxonomy_hash": meta["taxonomy_hash"], "labelgen": __version__,
                  "spec_version": config.spec.version, "shard_schema": SCHEMA_VERSION}
    fingerprint = config.output_fingerprint(provenance)
    with exclusive(out_dir):
        prepare_output(out_dir, config, fingerprint, provenance, overwrite)
        with writing_into(out_dir, "opening run.log"):
            handler = _attach_log(out_dir)
        try:
            return _run(config, out_dir, meta, fingerprint, progress)
        finally:
            logging.getLogger("labelgen").removeHandler(handler)
            handler.close()


def _run(config: RunConfig, out_dir: Path, meta: dict, fingerprint: str, progress: bool) -> RunResult:
    start = time.perf_counter()
    local = not (config.engine.scheduler.startswith("tcp://") or config.engine.cluster.kind)
    device = resolve_device(config.engine.device) if local else config.engine.device  # remote: on the worker
    gpu = wants_gpu(config.engine, device)
    indexed = index_inputs(config.input, out_dir)
    index_s = time.perf_counter() - start
    log.info("indexed %d samples, %d pairs, %d problems", len(indexed.result.records), len(indexed.result.pairs),
             len(indexed.result.problems))
    tasks = _tasks(config, indexed, out_dir, meta, device, fingerprint)
    with open_client(config.engine, gpu=gpu) as client:
        client.run(warm_up, config.keypoints.enabled)
        start_up_s = time.perf_counter() - start - index_s
        markers, shard_errors = _schedule(client, tasks, config, gpu, progress)
    shard_errors += misplaced_shards(out_dir, markers)
    report = build_report(markers, indexed.result.problems, samples_total=sum(len(t.records) for t in tasks),
                          timings={"index_s": index_s, "start_up_s": start_up_s,
                                   "wall_s": time.perf_counter() - start},
                          meta=meta, scheduler=config.engine.scheduler, shard_errors=shard_errors)
    with writing_into(out_dir, "writing the index and the report"):
        if shard_errors:
            write_json_atomic(out_dir / REPORT_FILE, report)
            write_report(out_dir)
            return RunResult(out_dir, report, complete=False)
        finalize(out_dir, markers, indexed.result.pairs, meta, report)
    return RunResult(out_dir, report, complete=True)
