"""The input kinds `labelgen run` knows (input.kind), found by name. Adding one: a config subclass of
InputConfig with the keys it reads, an indexer (config, out_dir) -> (root, IndexResult), and one entry here."""
from __future__ import annotations

import os
from pathlib import Path

from ..demo.kind import DemoInput, index_demo_input
from ..errors import ConfigError
from .colmap import ColmapInput, index_colmap_input
from .folder import FolderInput, index_folder_input
from .indexing import IndexResult
from .input_config import InputConfig, InputKind
from .manifest import pairs_path, read_manifest, read_pairs
from .megadepth import MegaDepthInput, index_megadepth_input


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
    "manifest": InputKind("manifest", InputConfig, read_manifest_input, needs_root=False),
    "demo": InputKind("demo", DemoInput, index_demo_input, needs_root=False),
}


def input_kind(name, where: str = "input") -> InputKind:
    """The registry entry of input.kind `name`; a ConfigError listing the kinds otherwise."""
    try:
        return INPUT_KINDS[name]
    except (KeyError, TypeError):
        raise ConfigError(f"{where}.kind={name!r} is not an input kind", kind="unknown_key",
                          hint=f"valid kinds: {', '.join(INPUT_KINDS)}") from None
