"""The images an evaluation describes and what names them; the feature cache is keyed by the digest of their bytes
(labelgen.files.digest.content_digest: another data root with the same names, or an image changed in place, is
described again)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class ImageItem:
    """One image to describe. key: unique name in this evaluation (sample name, "sequence/k"); path: the file;
    stored_name: its path relative to the data root, the group name `export-features --images ROOT` writes."""

    key: str
    path: Path
    stored_name: str
