"""Data-parallel training across processes (torch.distributed): who this process is (torchrun's RANK /
WORLD_SIZE / LOCAL_RANK, or srun's SLURM_PROCID / SLURM_NTASKS / SLURM_LOCALID with MASTER_ADDR taken from the
step's node list), the process group (NCCL on CUDA, gloo on CPU), the few collectives the trainer needs, and a
heartbeat per rank through the rendezvous store, so that a rank that dies is named by the ranks that survive."""
from __future__ import annotations

import datetime
import os
import re
import threading
import time
from dataclasses import dataclass, field

import torch

from ..errors import ConfigError, LabelgenError

DEFAULT_PORT = 29500
BEAT_S = 0.5            # heartbeat period of every rank
STALLED_S = 3.0         # a rank whose heartbeat has not moved for this long is gone
TIMEOUT_S = 1800        # a collective waits this long (rank 0 validating, checkpointing) before failing


class RankLost(LabelgenError):
    """Another rank of a data-parallel run stopped (killed, failed, or its node lost): the job stops."""


@dataclass(frozen=True)
class Placement:
    """Where this process sits in a data-parallel job, read from the environment before any process group
    exists. size 1: a plain single-process run."""

    rank: int = 0
    size: int = 1
    local_rank: int = 0
    address: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    launcher: str = "none"      # torchrun | srun | none
    attempt: int = 0            # torchrun's restart count: the store outlives a restart, the keys must not

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def first_host(nodelist: str) -> str:
    """The first host of a SLURM node list: 'gpu[003-004,9],cpu1' -> 'gpu003', 'a,b' -> 'a'."""
    match = re.match(r"([^,\[]+)(?:\[([^\]]+)\])?", nodelist.strip())
    if match is None:
        raise ConfigError(f"cannot read the SLURM node list {nodelist!r}",
                          hint="export MASTER_ADDR=<first node's host name> before srun", kind="bad_value")
    prefix, ranges = match.groups()
    return prefix + (ranges.split(",")[0].split("-")[0] if ranges else "")


def _int_env(env, name: str) -> int:
    try:
        return int(env[name])
    except ValueError:
        raise ConfigError(f"${name}={env[name]!r} is not an integer", kind="bad_value") from None


def placement_from(env=None) -> Placement:
    """torchrun's variables when set, else srun's (inside a job step: SLURM_STEP_ID is set, so a batch script
    that runs labelgen without srun stays one process), else a single process. MASTER_ADDR / MASTER_PORT
    override the address and port; under srun the default address is the step's first node and the port
    29500 + SLURM_JOB_ID % 10000 (two jobs sharing a node do not collide)."""
    env = os.environ if env is None else env
    if "RANK" in env and "WORLD_SIZE" in env:
        rank, size = _int_env(env, "RANK"), _int_env(env, "WORLD_SIZE")
        local, launcher = _int_env(env, "LOCAL_RANK") if "LOCAL_RANK" in env else 0, "torchrun"
        address, port = env.get("MASTER_ADDR", "127.0.0.1"), DEFAULT_PORT
        attempt = _int_env(env, "TORCHELASTIC_RESTART_COUNT") if "TORCHELASTIC_RESTART_COUNT" in env else 0
    elif "SLURM_PROCID" in env and "SLURM_STEP_ID" in env and "SLURM_NTASKS" in env:
        rank, size, launcher, attempt = _int_env(env, "SLURM_PROCID"), _int_env(env, "SLURM_NTASKS"), "srun", 0
        local = _int_env(env, "SLURM_LOCALID") if "SLURM_LOCALID" in env else 0
        nodes = env.get("SLURM_STEP_NODELIST") or env.get("SLURM_JOB_NODELIST", "127.0.0.1")
        address = env.get("MASTER_ADDR") or first_host(nodes)
        port = DEFAULT_PORT + _int_env(env, "SLURM_JOB_ID") % 10000 if "SLURM_JOB_ID" in env else DEFAULT_PORT
    else:
        return Placement()
    if "MASTER_PORT" in env:
        port = _int_env(env, "MASTER_PORT")
    if not 0 <= rank < size:
        raise ConfigError(f"rank {rank} is outside a world of {size} processes ({launcher}'s variables)",
                          kind="bad_value")
    return Placement(rank, size, local, address, port, launcher, attempt)


@dataclass
class World:
    """The process group of a data-parallel run (size 1: none; every collective is then a no-op)."""

    placement: Placement = field(default_factory=Placement)
    # where its collectives' tensors live (NCCL: the rank's GPU)
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    _heart: _Heartbeat | None = None

    rank = property(lambda self: self.placement.rank)
    size = property(lambda self: self.placement.size)
    is_main = property(lambda self: self.placement.is_main)

    def mean(self, values: torch.Tensor) -> torch.Tensor:
        """The element-wise mean of `values` over the ranks (in place, on their device)."""
        if self.size > 1:
            torch.distributed.all_reduce(values)
            values /= self.size
        return values

    def max(self, value: int) -> int:
        """The largest of every rank's `value` (a host sync)."""
        if self.size == 1:
            return value
        tensor = torch.tensor([value], dtype=torch.int64, device=self.device)
        torch.distributed.all_reduce(tensor, op=torch.distributed.ReduceOp.MAX)
        return int(tensor.item())

    def lost_ranks(self) -> list[int] | None:
        """The ranks whose heartbeat stopped, or None when the store itself is gone (its host died)."""
        return self._heart.stalled() if self._heart is not None else []

    def close(self) -> None:
        if self._heart is not None:
            self._heart.stop()
        if self.size > 1 and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


class _Heartbeat:
    """A daemon thread adding 1 to the store key beat/RANK every BEAT_S; stalled() compares every rank's
    count over STALLED_S. Its own store client: the main thread may be blocked inside one."""

    def __init__(self, placement: Placement):
        self.placement, self.stopped = placement, threading.Event()
        self.store = _client(placement)
        self.prefix = f"labelgen/{placement.attempt}/beat/"
        self.store.add(self.prefix + str(placement.rank), 1)
        self.thread = threading.Thread(target=self._beat, name="labelgen-heartbeat", daemon=True)
        self.thread.start()

    def _beat(self) -> None:
        while not self.stopped.wait(BEAT_S):
            try:
                self.store.add(self.prefix + str(self.placement.rank), 1)
            except (RuntimeError, OSError):   # the store's host is gone: stalled() says so to the main thread
                return

    def _counts(self) -> list[int]:
        return [self.store.add(self.prefix + str(rank), 0) for rank in range(self.placement.size)]

    def stalled(self) -> list[int] | None:
        try:
            before = self._counts()
            time.sleep(STALLED_S)
            after = self._counts()
        except (RuntimeError, OSError):
            return None
        return [rank for rank, (a, b) in enumerate(zip(before, after)) if a == b and rank != self.placement.rank]

    def stop(self) -> None:
        self.stopped.set()


def _client(placement: Placement, *, host_it: bool = False) -> torch.distributed.TCPStore:
    try:
        return torch.distributed.TCPStore(placement.address, placement.port, placement.size, is_master=host_it,
                                          timeout=datetime.timedelta(seconds=120), wait_for_workers=False)
    except (RuntimeError, OSError) as err:
        raise ConfigError(f"rank {placement.rank} cannot reach the rendezvous store at {placement.address}:"
                          f"{placement.port} ({placement.launcher}): {err}",
                          hint="check MASTER_ADDR / MASTER_PORT (reachable from every node, port free)",
                          kind="no_rendezvous") from None


def check_sync_bn(config, device: torch.device) -> None:
    """model.sync_bn on a device SyncBatchNorm runs on (CUDA), else ConfigError naming the device."""
    if config.model.sync_bn and device.type != "cuda":
        raise ConfigError(f"model.sync_bn needs CUDA devices: torch's SyncBatchNorm does not run on {device.type}",
                          hint="train with model.sync_bn=false (BatchNorm per rank) on the CPU", kind="bad_value")


def join(placement: Placement, device: torch.device) -> World:
    """Join the process group: NCCL on CUDA, gloo on CPU, over a TCP store on placement.address:port (hosted
    by torchrun's agent, else by rank 0). A single process joins nothing."""
    if placement.size == 1:
        return World(placement)
    backend = "nccl" if device.type == "cuda" else "gloo"
    # torchrun's agent hosts the store (TORCHELASTIC_USE_AGENT_STORE); under srun rank 0 does
    host_it = placement.is_main and os.environ.get("TORCHELASTIC_USE_AGENT_STORE") != "True"
    store = torch.distributed.PrefixStore(f"labelgen/{placement.attempt}/pg", _client(placement, host_it=host_it))
    if device.type == "cuda":
        torch.cuda.set_device(device)
    torch.distributed.init_process_group(backend, store=store, rank=placement.rank, world_size=placement.size,
                                         timeout=datetime.timedelta(seconds=TIMEOUT_S))
    return World(placement, device, _Heartbeat(placement))


def raise_if_rank_lost(world: World, err: BaseException, during: str, checkpointed: int | None) -> None:
    """Raise RankLost (from err) when err is a collective (gloo, NCCL) that failed because another rank is gone;
    return otherwise. during: what this rank was doing ("step 7"); checkpointed: the step of the last checkpoint
    (0: none yet, None: not known here)."""
    if world.size == 1 or not isinstance(err, RuntimeError):
        return
    lost = world.lost_ranks()
    if lost == []:
        return
    who = ("the rendezvous store's host (rank 0 under srun, torchrun's agent under torchrun)" if lost is None
           else ", ".join(f"rank {rank}" for rank in lost))
    resume = ("--resume continues from the last checkpoint written, if any" if checkpointed is None else
              f"--resume continues from checkpoints/last.pt (step {checkpointed})" if checkpointed else
              "no checkpoint was written yet: start again without --resume")
    error = RankLost(f"{who} of {world.size} stopped (killed, failed, or its node lost) during {during}; "
                     "every rank stops", hint=resume, kind="rank_lost")
    error.lost = lost
    raise error from err
