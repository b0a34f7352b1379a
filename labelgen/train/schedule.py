"""Learning-rate schedule: a function of the step alone, so a resumed run (even with more steps) continues it."""
from __future__ import annotations

import math
from collections.abc import Callable

from .train_recipe import OptimConfig


def lr_factor(optim: OptimConfig, total_steps: int) -> Callable[[int], float]:
    """Multiplier of optim.lr at step s (0-based, the step about to be taken) of a `total_steps` run: a linear
    warmup from 1/(warmup+1) to 1 over optim.warmup_steps, then `linear` or `cosine` decay to
    optim.final_lr_factor at the last step, or `step`: x optim.step_gamma every optim.step_every steps."""
    warmup, final = optim.warmup_steps, optim.final_lr_factor
    span = max(total_steps - warmup, 1)

    def decay(s: int) -> float:
        progress = min(s, span) / span
        if optim.schedule == "linear":
            return 1.0 - (1.0 - final) * progress
        if optim.schedule == "cosine":
            return final + (1.0 - final) * 0.5 * (1.0 + math.cos(math.pi * progress))
        return optim.step_gamma ** (s // optim.step_every)

    return lambda step: (step + 1) / (warmup + 1) if step < warmup else decay(step - warmup)
