"""ShardDataset: single views from a labelgen dataset with random crops, resizes and flips."""
from __future__ import annotations

import torch

from ...errors import ConfigError
from .sampling import check_hw, check_range, item_rng, random_scale, random_window, source_size
from .source import LazySource, SampleDataset, windowed_view
from .transforms import crop_resize, hflip
from .views import view_to_tensors


class ShardDataset(torch.utils.data.Dataset):
    """Map-style dataset of single views; an item is V (views.view_to_tensors) plus ``name``.

    source: a labelgen output directory (opened lazily in each worker) or a SampleDataset object.
    crop: (H, W) of every item, or None for the whole stored grid (then batch only equal sizes).
    scale_range: log-uniform resize factor before the crop (K follows exactly).
    flip_prob: chance of a left-right mirror (normals and V* negate x; see transforms.hflip).
    Items depend on (seed, epoch, index) only; call set_epoch(e) to draw new crops each epoch.
    """

    def __init__(self, source, *, crop: tuple[int, int] | None = (400, 400),
                 scale_range: tuple[float, float] = (1.0, 1.0), flip_prob: float = 0.5, seed: int = 0):
        self.crop = None if crop is None else check_hw("crop", crop)
        self.scale_range = check_range("scale_range", scale_range, 1e-3, 1e3)
        if not 0.0 <= flip_prob <= 1.0:
            raise ConfigError(f"flip_prob={flip_prob} must be in [0, 1]")
        self.flip_prob = float(flip_prob)
        self.seed, self.epoch = int(seed), 0
        self._source = LazySource(source)
        self._length = len(self._source.get_checked(SampleDataset))
        self._source.release()

    def __len__(self) -> int:
        return self._length

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __getitem__(self, index: int) -> dict:
        rng = item_rng(self.seed, self.epoch, index)
        dataset = self._source.get()
        image_hw = dataset.shape_of(index)
        scale = random_scale(rng, self.scale_range)
        out_hw = self.crop or (max(2, round(image_hw[0] * scale)), max(2, round(image_hw[1] * scale)))
        size = source_size(out_hw, scale) if self.crop else image_hw
        view, x0, y0 = windowed_view(dataset, index, *random_window(rng, image_hw, size), size)
        view = crop_resize(view, x0, y0, size[1], size[0], out_hw)
        if rng.random() < self.flip_prob:
            view = hflip(view)
        item = view_to_tensors(view)
        item["name"] = view["name"]
        return item
