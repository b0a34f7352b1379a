"""Every kernel twin of the label ops, by name: tests/ops/test_twins.py proves each pair agrees."""
from __future__ import annotations

from .normals import NORMAL_VALID, NORMALS
from .semantics import SEMANTIC_VECTOR
from .stability import PERCENTILES, STABILITY

KERNEL_TWINS = {twin.name: twin for twin in (PERCENTILES, STABILITY, NORMALS, NORMAL_VALID, SEMANTIC_VECTOR)}
