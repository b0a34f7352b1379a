"""Per-image CPU kernels return lists of maps; batch them without a copy for the common B = 1."""
from __future__ import annotations

import numpy as np


def stack_maps(maps: list[np.ndarray]) -> np.ndarray:
    """(B, ...) from B same-shape arrays; a view for one array (no copy of a full map)."""
    return maps[0][None] if len(maps) == 1 else np.stack(maps)
