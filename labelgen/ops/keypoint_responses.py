"""Keypoint response functions and their registry: what ``keypoints.detector`` names.

A response function is a dense detector: ``response(gray) -> (H, W) float32``, higher = more corner-like.
No MagicPoint/SuperPoint weights ship with labelgen, so the built-in ones are classical: shi_tomasi (the
default), harris (fused numba kernels, plus a torch response for the GPU path) and fast (OpenCV only).

A user with SuperPoint weights plugs one in by name (``register_response``) or by import path
(``detector: "my_pkg.sp:SuperPointResponse"``, a zero-argument factory returning an object with
``response(gray) -> (H, W) float32`` and, to run on the GPU, ``response_torch(gray (B, 1, H, W)) -> (B, 1, H, W)``).
"""
from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import cv2
import numpy as np

from ..errors import ConfigError
from . import keypoint_kernels as kernels

if TYPE_CHECKING:  # response_torch imports torch itself: the CPU keypoint stage and a run's config never load it
    import torch

_WHOLE_IMAGE = np.zeros((0, 3))  # a region with no half-planes


@runtime_checkable
class KeypointResponse(Protocol):
    """A dense detector: ``response(gray f32 (H, W) in [0, 1]) -> (H, W) f32``, higher = more corner-like.
    Optional: ``response_torch(gray (B, 1, H, W) tensor in [0, 1]) -> (B, 1, H, W)`` on gray's device, which
    lets the keypoint stage run on a GPU (keypoints_torch.has_torch_response)."""

    def response(self, gray: np.ndarray) -> np.ndarray: ...


def uint8_sobel(gray: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> None:
    """3x3 Sobel gradients of a uint8 (H, W) image into int16 (H, W) gx, gy (exact integers, reflect-101 at the
    image border; a view's outermost pixel ring reads the pixels beyond the view)."""
    cv2.Sobel(gray, cv2.CV_16S, 1, 0, dst=gx, ksize=3, borderType=cv2.BORDER_REFLECT_101)
    cv2.Sobel(gray, cv2.CV_16S, 0, 1, dst=gy, ksize=3, borderType=cv2.BORDER_REFLECT_101)


def sobel_gradients(gray: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(gx, gy) 3x3 Sobel gradients of an (H, W) image, reflect-101: int16 for uint8 (OpenCV, exact), else f32
    (keypoint_kernels.sobel_gradients, one fixed order of operations)."""
    if gray.dtype == np.uint8:
        gx, gy = np.empty(gray.shape, np.int16), np.empty(gray.shape, np.int16)
        uint8_sobel(gray, gx, gy)
    else:
        gx, gy = np.empty(gray.shape, np.float32), np.empty(gray.shape, np.float32)
        kernels.sobel_gradients(gray, gx, gy)
    return gx, gy


class StructureTensorResponse:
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


class ShiTomasiResponse(StructureTensorResponse):
    """Shi-Tomasi: (a + c) - sqrt((a - c)^2 + 4 b^2) = 2 lambda_min, = cv2.cornerMinEigenVal(gray, 3, 3) * 288."""

    kind, scale, power = kernels.MIN_EIGENVALUE, 1.0, 2


class HarrisResponse(StructureTensorResponse):
    """Harris det - 0.04 trace^2, negative (edge) values clipped to 0; = cv2.cornerHarris(gray, 3, 3, 0.04)
    (whose Sobel is scaled by 1/12) clipped."""

    kind, scale, power = kernels.HARRIS, 12.0 ** -4, 4


class FastResponse:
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


_RESPONSES: dict[str, Callable[[], KeypointResponse]] = {
    "shi_tomasi": ShiTomasiResponse,
    "harris": HarrisResponse,
    "fast": FastResponse,
}


def register_response(name: str, factory: Callable[[], KeypointResponse]) -> None:
    """Make ``detector: name`` resolve to ``factory()`` (e.g. a SuperPoint wrapper with its weights)."""
    _RESPONSES[name] = factory
    get_response.cache_clear()


@functools.cache
def get_response(name: str) -> KeypointResponse:
    """The response function registered as ``name``, or built from the import path ``"module:attr"``. Cached."""
    if name in _RESPONSES:
        detector = _RESPONSES[name]()
    elif ":" in name:
        module_name, _, attr = name.partition(":")
        try:
            factory = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as err:
            raise ConfigError(f"keypoints.detector={name!r} cannot be imported: {err}",
                              hint="use 'package.module:factory' with an importable module") from err
        detector = factory()
    else:
        raise ConfigError(f"keypoints.detector={name!r} is not a registered response function",
                          hint=f"use one of {sorted(_RESPONSES)} or an import path 'module:factory'")
    if not isinstance(detector, KeypointResponse):
        raise ConfigError(f"keypoints.detector={name!r} gave {type(detector).__name__}, which has no "
                          "response(gray) method", hint="see labelgen.ops.keypoint_responses.KeypointResponse")
    return detector
