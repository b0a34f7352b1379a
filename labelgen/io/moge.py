"""MoGe-2 output folders (`moge infer --maps`): depth.exr, mask.png, normal.png, fov.json.

normal.png stores RGB = (0.5 nx + 0.5, -0.5 ny + 0.5, -0.5 nz + 0.5) * 255 (docs/labels.md section 2), written by
OpenCV, so the file's channel order is BGR.
"""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError, ShapeError
from . import exr
from .images import decode_image
from .jsonfile import read_json
from .policy import input_file, optional_input_file

DEPTH_FILE = "depth.exr"
MASK_FILE = "mask.png"
NORMAL_FILE = "normal.png"
FOV_FILE = "fov.json"
NORMAL_SIGNS = np.array([1.0, -1.0, -1.0], np.float32)  # file RGB -> camera (x right, y down, z forward)
MIN_NORMAL_NORM = 0.5  # decoded vectors shorter than this are MoGe's "no normal" grey (127, 127, 127)


def read_moge_mask(folder) -> np.ndarray | None:
    """mask.png as bool (H, W) (True = valid), or None when the folder has no mask."""
    path = optional_input_file(Path(folder) / MASK_FILE, what="MoGe mask", missing_kind="missing_mask")
    if path is None:
        return None
    return decode_image(path, cv2.IMREAD_GRAYSCALE, what="MoGe mask", missing_kind="missing_mask",
                        unreadable_kind="unreadable_mask") > 127


def read_moge_depth(folder) -> np.ndarray:
    """depth.exr as float32 (H, W) metres with pixels outside mask.png set to 0 (inf/NaN are left to the caller)."""
    folder = input_file(folder, what="MoGe folder", missing_kind="missing_depth", folder=True)
    depth = exr.read_exr(folder / DEPTH_FILE)
    if depth.ndim == 3:
        depth = depth[..., 0]
    mask = read_moge_mask(folder)
    if mask is not None:
        if mask.shape != depth.shape:
            raise ShapeError(f"mask {mask.shape} and depth {depth.shape} differ in size", path=folder / MASK_FILE)
        depth = np.where(mask, depth, 0).astype(np.float32)
    return depth


def decode_moge_normal(bgr: np.ndarray) -> np.ndarray:
    """uint8 BGR (H, W, 3) as read by cv2 -> unit normals float32 (H, W, 3) in the OpenCV camera frame
    pointing towards the camera; (0, 0, 0) where the pixel holds no normal."""
    rgb = bgr[..., ::-1].astype(np.float32) / 255.0
    normals = (rgb - 0.5) * 2.0 * NORMAL_SIGNS
    return unit_normals(normals)


def unit_normals(normals: np.ndarray) -> np.ndarray:
    """Renormalise (H, W, 3) vectors; non-finite or too-short ones (no normal) become (0, 0, 0)."""
    normals = np.asarray(normals, np.float32)
    norm = np.linalg.norm(normals, axis=-1, keepdims=True)
    valid = np.isfinite(norm) & (norm >= MIN_NORMAL_NORM)
    return np.where(valid, normals / np.where(valid, norm, 1.0), 0.0).astype(np.float32)


def read_normal_png(path) -> np.ndarray:
    """A MoGe-encoded normal PNG -> float32 (H, W, 3) unit normals, (0, 0, 0) where invalid."""
    bgr = decode_image(path, cv2.IMREAD_COLOR, what="normal map", missing_kind="missing_normals",
                       unreadable_kind="unreadable_normals")
    return decode_moge_normal(bgr)


def read_moge_normals(folder) -> np.ndarray:
    """normal.png of a MoGe folder, zeroed outside mask.png."""
    folder = input_file(folder, what="MoGe folder", missing_kind="missing_normals", folder=True)
    normals = read_normal_png(folder / NORMAL_FILE)
    mask = read_moge_mask(folder)
    if mask is not None:
        if mask.shape != normals.shape[:2]:
            raise ShapeError(f"mask {mask.shape} and normals {normals.shape[:2]} differ in size",
                             path=folder / MASK_FILE)
        normals = normals * mask[..., None]
    return normals


def encode_moge_normal_png(path, normals: np.ndarray, mask: np.ndarray | None = None) -> None:
    """Write (H, W, 3) camera-frame normals as MoGe writes normal.png (truncating to uint8, BGR file order);
    pixels outside `mask` get MoGe's zero normal."""
    normals = np.asarray(normals, np.float32)
    if mask is not None:
        normals = np.where(mask[..., None], normals, 0.0)
    rgb = ((normals * (0.5 * NORMAL_SIGNS) + 0.5).clip(0, 1) * 255).astype(np.uint8)
    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1])):
        raise InputError("could not write normal PNG", path=path, kind="write_failed")


def fov_to_K(fov_x_deg: float, fov_y_deg: float, image_hw: tuple[int, int]) -> np.ndarray:
    """Pinhole K (3, 3) float64 for a W x H image: fx = W / (2 tan(fov_x / 2)), likewise fy; centre W/2, H/2."""
    H, W = image_hw
    fx = W / (2.0 * math.tan(math.radians(fov_x_deg) / 2.0))
    fy = H / (2.0 * math.tan(math.radians(fov_y_deg) / 2.0))
    return np.array([[fx, 0.0, W / 2.0], [0.0, fy, H / 2.0], [0.0, 0.0, 1.0]])


def K_to_fov(K: np.ndarray, image_hw: tuple[int, int]) -> dict:
    """Inverse of fov_to_K: {"fov_x": deg, "fov_y": deg} as MoGe's fov.json holds it."""
    H, W = image_hw
    return {"fov_x": math.degrees(2.0 * math.atan(W / (2.0 * K[0, 0]))),
            "fov_y": math.degrees(2.0 * math.atan(H / (2.0 * K[1, 1])))}


def read_fov_K(folder, image_hw: tuple[int, int]) -> np.ndarray:
    """K at the image size `image_hw` from the folder's fov.json; InputError kind "no_intrinsics" or
    "bad_intrinsics"."""
    path = Path(folder) / FOV_FILE
    fov = read_json(path, what="MoGe fov.json", kind="bad_intrinsics", missing_kind="no_intrinsics",
                    hint="run `moge infer --maps` again, or give K in cameras.json")
    try:
        fov_x, fov_y = float(fov["fov_x"]), float(fov["fov_y"])
    except (ValueError, KeyError, TypeError) as err:
        raise InputError(f"fov.json must hold numbers fov_x and fov_y in degrees ({err})", path=path,
                         kind="bad_intrinsics") from None
    if not (0.0 < fov_x < 180.0 and 0.0 < fov_y < 180.0):
        raise InputError(f"field of view ({fov_x}, {fov_y}) degrees is outside (0, 180)", path=path,
                         kind="bad_intrinsics")
    return fov_to_K(fov_x, fov_y, image_hw)
