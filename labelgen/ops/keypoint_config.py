"""The keypoints stage's config section (pipeline key ``keypoints``): which detector, how many homographies,
NMS, top-k and the random homography ranges. Written into every shard's config as it is.

Defaults (docs/clusters.md): the shi_tomasi detector (cv2.cornerMinEigenVal's response, 3x3 block), 16
homographies (cost is linear in it), NMS radius 4 (square window), top-k 1024, threshold 0.01 of the image's
maximum aggregated response, border 4 px.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..errors import ConfigError


@dataclass(frozen=True)
class KeypointConfig:
    """Typed config of the keypoints stage (pipeline key ``keypoints``)."""

    enabled: bool = True
    detector: str = "shi_tomasi"       # registered response function name or "module:attr" import path
    num_homographies: int = 16         # including the identity; 1 = plain detection
    nms_radius: int = 4                # square window: kept points are > nms_radius apart (Chebyshev)
    top_k: int = 1024                  # at most this many keypoints per image (0 = no limit)
    threshold: float = 0.01            # fraction of the image's maximum aggregated response
    seed: int = 0
    border: int = 4                    # no keypoints within this many pixels of the image border
    # random homography ranges (SuperPoint's sample_homography, simplified)
    max_rotation_deg: float = 25.0
    scale_range: tuple[float, float] = (0.8, 1.25)
    max_perspective: float = 0.1       # corner jitter as a fraction of the image size
    max_translation: float = 0.1       # as a fraction of the image size

    def __post_init__(self):
        object.__setattr__(self, "scale_range", tuple(float(s) for s in self.scale_range))
        checks = [
            (self.num_homographies >= 1, "num_homographies must be >= 1"),
            (self.nms_radius >= 0, "nms_radius must be >= 0"),
            (self.top_k >= 0, "top_k must be >= 0 (0 = no limit)"),
            (0.0 <= self.threshold < 1.0, "threshold is a fraction of the maximum response, in [0, 1)"),
            (self.border >= 0, "border must be >= 0"),
            (len(self.scale_range) == 2 and 0 < self.scale_range[0] <= self.scale_range[1],
             "scale_range must be (low, high) with 0 < low <= high"),
            (self.max_perspective >= 0 and self.max_translation >= 0 and self.max_rotation_deg >= 0,
             "homography ranges must be >= 0"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"keypoints: {message}", hint=f"got {self}")

    def homography_ranges(self) -> dict:
        """The random homography ranges as keyword arguments of homographies.sample_homography."""
        return {"max_rotation_deg": self.max_rotation_deg, "scale_range": self.scale_range,
                "max_perspective": self.max_perspective, "max_translation": self.max_translation}
