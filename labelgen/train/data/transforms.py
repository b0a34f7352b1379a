"""Geometric transforms of a working view (see views.py) that keep K, pose and keypoints exact.

K follows the views through labelgen.ops.camera.Camera (OpenCV's pixel centres, docs/labels.md section 1).
"""
from __future__ import annotations

import cv2
import numpy as np

from ...fields import map_fields
from ...ops.camera import Camera, grid_points

INSIDE_FILL = False   # the view's "inside" mask: True on real image pixels


def _fills() -> dict:
    """Fill value of each map where a crop or warp leaves the image (labelgen.fields), plus "inside"."""
    return {**{f.name: f.fill for f in map_fields()}, "inside": INSIDE_FILL}


def _window(array: np.ndarray, x0: int, y0: int, w: int, h: int, fill) -> np.ndarray:
    """array[y0:y0+h, x0:x0+w] with `fill` where the window leaves the array."""
    H, W = array.shape[:2]
    if x0 >= 0 and y0 >= 0 and x0 + w <= W and y0 + h <= H:
        return array[y0:y0 + h, x0:x0 + w]
    out = np.full((h, w) + array.shape[2:], fill, array.dtype)
    sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x0 + w, W), min(y0 + h, H)
    if sx1 > sx0 and sy1 > sy0:
        out[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = array[sy0:sy1, sx0:sx1]
    return out


def _resize(area: bool, array: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    h, w = hw
    if area:
        shrinking = h <= array.shape[0] and w <= array.shape[1]
        return cv2.resize(array, (w, h), interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)
    # never blend depth, labels or masks across an edge
    if array.dtype == bool:
        return cv2.resize(array.view(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST_EXACT).astype(bool)
    return cv2.resize(array, (w, h), interpolation=cv2.INTER_NEAREST_EXACT)


def crop_resize(view: dict, x0: int, y0: int, w_src: int, h_src: int, out_hw: tuple[int, int]) -> dict:
    """The window (x0, y0, w_src, h_src) of a view, resized to out_hw; padded where it leaves the image."""
    out = dict(view)
    area = {f.name for f in map_fields() if f.resample == "area"}
    for key, fill in _fills().items():
        array = _window(view[key], x0, y0, w_src, h_src, fill)
        out[key] = array if (h_src, w_src) == tuple(out_hw) else _resize(key in area, array, out_hw)
    window = Camera(view["K"], view["depth"].shape[:2]).cropped(x0, y0, (h_src, w_src))
    out["K"] = window.resized(out_hw).K
    if view["keypoints"] is not None:
        out["keypoints"] = grid_points(view["keypoints"] - (x0, y0), window.hw, out_hw).astype(np.float32)
    return out


def hflip(view: dict) -> dict:
    """Mirror a view left-right. The camera frame mirrors with it (x -> -x), so normals and V* negate x,
    K keeps fx and gets cx' = W - 1 - cx, and the world-to-camera pose becomes diag(-1, 1, 1, 1) T
    (a reflection: correspondences of two views flipped together still reproject exactly)."""
    out = dict(view)
    W = view["depth"].shape[1]
    for key in _fills():
        out[key] = view[key][:, ::-1].copy()
    for field in map_fields():
        if field.flips_x:
            out[field.name][..., 0] *= -1.0
    out["K"] = Camera(view["K"], (view["depth"].shape[0], W)).flipped().K
    if view["pose"] is not None:
        out["pose"] = np.diag([-1.0, 1.0, 1.0, 1.0]) @ view["pose"]
    if view["keypoints"] is not None:
        out["keypoints"] = view["keypoints"] * (-1.0, 1.0) + (W - 1, 0.0)
        out["keypoints"] = out["keypoints"].astype(np.float32)
    return out


def warp_homography(view: dict, H: np.ndarray) -> dict:
    """The view warped by the homography H (3, 3) (xy -> H xy) on the same grid: image bilinear,
    semantics and masks nearest. Geometry labels (depth, normals, stability, V*) are masked: a
    homography is no camera motion, so they have no meaning in the warped frame (Field.warp says which is
    which). K stays, pose is None."""
    h, w = view["depth"].shape
    out = dict(view)

    def warp(array, fill, flags):
        return cv2.warpPerspective(array, H, (w, h), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=fill)

    flags = {"linear": cv2.INTER_LINEAR, "nearest": cv2.INTER_NEAREST}
    for field in map_fields():
        array = view[field.name]
        if field.warp == "invalid":
            out[field.name] = np.full_like(array, field.fill)
        elif array.dtype == bool:
            out[field.name] = warp(array.view(np.uint8), int(field.fill), flags[field.warp]).astype(bool)
        else:
            out[field.name] = warp(array, field.fill, flags[field.warp])
    out["inside"] = warp(view["inside"].view(np.uint8), 0, cv2.INTER_NEAREST).astype(bool)
    out["pose"] = None
    if view["keypoints"] is not None:
        out["keypoints"] = apply_homography(H, view["keypoints"])
    return out


def apply_homography(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """xy (N, 2) mapped by H (3, 3): (N, 2) f32 (non-finite where the point goes to infinity)."""
    homogeneous = np.concatenate([xy, np.ones((len(xy), 1))], axis=1) @ np.asarray(H, np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        return (homogeneous[:, :2] / homogeneous[:, 2:]).astype(np.float32)
