"""The images an evaluation describes: what names them, and the digest of their bytes the feature cache is keyed
by (so another data root with the same names, or an image changed in place, is described again)."""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

DIGEST_CHUNK = 1 << 20


@dataclass(frozen=True)
class ImageItem:
    """One image to describe. key: unique name in this evaluation (sample name, "sequence/k"); path: the file;
    stored_name: its path relative to the data root, the group name `export-features --images ROOT` writes."""

    key: str
    path: Path
    stored_name: str


def content_digest(path: Path) -> str | None:
    """SHA-256 hex of the file's bytes, or None when it cannot be read (the extractor then reports why)."""
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as handle:
            while chunk := handle.read(DIGEST_CHUNK):
                digest.update(chunk)
    except OSError:
        return None
    return digest.hexdigest()
