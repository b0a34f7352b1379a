"""Imported once by the fork server that local worker processes are forked from (scheduler.prestart_workers):
each worker then starts with dask, the shard task's modules and its numba kernels loaded, instead of
spending about 1.5 s of CPU importing and loading them itself. OpenCV is set to one thread before any of
its calls: a forked child must not inherit a thread pool (shard tasks use one thread each anyway)."""
import gc

# the imports below make some 10^6 objects and no garbage: the collections they would trigger cost ~0.1 s
# of the workers' start, which waits for this module
gc.disable()
try:
    import cv2

    cv2.setNumThreads(1)

    import distributed  # noqa: F401  (what every worker imports first)

    from .stages.pack import warm_up

    warm_up()
    # what is loaded now stays for the process's life: no collection walks it again, neither a worker's
    # (which shares these pages copy-on-write with the server) nor the server's at its exit (~0.2 s, during
    # which it kept the run's output pipe open after the command had finished)
    gc.freeze()
finally:
    gc.enable()  # also when an import fails: the fork server then goes on without it (multiprocessing's rule)
