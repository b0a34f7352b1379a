"""Input kind `demo`: the embedded synthetic scene set, generated under OUT/demo_data, then indexed."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..io.indexing import IndexResult
from ..io.input_section import InputConfig
from ..output_layout import DEMO_DATA_DIR


@dataclass(frozen=True)
class DemoConfig:
    """The embedded synthetic scene set (labelgen.demo.dataset)."""

    n_scenes: int = 2
    n_images: int = 4
    size: tuple[int, int] = (240, 320)
    seed: int = 0


@dataclass(frozen=True)
class DemoInput(InputConfig):
    """input.* of kind demo."""

    demo: DemoConfig = field(default_factory=DemoConfig)


def index_demo_input(cfg: DemoInput, out_dir: Path) -> tuple[Path, IndexResult]:
    from ..io.megadepth import index_megadepth
    from .dataset import SCENE_INFO_DIR, make_demo_dataset

    root = out_dir / DEMO_DATA_DIR
    demo = cfg.demo
    make_demo_dataset(root, n_scenes=demo.n_scenes, n_images=demo.n_images, size=tuple(demo.size), seed=demo.seed)
    # the demo wrote these npz files itself, so unpickling them is safe
    return root, index_megadepth(root, scene_info=SCENE_INFO_DIR, trust_pickle=True, moge="moge",
                                 segmentation="segmentation", min_overlap=cfg.min_overlap, policy=cfg.policy())
