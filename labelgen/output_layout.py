"""The output folder of `labelgen run` (OUT): the name of every file and folder labelgen writes there, in one
place. Imports nothing from labelgen, so any module may name OUT's files without importing what writes them.

    OUT/run.json                      the run's configuration and fingerprint (a resume checks it first)
    OUT/.lock                         held by the command writing the folder (files.lock: any folder a command
                                      writes has one, so its name lives there)
    OUT/.run-id                       the run that owns the folder now (engine.ownership)
    OUT/run.log                       labelgen's log and dask's
    OUT/logs/slurm/                   the SLURM jobs' --output/--error files (engine.executors.slurm)
    OUT/manifest.jsonl                the samples the run indexed (+ manifest.pairs.jsonl, manifest.problems.json)
    OUT/demo_data/                    the demo input kind's generated scenes
    OUT/teacher_cache/                the teachers' outputs, unless --teacher-cache names another folder
    OUT/shards/shard-NNNNN.h5         a shard; shard-NNNNN.json its marker (engine.stages.markers)
    OUT/shards/shard-NNNNN.partK.h5   part K of a shard labelled in parts, until its merge
    OUT/index.json, OUT/pairs.npz     what readers open (shards.index)
    OUT/report.json, OUT/report.html  what people read (engine.stages.finalize, report.html)
"""
from __future__ import annotations

import re

RUN_FILE = "run.json"
OWNER_FILE = ".run-id"
LOG_FILE = "run.log"
SLURM_LOGS_DIR = "logs/slurm"
MANIFEST_FILE = "manifest.jsonl"
DEMO_DATA_DIR = "demo_data"
TEACHER_CACHE_DIR = "teacher_cache"
SHARDS_DIR = "shards"
INDEX_FILE = "index.json"
PAIRS_FILE = "pairs.npz"
REPORT_FILE = "report.json"
REPORT_HTML_FILE = "report.html"

MARKER_GLOB = "shard-*.json"                            # in SHARDS_DIR: every shard's marker
SHARD_OR_MARKER = re.compile(r"shard-\d+\.(h5|json)")   # a shard or its marker, not a part file or a temp file


def shard_filename(shard_no: int) -> str:
    """A shard's path relative to OUT (as index.json and its marker record it)."""
    return f"{SHARDS_DIR}/shard-{shard_no:05d}.h5"


def marker_filename(shard_no: int) -> str:
    """The path of a shard's marker relative to OUT."""
    return f"{SHARDS_DIR}/shard-{shard_no:05d}.json"


def part_filename(shard_no: int, index: int) -> str:
    """The path of part `index` of a shard relative to OUT."""
    return f"{SHARDS_DIR}/shard-{shard_no:05d}.part{index}.h5"
