"""A file's sha256, read in 4 MiB blocks."""
from __future__ import annotations

import hashlib


def file_sha256(path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 22), b""):
            digest.update(block)
    return digest.hexdigest()


def content_digest(path) -> str | None:
    """file_sha256 of `path`, or None when it cannot be read (the caller then reports why)."""
    try:
        return file_sha256(path)
    except OSError:
        return None
