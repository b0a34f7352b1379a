"""The input kinds `labelgen run` knows (input.kind), found by name. Adding one: a config subclass of
InputConfig with the keys it reads, an indexer (config, out_dir) -> (root, IndexResult), and one entry here.

It sits above labelgen.io and labelgen.demo (it imports both; neither imports it)."""
from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .demo.kind import DemoInput, index_demo_input
from .errors import ConfigError
from .io.colmap import ColmapInput, index_colmap_input
from .io.folder import FolderInput, index_folder_input
from .io.indexing import IndexResult
from .io.input_section import InputConfig
from .io.manifest import pairs_path, read_manifest, read_pairs
from .io.megadepth import MegaDepthInput, index_megadepth_input


@dataclass(frozen=True)
class InputKind:
    """One input kind: its typed config and its indexer, (config, out_dir) -> (data root, IndexResult).
    needs_root: the kind indexes a data root (--root), unless a manifest is given.
    reads_manifest: the kind reads an existing manifest, so input.manifest must be given.
    makes_data: the kind writes its own data under OUT and reads no data root (a --root would go unused)."""

    name: str
    config: type
    index: Callable[[InputConfig, Path], tuple[Path, IndexResult]]
    needs_root: bool = True
    reads_manifest: bool = False
    makes_data: bool = False


def read_manifest_input(cfg: InputConfig, out_dir: Path) -> tuple[Path, IndexResult]:
    """An existing manifest (+ its .pairs.jsonl), paths relative to input.root or to the manifest's folder."""
    manifest = Path(cfg.manifest)
    root = Path(cfg.root) if cfg.root else manifest.parent
    pairs = read_pairs(pairs_path(manifest)) if os.path.lexists(pairs_path(manifest)) else []  # a FIFO is refused
    return root, IndexResult(records=read_manifest(manifest), pairs=pairs)


INPUT_KINDS = {
    "megadepth": InputKind("megadepth", MegaDepthInput, index_megadepth_input),
    "folder": InputKind("folder", FolderInput, index_folder_input),
    "colmap": InputKind("colmap", ColmapInput, index_colmap_input),
    "manifest": InputKind("manifest", InputConfig, read_manifest_input, needs_root=False, reads_manifest=True),
    "demo": InputKind("demo", DemoInput, index_demo_input, needs_root=False, makes_data=True),
}


def input_kind(name, where: str = "input") -> InputKind:
    """The registry entry of input.kind `name`; a ConfigError listing the kinds otherwise."""
    try:
        return INPUT_KINDS[name]
    except (KeyError, TypeError):
        raise ConfigError(f"{where}.kind={name!r} is not an input kind", kind="unknown_key",
                          hint=f"valid kinds: {', '.join(INPUT_KINDS)}") from None


def input_config_class(data: dict, where: str) -> type:
    """The config class of the kind named in the input section `data` (InputConfig's kind when it names none)."""
    return input_kind(data.get("kind", InputConfig.kind), where).config


def default_input() -> InputConfig:
    """The input section when a recipe has none: the config of InputConfig's default kind."""
    return input_config_class({}, "input")()
