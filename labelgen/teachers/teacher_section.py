"""The recipe's `teachers.*` section: which models compute normals and segmentations inside the run."""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Literal

from ..errors import ConfigError

Precision = Literal["fp32", "fp16", "bf16"]


@dataclass(frozen=True)
class NormalsTeacherConfig:
    """teachers.normals: model is "moge" (MoGe-2 via dlr-moge), an import path "module:factory", or null (off).
    checkpoint: a local model.pt (or folder holding one) or a Hugging Face id found in the local cache."""

    model: str | None = None
    checkpoint: str | None = None
    batch_size: int = 4                 # same-size images per forward
    precision: Precision = "fp16"       # autocast dtype on CUDA (the CPU runs fp32)
    num_tokens: int = 1200              # MoGe's base ViT tokens (its suggested range 1200-2500)


@dataclass(frozen=True)
class SegmentationTeacherConfig:
    """teachers.segmentation: model is "mask2former" (transformers), "module:factory", or null (off).
    checkpoint: a local save_pretrained folder or a Hugging Face id found in the local cache."""

    model: str | None = None
    checkpoint: str | None = None
    batch_size: int = 4
    precision: Precision = "fp16"
    threshold: float = 0.8              # post_process_panoptic_segmentation's segment score threshold
    mask_threshold: float = 0.5
    overlap_mask_area_threshold: float = 0.8


@dataclass(frozen=True)
class TeachersConfig:
    """cache: folder of teacher outputs (--teacher-cache), null = OUT/teacher_cache; allow_download: let a
    hub id that is not in the local cache be downloaded (off: a run never downloads; HF_HUB_OFFLINE wins).
    depth: "moge" = MoGe-2's metric depth for every image (needs normals.model moge; depth files are not read);
    null = the input's depth files, MoGe-2's depth only for an image without one when normals.model is moge."""

    normals: NormalsTeacherConfig = field(default_factory=NormalsTeacherConfig)
    segmentation: SegmentationTeacherConfig = field(default_factory=SegmentationTeacherConfig)
    depth: Literal["moge"] | None = None
    cache: str | None = None
    allow_download: bool = False

    def roles(self) -> dict:
        """role name -> its config, for the teachers that are on."""
        return {role: cfg for role, cfg in (("normals", self.normals), ("segmentation", self.segmentation))
                if cfg.model is not None}


def settings(cfg) -> dict:
    """What of a teacher's config changes its outputs (fingerprinted): all but where the checkpoint lies
    (its sha256 stands for it) and the batch size."""
    return {f.name: getattr(cfg, f.name) for f in fields(cfg) if f.name not in ("checkpoint", "batch_size")}


def validate_teachers(cfg: TeachersConfig) -> None:
    if cfg.depth is not None and cfg.normals.model != "moge":
        raise ConfigError(f"teachers.depth={cfg.depth!r} takes MoGe-2's depth, which needs teachers.normals.model=moge "
                          f"(it is {cfg.normals.model!r})", hint="set teachers.normals.model=moge with its checkpoint, "
                          "or drop teachers.depth to read the depth files")
    for role, teacher in cfg.roles().items():
        if teacher.batch_size < 1:
            raise ConfigError(f"teachers.{role}.batch_size must be >= 1, got {teacher.batch_size}")
    if cfg.normals.num_tokens < 1:
        raise ConfigError(f"teachers.normals.num_tokens must be >= 1, got {cfg.normals.num_tokens}")
    seg = cfg.segmentation
    for key in ("threshold", "mask_threshold", "overlap_mask_area_threshold"):
        if not 0.0 <= getattr(seg, key) <= 1.0:
            raise ConfigError(f"teachers.segmentation.{key} must be in [0, 1], got {getattr(seg, key)}")
