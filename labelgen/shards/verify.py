"""`labelgen verify`: schema, counts and checksums of a dataset; every problem named."""
from __future__ import annotations

from pathlib import Path

import h5py

from ..fields import FIELDS
from ..files.digest import file_sha256
from ..output_layout import PAIRS_FILE
from .codecs import stored_groups
from .integrity import attrs_crc32
from .reader import read_index
from .schema import SAMPLES_GROUP, SCHEMA_VERSION


def verify_dataset(out_dir, *, deep: bool = False) -> list[str]:
    """Problems found in the dataset at out_dir (empty list = healthy).

    Checks every shard listed in index.json: present, sha256 as recorded, schema version, sample count
    and names as indexed, every stored map present. deep=True also decompresses every map (of a shard whose
    sha256 differs too: which sample is damaged).
    """
    out_dir = Path(out_dir)
    index = read_index(out_dir)
    problems = []
    seen = set()
    for shard in index["shards"]:
        path = out_dir / shard["file"]
        for name in shard["samples"]:
            if name in seen:
                problems.append(f"{path}: sample {name} appears twice in the dataset")
            seen.add(name)
        if not path.is_file():
            problems.append(f"{path}: missing shard")
            continue
        digest = file_sha256(path)
        if digest != shard["sha256"]:
            problems.append(f"{path}: sha256 {digest[:16]}... differs from the index's {shard['sha256'][:16]}...")
            if not deep:  # deep: go on, to name the sample and map of a bad chunk
                continue
        try:
            with h5py.File(path, "r") as handle:
                problems.extend(_check_shard(handle, shard, path, deep))
        except OSError as err:
            problems.append(f"{path}: unreadable HDF5: {err}")
    pairs = out_dir / index.get("pairs_file", PAIRS_FILE)
    if not pairs.is_file():
        problems.append(f"{pairs}: missing pair index")
    elif file_sha256(pairs) != index.get("pairs_sha256"):
        problems.append(f"{pairs}: sha256 differs from the index's")
    if len(seen) != index.get("num_samples", len(seen)):
        problems.append(f"{out_dir}: index says {index['num_samples']} samples, its shards list {len(seen)}")
    return problems


def _check_shard(handle: h5py.File, shard: dict, path: Path, deep: bool) -> list[str]:
    if handle.attrs.get("schema_version") != SCHEMA_VERSION:
        return [f"{path}: schema version {handle.attrs.get('schema_version')} is not {SCHEMA_VERSION}"]
    groups = handle[SAMPLES_GROUP]
    names = [str(groups[key].attrs["name"]) for key in sorted(groups)]
    if names != list(shard["samples"]):
        return [f"{path}: holds samples {names[:3]}... but the index lists {shard['samples'][:3]}..."]
    problems = []
    for key in sorted(groups):
        group = groups[key]
        required = [name for codec, fields in stored_groups(FIELDS.values()) for name in codec.required(group, fields)]
        missing = [m for m in required if m not in group]
        if missing:
            problems.append(f"{path}: sample {group.attrs['name']} lacks {missing}")
        elif group.attrs.get("attrs_crc32") != attrs_crc32(group.attrs):
            problems.append(f"{path}: sample {group.attrs['name']}: attributes fail their CRC-32")
        elif deep:
            try:
                for m in required:
                    group[m][...]
            except OSError as err:  # a chunk failed its Fletcher-32 checksum or its filter
                problems.append(f"{path}: sample {group.attrs['name']}: corrupt data in {m!r}: {err}")
    return problems


