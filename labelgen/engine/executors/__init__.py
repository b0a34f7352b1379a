"""Where a run's shard tasks run, as one object: the embedded local cluster (the default), an existing dask
scheduler (tcp://...) or SLURM jobs. executor_for is the one place the engine section's scheduler and cluster
settings are told apart; base.Executor says what each executor answers."""
from __future__ import annotations

from pathlib import Path

from ..engine_section import SCHEDULERS, EngineConfig
from .base import Executor
from .external import ADDRESS_PREFIX, ExternalScheduler
from .local import EmbeddedCluster
from .slurm import SlurmJobs

__all__ = ["Executor", "executor_for", "scheduler_problem"]


def executor_for(engine: EngineConfig, out_dir) -> Executor:
    """The executor of an engine section (as scheduler_problem accepts it) for a run into out_dir."""
    out_dir = Path(out_dir).absolute()
    if engine.cluster.kind == "slurm":
        return SlurmJobs(engine, out_dir)
    if engine.scheduler.startswith(ADDRESS_PREFIX):
        return ExternalScheduler(engine, out_dir)
    return EmbeddedCluster(engine, out_dir)


def scheduler_problem(engine: EngineConfig) -> str | None:
    """What makes the engine section name no one place to run, None when it names one."""
    if not (engine.scheduler in SCHEDULERS or engine.scheduler.startswith(ADDRESS_PREFIX)):
        return "engine.scheduler must be threads, processes or tcp://HOST:PORT"
    if engine.cluster.kind and engine.scheduler.startswith(ADDRESS_PREFIX):
        return (f"engine.cluster.kind={engine.cluster.kind} starts its own dask scheduler, so engine.scheduler "
                f"(--scheduler) {engine.scheduler} would go unused")
    return None
