"""Process start-up helpers for `labelgen run` and its worker fork server."""
from __future__ import annotations

import contextlib
import gc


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
