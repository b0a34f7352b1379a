"""index.json: the dataset's table of contents (shards, names, checksums, spec, config), and pairs.npz."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .._version import __version__
from ..files.atomic import atomic_open, write_json_atomic
from ..files.digest import file_sha256
from ..output_layout import INDEX_FILE, PAIRS_FILE, shard_filename
from ..spec import LabelSpec
from ..structured import to_plain
from .schema import SCHEMA_VERSION
from .writer import ShardWriter


def dataset_meta(spec: LabelSpec, config: dict, taxonomy_hash: str) -> dict:
    """What every shard and the index record about how the data was made."""
    return {"labelgen_version": __version__, "spec_version": spec.version, "spec": to_plain(spec),
            "taxonomy_hash": taxonomy_hash, "config": config}


def write_pairs(path: Path, pairs, position: dict[str, int]) -> int:
    """pairs.npz: i, j (int32 sample positions in dataset order) and overlap (float64), atomically.
    MegaDepth's scene indices hold millions of pairs: as JSON they would make index.json unreadably large.
    Pairs naming an absent sample are dropped; returns the number kept."""
    kept = [(position[i], position[j], o) for i, j, o in pairs if i in position and j in position]
    table = np.asarray(kept, np.float64).reshape(-1, 3)
    with atomic_open(path, "wb") as handle:
        np.savez(handle, i=table[:, 0].astype(np.int32), j=table[:, 1].astype(np.int32),
                 overlap=table[:, 2])
    return len(kept)


def write_index(out_dir, shards: list[dict], pairs, meta: dict) -> dict:
    """Write OUT/pairs.npz and OUT/index.json. shards: [{"file", "sha256", "bytes", "samples": [names],
    "semantic_pixels"}] in shard order; pairs: (name_i, name_j, overlap)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = [name for shard in shards for name in shard["samples"]]
    num_pairs = write_pairs(out_dir / PAIRS_FILE, pairs, {name: k for k, name in enumerate(names)})
    index = {"schema_version": SCHEMA_VERSION, **meta, "num_samples": len(names), "num_shards": len(shards),
             "shards": shards, "pairs_file": PAIRS_FILE, "num_pairs": num_pairs,
             "pairs_sha256": file_sha256(out_dir / PAIRS_FILE)}
    write_json_atomic(out_dir / INDEX_FILE, index)
    return index


def write_dataset(out_dir, samples, pairs=(), *, spec: LabelSpec | None = None, shard_size: int = 64,
                  config: dict | None = None, taxonomy_hash: str = "") -> dict:
    """Write already-labelled samples (writer dicts, see ShardWriter.add) as a dataset; for tests and tools.

    Returns the index dict.
    """
    out_dir = Path(out_dir)
    meta = dataset_meta(spec or LabelSpec(), config or {}, taxonomy_hash)
    samples = list(samples)
    shards = []
    for shard_no, start in enumerate(range(0, len(samples), shard_size)):
        chunk = samples[start:start + shard_size]
        path = out_dir / shard_filename(shard_no)
        with ShardWriter(path, meta) as writer:
            for sample in chunk:
                writer.add(sample)
            digest = writer.commit()
        shards.append({"file": shard_filename(shard_no), "sha256": digest, "bytes": path.stat().st_size,
                       "samples": [s["name"] for s in chunk], "semantic_pixels": writer.semantic_pixels})
    return write_index(out_dir, shards, pairs, meta)
