"""What a teacher's batch needs of its device: autocast on CUDA, a non-blocking host-to-device copy, and the
batch's peak GPU memory."""
from __future__ import annotations

import contextlib

AUTOCAST_DTYPES = {"fp16": "float16", "bf16": "bfloat16"}


def on_cuda(device: str) -> bool:
    return device.startswith("cuda")


def autocast(device: str, precision: str):
    """torch.autocast to fp16/bf16 on CUDA; a no-op on the CPU (which runs fp32) and for precision fp32."""
    import torch

    if on_cuda(device) and precision in AUTOCAST_DTYPES:
        return torch.autocast("cuda", dtype=getattr(torch, AUTOCAST_DTYPES[precision]))
    return contextlib.nullcontext()


def to_device(tensor, device: str):
    """The tensor on `device`; to CUDA from pinned memory without blocking, so the CPU goes on queueing the
    forward's kernels while the copy runs (they wait for it on the stream)."""
    if not on_cuda(device):
        return tensor.to(device)
    return tensor.pin_memory().to(device, non_blocking=True)


@contextlib.contextmanager
def peak_memory(device: str):
    """Yields a dict whose "mib" is, after the block, the peak GPU memory allocated during it (MiB; the whole
    process's, torch.cuda.max_memory_allocated); None on the CPU."""
    measured = {"mib": None}
    if not on_cuda(device):
        yield measured
        return
    import torch

    torch.cuda.reset_peak_memory_stats(device)
    yield measured
    measured["mib"] = torch.cuda.max_memory_allocated(device) / 2**20
