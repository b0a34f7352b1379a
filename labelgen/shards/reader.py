"""Read a labelgen dataset back: `open_dataset(OUT)` and `read_sample(OUT, i_or_name)`.

HDF5 files open lazily on first access in each process and re-open after a fork, so a Dataset can be
built before DataLoader workers start and used inside them.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import json
import operator
import os
from pathlib import Path

import h5py
import numpy as np

from ..errors import SchemaError
from ..fields import FIELDS, derived_ops
from ..io.jsonfile import read_json
from ..ops.camera import Camera
from ..output_layout import INDEX_FILE, PAIRS_FILE
from ..spec import LabelSpec
from ..structured import build
from .coarse import coarse_grid
from .codecs import SampleRead, stored_groups
from .integrity import attrs_crc32
from .schema import COARSE_STRIDE, SAMPLES_GROUP, SCHEMA_VERSION


def read_index(out_dir) -> dict:
    """The dataset's index.json, checked for the keys readers rely on."""
    path = Path(out_dir) / INDEX_FILE
    if not path.is_file():
        raise SchemaError("no index.json: not a finished labelgen dataset", path=out_dir,
                          hint="run `labelgen run` to completion (rerunning resumes and finalizes)")
    index = read_json(path, what="index.json", kind="bad_index", missing_kind="bad_index", error=SchemaError,
                      hint="rerun `labelgen run` to rewrite it")
    if not isinstance(index, dict):
        raise SchemaError("index.json is not a JSON object", path=path, kind="bad_index",
                          hint="rerun `labelgen run` to rewrite it")
    missing = [k for k in ("schema_version", "shards", "spec") if k not in index]
    if missing:
        raise SchemaError(f"index.json lacks {missing}", path=path)
    if index["schema_version"] != SCHEMA_VERSION:
        raise SchemaError(f"schema version {index['schema_version']} is not {SCHEMA_VERSION}", path=path,
                          hint="read it with the labelgen version that wrote it, or regenerate")
    return index


def check_window(window, hw: tuple[int, int]) -> tuple[int, int, int, int]:
    """window (y0, x0, h, w) as ints, which must lie inside the (H, W) grid."""
    y0, x0, h, w = (int(v) for v in window)
    if y0 < 0 or x0 < 0 or h < 1 or w < 1 or y0 + h > hw[0] or x0 + w > hw[1]:
        raise IndexError(f"window {window} (y0, x0, h, w) does not lie inside the {hw[0]}x{hw[1]} grid")
    return y0, x0, h, w


class Dataset:
    """A finished labelgen output folder. len(ds), ds[i] / ds[name] -> read-contract dict, ds.names, ds.pairs."""

    def __init__(self, out_dir):
        self.root = Path(out_dir)
        self.index = read_index(self.root)
        self.spec = build(LabelSpec, self.index["spec"], "spec")
        self._locations: list[tuple[int, int]] = []
        self.names: list[str] = []
        for shard_no, shard in enumerate(self.index["shards"]):
            for k, name in enumerate(shard["samples"]):
                self._locations.append((shard_no, k))
                self.names.append(name)
        recorded = self.index.get("num_samples", len(self.names))
        if recorded != len(self.names):
            raise SchemaError(f"index.json says {recorded} samples but its shards list {len(self.names)} (edited?)",
                              path=self.root / INDEX_FILE, kind="bad_index",
                              hint="rerun `labelgen run` into this folder to rewrite it")
        self._by_name = {name: i for i, name in enumerate(self.names)}
        self._pairs = None
        self._files: dict[int, h5py.File] = {}
        self._meta: dict[int, dict] = {}
        self._pid = os.getpid()

    def __len__(self) -> int:
        return len(self.names)

    @property
    def pairs(self) -> list[tuple[str, str, float]]:
        """(name_i, name_j, overlap) of the stored pair index (from scene_info), loaded on first use."""
        if self._pairs is None:
            path = self.root / self.index.get("pairs_file", PAIRS_FILE)
            hint = "run `labelgen verify`; rerun `labelgen run` to rewrite it"
            try:
                data = path.read_bytes()
                with np.load(io.BytesIO(data)) as table:
                    i, j, overlap = table["i"], table["j"], table["overlap"]
            except (OSError, KeyError, ValueError) as err:
                raise SchemaError(f"pair index unreadable: {err}", path=path, hint=hint) from None
            recorded = self.index.get("pairs_sha256")
            if recorded is not None and hashlib.sha256(data).hexdigest() != recorded:
                raise SchemaError("the pair index's sha256 is not the one index.json recorded (another run's "
                                  "pairs.npz?)", path=path, kind="bad_index", hint=hint)
            names = self.names
            if len(i) and (max(i.max(), j.max()) >= len(names) or min(i.min(), j.min()) < 0):
                raise SchemaError(f"the pair index names samples past the {len(names)} of index.json", path=path,
                                  kind="bad_index", hint=hint)
            self._pairs = [(names[a], names[b], float(o)) for a, b, o in zip(i.tolist(), j.tolist(), overlap.tolist())]
        return self._pairs

    def has_semantic_labels(self) -> bool | None:
        """Whether any sample has a pixel with a class (not 255); None when the index does not record it."""
        counts = [shard.get("semantic_pixels") for shard in self.index["shards"]]
        return None if None in counts else sum(counts) > 0

    def index_of(self, name: str) -> int:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"no sample named {name!r} in {self.root}") from None

    def _file(self, shard_no: int) -> h5py.File:
        if os.getpid() != self._pid:  # forked: handles from the parent must not be shared
            self._files = {}
            self._pid = os.getpid()
        handle = self._files.get(shard_no)
        if handle is None:
            shard = self.index["shards"][shard_no]
            path = self.root / shard["file"]
            try:
                handle = h5py.File(path, "r")
                names = json.loads(handle.attrs.get("sample_names", "null"))
            except (OSError, ValueError) as err:
                raise SchemaError(f"cannot open shard: {err}", path=path, kind="corrupt_shard",
                                  hint="run `labelgen verify` on the dataset; rerun `labelgen run` to rebuild it")
            try:
                _check_shard(handle, names, shard, path)
            except SchemaError:
                handle.close()
                raise
            self._files[shard_no] = handle
        return handle

    def _shard_path(self, i: int) -> Path:
        return self.root / self.index["shards"][self._locations[i][0]]["file"]

    def group(self, i: int) -> h5py.Group:
        """The HDF5 group of sample i."""
        shard_no, k = self._locations[i]
        return self._file(shard_no)[SAMPLES_GROUP][f"{k:05d}"]

    def _attrs(self, i: int, g: h5py.Group) -> dict:
        """A sample's small attributes, read and checked once per process (each h5py attribute access is a
        lookup in the file): their CRC-32 and the name the index gives the sample."""
        meta = self._meta.get(i)
        if meta is None:
            attrs = g.attrs
            if attrs.get("attrs_crc32") != attrs_crc32(attrs) or str(attrs.get("name")) != self.names[i]:
                raise SchemaError(f"sample {self.names[i]!r}: its attributes (name, K, pose) are corrupt or belong "
                                  f"to another sample", path=self._shard_path(i), kind="corrupt_shard",
                                  hint="rerun `labelgen run` into this folder to rebuild the shard")
            meta = {"name": str(attrs["name"]), "K": attrs["K"].astype(np.float64),
                    "pose": attrs["pose"].astype(np.float64) if "pose" in attrs else None,
                    "normal_source": attrs.get("normal_source"), "hw": tuple(g["depth"].shape)}
            self._meta[i] = meta
        return meta

    def _position(self, key) -> int:
        if isinstance(key, str):
            i = self.index_of(key)
        elif isinstance(key, (bool, np.bool_)) or not hasattr(key, "__index__"):  # 3.0, True: a caller's slip
            raise TypeError(f"a sample is picked by an integer index or its name, not {key!r} ({type(key).__name__})")
        else:
            i = operator.index(key)
        if not -len(self) <= i < len(self):
            raise IndexError(f"sample {i} out of range for {len(self)} samples in {self.root}")
        return i % len(self)

    def read(self, key, window: tuple[int, int, int, int] | None = None) -> dict:
        """Decode one sample (index or name) into the read contract (labelgen.fields); `window` = (y0, x0, h, w)
        reads a crop (only the HDF5 chunks it touches; K shifted to the crop, keypoints outside it dropped).
        A corrupt chunk or attribute raises SchemaError (kind corrupt_shard) naming the shard and sample."""
        i = self._position(key)
        with self._corruption_named(i):
            return self._decode(i, window)

    @contextlib.contextmanager
    def _corruption_named(self, i: int):
        """h5py raises OSError when a chunk fails its Fletcher-32 checksum or a filter fails: name the shard
        and the sample instead."""
        try:
            yield
        except OSError as err:
            raise SchemaError(f"sample {self.names[i]!r} is corrupt: {err}", path=self._shard_path(i),
                              kind="corrupt_shard", hint="run `labelgen verify --deep`; rerun `labelgen run` "
                              "into this folder to rebuild the shard") from None

    def _decode(self, i: int, window) -> dict:
        g = self.group(i)
        meta = self._attrs(i, g)
        if window is not None:
            window = check_window(window, meta["hw"])
        decoded = SampleRead(g, window, meta, stored_groups(FIELDS.values())).all()
        context = {**decoded, "spec": self.spec}
        for op in derived_ops(FIELDS.values()):
            batch = op.fn(*(context[n][None] if isinstance(context[n], np.ndarray) else context[n]
                            for n in op.inputs))
            context.update({name: value[0] for name, value in zip(op.outputs, batch)})
        return {f.name: context[f.name] for f in FIELDS.values() if f.name in context}

    def shape_of(self, key) -> tuple[int, int]:
        """(H, W) of a sample's stored grid, without decoding it."""
        i = self._position(key)
        meta = self._meta.get(i)  # cached: no HDF5 lookups (the trainer asks for every view)
        return (meta if meta is not None else self._attrs(i, self.group(i)))["hw"]

    def read_geometry(self, key, stride: int = 1) -> dict:
        """name, depth, K and pose of a sample on the coarse grid of every stride-th pixel (coarse_grid,
        Camera.subsampled): what pair sampling needs, without the image or labels. stride 8 reads the stored
        coarse depth (a few kB) instead of decompressing the full map."""
        i = self._position(key)
        with self._corruption_named(i):
            g = self.group(i)
            meta = self._attrs(i, g)
            depth = g["depth_coarse"][...] if stride == COARSE_STRIDE else coarse_grid(g["depth"][...], stride)
        return {"name": meta["name"], "depth": depth, "K": Camera(meta["K"], meta["hw"]).subsampled(stride).K,
                "pose": None if meta["pose"] is None else meta["pose"].copy()}

    def __getitem__(self, key) -> dict:
        return self.read(key)

    def __iter__(self):
        for i in range(len(self)):
            yield self.read(i)

    def close(self) -> None:
        for handle in self._files.values():
            handle.close()
        self._files = {}

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_files"] = {}
        state["_pairs"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._pid = os.getpid()


def _check_shard(handle: h5py.File, names, shard: dict, path: Path) -> None:
    """SchemaError unless the open shard is the one index.json lists: its schema, its sample names, and its
    size (one stat, where a sha256 would read the whole file; `labelgen verify` compares those)."""
    if handle.attrs.get("schema_version") != SCHEMA_VERSION:
        raise SchemaError(f"shard schema {handle.attrs.get('schema_version')} is not {SCHEMA_VERSION}", path=path)
    rebuild = "rerun `labelgen run` into this folder to rebuild the shard"
    if names != list(shard["samples"]):
        raise SchemaError(f"the shard holds samples {(names or [])[:3]}... but index.json lists "
                          f"{shard['samples'][:3]}... for it (a shard file copied over another?)",
                          path=path, kind="corrupt_shard", hint=rebuild)
    size = path.stat().st_size
    if shard.get("bytes") not in (None, size):
        raise SchemaError(f"the shard is {size} bytes, index.json recorded {shard['bytes']} (a shard of another run "
                          "copied in under the same sample names?)", path=path, kind="corrupt_shard",
                          hint=f"run `labelgen verify` on the dataset; {rebuild}")


def open_dataset(out_dir) -> Dataset:
    """Open a finished labelgen output folder for reading."""
    return Dataset(out_dir)


def read_sample(out_dir, key) -> dict:
    """One sample (index or name) of the dataset at out_dir, as the read-contract dict."""
    dataset = Dataset(out_dir)
    try:
        return dataset.read(key)
    finally:
        dataset.close()
