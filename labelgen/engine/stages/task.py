"""A shard task's inputs (ShardTask, PackConfig): what engine/run.py submits and stages/pack.py runs; its own
module so that the task's parts (loading, markers) name its type without importing the task."""
from __future__ import annotations

from dataclasses import dataclass, field

from ...io.policy import InputPolicy
from ...teachers.stage import TeacherStage
from .labels import LabelStageConfig


@dataclass(frozen=True)
class PackConfig:
    jpeg_quality: int = 95
    compression: str = "zstd"
    taxonomy_tables: tuple[str, ...] = ()


@dataclass(frozen=True)
class ShardTask:
    """Everything one shard needs; picklable so it travels to any dask worker, and small (its COLMAP points,
    when MoGe-2's depth is checked, take 12 bytes per observation)."""

    shard_no: int
    records: tuple[dict, ...]      # manifest lines
    root: str
    out_dir: str
    meta: dict                     # dataset_meta(): versions, spec, config, taxonomy hash
    fingerprint: str
    labels: LabelStageConfig
    pack: PackConfig
    policy: InputPolicy = field(default_factory=InputPolicy)   # which input files may be read (root, pixels)
    run_id: str = ""               # the invocation that submitted it (ownership.check_owner)
    teachers: TeacherStage = field(default_factory=TeacherStage)  # models computing normals / segmentations
    sfm_points: dict = field(default_factory=dict)  # name -> COLMAP points it sees (io.sfm_scale): MoGe's depth check
