"""The input.* keys every input kind reads, and the registry entry type of an input kind.

Each kind (labelgen/io/input_kinds.py) subclasses InputConfig with the keys it reads, so a key the chosen
kind does not read is a config error naming the valid ones. Paths are relative to `root` unless absolute.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from .indexing import IndexResult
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

    @classmethod
    def config_variant(cls, data: dict, where: str) -> type:
        """The config class of the kind named in `data` (the loader builds that one)."""
        from .input_kinds import input_kind

        return input_kind(data.get("kind", cls.kind), where).config


@dataclass(frozen=True)
class InputKind:
    """One input kind: its typed config and its indexer, (config, out_dir) -> (data root, IndexResult).
    needs_root: the kind indexes a data root (--root), unless a manifest is given."""

    name: str
    config: type
    index: Callable[[InputConfig, Path], tuple[Path, IndexResult]]
    needs_root: bool = True
