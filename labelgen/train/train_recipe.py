"""Trainer configuration: typed sections, strict loading from YAML plus `--set section.key=value` overrides."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from ..errors import ConfigError
from ..structured import load_structured, to_plain


@dataclass
class ModelConfig:
    """Architecture switches. `backbone: plain` + utcf/sdak off is the MTLDesc-like baseline."""

    backbone: str = "mlsnet"  # mlsnet | plain
    widths: list[int] = field(default_factory=lambda: [24, 48, 96, 192])  # channels at 1, 1/2, 1/4, 1/8
    depths: list[int] = field(default_factory=lambda: [2, 2, 2])  # blocks at 1/2, 1/4, 1/8
    fused: int = 128  # channels of the multi-scale fusion at 1/4
    descriptor_dim: int = 128
    aux_heads: bool = True  # semantic-normal and stability heads (and their losses)
    utcf: bool = True  # needs aux_heads
    sdak: bool = True  # needs aux_heads
    sync_bn: bool = False  # data-parallel: BatchNorm statistics over every rank's batch (SyncBatchNorm, CUDA only)


@dataclass
class LossConfig:
    """Weights of the five loss terms (paper eq. 15, all 1) and their constants (MTLDesc defaults)."""

    det: float = 1.0
    des: float = 1.0
    normal: float = 1.0
    seg: float = 1.0
    sta: float = 1.0
    det_pos_weight: float = 200.0
    des_margin: float = 1.0
    des_temperature: float = 15.0


@dataclass
class OptimConfig:
    """Adam; the learning rate at every step is lr x labelgen.train.schedule.lr_factor(step)."""

    lr: float = 1e-3
    weight_decay: float = 1e-4
    schedule: Literal["linear", "cosine", "step"] = "linear"
    final_lr_factor: float = 0.0  # linear, cosine: from lr down to lr * final_lr_factor at the last step
    warmup_steps: int = 0  # linear ramp from 0 to lr first
    step_every: int = 1000  # step: multiply by step_gamma every this many steps (after the warmup)
    step_gamma: float = 0.1
    grad_clip: float = 0.0  # clip the global gradient norm to this; 0 = no clipping (the norm is logged)


@dataclass
class ValConfig:
    """Validation while training (train.val_every): losses on held-out pairs and pose AUC on a manifest."""

    data: str | None = None  # held-out labelgen output (shards + pairs): validation losses
    batches: int = 4  # of data's pairs (fixed crops), batch_size as training
    manifest: str | None = None  # pose manifest (labelgen index): AUC@5/10/20 as `labelgen eval pose`
    root: str | None = None  # the folder the manifest's image paths are relative to
    pairs: str | None = None  # pairs JSON lines (default MANIFEST.pairs.jsonl)
    resize: int | None = 640  # long side of the pose images (null: stored size)
    max_keypoints: int = 2048
    ransac_px: float = 0.5
    best: Literal["auc@5", "auc@10", "auc@20", "loss"] = "auc@10"  # best.pt: highest AUC, or lowest loss


@dataclass
class TrainConfig:
    batch_size: int = 8  # the global batch: split among data-parallel ranks, then into grad_accum micro-batches
    grad_accum: int = 1  # micro-batches per rank and step (their gradients add up to the step's)
    steps: int | None = None  # total optimiser steps; when null, epochs decides
    epochs: int = 1
    num_workers: int = 2
    seed: int = 0
    checkpoint_every: int = 500  # last.pt every this many steps (and at the end)
    keep_last: int = 0  # also keep this many step-NNNNNNN.pt of those checkpoints; 0: last.pt only
    precision: Literal["fp32", "bf16", "fp16"] = "fp32"  # bf16, fp16: autocast on CUDA (fp16 + GradScaler)
    log_every: int = 10  # loss rows reach the log (and the GPU syncs) every this many steps
    tensorboard: bool = True  # RUN/tb event files (needs the `train` extra: pip install labelgen[train])
    val_every: int = 500  # validate every this many steps (and at the end) when val names data or a manifest
    val: ValConfig = field(default_factory=ValConfig)


@dataclass
class DataConfig:
    """PairDataset settings (labelgen.train.data.PairDataset); crop and grid are square."""

    crop: int = 400  # training crop side in pixels (MTLDesc: 400 x 400)
    grid: int = 20  # correspondences: one random point per cell of a grid x grid lattice
    overlap: list[float] = field(default_factory=lambda: [0.5, 1.0])
    scale_range: list[float] = field(default_factory=lambda: [1.0, 1.0])
    flip_prob: float = 0.0
    homography_prob: float = 0.0
    depth_rel_tol: float = 0.1
    not_search_radius: float = 16.0


@dataclass
class Config:
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    data: DataConfig = field(default_factory=DataConfig)

    def to_dict(self) -> dict:
        return to_plain(self)


def load_config(path: str | Path | None = None, overrides: list[str] = ()) -> Config:
    """Defaults, then the YAML file at `path`, then `section.key=value` overrides (values parsed as YAML)."""
    config = load_structured(Config, path, overrides)
    validate(config)
    return config


def validate(config: Config) -> None:
    """Cross-field checks that the types alone do not catch."""
    m = config.model
    if m.backbone not in ("mlsnet", "plain"):
        raise ConfigError(f"model.backbone must be mlsnet or plain, got {m.backbone!r}")
    if len(m.widths) != 4 or len(m.depths) != 3 or min(m.widths) < 1 or min(m.depths) < 0:
        raise ConfigError("model.widths needs 4 positive channel counts and model.depths 3 block counts",
                          hint="e.g. widths: [24, 48, 96, 192], depths: [2, 2, 2]")
    if (m.utcf or m.sdak) and not m.aux_heads:
        raise ConfigError("model.utcf and model.sdak use the semantic-normal and stability heads",
                          hint="set model.aux_heads=true, or switch utcf and sdak off")
    t, o, v = config.train, config.optim, config.train.val
    positive = {"train.batch_size": t.batch_size, "train.grad_accum": t.grad_accum, "train.epochs": t.epochs,
                "train.checkpoint_every": t.checkpoint_every, "train.log_every": t.log_every,
                "train.val_every": t.val_every, "train.val.batches": v.batches,
                "train.val.max_keypoints": v.max_keypoints, "optim.step_every": o.step_every,
                "data.crop": config.data.crop, "data.grid": config.data.grid, "model.descriptor_dim": m.descriptor_dim}
    if t.steps is not None:
        positive["train.steps"] = t.steps
    for name, value in positive.items():
        if value < 1:
            raise ConfigError(f"{name} must be >= 1, got {value}", kind="bad_value")
    domains = {"optim.lr": (o.lr > 0, "> 0"), "optim.weight_decay": (o.weight_decay >= 0, ">= 0"),
               "optim.final_lr_factor": (0 <= o.final_lr_factor <= 1, "in [0, 1]"),
               "optim.step_gamma": (0 < o.step_gamma <= 1, "in (0, 1]"),
               "optim.grad_clip": (o.grad_clip >= 0, ">= 0 (0: no clipping)"),
               "optim.warmup_steps": (o.warmup_steps >= 0, ">= 0"), "train.keep_last": (t.keep_last >= 0, ">= 0"),
               "train.num_workers": (t.num_workers >= 0, ">= 0"), "train.val.ransac_px": (v.ransac_px > 0, "> 0"),
               "train.val.resize": (v.resize is None or v.resize >= 8, ">= 8 or null")}
    for name, (ok, domain) in domains.items():
        if not ok:
            value = _value_at(config, name)
            raise ConfigError(f"{name} must be {domain}, got {value}", kind="bad_value")
    if v.best != "loss" and v.data is not None and v.manifest is None:
        raise ConfigError(f"train.val.best={v.best} needs a pose manifest (train.val.manifest)",
                          hint="set train.val.best=loss to keep the checkpoint of the lowest validation loss",
                          kind="bad_value")
    if v.manifest is not None and v.root is None:
        raise ConfigError("train.val.manifest needs train.val.root, the folder its image paths are relative to",
                          kind="bad_value")
    if len(config.data.overlap) != 2 or len(config.data.scale_range) != 2:
        raise ConfigError("data.overlap and data.scale_range are [low, high] pairs")
    if config.data.crop % 8:
        raise ConfigError(f"data.crop must be a multiple of 8 (the backbone's 1/8 scale), got {config.data.crop}")


def micro_batch(train: TrainConfig, ranks: int = 1) -> int:
    """Pairs per forward pass: train.batch_size / (ranks x train.grad_accum); ConfigError naming them all when
    that does not divide."""
    parts = ranks * train.grad_accum
    if train.batch_size % parts:
        raise ConfigError(f"train.batch_size={train.batch_size} does not divide into {ranks} rank(s) x "
                          f"train.grad_accum={train.grad_accum} equal micro-batches", kind="bad_value",
                          hint=f"use a train.batch_size that is a multiple of {parts}, or change grad_accum")
    return train.batch_size // parts


def _value_at(config: Config, dotted: str):
    """The value of `section.key[.key]` in config."""
    value = config
    for part in dotted.split("."):
        value = getattr(value, part)
    return value
