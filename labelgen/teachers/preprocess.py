"""Mask2Former's image preprocessing in torch on the worker's device: resize, rescale, normalise and pad as the
checkpoint's image processor config says, equal to transformers' PIL processor within 1/255 per pixel
(tests/teachers/test_preprocess.py) without its per-image PIL round trip on the worker's CPU.

PIL resizes uint8 images with an antialiased filter and rounds to uint8; here torch's antialiased
interpolation (the same filters) is rounded and clipped the same way before rescaling.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .device import to_device

# PIL's resample codes -> torch interpolation modes with the same filter ("nearest-exact": PIL's pixel centres)
RESAMPLE_MODES = {0: "nearest-exact", 2: "bilinear", 3: "bicubic"}
RESAMPLE_NAMES = {1: "lanczos", 4: "box", 5: "hamming"}


@dataclass(frozen=True)
class ImagePreprocess:
    """What the checkpoint's processor config asks of an image. size: (shortest_edge, longest_edge) or the
    fixed (height, width) (fixed=True); pad_size: (height, width) to pad to, or None for the batch's largest."""

    do_resize: bool
    size: tuple[int, int]
    fixed: bool
    size_divisor: int
    mode: str
    do_rescale: bool
    rescale_factor: float
    do_normalize: bool
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    pad_size: tuple[int, int] | None

    def resized_hw(self, hw: tuple[int, int]) -> tuple[int, int]:
        """The (height, width) an image of `hw` is resized to (transformers' rule, size_divisor rounding up)."""
        from transformers.image_transforms import get_size_with_aspect_ratio

        if not self.do_resize:
            return tuple(hw)
        new = self.size if self.fixed else get_size_with_aspect_ratio(tuple(hw), *self.size)
        if self.size_divisor > 0:
            new = tuple(int(math.ceil(edge / self.size_divisor) * self.size_divisor) for edge in new)
        return tuple(new)

    def __call__(self, images: np.ndarray, device: str) -> dict:
        """{"pixel_values": float32 (B, 3, H', W'), "pixel_mask": int64 (B, H', W')} on `device` of same-size
        uint8 RGB images (B, H, W, 3)."""
        import torch
        import torch.nn.functional as F

        x = to_device(torch.from_numpy(np.ascontiguousarray(images)), device).permute(0, 3, 1, 2).float()
        hw = self.resized_hw(images.shape[1:3])
        if hw != tuple(images.shape[1:3]):
            x = self._resize(x, hw)
        if self.do_rescale:
            x = x * self.rescale_factor
        if self.do_normalize:
            mean = torch.tensor(self.mean, device=x.device).view(1, 3, 1, 1)
            std = torch.tensor(self.std, device=x.device).view(1, 3, 1, 1)
            x = (x - mean) / std
        padded = self.pad_size or hw
        mask = torch.zeros((len(images), *padded), dtype=torch.int64, device=x.device)
        mask[:, :hw[0], :hw[1]] = 1
        if tuple(padded) != hw:
            x = F.pad(x, (0, padded[1] - hw[1], 0, padded[0] - hw[0]))
        return {"pixel_values": x.contiguous(), "pixel_mask": mask}

    def _resize(self, x, hw: tuple[int, int]):
        """x (B, 3, H, W) float in 0..255 resized to hw and rounded into uint8, as PIL does. Bicubic goes width
        first, then height, clipped into uint8 between the passes as PIL does: its overshoot makes that clip
        matter (up to 20 levels otherwise). Bilinear and nearest never overshoot: one pass is within a level."""
        import torch.nn.functional as F

        if self.mode == "nearest-exact":
            return F.interpolate(x, size=hw, mode=self.mode)
        steps = ((x.shape[2], hw[1]), hw) if self.mode == "bicubic" else (hw,)
        for size in steps:
            if tuple(x.shape[2:]) != tuple(size):
                x = F.interpolate(x, size=size, mode=self.mode, align_corners=False, antialias=True)
                x = x.round_().clamp_(0, 255)
        return x


def _pair(values, path: Path) -> tuple[float, float, float]:
    values = tuple(float(v) for v in (values if isinstance(values, (list, tuple)) else [values] * 3))
    if len(values) != 3:
        raise ConfigError(f"image processor config has {len(values)} channel means/stds, not 3", path=path,
                          kind="bad_checkpoint", hint="give image_mean and image_std for R, G, B")
    return values


def image_preprocess(processor, path: Path) -> ImagePreprocess:
    """The ImagePreprocess of a loaded transformers Mask2Former image processor; a size or resample this
    does not reproduce is a ConfigError naming the checkpoint folder."""
    size = processor.size
    if getattr(size, "shortest_edge", None) and getattr(size, "longest_edge", None):
        edges, fixed = (int(size.shortest_edge), int(size.longest_edge)), False
    elif getattr(size, "height", None) and getattr(size, "width", None):
        edges, fixed = (int(size.height), int(size.width)), True
    elif processor.do_resize:
        raise ConfigError(f"image processor size {dict(size.__dict__) if hasattr(size, '__dict__') else size} "
                          "is neither shortest_edge+longest_edge nor height+width", path=path,
                          kind="bad_checkpoint", hint="fix size in preprocessor_config.json")
    else:
        edges, fixed = (0, 0), False
    resample = int(processor.resample if processor.resample is not None else 2)
    if resample not in RESAMPLE_MODES:
        raise ConfigError(f"image processor resample {RESAMPLE_NAMES.get(resample, resample)} has no torch "
                          "equivalent", path=path, kind="bad_checkpoint",
                          hint="set resample to 2 (bilinear), 3 (bicubic) or 0 (nearest) in preprocessor_config.json")
    pad = getattr(processor, "pad_size", None)
    return ImagePreprocess(
        do_resize=bool(processor.do_resize), size=edges, fixed=fixed, size_divisor=int(processor.size_divisor or 0),
        mode=RESAMPLE_MODES[resample], do_rescale=bool(processor.do_rescale),
        rescale_factor=float(processor.rescale_factor), do_normalize=bool(processor.do_normalize),
        mean=_pair(processor.image_mean, path), std=_pair(processor.image_std, path),
        pad_size=(int(pad.height), int(pad.width)) if pad is not None and getattr(pad, "height", None) else None)
