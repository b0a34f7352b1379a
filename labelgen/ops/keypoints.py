"""Keypoint targets for L_det by homographic adaptation (SuperPoint, DeTone et al. 2018, section 5).

No MagicPoint/SuperPoint weights ship with labelgen, so the default teacher is a classical corner
response. The procedure is SuperPoint's: warp the image by N random homographies (the first
is the identity), run the teacher's dense response on each warp, warp each response back to the
original frame, average over the warps that see a pixel, then NMS and top-k.

Conventions: xy are pixel coordinates with pixel centres at integers (OpenCV), x = column.
Defaults (documented in the README): shi_tomasi teacher (cv2.cornerMinEigenVal's response, 3x3 block),
16 homographies (cost is linear in it), NMS radius 4 (square window), top-k 1024, threshold 0.01 of the image's maximum
aggregated response, border 4 px. Deterministic for a given seed: the homographies depend on the
seed and the image size only.

This module is the CPU path: warped images are OpenCV uint8 warps with OpenCV's integer Sobel gradients, the
built-in teachers' responses and the warps back are fused numba kernels (keypoint_kernels); bit-identical across
runs, processes and thread counts.
keypoints_torch runs the same adaptation batched on a GPU for teachers with a torch response.

A user with SuperPoint weights plugs a teacher in by name (``register_teacher``) or by import path
(``detector: "my_pkg.sp:SuperPointTeacher"``, a zero-argument factory returning an object with
``response(gray) -> (H, W) float32`` and, to run on the GPU, ``response_torch(gray (B, 1, H, W)) -> (B, 1, H, W)``).
"""
from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import cv2
import numpy as np

from ..errors import ConfigError, ShapeError
from . import keypoint_kernels as kernels

if TYPE_CHECKING:  # response_torch imports torch itself: the CPU keypoint stage and a run's config never load it
    import torch

# a warped image has a hard edge where the warp leaves the image; responses within this many pixels
# of it are dropped (teacher support radius + 1 for the 3x3 block over 3x3 Sobel of the defaults)
_EDGE_MARGIN = 3
# aggregated responses at or below this are flat image, never keypoints
_MIN_RESPONSE = 1e-8
_WHOLE_IMAGE = np.zeros((0, 3))  # a region with no half-planes


@runtime_checkable
class KeypointTeacher(Protocol):
    """A dense detector: ``response(gray f32 (H, W) in [0, 1]) -> (H, W) f32``, higher = more corner-like.
    Optional: ``response_torch(gray (B, 1, H, W) tensor in [0, 1]) -> (B, 1, H, W)`` on gray's device, which
    lets the keypoint stage run on a GPU (keypoints_torch.has_torch_response)."""

    def response(self, gray: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class KeypointConfig:
    """Typed config of the keypoints stage (pipeline key ``keypoints``)."""

    enabled: bool = True
    detector: str = "shi_tomasi"       # registered teacher name or "module:attr" import path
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


# ----------------------------------------------------------------------------- teachers
def _uint8_sobel(gray: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> None:
    """3x3 Sobel gradients of a uint8 (H, W) image into int16 (H, W) gx, gy (exact integers, reflect-101 at the
    image border; a view's outermost pixel ring reads the pixels beyond the view)."""
    cv2.Sobel(gray, cv2.CV_16S, 1, 0, dst=gx, ksize=3, borderType=cv2.BORDER_REFLECT_101)
    cv2.Sobel(gray, cv2.CV_16S, 0, 1, dst=gy, ksize=3, borderType=cv2.BORDER_REFLECT_101)


def sobel_gradients(gray: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(gx, gy) 3x3 Sobel gradients of an (H, W) image, reflect-101: int16 for uint8 (OpenCV, exact), else f32
    (keypoint_kernels.sobel_gradients, one fixed order of operations)."""
    if gray.dtype == np.uint8:
        gx, gy = np.empty(gray.shape, np.int16), np.empty(gray.shape, np.int16)
        _uint8_sobel(gray, gx, gy)
    else:
        gx, gy = np.empty(gray.shape, np.float32), np.empty(gray.shape, np.float32)
        kernels.sobel_gradients(gray, gx, gy)
    return gx, gy


class StructureTensorTeacher:
    """Corner response of the 3x3 structure tensor (a, b; b, c) of 3x3 Sobel gradients, reflect-101 borders.

    The numpy response is a fused numba kernel (bit-identical everywhere); ``response_torch`` is the same
    math as batched torch convolutions on the input's device. Subclasses set ``kind`` and the scale of a
    [0, 1] image's response; ``power`` is the response's degree in the image intensity.
    """

    kind: int
    scale: float
    power: int

    def response(self, gray: np.ndarray) -> np.ndarray:
        """(H, W) f32 of an (H, W) image: float32 in [0, 1], or uint8 (read as gray / 255)."""
        if gray.dtype != np.uint8:
            gray = np.ascontiguousarray(gray, np.float32)
        out = np.empty(gray.shape, np.float32)
        if min(gray.shape) < 2:
            out[:] = 0.0
            return out
        gx, gy = sobel_gradients(gray)
        kernels.structure_response(gx, gy, self.kind, self.scale_for(gray.dtype), _WHOLE_IMAGE,
                                   np.array([0, gray.shape[0], 0, gray.shape[1]]), out)
        return out

    def scale_for(self, dtype: np.dtype) -> float:
        """The factor on the raw tensor response of an image of this dtype (uint8 is read as gray / 255)."""
        return self.scale / 255.0 ** self.power if dtype == np.uint8 else self.scale

    def response_torch(self, gray: torch.Tensor) -> torch.Tensor:
        """(B, 1, H, W) float tensor in [0, 1] -> (B, 1, H, W) response, on gray's device and in its dtype."""
        import torch
        import torch.nn.functional as F

        sobel = torch.tensor([[[-1.0, 0.0, 1.0], [-2.0, 0.0, 2.0], [-1.0, 0.0, 1.0]]], dtype=gray.dtype,
                             device=gray.device)
        gradients = F.conv2d(F.pad(gray, (1, 1, 1, 1), mode="reflect"), torch.stack([sobel, sobel.transpose(1, 2)]))
        ix, iy = gradients[:, :1], gradients[:, 1:]
        products = F.pad(torch.cat([ix * ix, ix * iy, iy * iy], 1), (1, 1, 1, 1), mode="reflect")
        a, b, c = F.conv2d(products, products.new_ones(3, 1, 3, 3), groups=3).split(1, dim=1)
        if self.kind == kernels.MIN_EIGENVALUE:
            value = (a + c) - torch.sqrt((a - c) ** 2 + 4.0 * b * b)
        else:
            value = torch.clamp(a * c - b * b - kernels.HARRIS_K * (a + c) ** 2, min=0.0)
        return value * self.scale


class ShiTomasiTeacher(StructureTensorTeacher):
    """Shi-Tomasi: (a + c) - sqrt((a - c)^2 + 4 b^2) = 2 lambda_min, = cv2.cornerMinEigenVal(gray, 3, 3) * 288."""

    kind, scale, power = kernels.MIN_EIGENVALUE, 1.0, 2


class HarrisTeacher(StructureTensorTeacher):
    """Harris det - 0.04 trace^2, negative (edge) values clipped to 0; = cv2.cornerHarris(gray, 3, 3, 0.04)
    (whose Sobel is scaled by 1/12) clipped."""

    kind, scale, power = kernels.HARRIS, 12.0 ** -4, 4


class FastTeacher:
    """FAST-9 detections rendered as a binary map (1 where FAST fires, else 0): averaged over the warps it
    is the fraction of warps that see a corner there. OpenCV only (no torch response). OpenCV computes no
    FAST score without its own non-maximum suppression (kp.response is 0), hence the binary map."""

    def __init__(self, threshold: int = 10):
        self._detector = cv2.FastFeatureDetector_create(threshold=threshold, nonmaxSuppression=False)

    def response(self, gray: np.ndarray) -> np.ndarray:
        found = self._detector.detect(np.clip(gray * 255.0 + 0.5, 0, 255).astype(np.uint8))
        out = np.zeros(gray.shape, np.float32)
        if found:
            xy = np.array([kp.pt for kp in found]).round().astype(np.intp)
            out[xy[:, 1], xy[:, 0]] = 1.0
        return out


_TEACHERS: dict[str, Callable[[], KeypointTeacher]] = {
    "shi_tomasi": ShiTomasiTeacher,
    "harris": HarrisTeacher,
    "fast": FastTeacher,
}


def register_teacher(name: str, factory: Callable[[], KeypointTeacher]) -> None:
    """Make ``detector: name`` resolve to ``factory()`` (e.g. a SuperPoint wrapper with its weights)."""
    _TEACHERS[name] = factory
    get_teacher.cache_clear()


@functools.cache
def get_teacher(name: str) -> KeypointTeacher:
    """The teacher registered as ``name``, or built from the import path ``"module:attr"``. Cached."""
    if name in _TEACHERS:
        teacher = _TEACHERS[name]()
    elif ":" in name:
        module_name, _, attr = name.partition(":")
        try:
            factory = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as err:
            raise ConfigError(f"keypoints.detector={name!r} cannot be imported: {err}",
                              hint="use 'package.module:factory' with an importable module") from err
        teacher = factory()
    else:
        raise ConfigError(f"keypoints.detector={name!r} is not a registered teacher",
                          hint=f"use one of {sorted(_TEACHERS)} or an import path 'module:factory'")
    if not isinstance(teacher, KeypointTeacher):
        raise ConfigError(f"keypoints.detector={name!r} gave {type(teacher).__name__}, which has no "
                          "response(gray) method", hint="see labelgen.ops.keypoints.KeypointTeacher")
    return teacher


# ----------------------------------------------------------------------------- homographies
def sample_homography(rng: np.random.Generator, hw: tuple[int, int], *, max_rotation_deg: float = 25.0,
                      scale_range: tuple[float, float] = (0.8, 1.25), max_perspective: float = 0.1,
                      max_translation: float = 0.1) -> np.ndarray:
    """A random homography (3, 3) f64 mapping xy of an (H, W) image to xy of its warp.

    Rotation and log-uniform scale about the image centre, then a translation, then a perspective
    jitter of the four corners; the identity when every range is zero.
    """
    h, w = hw
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    angle = np.deg2rad(rng.uniform(-max_rotation_deg, max_rotation_deg))
    scale = np.exp(rng.uniform(np.log(scale_range[0]), np.log(scale_range[1])))
    rot = scale * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    shift = rng.uniform(-max_translation, max_translation, 2) * (w, h)
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)
    moved = (corners - centre) @ rot.T + centre + shift
    moved += rng.uniform(-max_perspective, max_perspective, (4, 2)) * (w, h)
    return cv2.getPerspectiveTransform(corners.astype(np.float32), moved.astype(np.float32))


def sample_homographies(config: KeypointConfig, hw: tuple[int, int]) -> np.ndarray:
    """The config's N homographies (N, 3, 3) f64 for an (H, W) image, the identity first; they depend on
    the seed and the image size only (the CPU and torch paths both draw them here)."""
    rng = np.random.default_rng(config.seed)
    ranges = {"max_rotation_deg": config.max_rotation_deg, "scale_range": config.scale_range,
              "max_perspective": config.max_perspective, "max_translation": config.max_translation}
    return np.stack([np.eye(3)] + [sample_homography(rng, hw, **ranges) for _ in range(config.num_homographies - 1)])


def _image_corners(h: int, w: int) -> np.ndarray:
    return np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)


def _polygon_region(polygon: np.ndarray, margin: float) -> np.ndarray:
    """Half-planes (K, 3) of a convex polygon (K, 2) moved inwards by ``margin`` px in Chebyshev distance
    (a negative margin grows it): pixel (x, y) is inside when a x + b y + c >= 0 for all rows."""
    ends = np.roll(polygon, -1, axis=0)
    a, b = polygon[:, 1] - ends[:, 1], ends[:, 0] - polygon[:, 0]
    c = -(a * polygon[:, 0] + b * polygon[:, 1])
    centre = polygon.mean(axis=0)
    sign = np.where(a * centre[0] + b * centre[1] + c < 0, -1.0, 1.0)
    a, b, c = a * sign, b * sign, c * sign
    return np.stack([a, b, c - margin * (np.abs(a) + np.abs(b))], axis=1)


def _project(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    points = np.c_[xy, np.ones(len(xy))] @ H.T
    return points[:, :2] / points[:, 2:]


@dataclass(frozen=True)
class Adaptation:
    """What homographic adaptation of one (config, image size) needs; image independent.

    homographies (N, 3, 3) f64, the identity first: xy of the image -> xy of warp n.
    seen (N - 1, 8, 3) f64 half-planes: the pixels of warp n that see the image, _EDGE_MARGIN px inside both
    the warped image's outline and the frame (a warp's response is kept there only).
    boxes (N - 1, 4) int64 (y0, y1, x0, x1): bounding box of seen in the warped frame.
    spans (N - 1, 4, 3) f64 half-planes: the pixels of the image whose warp lands within a few pixels of the
    box (where the warped-back response can be non-zero).
    """

    homographies: np.ndarray
    seen: np.ndarray
    boxes: np.ndarray
    spans: np.ndarray


@functools.lru_cache(maxsize=4)
def adaptation(config: KeypointConfig, hw: tuple[int, int]) -> Adaptation:
    """The cached Adaptation of (config, hw)."""
    h, w = hw
    homographies = sample_homographies(config, hw)
    frame = _polygon_region(_image_corners(h, w), _EDGE_MARGIN)
    seen, boxes, spans = [], [], []
    for H in homographies[1:]:
        quad = _project(H, _image_corners(h, w))
        seen.append(np.concatenate([_polygon_region(quad, _EDGE_MARGIN), frame]))
        lo = np.maximum(np.floor(quad.min(axis=0)), _EDGE_MARGIN).astype(np.int64)
        hi = np.minimum(np.ceil(quad.max(axis=0)) + 1, (w - _EDGE_MARGIN, h - _EDGE_MARGIN)).astype(np.int64)
        hi = np.maximum(hi, lo)
        boxes.append((lo[1], hi[1], lo[0], hi[0]))
        box_corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]], np.float64)
        spans.append(_polygon_region(_project(np.linalg.inv(H), box_corners), -3.0))
    return Adaptation(homographies, np.array(seen).reshape(-1, 8, 3), np.array(boxes, np.int64).reshape(-1, 4),
                      np.array(spans).reshape(-1, 4, 3))


@functools.lru_cache(maxsize=4)
def coverage_weight(config: KeypointConfig, hw: tuple[int, int]) -> np.ndarray:
    """(H, W) f32: 1 / the number of warps (identity included) that see each pixel, bilinearly weighted."""
    warps = adaptation(config, hw)
    count = np.ones(hw, np.float32)
    for H, seen, span in zip(warps.homographies[1:], warps.seen, warps.spans):
        kernels.add_coverage(seen, H, span, count)
    return np.divide(np.float32(1.0), count, out=count)


# ----------------------------------------------------------------------------- stage
def aggregate_response(gray: np.ndarray, teacher: KeypointTeacher, config: KeypointConfig) -> np.ndarray:
    """Mean teacher response over the config's warps of a uint8 (H, W) image (H, W >= 2), in its frame:
    (H, W) f32, 0 where no warp sees it. Warped images are uint8 (OpenCV's uint8 warps, unlike its float
    ones, do not depend on cv2.setNumThreads); built-in teachers then run fused over the seen box only."""
    h, w = gray.shape
    warps = adaptation(config, (h, w))
    fused = isinstance(teacher, StructureTensorTeacher)
    # the fused response is a new f32 array; a user teacher's may be a view or another dtype
    total = teacher.response(gray) if fused else np.array(teacher.response(gray / np.float32(255.0)), np.float32)
    warped = np.zeros_like(gray)
    response = np.empty_like(total)
    if fused:
        gx, gy = np.empty((h, w), np.int16), np.empty((h, w), np.int16)
        scale = teacher.scale_for(gray.dtype)
    for H, seen, box, span in zip(warps.homographies[1:], warps.seen, warps.boxes, warps.spans):
        if fused:
            # the response of the box reads gradients 1 px and pixels 2 px beyond it; the rest is not read
            y0, y1, x0, x1 = max(box[0] - 2, 0), min(box[1] + 2, h), max(box[2] - 2, 0), min(box[3] + 2, w)
            shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
            cv2.warpPerspective(gray, shift @ H, (x1 - x0, y1 - y0), dst=warped[y0:y1, x0:x1],
                                flags=cv2.INTER_LINEAR, borderValue=0)
            _uint8_sobel(warped[y0:y1, x0:x1], gx[y0:y1, x0:x1], gy[y0:y1, x0:x1])
            kernels.structure_response(gx, gy, teacher.kind, scale, seen, box, response)
        else:
            cv2.warpPerspective(gray, H, (w, h), dst=warped, flags=cv2.INTER_LINEAR, borderValue=0)
            response[:] = teacher.response(warped / np.float32(255.0))
            kernels.zero_outside(response, seen)  # responses at the warp's own edge are artefacts of the fill
        kernels.add_warped_back(response, H, span, total)
    return cv2.multiply(total, coverage_weight(config, (h, w)), dst=total)


def nms_top_k(response: np.ndarray, *, radius: int, top_k: int, threshold: float,
              border: int) -> tuple[np.ndarray, np.ndarray]:
    """Greedy NMS on a (H, W) response: xy (N, 2) f32 and scores (N,) f32, strongest first.

    Kept points are more than ``radius`` apart in Chebyshev distance (ties broken by raster order);
    scores > threshold * max(response); none within ``border`` px of the image edge.
    """
    h, w = response.shape
    inner = np.zeros_like(response)
    if border * 2 < min(h, w):
        inner[border:h - border, border:w - border] = response[border:h - border, border:w - border]
    peak = inner.max(initial=0.0)
    if peak <= _MIN_RESPONSE:
        return np.zeros((0, 2), np.float32), np.zeros((0,), np.float32)
    size = 2 * radius + 1
    ys, xs = kernels.local_maxima(inner, cv2.dilate(inner, np.ones((size, size), np.uint8)),
                                  max(threshold * peak, _MIN_RESPONSE))
    scores = inner[ys, xs]
    # few candidates survive the max filter; only plateaus need the greedy pass
    keep = kernels.greedy_nms(ys, xs, np.argsort(-scores, kind="stable"), h, w, radius, top_k)
    return np.stack([xs[keep], ys[keep]], axis=1).astype(np.float32), scores[keep].astype(np.float32)


def _gray(image: np.ndarray) -> np.ndarray:
    """uint8 (H, W) gray of an RGB uint8 (H, W, 3) image; ShapeError otherwise."""
    if not (isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8):
        got = f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
        raise ShapeError(f"detect_keypoints needs an RGB uint8 (H, W, 3) image, got {got}")
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def _no_keypoints() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((0, 2), np.float32), np.zeros((0,), np.float32)


def detect_keypoints(image: np.ndarray, config: KeypointConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Keypoint targets of one RGB image (H, W, 3) uint8 on the CPU: xy (N, 2) f32 pixels and scores (N,) f32.
    Bit-identical across runs, processes and thread counts."""
    config = config or KeypointConfig()
    gray = _gray(image)
    teacher = get_teacher(config.detector)
    if min(gray.shape) < 2:
        return _no_keypoints()
    return nms_top_k(aggregate_response(gray, teacher, config), radius=config.nms_radius, top_k=config.top_k,
                     threshold=config.threshold, border=config.border)
