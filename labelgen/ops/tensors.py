"""Telling tensors from arrays without importing torch: a CPU run of the label ops never loads it (torch's
import is the largest part of a process's start-up), and no tensor can exist before torch is imported."""
from __future__ import annotations

import sys


def is_tensor(x) -> bool:
    """isinstance(x, torch.Tensor), False without importing torch when it is not loaded."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(x, torch.Tensor)
