"""resolve_device: the one place a device name from the command line becomes a concrete torch device.
Library code never picks a device on its own; `labelgen run` and `labelgen train` resolve theirs here."""
from __future__ import annotations

import sys
from pathlib import Path

from .errors import ConfigError

# device files of the kernel drivers torch.cuda can use: NVIDIA, AMD ROCm, WSL2's GPU paravirtualisation
_GPU_DRIVER_FILES = ("/proc/driver/nvidia/version", "/dev/nvidiactl", "/dev/kfd", "/dev/dxg")


def _cuda_available() -> bool:
    """torch.cuda.is_available(); on a Linux machine without any GPU driver, False without importing torch
    (its import is a large start-up cost, which a CPU run does not otherwise pay)."""
    if (sys.platform == "linux" and "torch" not in sys.modules
            and not any(Path(name).exists() for name in _GPU_DRIVER_FILES)):
        return False
    import torch

    return torch.cuda.is_available()


def resolve_device(name: str, rank: int = 0) -> str:
    """'auto' -> 'cuda' when a GPU is visible, else 'cpu'; 'cuda' without a GPU is a ConfigError.
    On a multi-GPU machine plain 'cuda' becomes cuda:k with k = rank modulo the GPU count (one GPU per
    dask worker rank); 'cuda:N' and 'cpu' pass as given."""
    if name == "auto":
        name = "cuda" if _cuda_available() else "cpu"
    if name.startswith("cuda") and not _cuda_available():
        raise ConfigError(f"--device {name} asked for, but torch sees no CUDA device (no CUDA GPU on this machine)",
                          hint="use --device auto or cpu, or run on a GPU node")
    if name == "cuda":
        import torch

        if torch.cuda.device_count() > 1:
            return f"cuda:{rank % torch.cuda.device_count()}"
    return name
