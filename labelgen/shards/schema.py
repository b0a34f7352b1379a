"""On-disk schema of a labelgen shard (HDF5) and how each read-contract key is encoded.

One shard file holds N samples as groups /samples/<k> (k = 0..N-1, zero-padded). Stored per sample:
  image           uint8 (nbytes,)   JPEG bytes (quality output.jpeg_quality, >= 90), decoded RGB on read
  depth           float32 (H, W)    lossless, 0 = invalid
  depth_coarse    float32 (H/8, W/8) depth[::8, ::8], for cheap pair sampling (read_geometry(stride=8))
  normal          int8 (H, W, 3)    round(127 n); decoded n / |n| (<= 0.4 degree error). Absent when the
                                    normals were computed from depth (attr normal_source = "depth"): the
                                    reader recomputes them bit for bit from the stored depth and K
  flags           uint8 (H, W)      bits 0-2 semantic (0..3, 4 = 255), bit 3 normal_valid, bit 4 stability_valid
  stability       uint8 (H, W)      round(255 s*); decoded / 255 (abs error <= 0.5 / 255)
  keypoints       float32 (N, 2)    xy on the stored grid (only when the keypoints stage ran)
  keypoint_scores float32 (N,)
and attributes name, K (3, 3), pose (4, 4) or absent, native_hw, sources (JSON), normal_source.
semantic_weight, sn_vector and sn_valid are exact functions of semantic and normal (docs/labels.md sections 5-6) and are
derived on read: semantic_weight is exact, sn_vector inherits the normal's 1/254 step.
Masks and classes share one byte per pixel because each HDF5 dataset costs a compression pass (~10 ms per
1600x1200 map here); not storing derivable normals saves ~40 % of a sample's bytes and write time.
"""
from __future__ import annotations

from typing import Literal

import hdf5plugin

SCHEMA_VERSION = 1
SAMPLES_GROUP = "samples"
MAP_CHUNK = 128
COARSE_STRIDE = 8
NORMAL_SCALE = 127.0
STABILITY_SCALE = 255.0

# read-contract key -> (stored dtype, decoded dtype and shape, encoding); written into every shard's attrs
CONTRACT = {
    "name": ("attr str", "str", "sample name, unique in the dataset"),
    "image": ("uint8 bytes", "uint8 H x W x 3 RGB", "JPEG"),
    "depth": ("float32 H x W", "float32 H x W", "lossless, 0 = invalid"),
    "K": ("attr float64 3 x 3", "float64 3 x 3", "intrinsics on the stored grid"),
    "pose": ("attr float64 4 x 4", "float64 4 x 4 or None", "world-to-camera"),
    "normal": ("int8 H x W x 3 or derived", "float32 H x W x 3",
               "round(127 n), renormalised on read; recomputed from depth when normal_source = depth"),
    "normal_valid": ("flags bit 3", "bool H x W", "exact"),
    "semantic": ("flags bits 0-2", "uint8 H x W", "exact, code 4 = 255"),
    "semantic_weight": ("derived", "float32 H x W", "class_weights[semantic], 0 for 255"),
    "stability": ("uint8 H x W", "float32 H x W", "round(255 s*) / 255"),
    "stability_valid": ("flags bit 4", "bool H x W", "exact"),
    "sn_vector": ("derived", "float32 H x W x 3", "semantic_weight * normal"),
    "sn_valid": ("derived", "bool H x W", "normal_valid & (semantic != 255)"),
    "keypoints": ("float32 N x 2", "float32 N x 2", "xy pixels on the stored grid, optional"),
    "keypoint_scores": ("float32 N", "float32 N", "optional"),
}
STORED_MAPS = ("depth", "flags", "stability")
Compression = Literal["zstd", "lz4", "gzip"]


def filter_kwargs(compression: str, dtype_kind: str) -> dict:
    """h5py create_dataset keywords for a codec. Byte-shuffle for floats, bit-shuffle for bytes and masks.

    Measured on a noisy 1600x1200 depth (benchmarks/shard_codecs.py): blosc-zstd-1 3.65 MB, write 39 ms,
    read 26 ms; blosc-lz4 4.96 MB, 23 / 13 ms; gzip-4 3.59 MB, 345 / 73 ms. zstd-1 is the default: gzip's size
    at a ninth of its write time. Readers need hdf5plugin (imported by labelgen.shards).
    """
    if compression == "gzip":
        return {"compression": "gzip", "compression_opts": 4, "shuffle": dtype_kind == "f"}
    shuffle = hdf5plugin.Blosc.SHUFFLE if dtype_kind == "f" else hdf5plugin.Blosc.BITSHUFFLE
    return dict(hdf5plugin.Blosc(cname=compression, clevel=1 if compression == "zstd" else 5, shuffle=shuffle))
