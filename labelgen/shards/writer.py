"""Write one shard file: one writer per file, temp name, fsync, atomic rename, sha256 of the result."""
from __future__ import annotations

import errno
import hashlib
import json
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np

from ..errors import LabelgenError
from ..fields import FIELDS, contract
from ..files.atomic import atomic_write, temp_name
from ..spec import IGNORE_CLASS
from .codecs import map_chunks, stored_groups
from .integrity import attrs_crc32
from .schema import SAMPLES_GROUP, SCHEMA_VERSION, filter_kwargs


class ShardWriter:
    """Writes samples into `path` via a private temp file; `commit()` fsyncs, renames and returns sha256.
    The file is built in memory (a shard is tens of MB) and reaches the disk in one write at commit.

    meta: JSON-ready dict stored as file attributes (spec, config, versions); run_id, when given, is part of the
    temp file's name (whose run left it). Leaving the context without
    commit (an exception, a kill) leaves only the temp file, which the next run removes.
    """

    def __init__(self, path, meta: dict, *, compression: str = "zstd", jpeg_quality: int = 95, run_id: str = ""):
        self.path = Path(path)
        self.run_id = run_id
        self.tmp_path = temp_name(self.path, run_id)  # the in-memory file's name, and a detached part's
        self.compression = compression
        self.jpeg_quality = jpeg_quality
        self.count = 0
        self.names: list[str] = []
        self.semantic_pixels = 0      # pixels with a class (not 255): the trainer warns when a dataset has none
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # built in memory, written with one plain write at commit: a full disk is then an ordinary OSError
        # instead of HDF5 failing inside object deallocation (which crashed the process with SIGSEGV)
        self._file = h5py.File(self.tmp_path.name, "w", driver="core", backing_store=False, libver=("v110", "v114"))
        self._file.attrs["schema_version"] = SCHEMA_VERSION
        self._file.attrs["contract"] = json.dumps(contract())
        for key, value in meta.items():
            self._file.attrs[key] = json.dumps(value)
        self._samples = self._file.create_group(SAMPLES_GROUP)

    def map(self, group, key: str, array: np.ndarray) -> None:
        """An (H, W[, C]) map, chunked for windowed reads, compressed, Fletcher-32 checksummed per chunk."""
        _placed(group.create_dataset(key, data=array, chunks=map_chunks(array), fletcher32=True,
                                     track_times=False, **filter_kwargs(self.compression, array.dtype.kind)))

    def array(self, group, key: str, array: np.ndarray) -> None:
        """A small array (JPEG bytes, points, the coarse grid), one checksummed chunk."""
        array = np.ascontiguousarray(array)
        _placed(group.create_dataset(key, data=array, chunks=array.shape if array.size else None,
                                     fletcher32=array.size > 0, track_times=False))

    def add(self, sample: dict) -> None:
        """Append one sample: every stored field of labelgen.fields (optional ones may be None or absent),
        plus sources (dict), native_hw and normal_source ("depth": normals not stored, recomputed on read)."""
        group = self._samples.create_group(f"{self.count:05d}")
        group.attrs["native_hw"] = np.asarray(sample.get("native_hw", sample["depth"].shape[:2]), np.int64)
        group.attrs["sources"] = json.dumps(sample.get("sources", {}))
        for codec, fields in stored_groups(FIELDS.values()):
            codec.write(self, group, sample, fields)
        group.attrs["attrs_crc32"] = attrs_crc32(group.attrs)
        self.names.append(str(sample["name"]))
        self.semantic_pixels += int(np.count_nonzero(np.asarray(sample["semantic"]) != IGNORE_CLASS))
        self.count += 1

    def copy_samples(self, path) -> int:
        """Append the samples of a detached writer's file (see detach), in their order, as stored: an HDF5
        object copy moves the compressed, checksummed chunks without decoding or re-encoding them. Returns
        how many were copied."""
        with h5py.File(path, "r") as part:
            source = part[SAMPLES_GROUP]
            keys = sorted(source)
            for key in keys:
                self._samples.copy(source[key], f"{self.count:05d}")
                self.count += 1
            self.names.extend(json.loads(part.attrs["sample_names"]))
            self.semantic_pixels += int(part.attrs["semantic_pixels"])
        return len(keys)

    def detach(self) -> Path:
        """Write the samples so far to the temp file (not fsynced, not renamed) and return its path: a part
        of a shard, which the shard's one writer appends with copy_samples and then deletes."""
        self._file.attrs["num_samples"] = self.count
        self._file.attrs["sample_names"] = json.dumps(self.names)
        self._file.attrs["semantic_pixels"] = self.semantic_pixels
        self._file.flush()
        image = self._file.id.get_file_image()
        self._file.close()
        self.tmp_path.write_bytes(image)
        return self.tmp_path

    def commit(self, before_rename: Callable[[], None] | None = None) -> str:
        """Write the file, fsync, rename onto the final path; return its sha256. A failed write (a full disk)
        removes the temp file and raises a LabelgenError naming the folder. before_rename() runs between the
        fsync and the rename; if it raises, the temp file is removed and nothing is renamed."""
        self._file.attrs["num_samples"] = self.count
        self._file.attrs["sample_names"] = json.dumps(self.names)
        self._file.flush()
        image = self._file.id.get_file_image()
        self._file.close()
        try:
            atomic_write(self.path, image, tag=self.run_id, before_rename=before_rename)
        except OSError as err:
            raise LabelgenError(f"cannot write a {len(image) / 1e6:.1f} MB shard: {err.strerror or err}",
                                path=self.path.parent, kind="disk_full" if err.errno == errno.ENOSPC else "write_failed",
                                hint="free space in the output folder and rerun the same command: it resumes") from None
        return hashlib.sha256(image).hexdigest()

    def abort(self) -> None:
        """Drop the temp file."""
        if self._file.id.valid:
            self._file.close()
        self.tmp_path.unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            self.abort()
        return False


def _placed(dataset) -> None:
    """Flush a new dataset's chunks now: HDF5 allocates their place in the file when they leave its chunk
    cache, which otherwise happens when the Dataset object is freed (for one caught in a reference cycle, at a
    garbage collection whose moment varies), so the same samples could give files of different bytes."""
    dataset.id.flush()


