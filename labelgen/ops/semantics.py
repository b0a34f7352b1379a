"""Semantic weights and the semantic-normal vector V* (docs/labels.md sections 5-6). numpy (CPU kernel) or torch."""
from __future__ import annotations

import numpy as np

from ..spec import IGNORE_CLASS, LabelSpec
from . import cpu_kernels
from .kernel_twin import KernelTwin
from .stacking import stack_maps


def weight_table(spec: LabelSpec) -> np.ndarray:
    """(256,) float32 lookup: w[class] for 0..3, 0 elsewhere (255 = ignore)."""
    table = np.zeros(256, np.float32)
    table[:4] = spec.class_weights
    return table


def _semantic_cpu(classes, normal, normal_valid, table):
    weight = np.empty(classes.shape, np.float32)
    vector = np.empty(normal.shape, np.float32)
    valid = np.empty(classes.shape, bool)
    cpu_kernels.semantic_vector(np.ascontiguousarray(classes), np.ascontiguousarray(normal), normal_valid, table,
                                weight, vector, valid)
    return weight, vector, valid


def _semantic_batch_cpu(classes, normal, normal_valid, spec: LabelSpec):
    table = weight_table(spec)
    parts = [_semantic_cpu(c, n, m, table) for c, n, m in zip(classes, normal, normal_valid)]
    return tuple(stack_maps([p[k] for p in parts]) for k in range(3))


def _semantic_torch(classes, normal, normal_valid, spec: LabelSpec):
    import torch

    weight = torch.from_numpy(weight_table(spec)).to(classes.device)[classes.long()]
    valid = normal_valid & (classes != IGNORE_CLASS)
    return weight, normal.to(torch.float32) * torch.where(valid, weight, 0.0)[..., None], valid


# (classes, normal, normal_valid, spec) -> (semantic_weight, sn_vector, sn_valid)
SEMANTIC_VECTOR_KERNELS = KernelTwin("semantic_vector", _semantic_batch_cpu, _semantic_torch)


def semantic_labels(classes, normal, normal_valid, spec: LabelSpec | None = None):
    """semantic_weight = w[class] (0 for 255), V* = w n with sn_valid = normal_valid & (class != 255), V* = 0
    elsewhere. classes: (B, H, W) uint8; normal: (B, H, W, 3); normal_valid: (B, H, W) bool.
    Returns (semantic_weight (B, H, W) f32, sn_vector (B, H, W, 3) f32, sn_valid (B, H, W) bool)."""
    return SEMANTIC_VECTOR_KERNELS(classes, normal, normal_valid, spec or LabelSpec())
