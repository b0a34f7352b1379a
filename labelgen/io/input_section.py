"""The input.* keys every input kind reads.

Each kind (labelgen/input_kinds.py) subclasses InputConfig with the keys it reads, so a key the chosen
kind does not read is a config error naming the valid ones. Paths are relative to `root` unless absolute.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .policy import DEFAULT_MAX_PIXELS, InputPolicy


@dataclass(frozen=True)
class InputConfig:
    """Keys of every kind. manifest: an existing manifest (--manifest); given, the run skips indexing and
    reads it as is (the kind's own keys then only record how it was made)."""

    kind: str = "megadepth"
    root: str | None = None             # data root (--root)
    manifest: str | None = None
    min_overlap: float = 0.1            # scene_info / pairs.txt pairs with overlap <= this are not kept
    normals: Literal["given", "depth"] = "given"   # depth: always compute normals from depth
    allow_outside_root: bool = False    # read files that resolve outside the data root (symlinked in on purpose)
    max_pixels: int = DEFAULT_MAX_PIXELS  # largest H x W of any input file, read from its header before decoding

    def policy(self) -> InputPolicy:
        """Which input files the run reads (labelgen.io.policy)."""
        return InputPolicy(allow_outside_root=self.allow_outside_root, max_pixels=self.max_pixels)
