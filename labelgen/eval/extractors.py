"""Feature extractors under evaluation: OpenCV SIFT and ORB, GESS checkpoints (the export-features code) and
precomputed features (feature_files.py: export-features' HDF5 layout or hloc's).

Every extractor gives, per image, a dict: keypoints (N,2) f32 xy pixels on the grid detected on, scores (N,),
descriptors (N,D) f32 or (N,B) uint8 packed bits, image_size [W,H] of that grid and native_size [W0,H0] of the
stored image file.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files.digest import content_digest
from ..train.export import extract_images, load_model, read_rgb, to_tensor
from .extractor_specs import DEFAULT_MAX_KEYPOINTS, ExtractorSpec
from .feature_files import PrecomputedFeatures, size_wh
from .images import ImageItem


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
                "image_size": size_wh(rgb.shape)}

    def extract(self, items: Iterable[ImageItem]) -> Iterator[tuple[ImageItem, dict | InputError]]:
        for item in items:
            try:
                rgb, native_hw = read_rgb(item.path, self.long_side)
            except InputError as err:
                yield item, err
                continue
            yield item, {**self.detect(rgb), "native_size": size_wh(native_hw)}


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
                features["native_size"] = size_wh(native.pop(item.key))
            yield item, features


def build_extractor(spec: str | ExtractorSpec, *, max_keypoints: int = DEFAULT_MAX_KEYPOINTS,
                    long_side: int | None = None, nms: int = 4, device_name: str = "auto", batch_size: int = 8):
    """The extractor an ExtractorSpec (or a --extractor text with the settings given here) names, see SPEC_HELP.
    ConfigError for unknown values or bad settings, InputError for a missing checkpoint or features file."""
    if isinstance(spec, str):
        spec = ExtractorSpec(spec, max_keypoints=max_keypoints, long_side=long_side, nms=nms, device=device_name,
                             batch_size=batch_size)
    kind = spec.kind
    if kind in ("sift", "orb"):
        return OpenCVExtractor(kind, max_keypoints=spec.max_keypoints, long_side=spec.long_side)
    if kind in ("features", "hloc"):
        return PrecomputedFeatures(Path(spec.file), max_keypoints=spec.max_keypoints,
                                   layout="hloc" if kind == "hloc" else "auto")
    from ..device import resolve_device

    return GessExtractor(Path(spec.file), max_keypoints=spec.max_keypoints, long_side=spec.long_side, nms=spec.nms,
                         device=resolve_device(spec.device), batch_size=spec.batch_size)
