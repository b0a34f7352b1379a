"""Imported once by the fork server that local worker processes are forked from (scheduler.prestart_workers):
each worker then starts with dask, the shard task's modules and its numba kernels loaded, instead of
spending about 1.5 s of CPU importing and loading them itself. OpenCV is set to one thread before any of
its calls: a forked child must not inherit a thread pool (shard tasks use one thread each anyway)."""
import cv2

cv2.setNumThreads(1)

import distributed  # noqa: F401  (what every worker imports first)

from .stages.pack import warm_up

warm_up()
