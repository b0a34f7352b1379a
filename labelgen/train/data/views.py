"""A view: one sample's arrays while it is being cropped, flipped or warped, and its tensor form.

The working form is the read contract (docs/labels.md section 7, H x W (x C) numpy) plus:
  keypoints (M, 2) f32 xy | None   stored keypoint targets, moved with every transform; None = not stored
  inside    (H, W) bool            True on real image pixels, False where a crop or warp padded
The tensor form ``V`` is what the trainer reads (channels first, float images in [0, 1]).
"""
from __future__ import annotations

import numpy as np
import torch

from ...errors import SchemaError

LABEL_ARRAYS = ("image", "depth", "normal", "normal_valid", "semantic", "semantic_weight", "stability",
                "stability_valid", "sn_vector", "sn_valid")
VIEW_KEYS = ("image", "depth", "K", "normal", "normal_valid", "semantic", "semantic_weight", "stability",
             "stability_valid", "sn_vector", "sn_valid", "keypoint_heatmap", "keypoint_valid")


def view_from_sample(sample: dict) -> dict:
    """Working view of one read-contract dict (arrays are not copied; transforms return new arrays)."""
    missing = [key for key in LABEL_ARRAYS + ("K",) if key not in sample]
    if missing:
        raise SchemaError(f"sample {sample.get('name')!r} lacks {missing}",
                          hint="read it with labelgen.open_dataset from a complete `labelgen run` output")
    view = {key: np.asarray(sample[key]) for key in LABEL_ARRAYS}
    view["K"] = np.asarray(sample["K"], np.float64)
    pose = sample.get("pose")
    view["pose"] = None if pose is None else np.asarray(pose, np.float64)
    keypoints = sample.get("keypoints")
    view["keypoints"] = None if keypoints is None else np.asarray(keypoints, np.float32).reshape(-1, 2)
    view["inside"] = np.ones(view["depth"].shape, bool)
    view["name"] = sample.get("name", "")
    return view


def render_heatmap(keypoints: np.ndarray | None, hw: tuple[int, int]) -> np.ndarray:
    """(H, W) f32 with 1 at the pixel nearest each keypoint that lands in the image, 0 elsewhere."""
    heatmap = np.zeros(hw, np.float32)
    if keypoints is None or len(keypoints) == 0:
        return heatmap
    xy = np.rint(keypoints).astype(np.int64)
    keep = (xy[:, 0] >= 0) & (xy[:, 0] < hw[1]) & (xy[:, 1] >= 0) & (xy[:, 1] < hw[0])
    heatmap[xy[keep, 1], xy[keep, 0]] = 1.0
    return heatmap


def _chw(array: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(array.transpose(2, 0, 1), np.float32))


def _hw(array: np.ndarray, dtype) -> torch.Tensor:
    return torch.from_numpy(np.array(array, dtype))  # a copy: never alias the source's arrays


def view_to_tensors(view: dict) -> dict[str, torch.Tensor]:
    """Tensor form V of a working view.

    image (3, H, W) f32 in [0, 1]; depth (H, W) f32; K (3, 3) f32; normal, sn_vector (3, H, W) f32;
    semantic (H, W) int64; semantic_weight, stability, keypoint_heatmap (H, W) f32; the *_valid (H, W) bool.
    keypoint_valid is False everywhere when the sample has no stored keypoints (nothing to supervise).
    """
    hw = view["depth"].shape
    known = view["keypoints"] is not None
    return {
        "image": _chw(view["image"]) / 255.0,
        "depth": _hw(view["depth"], np.float32),
        "K": _hw(view["K"], np.float32),
        "normal": _chw(view["normal"]),
        "normal_valid": _hw(view["normal_valid"], bool),
        "semantic": _hw(view["semantic"], np.int64),
        "semantic_weight": _hw(view["semantic_weight"], np.float32),
        "stability": _hw(view["stability"], np.float32),
        "stability_valid": _hw(view["stability_valid"], bool),
        "sn_vector": _chw(view["sn_vector"]),
        "sn_valid": _hw(view["sn_valid"], bool),
        "keypoint_heatmap": torch.from_numpy(render_heatmap(view["keypoints"], hw)),
        "keypoint_valid": _hw(view["inside"] if known else np.zeros(hw, bool), bool),
    }
