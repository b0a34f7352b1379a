"""Process start-up helpers for `labelgen run` and its worker fork server."""
from __future__ import annotations

import contextlib
import gc

# the modules of the numba kernels worker_setup.warm_up compiles (without and with the keypoint stage)
KERNEL_MODULES = ("labelgen.ops.cpu_kernels", "labelgen.shards.encoding", "labelgen.engine.stats")
KEYPOINT_KERNEL_MODULES = ("labelgen.ops.keypoint_kernels",)


@contextlib.contextmanager
def loading_for_good():
    """For a block of imports whose modules stay for the process's life: no cyclic garbage collection inside
    it (imports make many long-lived objects and no garbage, so the collections they would trigger find
    nothing), then everything alive is frozen (gc.freeze): no later collection
    walks it again, the interpreter's last one at exit included. Collection is as it was after the block;
    nothing is frozen when it raises."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
        gc.freeze()
    finally:
        if enabled:
            gc.enable()


def uncached_kernel_modules(module_names) -> list[str]:
    """Those of the named modules of numba kernels (cache=True) none of whose kernels numba's on-disk cache
    holds for the module's current source: their first call compiles them (the first run on a machine, or
    after an upgrade). Reads the cache's index files only; compiles and loads nothing."""
    import importlib

    from numba.core.registry import CPUDispatcher

    cold = []
    for name in module_names:
        kernels = [value for value in vars(importlib.import_module(name)).values()
                   if isinstance(value, CPUDispatcher) and value._cache is not None]
        if kernels and not any(_cached(kernel) for kernel in kernels):
            cold.append(name)
    return cold


def _cached(kernel) -> bool:
    """Whether numba's cache index of a kernel lists a compiled version (an index whose source stamp no
    longer matches the module's file reads as empty)."""
    load_index = getattr(getattr(kernel._cache, "_cache_file", None), "_load_index", None)
    return load_index is None or bool(load_index())  # numba's layout unknown: say nothing rather than wrongly
