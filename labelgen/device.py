"""resolve_device: the one place a device name from the command line becomes a concrete torch device.
Library code never picks a device on its own; `labelgen run` and `labelgen train` resolve theirs here."""
from __future__ import annotations

from .errors import ConfigError


def resolve_device(name: str, rank: int = 0) -> str:
    """'auto' -> 'cuda' when a GPU is visible, else 'cpu'; 'cuda' without a GPU is a ConfigError.
    On a multi-GPU machine plain 'cuda' becomes cuda:k with k = rank modulo the GPU count (one GPU per
    dask worker rank); 'cuda:N' and 'cpu' pass as given."""
    import torch

    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"--device {name} asked for, but torch sees no CUDA device (no CUDA GPU on this machine)",
                          hint="use --device auto or cpu, or run on a GPU node")
    if name == "cuda" and torch.cuda.device_count() > 1:
        return f"cuda:{rank % torch.cuda.device_count()}"
    return name
