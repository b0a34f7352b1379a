"""The run recipe: typed sections of `labelgen run PIPELINE.yaml` (pipelines/*.yaml)."""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

from ..errors import ConfigError
from ..input_kinds import default_input, input_config_class, input_kind
from ..io.input_section import InputConfig
from ..ops.keypoint_config import KeypointConfig
from ..shards.schema import Compression
from ..spec import LabelSpec
from ..structured import load_structured, to_plain
from ..teachers.teacher_section import TeachersConfig, validate_teachers
from .engine_section import EngineConfig
from .executors import scheduler_problem


@dataclass(frozen=True)
class OutputConfig:
    long_side: int | None = 1024        # stored grid's long side (never upscaled); null = native
    shard_size: int = 64
    jpeg_quality: int = 95
    compression: Compression = "zstd"


@dataclass(frozen=True)
class SemanticsConfig:
    tables: list[str] = field(default_factory=list)   # user taxonomy CSVs, override the packaged tables


@dataclass(frozen=True)
class RunConfig:
    input: InputConfig = field(default_factory=default_input, metadata={"variant": input_config_class})
    output: OutputConfig = field(default_factory=OutputConfig)
    spec: LabelSpec = field(default_factory=LabelSpec)
    semantics: SemanticsConfig = field(default_factory=SemanticsConfig)
    keypoints: KeypointConfig = field(default_factory=KeypointConfig)
    teachers: TeachersConfig = field(default_factory=TeachersConfig)
    engine: EngineConfig = field(default_factory=EngineConfig)

    def to_dict(self) -> dict:
        return to_plain(self)

    def output_fingerprint(self, provenance: dict) -> str:
        """sha256 of fingerprinted(self.to_dict(), provenance)."""
        data = fingerprinted(self.to_dict(), provenance)
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def fingerprinted(config: dict, provenance: dict) -> dict:
    """What decides the shards' content: the config (RunConfig.to_dict()) without engine settings and without
    where the data lives (a shard's marker checks its sample names), plus `provenance` (taxonomy hash, versions,
    the teachers' models, checkpoint sha256 and settings: their config section is left to that)."""
    data = {k: v for k, v in config.items() if k not in ("engine", "teachers")}
    data["input"] = {k: v for k, v in data.get("input", {}).items() if k not in ("root", "manifest")}
    return {**data, **provenance}


def validate(config: RunConfig) -> RunConfig:
    where = scheduler_problem(config.engine)
    checks = [
        (config.input.max_pixels >= 1, "input.max_pixels must be >= 1"),
        (0 <= config.input.min_overlap < 1, "input.min_overlap must be in [0, 1)"),
        (config.output.long_side is None or config.output.long_side >= 16, "output.long_side must be >= 16 or null"),
        (config.output.shard_size >= 1, "output.shard_size must be >= 1"),
        (90 <= config.output.jpeg_quality <= 100, "output.jpeg_quality must be in [90, 100] (the read contract)"),
        (where is None, where),
        (config.engine.workers >= 1 and config.engine.batch_size >= 1 and config.engine.retries >= 0,
         "engine.workers and engine.batch_size must be >= 1, engine.retries >= 0"),
        (config.engine.device in ("auto", "cpu") or config.engine.device.startswith("cuda"),
         "engine.device must be auto, cpu or cuda[:N]"),
        (config.engine.limit is None or config.engine.limit >= 1, "engine.limit must be >= 1"),
    ]
    for ok, message in checks:
        if not ok:
            raise ConfigError(message)
    validate_teachers(config.teachers)
    # a kind-specific key (megadepth): its depth-less images need a teacher that gives depth
    if getattr(config.input, "allow_missing_depth", False) and config.teachers.normals.model != "moge":
        raise ConfigError("input.allow_missing_depth keeps images without a depth map, which only MoGe-2's depth "
                          f"can label; teachers.normals.model is {config.teachers.normals.model!r}",
                          hint="set teachers.normals.model=moge with its checkpoint, or drop input.allow_missing_depth")
    kind = input_kind(config.input.kind)
    if kind.needs_root and not (config.input.root or config.input.manifest):
        raise ConfigError(f"input.kind={kind.name} needs a data root", hint="pass --root DIR")
    if kind.makes_data and config.input.root and not config.input.manifest:
        raise ConfigError(f"input.kind={kind.name} generates its own data under OUT/ and reads no data root, so "
                          f"input.root (--root) {config.input.root} would go unused",
                          hint="drop --root; to label your data use its kind's recipe (pipelines/megadepth_gt.yaml, "
                               "folder.yaml, colmap.yaml) with --root")
    if kind.reads_manifest and not config.input.manifest:
        raise ConfigError(f"input.kind={kind.name} needs input.manifest", hint="pass --manifest FILE.jsonl")
    return config


def load_run_config(path=None, overrides=(), extra: dict | None = None) -> RunConfig:
    """Defaults < recipe YAML < `extra` (from dedicated CLI flags) < --set overrides."""
    return validate(load_structured(RunConfig, path, overrides, extra))
