"""Stage 1, index: turn the configured input (input.kind, or an existing manifest) into a manifest."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ...files.writing import writing_into
from ...input_kinds import input_kind, read_manifest_input
from ...io.indexing import IndexResult
from ...io.input_section import InputConfig
from ...output_layout import MANIFEST_FILE


@dataclass
class Indexed:
    """The samples a run works on. root: folder the records' paths are relative to. duplicate_pairs: entries
    of the input's pair list that repeated an earlier pair, dropped from the dataset's pair index."""

    root: Path
    result: IndexResult
    duplicate_pairs: int = 0


def index_inputs(cfg: InputConfig, out_dir) -> Indexed:
    """Index the input and write OUT/manifest.jsonl (+ .pairs.jsonl, .problems.json) for provenance. The pair
    index keeps each pair once (its first entry): a training set samples pairs, a repeat would weigh double."""
    out_dir = Path(out_dir)
    index = read_manifest_input if cfg.manifest else input_kind(cfg.kind).index
    root, result = index(cfg, out_dir)
    duplicates = result.drop_duplicate_pairs()
    if cfg.normals == "depth":
        for record in result.records:
            record.normals = None
    if not cfg.manifest:  # a user's manifest is its own record; never overwrite it (it may live in OUT)
        with writing_into(out_dir, f"writing {MANIFEST_FILE}"):
            result.write(out_dir / MANIFEST_FILE)
    return Indexed(root=root.resolve(), result=result, duplicate_pairs=duplicates)
