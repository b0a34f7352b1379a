"""Run a trained GESS model on images: keypoints, scores and descriptors per image (eval/export_features.py
writes them to HDF5, eval/extractors.py evaluates them)."""
from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import numpy as np
import torch

from ..errors import InputError
from .checkpoint import load_checkpoint, load_weights, model_config_of
from .model import GESS
from .shipped import ShippedGESS, select_keypoints

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".ppm", ".bmp", ".tif", ".tiff", ".webp")


def load_model(checkpoint: str | Path, device: str | torch.device = "cpu") -> GESS:
    """The GESS model of a training checkpoint, in eval mode on `device`."""
    checkpoint = Path(checkpoint)
    state = load_checkpoint(checkpoint, map_location=device)
    model = GESS(model_config_of(state, checkpoint))
    load_weights(model, state["model"], checkpoint)
    return model.to(device).eval()


def list_images(images: str | Path) -> list[tuple[str, Path, str | None]]:
    """(name, path, where) of every image under a folder (name = path relative to it, where = None), or of
    every line of a text list (name = the line, where = "line N of LIST"). A relative line is resolved against
    the list's folder, not the working directory; blank lines and lines starting with # are skipped."""
    images = Path(images)
    if images.is_dir():
        found = sorted(p for p in images.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
        listed = [(p.relative_to(images).as_posix(), p, None) for p in found]
    elif images.is_file():
        try:
            text = images.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise InputError(f"cannot read the image list: {err}", path=images, kind="missing_input") from None
        lines = [(number, line.strip()) for number, line in enumerate(text.splitlines(), start=1)]
        listed = [(line, Path(line) if Path(line).is_absolute() else images.parent / line,
                   f"line {number} of {images.name}") for number, line in lines if line and not line.startswith("#")]
    else:
        raise InputError("no such image folder or list", path=images, kind="missing_input")
    if not listed:
        raise InputError("no images found", path=images, hint=f"looked for {', '.join(IMAGE_SUFFIXES)}",
                         kind="missing_input")
    return listed


def read_rgb(path: Path, long_side: int | None = None) -> tuple[np.ndarray, tuple[int, int]]:
    """Image file -> (RGB (H,W,3) uint8 on its stored pixel grid, EXIF orientation ignored, long side scaled
    down to `long_side` (area; never upscaled), native (H0, W0)). InputError when missing or unreadable."""
    from ..io.images import read_image as read_native
    from ..ops.resize import resize_image, stored_size

    rgb = read_native(path)
    native_hw = rgb.shape[:2]
    return resize_image(rgb, stored_size(native_hw, long_side)), native_hw


def to_tensor(rgb: np.ndarray) -> torch.Tensor:
    """(H,W,3) uint8 -> (3,H,W) f32 in [0,1]."""
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float() / 255.0


def nms_top_k(heatmap: torch.Tensor, radius: int, top_k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Local maxima of a (H,W) score map within (2 radius + 1)^2 windows, best `top_k` first.
    -> keypoints (N,2) f32 xy pixels, scores (N,) f32."""
    keypoints, scores = select_keypoints(heatmap[None], heatmap.shape[0], heatmap.shape[1], radius, top_k)
    found = int((scores[0] > 0).sum())
    return keypoints[0, :found], scores[0, :found]


@torch.no_grad()
def extract_batch(model: GESS, images: torch.Tensor, *, top_k: int = 2048,
                  nms: int = 4) -> list[dict[str, np.ndarray]]:
    """Features of a batch of same-size images (B,3,H,W), one dict per image: keypoints (N,2) xy, scores (N,),
    descriptors (N,D) unit-norm, image_size [W,H]. The batch is padded (replicate) to a multiple of 8 and the
    padding is never detected in. This is the graph `labelgen export-model` ships (shipped.ShippedGESS), its
    padding rows dropped."""
    device = next(model.parameters()).device
    h, w = images.shape[-2:]
    keypoints, scores, descriptors = (value.cpu().numpy() for value in
                                      ShippedGESS(model, top_k, nms)(images.to(device)))
    features = []
    for k in range(len(images)):
        found = int((scores[k] > 0).sum())
        features.append({"keypoints": keypoints[k, :found], "scores": scores[k, :found],
                         "descriptors": descriptors[k, :found], "image_size": np.array([w, h], dtype=np.int64)})
    return features


def extract(model: GESS, image: torch.Tensor, *, top_k: int = 2048, nms: int = 4) -> dict[str, np.ndarray]:
    """Features of one (3,H,W) image, as extract_batch gives them."""
    return extract_batch(model, image[None], top_k=top_k, nms=nms)[0]


def extract_images(model: GESS, items: Iterable, load: Callable[[object], torch.Tensor], *,
                   batch_size: int = 1, top_k: int = 2048,
                   nms: int = 4) -> Iterator[tuple[object, dict | InputError]]:
    """(item, features) for each item, `load(item)` giving its (3,H,W) image; same-size images run together in
    batches of up to `batch_size` (so results may come out of order). An item whose load raises InputError
    comes back with that error instead of features."""
    pending: dict[tuple[int, int], list] = {}

    def run(size):
        group = pending.pop(size)
        batch = torch.stack([image for _, image in group])
        yield from zip((item for item, _ in group), extract_batch(model, batch, top_k=top_k, nms=nms))

    for item in items:
        try:
            image = load(item)
        except InputError as err:
            yield item, err
            continue
        size = tuple(image.shape[-2:])
        pending.setdefault(size, []).append((item, image))
        if len(pending[size]) >= batch_size:
            yield from run(size)
        elif sum(map(len, pending.values())) >= 4 * batch_size:  # many sizes: bound the images held
            yield from run(max(pending, key=lambda s: len(pending[s])))
    while pending:
        yield from run(next(iter(pending)))
