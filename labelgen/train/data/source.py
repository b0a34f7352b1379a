"""The dataset a torch Dataset reads from: a labelgen output path (opened lazily, once per process)
or any object with the same interface (SampleDataset, PairedDataset), such as InMemoryDataset."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from ...errors import ConfigError
from ...spec import IGNORE_CLASS


@runtime_checkable
class SampleDataset(Protocol):
    """What ShardDataset reads: labelgen.open_dataset's Dataset (shards/reader.py) and InMemoryDataset.
    A key is a sample's index or name; a window is (y0, x0, h, w) on the stored grid."""

    def __len__(self) -> int: ...

    def shape_of(self, key) -> tuple[int, int]:
        """(H, W) of the sample's stored grid."""

    def read(self, key, window: tuple[int, int, int, int] | None = None) -> dict:
        """The read-contract dict of the sample (labelgen/fields.py), or of its window: maps (h, w, ...), K
        shifted, keypoints moved into the window."""


@runtime_checkable
class PairedDataset(SampleDataset, Protocol):
    """What PairDataset reads as well: the names, the pair index and each sample's geometry."""

    names: list[str]
    pairs: list[tuple[str, str, float]]  # (name_i, name_j, overlap)

    def read_geometry(self, key, stride: int = 1) -> dict:
        """name, depth (H / stride, W / stride) f32 on every stride-th pixel, K (3, 3) of that grid, pose
        (4, 4) or None."""

    def has_semantic_labels(self) -> bool | None:
        """Whether any sample has a pixel with a class (not 255); None when that is not known."""


def open_path(path: Path):
    """labelgen.open_dataset(path), imported here: the shard reader is only needed where samples are read."""
    import labelgen

    opener = getattr(labelgen, "open_dataset", None)
    if opener is None:
        try:
            from labelgen.shards.reader import open_dataset as opener
        except ImportError as err:
            raise ConfigError("this labelgen build has no labelgen.open_dataset", path=path,
                              hint="pass a dataset object instead of a path, or update labelgen") from err
    return opener(path)


class LazySource:
    """Holds a path or a dataset object; ``get()`` returns the dataset, opening a path in the calling
    process on first use and again after a fork, so DataLoader workers never share HDF5 handles.
    Pickles as the path alone (spawned workers reopen)."""

    def __init__(self, source):
        self._path = Path(source) if isinstance(source, (str, os.PathLike)) else None
        self._dataset = None if self._path is not None else source
        self._pid = os.getpid()

    def get(self):
        if self._path is not None and (self._dataset is None or self._pid != os.getpid()):
            self._dataset, self._pid = open_path(self._path), os.getpid()
        return self._dataset

    def get_checked(self, interface: type):
        """get(), refused with ConfigError unless it has the attributes of ``interface`` (SampleDataset or
        PairedDataset): a wrong object fails here, not with an AttributeError deep in a DataLoader worker."""
        dataset = self.get()
        if not isinstance(dataset, interface):
            raise ConfigError(f"a {type(dataset).__name__} is not a labelgen dataset: it lacks what "
                              f"labelgen.train.data.source.{interface.__name__} declares", path=self._path,
                              hint="pass a labelgen output folder, labelgen.open_dataset(path) or an "
                                   "InMemoryDataset")
        return dataset

    def release(self) -> None:
        """Close what ``get()`` opened from a path (call after reading metadata, before workers fork)."""
        if self._path is not None:
            self._dataset = None

    def describe(self) -> str:
        return str(self._path) if self._path is not None else type(self._dataset).__name__

    def __getstate__(self):
        state = dict(self.__dict__)
        if self._path is not None:
            state["_dataset"] = None
        return state


class InMemoryDataset:
    """labelgen.open_dataset's interface (PairedDataset, and index_of, ds[key]) over in-memory read-contract
    dicts (tests, small tools)."""

    def __init__(self, samples, pairs=()):
        self.samples = list(samples)
        self.names = [s["name"] for s in self.samples]
        self.pairs = list(pairs)

    def __len__(self) -> int:
        return len(self.samples)

    def index_of(self, name: str) -> int:
        return self.names.index(name)

    def _sample(self, key) -> dict:
        return self.samples[self.index_of(key) if isinstance(key, str) else key]

    def __getitem__(self, key) -> dict:
        return self._sample(key)

    def shape_of(self, key) -> tuple[int, int]:
        return tuple(self._sample(key)["depth"].shape[:2])

    def has_semantic_labels(self) -> bool:
        """Whether any sample has a pixel with a class (not 255)."""
        return any((np.asarray(s["semantic"]) != IGNORE_CLASS).any() for s in self.samples if "semantic" in s)

    def read_geometry(self, key, stride: int = 1) -> dict:
        from ...ops.camera import Camera
        from ...shards.coarse import coarse_grid

        sample = self._sample(key)
        return {"name": sample.get("name"), "depth": coarse_grid(np.asarray(sample["depth"]), stride),
                "K": Camera(sample["K"], self.shape_of(key)).subsampled(stride).K, "pose": sample.get("pose")}

    def read(self, key, window=None) -> dict:
        """The sample, or its window (y0, x0, h, w) with K shifted and keypoints moved, like the shard reader."""
        from ...fields import map_fields
        from ...ops.camera import Camera
        from ...shards.codecs import window_keypoints
        from ...shards.reader import check_window

        sample = self._sample(key)
        if window is None:
            return sample
        full_hw = self.shape_of(key)
        y0, x0, h, w = check_window(window, full_hw)
        maps = {f.name for f in map_fields()}
        out = {k: v[y0:y0 + h, x0:x0 + w] if k in maps else v for k, v in sample.items()}
        out["K"] = Camera(sample["K"], full_hw).cropped(x0, y0, (h, w)).K
        if sample.get("keypoints") is not None:
            out["keypoints"], out["keypoint_scores"] = window_keypoints(
                np.asarray(sample["keypoints"], np.float32), np.asarray(sample["keypoint_scores"], np.float32),
                (y0, x0, h, w))
        return out


def windowed_view(dataset: SampleDataset, key, x0: int, y0: int, size_hw: tuple[int, int]):
    """Read only the part of sample `key` that the window (x0, y0, size) covers, as a working view.

    Returns (view, x0', y0'): the window's origin relative to the part read, for transforms.crop_resize,
    which pads where the window leaves the image."""
    from .views import view_from_sample

    H, W = dataset.shape_of(key)
    h, w = size_hw
    ya, xa = min(max(y0, 0), H - 1), min(max(x0, 0), W - 1)
    yb, xb = max(min(y0 + h, H), ya + 1), max(min(x0 + w, W), xa + 1)
    return view_from_sample(dataset.read(key, window=(ya, xa, yb - ya, xb - xa))), x0 - xa, y0 - ya
