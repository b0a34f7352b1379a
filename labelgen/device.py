"""resolve_device: the one place a device name from the command line becomes a concrete torch device.
Library code never picks a device on its own; `labelgen run` and `labelgen train` resolve theirs here."""
from __future__ import annotations

import re
import sys
from pathlib import Path

from .errors import ConfigError

# device files of the kernel drivers torch.cuda can use: NVIDIA, AMD ROCm, WSL2's GPU paravirtualisation
_GPU_DRIVER_FILES = ("/proc/driver/nvidia/version", "/dev/nvidiactl", "/dev/kfd", "/dev/dxg")
_DEVICE_NAME = re.compile(r"auto|cpu|cuda(:\d+)?")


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
    dask worker rank); 'cuda:N' and 'cpu' pass as given. Any other name, or a cuda:N past the GPUs there are,
    is a ConfigError (torch's own errors for them are tracebacks)."""
    if not _DEVICE_NAME.fullmatch(name):
        raise ConfigError(f"--device {name!r} is not a device", hint="use --device auto, cpu, cuda or cuda:N",
                          kind="bad_value")
    if name == "auto":
        name = "cuda" if _cuda_available() else "cpu"
    if name.startswith("cuda") and not _cuda_available():
        raise ConfigError(f"--device {name} asked for, but torch sees no CUDA device (no CUDA GPU on this machine)",
                          hint="use --device auto or cpu, or run on a GPU node")
    if name.startswith("cuda"):
        import torch

        count = torch.cuda.device_count()
        if name == "cuda":
            return f"cuda:{rank % count}" if count > 1 else name
        if int(name[5:]) >= count:
            raise ConfigError(f"--device {name} asked for, but torch sees {count} CUDA device(s)",
                              hint=f"use cuda:0 to cuda:{count - 1}, or plain cuda", kind="bad_value")
    return name
