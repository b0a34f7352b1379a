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


# the processor's size forms (transformers' order of precedence) -> how each turns an image's size into its new one
SIZE_RULES = (("shortest_edge", "longest_edge"), ("max_height", "max_width"), ("height", "width"))


@dataclass(frozen=True)
class ImagePreprocess:
    """What the checkpoint's processor config asks of an image. size: the two numbers of its size form `rule`
    (one of SIZE_RULES: (shortest_edge, longest_edge), (max_height, max_width) or the fixed (height, width));
    pad_size: (height, width) to pad to, or None for the batch's largest."""

    do_resize: bool
    size: tuple[int, int]
    rule: tuple[str, str]
    size_divisor: int
    mode: str
    do_rescale: bool
    rescale_factor: float
    do_normalize: bool
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    pad_size: tuple[int, int] | None
    path: Path | None = None     # the checkpoint folder, named by a pad_size smaller than an image

    def resized_hw(self, hw: tuple[int, int]) -> tuple[int, int]:
        """The (height, width) an image of `hw` is resized to (transformers' rule, size_divisor rounding up)."""
        from transformers.image_transforms import get_size_with_aspect_ratio
        from transformers.image_utils import get_image_size_for_max_height_width

        if not self.do_resize:
            return tuple(hw)
        if self.rule == SIZE_RULES[0]:
            new = get_size_with_aspect_ratio(tuple(hw), *self.size)
        elif self.rule == SIZE_RULES[1]:
            new = get_image_size_for_max_height_width(tuple(hw), *self.size)
        else:
            new = self.size
        if self.size_divisor > 0:
            new = tuple(int(math.ceil(edge / self.size_divisor) * self.size_divisor) for edge in new)
        return tuple(new)

    def __call__(self, images: np.ndarray, device: str) -> dict:
        """{"pixel_values": float32 (B, 3, H', W'), "pixel_mask": int64 (B, H', W')} on `device` of same-size
        uint8 RGB images (B, H, W, 3)."""
        import torch
        import torch.nn.functional as F

        hw = self.resized_hw(images.shape[1:3])
        padded = self.pad_size or hw
        if padded[0] < hw[0] or padded[1] < hw[1]:
            raise ConfigError(f"image processor pad_size {padded[0]}x{padded[1]} is smaller than an image resized "
                              f"to {hw[0]}x{hw[1]}", path=self.path, kind="bad_checkpoint",
                              hint="raise pad_size in preprocessor_config.json, or remove it")
        # uint8 crosses to the device (4x fewer bytes than float); the float copy is this call's own
        x = to_device(torch.from_numpy(np.ascontiguousarray(images)), device).permute(0, 3, 1, 2)
        x = x.to(torch.float32, copy=True)
        if hw != tuple(images.shape[1:3]):
            x = self._resize(x, hw)
        if self.do_rescale:   # in place (x is this call's own): transformers' float32 arithmetic, no copies
            x.mul_(self.rescale_factor)
        if self.do_normalize:
            x.sub_(torch.tensor(self.mean, device=x.device).view(1, 3, 1, 1))
            x.div_(torch.tensor(self.std, device=x.device).view(1, 3, 1, 1))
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
    rule = next((rule for rule in SIZE_RULES if all(getattr(size, key, None) for key in rule)), None)
    if rule is None and processor.do_resize:
        raise ConfigError(f"image processor size {dict(size.__dict__) if hasattr(size, '__dict__') else size} "
                          "is none of " + ", ".join("+".join(rule) for rule in SIZE_RULES), path=path,
                          kind="bad_checkpoint", hint="fix size in preprocessor_config.json")
    edges = (0, 0) if rule is None else tuple(int(getattr(size, key)) for key in rule)
    resample = int(processor.resample if processor.resample is not None else 2)
    if resample not in RESAMPLE_MODES:
        raise ConfigError(f"image processor resample {RESAMPLE_NAMES.get(resample, resample)} has no torch "
                          "equivalent", path=path, kind="bad_checkpoint",
                          hint="set resample to 2 (bilinear), 3 (bicubic) or 0 (nearest) in preprocessor_config.json")
    pad = getattr(processor, "pad_size", None)
    return ImagePreprocess(
        do_resize=bool(processor.do_resize), size=edges, rule=rule or SIZE_RULES[0], size_divisor=int(processor.size_divisor or 0),
        mode=RESAMPLE_MODES[resample], do_rescale=bool(processor.do_rescale),
        rescale_factor=float(processor.rescale_factor), do_normalize=bool(processor.do_normalize),
        mean=_pair(processor.image_mean, path), std=_pair(processor.image_std, path),
        pad_size=(int(pad.height), int(pad.width)) if pad is not None and getattr(pad, "height", None) else None,
        path=path)
