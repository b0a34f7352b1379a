"""Features of the evaluated images: extracted once into a per-image cache (so an interrupted evaluation
resumes), or read from a precomputed file; handed out per image with a small in-memory LRU."""
from __future__ import annotations

import hashlib
import json
import os
import re
import sys
import zipfile
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ..errors import InputError
from .extractors import ImageItem

FEATURE_KEYS = ("keypoints", "scores", "descriptors", "image_size", "native_size")


def cache_folder(base: Path, name: str, fingerprint: dict) -> Path:
    """base/<name as a slug>-<10 hex of the fingerprint>: a different setting gets a different folder."""
    digest = hashlib.sha256(json.dumps(fingerprint, sort_keys=True, default=str).encode()).hexdigest()[:10]
    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(name).name).strip("_.") or "extractor"
    return base / f"{slug}-{digest}"


class FeatureCache:
    """One npz per image key under `folder` (keys with "/" become subfolders), written atomically, with the
    extractor's fingerprint in folder/fingerprint.json."""

    def __init__(self, folder: Path, fingerprint: dict):
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        text = json.dumps(fingerprint, indent=1, sort_keys=True, default=str)
        (folder / "fingerprint.json").write_text(text)

    def path(self, key: str) -> Path:
        parts = [re.sub(r"[^A-Za-z0-9._-]", "_", part) for part in key.split("/") if part]
        parts = ["_" if part in (".", "..") else part for part in parts] or ["_"]
        return self.folder.joinpath(*parts).with_name(parts[-1] + ".npz")

    def load(self, key: str) -> dict[str, np.ndarray] | None:
        """The cached features of `key`, or None when absent. A damaged file is reported and ignored."""
        path = self.path(key)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                return {name: data[name] for name in FEATURE_KEYS}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
            print(f"labelgen eval: ignoring damaged cache file {path} ({err}); extracting again",
                  file=sys.stderr)
            return None

    def save(self, key: str, features: dict[str, np.ndarray]) -> None:
        path = self.path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as handle:
            np.savez(handle, **{name: features[name] for name in FEATURE_KEYS})
        os.replace(tmp, path)


class FeatureSource:
    """get(item) -> features of one image, or raises the InputError that kept it from being described.

    Extractors run up front over the images not yet in the cache (progress bar); precomputed features are read
    on demand. `extracted` counts the images described in this run (0 when everything came from the cache)."""

    def __init__(self, extractor, items: list[ImageItem], cache_base: Path, *, progress: bool = True,
                 lru_size: int = 64):
        self.extractor, self.lru_size = extractor, lru_size
        self.failures: dict[str, InputError] = {}
        self.recent: OrderedDict[str, dict] = OrderedDict()
        self.extracted = 0
        self.cache = None
        if not extractor.precomputed:
            fingerprint = extractor.fingerprint()
            self.cache = FeatureCache(cache_folder(cache_base, extractor.name, fingerprint), fingerprint)
            self._fill(items, progress)

    def _fill(self, items: list[ImageItem], progress: bool) -> None:
        """Describe the images that have no cache file yet."""
        unique = list({item.key: item for item in items}.values())
        self._describe([item for item in unique if not self.cache.path(item.key).is_file()], progress)

    def _describe(self, todo: list[ImageItem], progress: bool) -> None:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=f"features {self.extractor.name}", disable=not progress or not todo)
        with bar:
            for item, features in self.extractor.extract(todo):
                if isinstance(features, InputError):
                    self.failures[item.key] = features
                    print(f"labelgen eval: {self.extractor.name}: skipped image: {features}", file=sys.stderr)
                else:
                    self.cache.save(item.key, features)
                    self.extracted += 1
                bar.update()

    def _read(self, item: ImageItem) -> dict[str, np.ndarray]:
        if item.key in self.failures:
            raise self.failures[item.key]
        if self.cache is None:
            return self.extractor.load(item)
        features = self.cache.load(item.key)
        if features is None:  # damaged (reported by load) or removed meanwhile: describe it again
            self._describe([item], progress=False)
            if item.key in self.failures:
                raise self.failures[item.key]
            features = self.cache.load(item.key)
            if features is None:
                raise InputError("cached features cannot be read back", path=self.cache.path(item.key),
                                 kind="bad_cache", hint="check the disk; delete the file to extract it again")
        return features

    def get(self, item: ImageItem) -> dict[str, np.ndarray]:
        if item.key in self.recent:
            self.recent.move_to_end(item.key)
            return self.recent[item.key]
        features = self._read(item)
        self.recent[item.key] = features
        if len(self.recent) > self.lru_size:
            self.recent.popitem(last=False)
        return features
