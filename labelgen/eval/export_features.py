"""`labelgen export-features`: the features of a GESS checkpoint (or OpenCV's SIFT / ORB) on a set of images,
written to HDF5 in labelgen's or hloc's layout."""
from __future__ import annotations

import sys
from pathlib import Path

import torch
from tqdm import tqdm

from ..errors import InputError
from ..files.digest import content_digest
from ..train.image_sets import image_set
from .extractors import GessExtractor, OpenCVExtractor
from .feature_layout import checked_features
from .feature_writer import feature_file
from .images import ImageItem


def _export_extractor(checkpoint, *, top_k: int, nms: int, long_side: int | None, batch_size: int, device):
    """The eval extractor export-features runs: OpenCV's for "sift" / "orb", else the GESS checkpoint's."""
    if str(checkpoint) in ("sift", "orb"):
        return OpenCVExtractor(str(checkpoint), max_keypoints=top_k, long_side=long_side)
    return GessExtractor(Path(checkpoint), max_keypoints=top_k, long_side=long_side, nms=nms, device=device,
                         batch_size=batch_size)


def _named(error: InputError, where: str | None) -> InputError:
    """A missing image that a list line or manifest sample names: "missing_input" naming the line."""
    if error.kind != "missing_image" or where is None:
        return error
    return InputError(f"{where}: image not found", path=error.path, kind="missing_input",
                      hint="a list's relative line is resolved against the list's folder, a manifest's image "
                           "against --root")


def export_features(checkpoint: str | Path, images: str | Path, out: str | Path, *, top_k: int = 2048,
                    nms: int = 4, long_side: int | None = None, batch_size: int = 1,
                    device: str | torch.device = "cpu", progress: bool = True, layout: str = "labelgen",
                    root: str | Path | None = None) -> dict:
    """Describe the images `images` stands for (image_sets.image_set: a layout's images, a manifest, a folder, a
    list) with a GESS checkpoint (or "sift" / "orb") and write one HDF5 group per image name, with the sha256 of
    its file: in labelgen's layout keypoints (N,2) f32 xy on the grid detected on (the stored image, long side
    scaled down to `long_side`), scores (N,), descriptors (N,D) and image_size [W,H] of that grid; in hloc's
    (eval/hloc_layout.py) keypoints on the stored image's grid and descriptors (D,N). Unreadable images are
    skipped and reported. Returns {"written": n, "skipped": [error records], "images": what was taken}."""
    extractor = _export_extractor(checkpoint, top_k=top_k, nms=nms, long_side=long_side, batch_size=batch_size,
                                  device=device)  # first: a damaged checkpoint is the one line said
    found = image_set(Path(images), None if root is None else Path(root))
    print(f"labelgen export-features: {images}: {found.description}", file=sys.stderr)
    first: dict[str, tuple[Path, str | None]] = {}
    for name, path, place in found.listed:  # a name listed twice (a manifest's shared image): described once
        first.setdefault(name, (path, place))
    items = [ImageItem(name, path, name) for name, (path, _) in first.items()]
    attrs = {"extractor": extractor.name, "top_k": top_k, "nms": nms, "long_side": long_side or 0}
    if str(checkpoint) not in ("sift", "orb"):
        attrs["checkpoint"] = str(checkpoint)
    skipped = []
    with feature_file(Path(out), layout, attrs) as writer:
        results = extractor.extract(items)
        for item, features in tqdm(results, total=len(items), desc="export", disable=not progress):
            if isinstance(features, InputError):
                error = _named(features, first[item.key][1])
                skipped.append(error.to_record())
                print(f"labelgen export-features: skipped: {error}", file=sys.stderr)
                continue
            writer.add(item.key, checked_features(features, path=item.path, what=item.key), content_digest(item.path))
    return {"written": len(items) - len(skipped), "skipped": skipped, "images": found.description}
