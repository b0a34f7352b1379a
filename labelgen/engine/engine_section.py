"""The recipe's engine section (where and how shard tasks run), apart from the other sections: it imports no
label stage, so `labelgen run` can read it first and start its worker processes' imports right away."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from ..errors import ConfigError
from ..structured import build, merge, parse_overrides, read_yaml

SCHEDULERS = ("threads", "processes")


@dataclass(frozen=True)
class ClusterConfig:
    """dask-jobqueue SLURMCluster settings (engine.cluster.kind: slurm)."""

    kind: Literal["slurm"] | None = None
    queue: str | None = None
    account: str | None = None
    cores: int = 8
    processes: int = 1                  # dask workers per job; 1 per GPU on GPU nodes
    memory: str = "32GB"
    walltime: str = "04:00:00"
    gpus_per_job: int = 0               # adds --gres=gpu:N and a GPU=N worker resource
    minimum_jobs: int = 1
    maximum_jobs: int = 8
    lifetime: str | None = None         # worker --lifetime; null = 90 % of walltime (retire before SLURM kills it)
    lifetime_stagger: str | None = "5m"
    job_extra_directives: list[str] = field(default_factory=list)
    local_directory: str | None = None
    config_file: str | None = None      # YAML with more SLURMCluster keywords (--cluster-config)


@dataclass(frozen=True)
class EngineConfig:
    scheduler: str = "processes"        # threads | processes | tcp://HOST:PORT
    workers: int = 2
    device: str = "auto"                # auto | cpu | cuda
    batch_size: int = 8                 # samples labelled together (GPU batches)
    retries: int = 2                    # resubmissions of a shard whose worker died
    limit: int | None = None            # first N samples only
    cluster: ClusterConfig = field(default_factory=ClusterConfig)


def peek_engine(path, overrides=(), extra: dict | None = None) -> EngineConfig | None:
    """The engine section that load_run_config(path, overrides, extra) gives (same order: defaults < recipe
    YAML < extra < --set), read without building the other sections. None when it does not build:
    load_run_config, called next, reports that problem with the recipe's path."""
    try:
        document = merge(merge(read_yaml(path) if path is not None else {}, extra or {}), parse_overrides(overrides))
        section = document.get("engine", {})
        return build(EngineConfig, section, "engine") if isinstance(section, dict) else None
    except ConfigError:
        return None
