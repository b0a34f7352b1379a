"""Imported once by the fork server that local worker processes are forked from
(executors/local.py: EmbeddedCluster.prestart_workers): each worker then starts with dask, the shard task's
modules and its numba kernels loaded, instead of spending CPU on importing and loading them itself. OpenCV is
set to one thread before any of its calls: a forked child must not inherit a thread pool (shard tasks use one
thread each anyway)."""
from .startup import loading_for_good

# frozen, what is loaded here is never walked by a collection: not a worker's (which shares these pages
# copy-on-write with the server) nor the server's at its exit (during which it kept the run's output pipe open
# after the command had finished); and the workers' start, which waits for this module, is sooner without
# collections
with loading_for_good():
    from .interrupts import ignore_terminal_interrupts

    ignore_terminal_interrupts()  # inherited by every worker forked from here: the run stops them itself

    import cv2

    cv2.setNumThreads(1)

    import distributed  # noqa: F401  (what every worker imports first)

    from .worker_setup import warm_up

    warm_up()
