"""The inputs of a built-in teacher's forwards prepared one ahead in a background thread, so the next
forward's preprocessing (Mask2Former's resize, rescale, normalise, pad: preprocess.py) overlaps the current
forward. Only the preparation moves: every forward's inputs are the ones it would have made itself."""
from __future__ import annotations

import contextlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from typing import Self

import numpy as np

from ..io.sample import RawSample
from .device import on_cuda
from .registry import BUILTIN_TEACHERS, ResolvedTeacher


def _key(chunk: list[RawSample]) -> tuple[int, ...]:
    return tuple(id(raw) for raw in chunk)


def stacked(chunk: list[RawSample]) -> np.ndarray:
    """The chunk's images (B, H, W, 3); one image is a view of it, not a copy (for built-ins, which only read it)."""
    return chunk[0].image[None] if len(chunk) == 1 else np.stack([raw.image for raw in chunk])


def _stream_of_this_thread(device: str):
    """A context that queues the kernels of the thread entering it on this (the calling) thread's current
    CUDA stream, so the forwards that use the prepared inputs see them complete, in stream order, whatever
    stream they run on; nullcontext on the CPU."""
    if not on_cuda(device):
        return contextlib.nullcontext
    import torch

    stream = torch.cuda.current_stream(device)
    return lambda: torch.cuda.stream(stream)


class Prefetch:
    """prepare(images (B, H, W, 3)) of each planned forward's samples, one forward ahead (at most two
    forwards' inputs exist at once: the one taken and the next). take(chunk) gives a forward's inputs: the
    prefetched ones when the chunk is the next planned; a planned chunk further on (the forwards between were
    made without the prefetch: a batch retried sample by sample) drops those between and goes on from it; a
    chunk out of the plan is prepared in the calling thread. A preparation's error is raised by take, as if
    made there; a dropped one's result or error is discarded with it (its forward prepared its own inputs)."""

    def __init__(self, prepare, plan: list[list[RawSample]], device: str = "cpu"):
        self.prepare, self.plan, self.pending = prepare, deque(plan), None
        self.planned = {_key(chunk) for chunk in plan}
        self.on_stream = _stream_of_this_thread(device)
        self.pool = ThreadPoolExecutor(1, thread_name_prefix="labelgen-teacher-prefetch")
        self._submit_next()

    @classmethod
    def of(cls, model, teacher: ResolvedTeacher, plan: list[list[RawSample]], device: str):
        """A context giving the Prefetch of a built-in teacher with prepare_inputs, else None."""
        prepare = getattr(model, "prepare_inputs", None)
        if prepare is None or teacher.config.model not in BUILTIN_TEACHERS[teacher.role] or not plan:
            return contextlib.nullcontext(None)
        return cls(prepare, plan, device)

    def _prepare_on_stream(self, images: np.ndarray):
        with self.on_stream():
            return self.prepare(images)

    def _submit_next(self) -> None:
        self.pending = None
        if self.plan:
            chunk = self.plan.popleft()
            self.planned.discard(_key(chunk))
            self.pending = (_key(chunk), self.pool.submit(self._prepare_on_stream, stacked(chunk)))

    def take(self, chunk: list[RawSample]):
        key = _key(chunk)
        if self.pending is not None and self.pending[0] != key and key in self.planned:
            self.pending[1].cancel()   # passed over, with the planned ones before this: made without it
            while _key(self.plan[0]) != key:
                self.planned.discard(_key(self.plan.popleft()))
            self._submit_next()
        if self.pending is None or self.pending[0] != key:
            return self.prepare(stacked(chunk))
        future = self.pending[1]
        self._submit_next()   # queued behind this one: the pool's one thread starts it when this one is done
        return future.result()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)
