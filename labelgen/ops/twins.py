"""Every kernel twin of the label ops, by name: tests/ops/test_twins.py proves each pair agrees."""
from __future__ import annotations

from .normals import NORMAL_VALID_KERNELS, NORMALS_KERNELS
from .semantics import SEMANTIC_VECTOR_KERNELS
from .stability import PERCENTILES_KERNELS, STABILITY_KERNELS

KERNEL_TWINS = {twin.name: twin for twin in (
    PERCENTILES_KERNELS, STABILITY_KERNELS, NORMALS_KERNELS, NORMAL_VALID_KERNELS, SEMANTIC_VECTOR_KERNELS)}
