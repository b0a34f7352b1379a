"""The teacher cache (--teacher-cache DIR, default OUT/teacher_cache): one npz per (teacher, image),
DIR/<teacher fingerprint>/<digest[:2]>/<image digest>.npz, the digest being the decoded image's sha256.

Entries are written atomically (temp file, fsync, rename) and hold a sha256 of their arrays; an entry that
is unreadable or fails its checksum counts as damaged and is recomputed, never read as garbage.
"""
from __future__ import annotations

import hashlib
import io
import zipfile
from pathlib import Path

import numpy as np

from ..io.atomic import atomic_write

DEFAULT_CACHE_DIR = "teacher_cache"
CHECKSUM_KEY = "_sha256"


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


class TeacherCache:
    """Teacher outputs by (teacher fingerprint, image digest)."""

    def __init__(self, folder):
        self.folder = Path(folder)

    def path(self, fingerprint: str, digest: str) -> Path:
        return self.folder / fingerprint / digest[:2] / f"{digest}.npz"

    def get(self, fingerprint: str, digest: str) -> tuple[dict[str, np.ndarray] | None, str]:
        """(arrays, "hit") | (None, "miss") | (None, "damaged")."""
        path = self.path(fingerprint, digest)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in data.files}
        except FileNotFoundError:
            return None, "miss"
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
            return None, "damaged"
        stored = arrays.pop(CHECKSUM_KEY, None)
        if stored is None or str(stored) != arrays_sha256(arrays):
            return None, "damaged"
        return arrays, "hit"

    def put(self, fingerprint: str, digest: str, arrays: dict[str, np.ndarray]) -> None:
        """Write one entry atomically (replacing a damaged one)."""
        path = self.path(fingerprint, digest)
        path.parent.mkdir(parents=True, exist_ok=True)
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays, **{CHECKSUM_KEY: np.array(arrays_sha256(arrays))})
        atomic_write(path, buffer.getvalue())
