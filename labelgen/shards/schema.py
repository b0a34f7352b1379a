"""On-disk layout of a labelgen shard (HDF5); what each field is and how it is encoded lives in one table.

One shard file holds N samples as groups /samples/<k> (k = 0..N-1, zero-padded), each holding the stored fields
of labelgen.fields.FIELDS as encoded by labelgen/shards/codecs.py, plus the attributes native_hw, sources (JSON)
and attrs_crc32. File attributes: schema_version, contract (the field table as JSON), num_samples, sample_names
(JSON list, checked against index.json on open) and the dataset meta (spec, config, versions).
Schema 2 added Fletcher-32 chunk checksums, sample_names and attrs_crc32 to schema 1's layout. Schema 3 (this
version) stores the image as JPEG tiles of IMAGE_TILE x IMAGE_TILE (datasets image and image_tiles) instead of one
JPEG, so a window decodes only the tiles it touches.
"""
from __future__ import annotations

from typing import Literal

import hdf5plugin

SCHEMA_VERSION = 3
SAMPLES_GROUP = "samples"
MAP_CHUNK = 128
IMAGE_TILE = 128    # JPEG tile side (a multiple of 16, the 4:2:0 MCU)
COARSE_STRIDE = 8
NORMAL_SCALE = 127.0
UNIT_SCALE = 255.0       # the unit_uint8 codec: round(255 x)

Compression = Literal["zstd", "lz4", "gzip"]


def filter_kwargs(compression: str, dtype_kind: str) -> dict:
    """h5py create_dataset keywords for a codec. Byte-shuffle for floats, bit-shuffle for bytes and masks.

    zstd-1 is the default: about gzip's size at a fraction of its write time (benchmarks/shard_codecs.py, its
    numbers in benchmarks/NOTES.md). Readers need hdf5plugin (imported by labelgen.shards).
    """
    if compression == "gzip":
        return {"compression": "gzip", "compression_opts": 4, "shuffle": dtype_kind == "f"}
    shuffle = hdf5plugin.Blosc.SHUFFLE if dtype_kind == "f" else hdf5plugin.Blosc.BITSHUFFLE
    return dict(hdf5plugin.Blosc(cname=compression, clevel=1 if compression == "zstd" else 5, shuffle=shuffle))
