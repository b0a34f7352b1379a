"""Stage 4, finalize: index.json (what readers open) and report.json / report.html (what people read)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ...files.atomic import write_json_atomic
from ...io.sfm_scale import scale_summary
from ...output_layout import REPORT_FILE
from ...shards.index import write_index
from ...teachers.stage import TeacherReport
from ..records import Failure, Marker, StageTimings
from ..stats import STABILITY_BINS, ShardStats


def samples_per_second(written: int, labelling_s: float) -> float:
    """The one throughput figure of a run (progress bar, summary line, report): samples written by this run
    (not found complete by a resume) per second of labelling wall time (first task submitted to last result;
    imports, indexing, worker start-up and finalize are reported apart)."""
    return written / labelling_s if labelling_s > 0 else 0.0


def build_report(markers: list[Marker], index_problems: list[dict], *, samples_total: int, timings: dict,
                 meta: dict, scheduler: str, shard_errors: list[Failure], data_root: str | None = None) -> dict:
    """Aggregate the shards' markers into the run report (format in labelgen/report/). Throughput and
    stage timings count only the shards built by this run, not those a resume found complete.
    samples_total: the samples handed to the shards; the report's samples_total adds those left out at
    indexing (index problems that name a sample), so that written + failed = every sample the input named.
    data_root: the folder the samples' paths were read under."""
    left_out = sum(1 for problem in index_problems if problem.get("name"))
    samples_total += left_out
    written = sum(len(m.labelled.samples) for m in markers)
    fresh = [m for m in markers if not m.resumed]
    stats, stage, teachers = ShardStats(), StageTimings(), TeacherReport()
    failures, depth_scales = [], {}
    for marker in markers:
        failures.extend(failure.to_json() for failure in marker.labelled.failures)
        depth_scales.update(marker.labelled.depth_scale)
        stats.merge(marker.labelled)
    for marker in fresh:
        stage += marker.labelled.timings
        teachers.merge(TeacherReport(marker.labelled.teachers))
    failures.extend(failure.to_json() for failure in shard_errors)
    total_bytes = sum(m.bytes for m in markers)
    return {
        "samples_total": samples_total, "samples_written": written, "samples_failed": samples_total - written,
        "samples_left_out": left_out,
        "num_shards": len(markers), "failures": failures, "index_problems": index_problems,
        "class_pixels": stats.class_pixels,
        "unmapped": dict(sorted(stats.unmapped.items(), key=lambda kv: -kv[1])),
        "stability_histogram": {"edges": np.linspace(0, 1, STABILITY_BINS + 1).tolist(),
                                "counts": stats.stability.tolist()},
        "samples_resumed": written - sum(len(m.labelled.samples) for m in fresh),
        "shards_resumed": len(markers) - len(fresh),
        "timings": {**timings, **stage.to_json()},
        "teachers": teachers.counts,   # role -> outputs computed / read from the cache / damaged entries redone
        "depth_scale": scale_summary(depth_scales),   # MoGe-2's depth against the COLMAP points' (io.sfm_scale)
        "samples_per_s": samples_per_second(sum(len(m.labelled.samples) for m in fresh),
                                            timings.get("labelling_s", 0.0)),
        "bytes_per_sample": total_bytes / written if written else 0.0,
        "device": ", ".join(sorted({m.device for m in markers})) or "-", "scheduler": scheduler,
        "data_root": data_root,
        "config": meta["config"], "spec": meta["spec"],
    }


def misplaced_shards(out_dir, markers: list[Marker]) -> list[Failure]:
    """A shard error for each marker whose file is not at OUT/<file> with the size the worker recorded: a
    worker that saw another OUT (another machine, a relative path) must not let the run report success."""
    errors = []
    for marker in markers:
        path = Path(out_dir) / marker.file
        size = path.stat().st_size if path.is_file() else None
        if size != marker.bytes:
            found = "absent" if size is None else f"{size} bytes, not {marker.bytes}"
            errors.append(Failure(kind="shard_missing", error="OutputError",
                                  message=f"the worker reported shard {marker.shard} written, but {path} is {found}",
                                  path=str(path), name=None, shard=marker.shard,
                                  hint="every worker must see the output folder at the same absolute path (a "
                                       "shared filesystem); rerun to rewrite it"))
    return errors


def finalize(out_dir, markers: list[Marker], pairs, meta: dict, report: dict, row_reader=None) -> dict:
    """Write index.json, report.json and report.html; return the index. markers: in shard order.
    row_reader: draws the report's preview rows (see report.html.preview_section)."""
    from ...report.html import write_report

    out_dir = Path(out_dir)
    index = write_index(out_dir, [marker.index_entry() for marker in markers], pairs, meta)
    write_json_atomic(out_dir / REPORT_FILE, report)
    write_report(out_dir, row_reader=row_reader)
    return index
