"""Feature extractors under evaluation: OpenCV SIFT and ORB, GESS checkpoints (the export-features code) and
precomputed features in export-features' HDF5 layout.

Every extractor gives, per image, a dict: keypoints (N,2) f32 xy pixels on the grid detected on, scores (N,),
descriptors (N,D) f32 or (N,B) uint8 packed bits, image_size [W,H] of that grid and native_size [W0,H0] of the
stored image file.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from ..errors import ConfigError, InputError
from ..train.export import extract_images, load_model, read_rgb, to_tensor
from .extractor_specs import SPEC_HELP
from .feature_layout import checked_features
from .images import ImageItem, content_digest


def _size_wh(hw) -> np.ndarray:
    return np.array([hw[1], hw[0]], dtype=np.int64)


class OpenCVExtractor:
    """SIFT (float descriptors, L2) or ORB (binary, Hamming), best `max_keypoints` by detector response."""

    precomputed = False

    def __init__(self, kind: str, *, max_keypoints: int, long_side: int | None):
        self.kind, self.name = kind, kind
        self.max_keypoints, self.long_side = max_keypoints, long_side

    def fingerprint(self) -> dict:
        import cv2

        return {"extractor": self.kind, "opencv": cv2.__version__, "max_keypoints": self.max_keypoints,
                "resize": self.long_side}

    def detect(self, rgb: np.ndarray) -> dict[str, np.ndarray]:
        """Features of one (H,W,3) uint8 image (no native_size)."""
        import cv2

        if self.kind == "sift":
            detector, width, dtype = cv2.SIFT_create(nfeatures=self.max_keypoints), 128, np.float32
        else:
            detector, width, dtype = cv2.ORB_create(nfeatures=self.max_keypoints), 32, np.uint8
        keypoints, descriptors = detector.detectAndCompute(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), None)
        if descriptors is None or not keypoints:
            points, scores, descriptors = np.zeros((0, 2)), np.zeros(0), np.zeros((0, width))
        else:
            points = np.array([k.pt for k in keypoints])
            scores = np.array([k.response for k in keypoints])
        order = np.argsort(-scores, kind="stable")[: self.max_keypoints]
        return {"keypoints": points[order].astype(np.float32), "scores": scores[order].astype(np.float32),
                "descriptors": np.asarray(descriptors)[order].astype(dtype),
                "image_size": _size_wh(rgb.shape)}

    def extract(self, items: Iterable[ImageItem]) -> Iterator[tuple[ImageItem, dict | InputError]]:
        for item in items:
            try:
                rgb, native_hw = read_rgb(item.path, self.long_side)
            except InputError as err:
                yield item, err
                continue
            yield item, {**self.detect(rgb), "native_size": _size_wh(native_hw)}


class GessExtractor:
    """A GESS training checkpoint run through export-features' extraction (batched on `device`)."""

    precomputed = False

    def __init__(self, checkpoint: Path, *, max_keypoints: int, long_side: int | None, nms: int, device,
                 batch_size: int):
        self.checkpoint, self.name = Path(checkpoint), str(checkpoint)
        self.model = load_model(self.checkpoint, device)
        self.max_keypoints, self.long_side = max_keypoints, long_side
        self.nms, self.batch_size = nms, batch_size

    def fingerprint(self) -> dict:
        """The checkpoint by its content (a retrained last.pt is another extractor) and the settings."""
        return {"extractor": "gess", "checkpoint_sha256": content_digest(self.checkpoint),
                "max_keypoints": self.max_keypoints, "nms": self.nms, "resize": self.long_side}

    def extract(self, items: Iterable[ImageItem]) -> Iterator[tuple[ImageItem, dict | InputError]]:
        native: dict[str, tuple[int, int]] = {}

        def load(item: ImageItem):
            rgb, native[item.key] = read_rgb(item.path, self.long_side)
            return to_tensor(rgb)

        for item, features in extract_images(self.model, items, load, batch_size=self.batch_size,
                                             top_k=self.max_keypoints, nms=self.nms):
            if not isinstance(features, InputError):
                features["native_size"] = _size_wh(native.pop(item.key))
            yield item, features


class PrecomputedFeatures:
    """Groups of an HDF5 file in export-features' layout (keypoints, descriptors, optional scores and
    image_size), looked up by the image's stored_name, else by its key."""

    precomputed = True

    def __init__(self, path: Path):
        import h5py

        self.path, self.name = Path(path), f"features:{path}"
        if not self.path.is_file():
            raise InputError("features file not found", path=self.path, kind="missing_features",
                             hint="write it with `labelgen export-features` (or any tool using its layout)")
        try:
            self.h5 = h5py.File(self.path, "r")
        except OSError as err:
            raise InputError(f"cannot open features file: {err}", path=self.path,
                             kind="bad_features") from None

    def fingerprint(self) -> dict:
        attrs = {key: value.tolist() if isinstance(value, (np.ndarray, np.generic)) else value
                 for key, value in self.h5.attrs.items()}
        return {"extractor": "features", "path": str(self.path.resolve()), **attrs}

    def load(self, item: ImageItem) -> dict[str, np.ndarray]:
        """The stored features of `item`; InputError when the file has no group for it, or one not in the
        feature layout (feature_layout.py)."""
        import h5py

        name = next((n for n in (item.stored_name, item.key) if n in self.h5), None)
        if name is None:
            raise InputError(f"no features for {item.stored_name!r} (nor {item.key!r})", path=self.path,
                             kind="missing_features", hint="export the features of every evaluated image")
        group = self.h5[name]
        if not isinstance(group, h5py.Group) or "keypoints" not in group or "descriptors" not in group:
            raise InputError(f"{name!r} is not a group with keypoints and descriptors", path=self.path,
                             kind="bad_features", hint="write features in export-features' layout")
        keypoints, descriptors = group["keypoints"][()], group["descriptors"][()]
        scores = group["scores"][()] if "scores" in group else np.ones(len(np.atleast_1d(keypoints)), np.float32)
        native = _size_wh(native_hw(item.path))
        size = group["image_size"][()] if "image_size" in group else native
        return checked_features({"keypoints": keypoints, "scores": scores, "descriptors": descriptors,
                                 "image_size": size, "native_size": native}, path=self.path, what=f"group {name!r}")


def native_hw(path: Path) -> tuple[int, int]:
    """(H, W) of an image file: from the JPEG/PNG header, else by decoding it."""
    from ..io.images import image_size, read_image

    try:
        return image_size(path)
    except InputError as err:
        if err.kind != "unreadable_image":
            raise
        return read_image(path).shape[:2]


def build_extractor(spec: str, *, max_keypoints: int, long_side: int | None, nms: int = 4,
                    device_name: str = "auto", batch_size: int = 8):
    """The extractor a --extractor value names (see SPEC_HELP). ConfigError for unknown values, InputError for
    a missing checkpoint or features file."""
    if spec in ("sift", "orb"):
        return OpenCVExtractor(spec, max_keypoints=max_keypoints, long_side=long_side)
    if spec.startswith("features:"):
        return PrecomputedFeatures(Path(spec.removeprefix("features:")))
    if spec.endswith((".pt", ".pth")):
        from ..device import resolve_device

        return GessExtractor(Path(spec), max_keypoints=max_keypoints, long_side=long_side, nms=nms,
                             device=resolve_device(device_name), batch_size=batch_size)
    raise ConfigError(f"unknown extractor {spec!r}", hint=f"use {SPEC_HELP}")
