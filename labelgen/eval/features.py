"""Features of the evaluated images: extracted once into a cache keyed by the image's content digest under a
folder fingerprinted by the extractor's settings (so an interrupted evaluation resumes, and another data root or
a changed image is described again), or read from a precomputed file; every entry checked on read, handed out
per image with a small in-memory LRU."""
from __future__ import annotations

import hashlib
import json
import re
import sys
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files.atomic import atomic_open, atomic_write
from ..files.digest import content_digest
from ..teachers.cache import arrays_sha256
from .feature_layout import FEATURE_KEYS, checked_features, descriptor_kind
from .images import ImageItem

DIGEST = re.compile(r"[0-9a-f]{64}")
SHOWN_SKIPS = 3  # images an extractor could not describe printed by name; the rest are counted
ENTRY_KEY, CHECKSUM = "_key", "_sha256"  # what an entry was written for, and the sha256 of its arrays and key
ENTRY_FILES = {*FEATURE_KEYS, ENTRY_KEY, CHECKSUM}


def cache_folder(base: Path, name: str, fingerprint: dict) -> Path:
    """base/<name as a slug>-<10 hex of the fingerprint>: a different setting gets a different folder."""
    digest = hashlib.sha256(json.dumps(fingerprint, sort_keys=True, default=str).encode()).hexdigest()[:10]
    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(name).name).strip("_.") or "extractor"
    return base / f"{slug}-{digest}"


class DamagedEntry(Exception):
    """A cache entry that is not what its name says (why in the message)."""


class FeatureCache:
    """One npz per image content digest (folder/<2 hex>/<64 hex>.npz), written atomically, with the extractor's
    fingerprint in folder/fingerprint.json. Every entry holds the key it was written for (the image's digest
    and the extractor's fingerprint, its settings included) and a sha256 of its arrays and key: a read checks
    both, so an entry copied over another, one of another extractor or a damaged one is never read as
    features. `damaged` lists the entries found damaged (each is described again)."""

    def __init__(self, folder: Path, fingerprint: dict):
        self.folder = folder
        self.fingerprint = json.loads(json.dumps(fingerprint, sort_keys=True, default=str))
        self.damaged: list[Path] = []
        folder.mkdir(parents=True, exist_ok=True)
        text = json.dumps(fingerprint, indent=1, sort_keys=True, default=str) + "\n"
        atomic_write(folder / "fingerprint.json", text)

    def path(self, digest: str) -> Path:
        if not DIGEST.fullmatch(digest):
            raise ValueError(f"not a SHA-256 hex digest: {digest!r}")
        return self.folder / digest[:2] / f"{digest}.npz"

    def entry_key(self, digest: str) -> str:
        """What the entry of this image digest is for, as stored in it."""
        return json.dumps({"image_sha256": digest, "extractor": self.fingerprint, "arrays": FEATURE_KEYS},
                          sort_keys=True)

    def load(self, digest: str, key: str) -> dict[str, np.ndarray] | None:
        """The cached features of the image with this digest (named `key` in messages), or None when absent.
        A damaged entry, whatever the damage, is named on stderr, counted in `damaged` and ignored."""
        path = self.path(digest)
        if not path.is_file():
            return None
        try:
            return self._read(path, digest, key)
        except Exception as err:  # noqa: BLE001 - numpy, zipfile, zlib, ast, tokenize: mangled bytes fail many ways
            self.damaged.append(path)
            why = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            print(f"labelgen eval: ignoring damaged cache file {path} ({why[:200]}); extracting again",
                  file=sys.stderr)
            return None

    def _read(self, path: Path, digest: str, key: str) -> dict[str, np.ndarray]:
        with np.load(path, allow_pickle=False) as data:
            if set(data.files) != ENTRY_FILES:
                raise DamagedEntry(f"holds {sorted(data.files)}, not {sorted(ENTRY_FILES)}")
            arrays = {name: data[name] for name in (*FEATURE_KEYS, ENTRY_KEY)}
            stored = data[CHECKSUM]
        if arrays[ENTRY_KEY].shape != () or str(arrays[ENTRY_KEY]) != self.entry_key(digest):
            raise DamagedEntry("written for another image or extractor")
        if stored.shape != () or str(stored) != arrays_sha256(arrays):
            raise DamagedEntry("its arrays do not match their checksum")
        return checked_features({name: arrays[name] for name in FEATURE_KEYS}, path=path, what=key)

    def save(self, digest: str, features: dict[str, np.ndarray]) -> None:
        path = self.path(digest)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {name: np.asarray(features[name]) for name in FEATURE_KEYS}
        arrays[ENTRY_KEY] = np.array(self.entry_key(digest))
        with atomic_open(path) as handle:
            np.savez(handle, **arrays, **{CHECKSUM: np.array(arrays_sha256(arrays))})


class FeatureSource:
    """get(item) -> features of one image, or raises the InputError that kept it from being described.

    Extractors run up front over the images whose content is not in the cache yet (progress bar); precomputed
    features are checked against the images' sha256 up front (InputError on a mismatch) and read on demand.
    `extracted` counts the images described in this run (0 when everything came from the cache). Every image
    handed out must have descriptors of the first one's kind and width."""

    def __init__(self, extractor, items: list[ImageItem], cache_base: Path, *, progress: bool = True,
                 lru_size: int = 64):
        self.extractor, self.lru_size = extractor, lru_size
        self.failures: dict[str, InputError] = {}
        self.recent: OrderedDict[str, dict] = OrderedDict()
        self.digests: dict[str, str | None] = {}
        self.unreadable: dict[str, dict] = {}  # described, but its bytes could not be read for a digest
        self.layout: tuple[tuple[str, int], str] | None = None
        self.extracted = 0
        self.cache = None
        if extractor.precomputed:
            extractor.check_images(items)
        else:
            fingerprint = extractor.fingerprint()
            self.cache = FeatureCache(cache_folder(cache_base, extractor.name, fingerprint), fingerprint)
            self._fill(items, progress)

    def _fill(self, items: list[ImageItem], progress: bool) -> None:
        """Describe the images whose content has no cache entry yet (each distinct content once)."""
        todo: dict[str, ImageItem] = {}
        for item in {item.key: item for item in items}.values():
            digest = self.digests[item.key] = content_digest(item.path)
            if digest is None or not self.cache.path(digest).is_file():
                todo.setdefault(digest or f"key:{item.key}", item)
        self._describe(list(todo.values()), progress)
        if len(self.failures) > SHOWN_SKIPS:
            print(f"labelgen eval: {self.extractor.name}: {len(self.failures) - SHOWN_SKIPS} more image(s) skipped; "
                  "each pair's failure is in results.json", file=sys.stderr)

    def _describe(self, todo: list[ImageItem], progress: bool) -> None:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=f"features {self.extractor.name}", disable=not progress or not todo)
        with bar:
            for item, features in self.extractor.extract(todo):
                if isinstance(features, InputError):
                    self.failures[item.key] = features
                    if len(self.failures) <= SHOWN_SKIPS:
                        print(f"labelgen eval: {self.extractor.name}: skipped image: {features}", file=sys.stderr)
                elif self.digests.get(item.key) is None:
                    self.unreadable[item.key] = features
                    self.extracted += 1
                else:
                    self.cache.save(self.digests[item.key], features)
                    self.extracted += 1
                bar.update()

    def _read(self, item: ImageItem) -> dict[str, np.ndarray]:
        if item.key in self.failures:
            raise self.failures[item.key]
        if self.cache is None:
            return self.extractor.load(item)
        if item.key in self.unreadable:
            return self.unreadable[item.key]
        digest = self.digests.get(item.key) or content_digest(item.path)
        if digest is None:
            raise InputError("image cannot be read", path=item.path, kind="missing_image")
        self.digests[item.key] = digest
        features = self.cache.load(digest, item.key)
        if features is None:  # damaged (reported by load), removed meanwhile or not seen before: describe it
            self._describe([item], progress=False)
            if item.key in self.failures:
                raise self.failures[item.key]
            features = self.cache.load(digest, item.key)
            if features is None:
                raise InputError("cached features cannot be read back", path=self.cache.path(digest),
                                 kind="bad_cache", hint="check the disk; delete the file to extract it again")
        return features

    @property
    def damaged(self) -> int:
        """Cache entries found damaged (and described again) in this run."""
        return 0 if self.cache is None else len(self.cache.damaged)

    def _check_layout(self, item: ImageItem, features: dict) -> None:
        kind = descriptor_kind(features)
        if self.layout is None:
            self.layout = (kind, item.key)
        elif kind != self.layout[0]:
            (first_kind, first_width), first = self.layout
            where = self.extractor.path if self.cache is None else item.path
            raise InputError(f"{item.key!r} has {kind[1]}-wide {kind[0]} descriptors, {first!r} "
                             f"{first_width}-wide {first_kind} ones: they cannot be matched", path=where,
                             kind="bad_features", hint="describe every image with the same method")

    def get(self, item: ImageItem) -> dict[str, np.ndarray]:
        if item.key in self.recent:
            self.recent.move_to_end(item.key)
            return self.recent[item.key]
        features = self._read(item)
        self._check_layout(item, features)
        self.recent[item.key] = features
        if len(self.recent) > self.lru_size:
            self.recent.popitem(last=False)
        return features
