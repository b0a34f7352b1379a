"""KernelTwin: one label computation with two kernels that must agree (tests/ops/test_twins.py checks every
registered pair): `cpu` takes and returns numpy arrays (numba passes, OpenCV), `torch` takes and returns
tensors on their own device (the GPU path). Calling a twin picks the kernel by its first argument's type."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .tensors import is_tensor


@dataclass(frozen=True)
class KernelTwin:
    name: str
    cpu: Callable
    torch: Callable

    def __call__(self, *args, **kwargs):
        kernel = self.torch if is_tensor(args[0]) else self.cpu  # no tensor exists before torch is imported
        return kernel(*args, **kwargs)
