"""Stage 4, finalize: index.json (what readers open) and report.json / report.html (what people read)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ...files.atomic import write_json_atomic
from ...io.sfm_scale import scale_summary
from ...shards.index import write_index
from ...spec import CLASS_KEYS
from ...teachers.stage import TeacherReport
from ..stats import STABILITY_BINS

REPORT_FILE = "report.json"


def samples_per_second(written: int, labelling_s: float) -> float:
    """The one throughput figure of a run (progress bar, summary line, report): samples written by this run
    (not found complete by a resume) per second of labelling wall time (first task submitted to last result;
    imports, indexing, worker start-up and finalize are reported apart)."""
    return written / labelling_s if labelling_s > 0 else 0.0


def build_report(markers: list[dict], index_problems: list[dict], *, samples_total: int, timings: dict,
                 meta: dict, scheduler: str, shard_errors: list[dict], data_root: str | None = None) -> dict:
    """Aggregate the shards' markers into the run report (format in labelgen/report/). Throughput and
    stage timings count only the shards built by this run, not those a resume found complete.
    samples_total: the samples handed to the shards; the report's samples_total adds those left out at
    indexing (index problems that name a sample), so that written + failed = every sample the input named.
    data_root: the folder the samples' paths were read under."""
    left_out = sum(1 for problem in index_problems if problem.get("name"))
    samples_total += left_out
    written = sum(len(m["samples"]) for m in markers)
    fresh = [m for m in markers if not m["resumed"]]
    class_pixels = dict.fromkeys(CLASS_KEYS.values(), 0)
    unmapped: dict[str, int] = {}
    stability = np.zeros(STABILITY_BINS, np.int64)
    stage = {"load_s": 0.0, "teacher_s": 0.0, "label_s": 0.0, "write_s": 0.0}
    teachers = TeacherReport()
    failures, depth_scales = [], {}
    for marker in markers:
        failures.extend(marker["failures"])
        depth_scales.update(marker.get("depth_scale", {}))
        for key, value in marker["class_pixels"].items():
            class_pixels[key] += value
        for name, pixels in marker["unmapped"].items():
            unmapped[name] = unmapped.get(name, 0) + pixels
        stability += np.asarray(marker["stability_counts"], np.int64)
    for marker in fresh:
        for key in stage:
            stage[key] += marker["timings"].get(key, 0.0)
        teachers.merge(TeacherReport(marker.get("teachers", {})))
    failures.extend(shard_errors)
    total_bytes = sum(m["bytes"] for m in markers)
    return {
        "samples_total": samples_total, "samples_written": written, "samples_failed": samples_total - written,
        "samples_left_out": left_out,
        "num_shards": len(markers), "failures": failures, "index_problems": index_problems,
        "class_pixels": class_pixels, "unmapped": dict(sorted(unmapped.items(), key=lambda kv: -kv[1])),
        "stability_histogram": {"edges": np.linspace(0, 1, STABILITY_BINS + 1).tolist(),
                                "counts": stability.tolist()},
        "samples_resumed": written - sum(len(m["samples"]) for m in fresh),
        "shards_resumed": len(markers) - len(fresh),
        "timings": {**timings, **stage},
        "teachers": teachers.counts,   # role -> outputs computed / read from the cache / damaged entries redone
        "depth_scale": scale_summary(depth_scales),   # MoGe-2's depth against the COLMAP points' (io.sfm_scale)
        "samples_per_s": samples_per_second(sum(len(m["samples"]) for m in fresh), timings.get("labelling_s", 0.0)),
        "bytes_per_sample": total_bytes / written if written else 0.0,
        "device": ", ".join(sorted({m.get("device", "?") for m in markers})) or "-", "scheduler": scheduler,
        "data_root": data_root,
        "config": meta["config"], "spec": meta["spec"],
    }


def misplaced_shards(out_dir, markers: list[dict]) -> list[dict]:
    """A shard error for each marker whose file is not at OUT/<file> with the size the worker recorded: a
    worker that saw another OUT (another machine, a relative path) must not let the run report success."""
    errors = []
    for marker in markers:
        path = Path(out_dir) / marker["file"]
        size = path.stat().st_size if path.is_file() else None
        if size != marker["bytes"]:
            found = "absent" if size is None else f"{size} bytes, not {marker['bytes']}"
            errors.append({"kind": "shard_missing", "error": "OutputError",
                           "message": f"the worker reported shard {marker['shard']} written, but {path} is {found}",
                           "path": str(path), "name": None, "shard": marker["shard"],
                           "hint": "every worker must see the output folder at the same absolute path (a shared "
                                   "filesystem); rerun to rewrite it"})
    return errors


def finalize(out_dir, markers: list[dict], pairs, meta: dict, report: dict, row_reader=None) -> dict:
    """Write index.json, report.json and report.html; return the index. markers: in shard order.
    row_reader: draws the report's preview rows (see report.html.preview_section)."""
    from ...report.html import write_report

    out_dir = Path(out_dir)
    shards = [{"file": m["file"], "sha256": m["sha256"], "bytes": m["bytes"], "samples": m["samples"],
               "semantic_pixels": m.get("semantic_pixels")} for m in markers]
    index = write_index(out_dir, shards, pairs, meta)
    write_json_atomic(out_dir / REPORT_FILE, report)
    write_report(out_dir, row_reader=row_reader)
    return index
