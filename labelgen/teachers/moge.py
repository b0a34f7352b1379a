"""teachers.normals: moge, MoGe-2 (package dlr-moge, import name `moge`) computing normals in the run, and its
metric depth where the run takes it (teachers.depth).

MoGe's in-memory `normal` is already in labelgen's frame (OpenCV: x right, y down, z forward; facing the
camera, docs/labels.md section 2): its normal.png writer flips y and z for display and labelgen's reader
(labelgen.io.moge) flips them back, so the in-run path only applies the mask and renormalises. Its `depth` is
z-depth (points[..., 2]) in metres, as depth.exr stores it; for depth MoGe is given the sample's horizontal FoV
from K, so the depth fits the K the labels use (MoGe assumes the principal point at the image centre).
tests/teachers/test_moge.py writes normal.png, depth.exr and mask.png with MoGe's own writers and reads them
back with labelgen's MoGe folder reader to prove both conventions.
"""
from __future__ import annotations

import pickle
import warnings
from pathlib import Path

import numpy as np

from ..errors import ConfigError, one_line
from ..io.moge import unit_normals
from .checkpoints import key_mismatch
from .device import on_cuda, to_device
from .teacher_section import NormalsTeacherConfig

CHECKPOINT_FILE = "model.pt"


def labelgen_normals(normal: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """MoGe's in-memory normal (H, W, 3) (+ its bool mask) -> labelgen's unit normals float32 (H, W, 3),
    (0, 0, 0) outside the mask."""
    normals = np.asarray(normal, np.float32)
    if mask is not None:
        normals = np.where(np.asarray(mask, bool)[..., None], normals, 0.0)
    return unit_normals(normals)


def labelgen_depth(depth: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """MoGe's in-memory depth (H, W) (inf outside its mask) (+ its bool mask) -> float32 (H, W), 0 = invalid
    (outside the mask, non-finite or <= 0), as labelgen.io.depth.sanitize_depth leaves a depth file."""
    depth = np.asarray(depth, np.float32)
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        valid &= np.asarray(mask, bool)
    return np.where(valid, depth, 0.0).astype(np.float32)


def fov_x_degrees(K: np.ndarray, width: int) -> np.ndarray:
    """Horizontal field of view in degrees of intrinsics K (B, 3, 3) for images `width` pixels wide (B,)."""
    return np.degrees(2.0 * np.arctan(width / (2.0 * np.asarray(K, np.float64)[:, 0, 0])))


def load_moge_model(checkpoint: Path, device: str):
    """MoGeModel from a model.pt (or a folder holding one) as MoGe's from_pretrained builds it, but strict:
    missing, unexpected or other-shaped weights are a ConfigError naming them (from_pretrained loads with
    strict=False, and a shape that does not fit its own model_config is a RuntimeError there)."""
    import torch
    from moge.model.v2 import MoGeModel

    path = checkpoint / CHECKPOINT_FILE if checkpoint.is_dir() else checkpoint
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
        model = MoGeModel(**saved["model_config"])
    except (OSError, RuntimeError, pickle.UnpicklingError, EOFError, KeyError, TypeError, AttributeError) as err:
        # torch's UnpicklingError runs to a page on weights_only; what it means here is one clause
        why = "torch.load reads no weights from it" if isinstance(err, pickle.UnpicklingError) else one_line(err)
        raise ConfigError(f"not a MoGe-2 checkpoint ({type(err).__name__}: {why})", path=path,
                          kind="bad_checkpoint", hint="give a MoGe-2 model.pt, e.g. of Ruicheng/moge-2-vitl-normal") from None
    if not hasattr(model, "normal_head"):
        raise ConfigError("this MoGe checkpoint has no normal head", path=path, kind="bad_checkpoint",
                          hint="use a '-normal' MoGe-2 checkpoint, e.g. Ruicheng/moge-2-vitl-normal")
    weights, own = saved["model"], model.state_dict()
    if not isinstance(weights, dict):
        raise ConfigError(f"not a MoGe-2 checkpoint (its 'model' is a {type(weights).__name__}, not weights)",
                          path=path, kind="bad_checkpoint", hint="give a MoGe-2 model.pt, e.g. of Ruicheng/moge-2-vitl-normal")
    key_mismatch([k for k in own if k not in weights], [k for k in weights if k not in own], path=path, what="MoGe-2",
                 mismatched=[k for k in own if k in weights and getattr(weights[k], "shape", None) != own[k].shape])
    model.load_state_dict(weights)
    return model.to(device).eval()


class MoGeNormals:
    """MoGe-2 on one device; predict() takes same-size uint8 RGB images (B, H, W, 3)."""

    def __init__(self, cfg: NormalsTeacherConfig, checkpoint: Path | None, device: str):
        if checkpoint is None:
            raise ConfigError("teachers.normals.model=moge needs teachers.normals.checkpoint",
                              hint="e.g. --set teachers.normals.checkpoint=Ruicheng/moge-2-vitl-normal")
        if cfg.precision == "bf16":
            raise ConfigError("teachers.normals.precision=bf16: MoGe-2 runs in fp16 or fp32",
                              hint="use teachers.normals.precision=fp16 or fp32")
        self.cfg, self.device = cfg, device
        self.model = load_moge_model(checkpoint, device)

    def infer(self, images: np.ndarray, keys=("normal", "mask"), fov_x: np.ndarray | None = None) -> dict:
        """MoGe's own infer() outputs `keys` for a batch as numpy arrays: normal (B, H, W, 3), mask (B, H, W)
        bool; points, depth, intrinsics on request (only what is asked for leaves the device). fov_x (B,)
        degrees: the cameras' horizontal FoV (None: MoGe estimates it)."""
        import torch

        batch = to_device(torch.from_numpy(np.ascontiguousarray(images)), self.device).permute(0, 3, 1, 2).float() / 255.0
        fp16 = self.cfg.precision == "fp16" and on_cuda(self.device)
        fov = None if fov_x is None else torch.as_tensor(np.asarray(fov_x, np.float32), device=self.device)
        with warnings.catch_warnings():  # infer() asks for an fp32 autocast, which the CPU declines (harmless)
            warnings.filterwarnings("ignore", "In CPU autocast", UserWarning)
            output = self.model.infer(batch, num_tokens=self.cfg.num_tokens, use_fp16=fp16, fov_x=fov)
        return {key: output[key].float().cpu().numpy() if output[key].is_floating_point() else output[key].cpu().numpy()
                for key in keys}

    def predict(self, images: np.ndarray, K: np.ndarray | None = None) -> list[dict]:
        """{"normals"} per image; with K (B, 3, 3) also {"depth": float32 (H, W) metres, 0 = invalid}, MoGe
        told each camera's FoV."""
        if K is None:
            output = self.infer(images)
            return [{"normals": labelgen_normals(output["normal"][k], output["mask"][k])} for k in range(len(images))]
        output = self.infer(images, ("normal", "mask", "depth"), fov_x=fov_x_degrees(K, images.shape[2]))
        return [{"normals": labelgen_normals(output["normal"][k], output["mask"][k]),
                 "depth": labelgen_depth(output["depth"][k], output["mask"][k])} for k in range(len(images))]
