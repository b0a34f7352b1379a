"""A view: one sample's arrays while it is being cropped, flipped or warped, and its tensor form.

The working form is the read contract (docs/labels.md section 7, H x W (x C) numpy) plus:
  keypoints (M, 2) f32 xy | None   stored keypoint targets, moved with every transform; None = not stored
  inside    (H, W) bool            True on real image pixels, False where a crop or warp padded
The tensor form ``V`` is what the trainer reads (channels first, float images in [0, 1]).
"""
from __future__ import annotations

import cv2
import numpy as np
import torch

from ...errors import SchemaError
from ...fields import map_fields

VIEW_EXTRA = ("K", "keypoint_heatmap", "keypoint_valid")   # tensor keys that are not maps of the sample


def view_keys() -> tuple[str, ...]:
    """Keys of the tensor form: every map field of labelgen.fields, K, and the keypoint targets."""
    return tuple(f.name for f in map_fields()) + VIEW_EXTRA


def view_from_sample(sample: dict) -> dict:
    """Working view of one read-contract dict (arrays are not copied; transforms return new arrays)."""
    maps = [f.name for f in map_fields()]
    missing = [key for key in maps + ["K"] if key not in sample]
    if missing:
        raise SchemaError(f"sample {sample.get('name')!r} lacks {missing}",
                          hint="read it with labelgen.open_dataset from a complete `labelgen run` output")
    view = {key: np.asarray(sample[key]) for key in maps}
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


def image_tensor(image: np.ndarray) -> torch.Tensor:
    """RGB uint8 (H, W, 3) -> (3, H, W) f32 in [0, 1], x / 255 exactly. In numpy, one plane at a time: no
    torch op, so no intra-op thread pool (a loader in the main process would run it on every core)."""
    out = np.empty((3,) + image.shape[:2], np.float32)
    for c, plane in enumerate(cv2.split(np.ascontiguousarray(image))):
        np.divide(plane, np.float32(255.0), out=out[c])
    return torch.from_numpy(out)


def _tensor(field, array: np.ndarray) -> torch.Tensor:
    """One map in the trainer's form (a copy: never alias the source's arrays)."""
    if field.tensor == "image":
        return image_tensor(array)
    dtype = {"float": np.float32, "index": np.int64, "mask": bool}[field.tensor]
    if field.channels is not None:
        return torch.from_numpy(np.ascontiguousarray(array.transpose(2, 0, 1), dtype))
    return torch.from_numpy(np.array(array, dtype))


def view_to_tensors(view: dict) -> dict[str, torch.Tensor]:
    """Tensor form V of a working view, one entry per map field (labelgen.fields: Field.tensor) plus K and
    the keypoint targets.

    image (3, H, W) f32 in [0, 1]; C-channel maps (normal, sn_vector) (C, H, W) f32; semantic (H, W) int64;
    other float maps (H, W) f32; masks (H, W) bool; K (3, 3) f32; keypoint_heatmap (H, W) f32.
    keypoint_valid is False everywhere when the sample has no stored keypoints (nothing to supervise).
    """
    hw = view["depth"].shape
    known = view["keypoints"] is not None
    out = {f.name: _tensor(f, view[f.name]) for f in map_fields()}
    out["K"] = torch.from_numpy(np.array(view["K"], np.float32))
    out["keypoint_heatmap"] = torch.from_numpy(render_heatmap(view["keypoints"], hw))
    out["keypoint_valid"] = torch.from_numpy(np.array(view["inside"] if known else np.zeros(hw, bool)))
    return out
