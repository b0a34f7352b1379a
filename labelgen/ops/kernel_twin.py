"""KernelTwin: one label computation with two kernels that must agree (tests/ops/test_twins.py checks every
registered pair): `cpu` takes and returns numpy arrays (numba passes, OpenCV), `torch` takes and returns
tensors on their own device (the GPU path). Calling a twin picks the kernel by its first argument's type."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class KernelTwin:
    name: str
    cpu: Callable
    torch: Callable

    def __call__(self, *args, **kwargs):
        kernel = self.torch if isinstance(args[0], torch.Tensor) else self.cpu
        return kernel(*args, **kwargs)
