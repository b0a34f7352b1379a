"""The inputs of a built-in teacher's forwards prepared one ahead in a background thread, so the next
forward's preprocessing (Mask2Former's resize, rescale, normalise, pad: preprocess.py) overlaps the current
forward. Only the preparation moves: every forward's inputs are the ones it would have made itself."""
from __future__ import annotations

import contextlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..io.sample import RawSample
from .registry import BUILTIN_TEACHERS, ResolvedTeacher


def _key(chunk: list[RawSample]) -> tuple[int, ...]:
    return tuple(id(raw) for raw in chunk)


class Prefetch:
    """prepare(images (B, H, W, 3)) of each planned forward's samples, one forward ahead. take(chunk) gives a
    forward's inputs: the prefetched ones when the chunk is the next planned, else (a batch retried sample by
    sample) prepared in the calling thread. A preparation's error is raised by take, as if made there."""

    def __init__(self, prepare, plan: list[list[RawSample]]):
        self.prepare, self.plan, self.pending = prepare, deque(plan), None
        self.pool = ThreadPoolExecutor(1, thread_name_prefix="labelgen-teacher-prefetch")
        self._submit_next()

    @classmethod
    def of(cls, model, teacher: ResolvedTeacher, plan: list[list[RawSample]]):
        """A context giving the Prefetch of a built-in teacher with prepare_inputs, else None."""
        prepare = getattr(model, "prepare_inputs", None)
        if prepare is None or teacher.config.model not in BUILTIN_TEACHERS[teacher.role] or not plan:
            return contextlib.nullcontext(None)
        return cls(prepare, plan)

    def _submit_next(self) -> None:
        self.pending = None
        if self.plan:
            chunk = self.plan.popleft()
            self.pending = (_key(chunk), self.pool.submit(self.prepare, np.stack([raw.image for raw in chunk])))

    def take(self, chunk: list[RawSample]):
        if self.pending is None or self.pending[0] != _key(chunk):
            return self.prepare(np.stack([raw.image for raw in chunk]))
        future = self.pending[1]
        self._submit_next()   # queued behind this one: the pool's one thread starts it when this one is done
        return future.result()

    def __enter__(self) -> Prefetch:
        return self

    def __exit__(self, *exc) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)
