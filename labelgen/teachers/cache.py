"""The teacher cache (--teacher-cache DIR, default OUT/teacher_cache): one npz per (teacher, image),
DIR/<teacher fingerprint>/<digest[:2]>/<image digest>.npz, the digest being the decoded image's sha256.

Entries are written atomically (temp file, fsync, rename) and hold the key they were written for
("<fingerprint>/<digest>") and a sha256 of their arrays and that key. A read trusts an entry only for what it
is, not for where it lies: one that cannot be read whatever the damage, or fails its checksum, is "damaged";
one whose recorded key is not the key asked for (copied or renamed inside the cache, or written by a
labelgen that recorded none) is "misfiled". Both are recomputed, never used.
"""
from __future__ import annotations

import hashlib
import io
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import one_line
from ..files.atomic import atomic_write

CHECKSUM_KEY = "_sha256"
KEY_KEY = "_key"


def image_digest(image: np.ndarray) -> str:
    """sha256 of a decoded image's shape and pixels (uint8 (H, W, 3)): equal for equal content, whatever
    its file name, folder or container."""
    digest = hashlib.sha256(repr(image.shape).encode())
    digest.update(np.ascontiguousarray(image).data)
    return digest.hexdigest()


def arrays_sha256(arrays: dict[str, np.ndarray]) -> str:
    digest = hashlib.sha256()
    for name in sorted(arrays):
        value = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}|{value.dtype.str}|{value.shape}|".encode())
        digest.update(value.data if value.dtype.kind != "U" else value.tobytes())
    return digest.hexdigest()


def entry_key(fingerprint: str, digest: str) -> str:
    """What an entry records of the key it was written for."""
    return f"{fingerprint}/{digest}"


class CacheRead(NamedTuple):
    """A lookup's result: arrays (None unless a hit), status "hit" | "miss" | "damaged" | "misfiled", and for
    the last two the problem in words."""

    arrays: dict[str, np.ndarray] | None
    status: str
    problem: str | None = None


def _read_checked(path: Path) -> tuple[dict[str, np.ndarray], str | None]:
    """(arrays, the key they record) of an entry whose checksum holds; ValueError when it does not. Any
    other exception: the file is not a readable npz."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    stored = arrays.pop(CHECKSUM_KEY, None)
    if stored is None or str(stored) != arrays_sha256(arrays):
        raise ValueError("its arrays do not match their checksum")
    key = arrays.pop(KEY_KEY, None)
    return arrays, None if key is None else str(key)


class TeacherCache:
    """Teacher outputs by (teacher fingerprint, image digest)."""

    def __init__(self, folder):
        self.folder = Path(folder)

    def path(self, fingerprint: str, digest: str) -> Path:
        return self.folder / fingerprint / digest[:2] / f"{digest}.npz"

    def get(self, fingerprint: str, digest: str) -> CacheRead:
        """The entry of (fingerprint, digest) if it is whole and was written for that key."""
        path = self.path(fingerprint, digest)
        try:
            arrays, key = _read_checked(path)
        except FileNotFoundError:
            return CacheRead(None, "miss")
        except Exception as err:  # noqa: BLE001 - whatever the damage (zlib.error, NotImplementedError, a
            # RuntimeError, a header that fails to parse, MemoryError for a mangled shape): counted, redone
            return CacheRead(None, "damaged", f"unreadable or damaged ({type(err).__name__}: {one_line(err)})")
        if key != entry_key(fingerprint, digest):
            recorded = "records no key (an older labelgen wrote it)" if key is None else f"was written for {key}"
            return CacheRead(None, "misfiled", f"{recorded}, not {entry_key(fingerprint, digest)}")
        return CacheRead(arrays, "hit")

    def put(self, fingerprint: str, digest: str, arrays: dict[str, np.ndarray]) -> None:
        """Write one entry atomically (replacing a damaged or misfiled one), recording its key. OSErrors
        (a read-only or full cache) are the caller's to report."""
        path = self.path(fingerprint, digest)
        path.parent.mkdir(parents=True, exist_ok=True)
        keyed = {**arrays, KEY_KEY: np.array(entry_key(fingerprint, digest))}
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **keyed, **{CHECKSUM_KEY: np.array(arrays_sha256(keyed))})
        atomic_write(path, buffer.getvalue())
