"""Where shard tasks run: an embedded local dask cluster, an existing scheduler, or SLURM via dask-jobqueue."""
from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import re

from ..device import resolve_device
from ..errors import ConfigError
from ..structured import read_yaml
from .engine_section import ClusterConfig, EngineConfig

log = logging.getLogger("labelgen.engine")
GPU_RESOURCE = "GPU"
PROCESSES_PER_JOB_ENV = "LABELGEN_WORKER_PROCESSES"   # exported by labelgen's SLURM job script


def worker_device(name: str, worker_name: str | None = None) -> str:
    """resolve_device on a dask worker: plain 'cuda' on a multi-GPU node becomes cuda:<worker rank>.
    worker_name: the worker's dask name, where get_worker() does not know it (outside a task)."""
    return resolve_device(name, _worker_rank(worker_name))


def _worker_rank(worker_name: str | None = None) -> int:
    """This worker process's index among the dask workers sharing its GPUs: LocalCluster names workers 0..N-1;
    a dask-jobqueue job of N > 1 processes names them JOB-0..JOB-(N-1) (`dask worker --nworkers N` appends the
    index), and a job of one process is rank 0 whatever its job number (the job script exports
    PROCESSES_PER_JOB_ENV). 0 outside a worker."""
    if os.environ.get(PROCESSES_PER_JOB_ENV) == "1":
        return 0
    if worker_name is None:
        try:
            from distributed import get_worker

            worker_name = str(get_worker().name)
        except ValueError:  # not running on a dask worker
            return 0
    digits = re.search(r"(\d+)$", worker_name)
    return int(digits.group(1)) if digits else 0


def wants_gpu(engine: EngineConfig, device: str) -> bool:
    """Whether shard tasks must go to workers declaring the GPU resource."""
    if device.startswith("cuda"):
        return True
    return device == "auto" and engine.cluster.kind == "slurm" and engine.cluster.gpus_per_job > 0


def _seconds(walltime: str) -> int:
    """SLURM [D-]HH:MM:SS (or MM:SS) -> seconds."""
    days, _, clock = walltime.rpartition("-")
    parts = [int(p) for p in clock.split(":")]
    while len(parts) < 3:
        parts.insert(0, 0)
    return int(days or 0) * 86400 + parts[0] * 3600 + parts[1] * 60 + parts[2]


def import_cluster_backend(engine: EngineConfig) -> None:
    """Import dask_jobqueue now, in the calling (main) thread, for a SLURM run: it installs a SIGINT handler at
    import, which fails in any other thread (the workers start in a helper thread) and would replace the run's
    own. Its handlers are put back as they were."""
    if engine.cluster.kind != "slurm":
        return
    from .interrupts import keeping_signal_handlers

    with keeping_signal_handlers():
        try:
            import dask_jobqueue  # noqa: F401
        except ImportError:
            raise ConfigError("--cluster slurm needs dask-jobqueue", hint="pip install 'labelgen[cluster]'") from None


SBATCH_CHECK_S = 30   # sbatch retries an unreachable controller for 60 s before it gives up
SCHEDULER_CONNECT_S = 30   # how long a run waits for an external dask scheduler to answer


def startup_wait(engine: EngineConfig) -> str | None:
    """What the run's start waits on that may not be there, and for how long (the CLI says it at once: an
    absent scheduler or controller is otherwise seconds of silence); None for an embedded cluster."""
    if engine.scheduler.startswith("tcp://"):
        return (f"connecting to the dask scheduler at {engine.scheduler} (waits up to {SCHEDULER_CONNECT_S} s for "
                "it to answer)")
    if engine.cluster.kind == "slurm":
        return (f"asking the SLURM controller to accept the worker job (`sbatch --test-only`, up to {SBATCH_CHECK_S} "
                "s), then waiting for the first job to start (as long as the queue holds it; Ctrl-C cancels)")
    return None


def slurm_keywords(cluster: ClusterConfig, *, gpu: bool) -> dict:
    """The SLURMCluster keywords of the config, the cluster YAML (--cluster-config) winning over them."""
    kwargs = {"cores": cluster.cores, "processes": cluster.processes, "memory": cluster.memory,
              "walltime": cluster.walltime}
    for key in ("queue", "account", "local_directory"):
        if getattr(cluster, key):
            kwargs[key] = getattr(cluster, key)
    extra = read_yaml(cluster.config_file) if cluster.config_file else {}
    directives = list(cluster.job_extra_directives) + list(extra.pop("job_extra_directives", []))
    extra_args = list(extra.pop("worker_extra_args", []))
    prologue = list(extra.pop("job_script_prologue", []))
    kwargs.update(extra)
    lifetime = cluster.lifetime or f"{int(_seconds(kwargs['walltime']) * 0.9)}s"
    extra_args += ["--lifetime", lifetime]
    if cluster.lifetime_stagger:
        extra_args += ["--lifetime-stagger", cluster.lifetime_stagger]
    if cluster.gpus_per_job:
        directives.append(f"--gres=gpu:{cluster.gpus_per_job}")
    if gpu or cluster.gpus_per_job:
        extra_args += ["--resources", f"{GPU_RESOURCE}=1"]
    # the job's worker processes share CUDA_VISIBLE_DEVICES; each takes the GPU of its rank (worker_device)
    prologue.append(f"export {PROCESSES_PER_JOB_ENV}={kwargs['processes']}")
    kwargs.update(job_extra_directives=directives, worker_extra_args=extra_args, job_script_prologue=prologue)
    return kwargs


def describe_slurm_jobs(cluster: ClusterConfig, *, gpu: bool) -> str:
    """What the run's first line says about its SLURM jobs: how many, and each one's resources."""
    kwargs = slurm_keywords(cluster, gpu=gpu)
    cores, processes, gpus = int(kwargs["cores"]), int(kwargs["processes"]), cluster.gpus_per_job
    return (f"slurm jobs ({cluster.minimum_jobs} to {cluster.maximum_jobs}; each {cores} core{'s' * (cores != 1)}, "
            f"{kwargs['memory']}, {gpus} GPU{'s' * (gpus != 1)}, {processes} worker process{'es' * (processes != 1)}"
            f", walltime {kwargs['walltime']})")


def check_slurm_job(job_script: str, cluster: ClusterConfig) -> None:
    """`sbatch --test-only` of the run's worker job script: a controller that does not answer, or a partition,
    account or resource request it refuses, is one ConfigError now, not jobs that never start (dask-jobqueue
    only logs a failed submission and tries again)."""
    import shutil
    import subprocess
    import tempfile

    if shutil.which("sbatch") is None:
        raise ConfigError("--cluster slurm: sbatch is not on this machine's PATH",
                          hint="run labelgen on a SLURM login node (or load SLURM's environment module first)")
    with tempfile.NamedTemporaryFile("w", suffix=".sh", prefix="labelgen-job-") as script:
        script.write(job_script)
        script.flush()
        try:
            done = subprocess.run(["sbatch", "--test-only", script.name], check=False, capture_output=True,
                                  text=True, timeout=SBATCH_CHECK_S)
        except subprocess.TimeoutExpired:
            raise ConfigError(f"`sbatch --test-only` of the worker job did not answer in {SBATCH_CHECK_S} s",
                              hint="check that this machine reaches the SLURM controller: `scontrol ping`") from None
    if done.returncode != 0:
        errors = [line.strip() for line in done.stderr.splitlines() if line.strip()]
        asked = ", ".join(f"{key} {getattr(cluster, key)}" for key in ("queue", "account", "cores", "memory", "walltime")
                          if getattr(cluster, key))
        raise ConfigError(f"SLURM refuses the run's worker job ({asked}): {errors[-1] if errors else done.returncode}",
                          hint="check engine.cluster.* (queue, account, cores, memory, walltime) and --cluster-config "
                               "against `sinfo`; `scontrol ping` checks the controller")


def slurm_cluster(cluster: ClusterConfig, *, gpu: bool):
    """A dask_jobqueue.SLURMCluster from the config (not yet scaled). One dask worker per GPU: set
    processes = gpus_per_job so each worker process owns one device."""
    try:
        from dask_jobqueue import SLURMCluster
    except ImportError:
        raise ConfigError("--cluster slurm needs dask-jobqueue", hint="pip install 'labelgen[cluster]'") from None
    try:
        return SLURMCluster(**slurm_keywords(cluster, gpu=gpu))
    except TypeError as err:
        raise ConfigError(f"bad SLURMCluster setting: {err}", path=cluster.config_file) from None


@contextlib.contextmanager
def open_client(engine: EngineConfig, *, gpu: bool):
    """A dask.distributed Client for the configured scheduler; closes what it started."""
    from distributed import Client

    if engine.scheduler.startswith("tcp://"):
        try:
            client = Client(engine.scheduler, timeout=f"{SCHEDULER_CONNECT_S}s")
        except OSError as err:
            raise ConfigError(f"cannot reach the dask scheduler at {engine.scheduler}: {err}",
                              hint="start it with `dask scheduler` and workers with `dask worker ADDRESS`, on a GPU "
                                   "node `dask worker ADDRESS --resources GPU=1`") from None
        with client:
            yield client
        return
    import dask

    # a worker that dies mid-task makes the scheduler resubmit the task elsewhere, up to this many times
    # (in-process schedulers only; an external scheduler keeps its own setting)
    settings = {"distributed.scheduler.allowed-failures": engine.retries}
    if _forks_workers(engine):
        prestart_workers(engine)  # a no-op when the caller started it earlier
        settings["distributed.worker.multiprocessing-method"] = "forkserver"
    with dask.config.set(settings):
        cluster = _start_cluster(engine, gpu)
    with cluster, Client(cluster) as client:
        yield client


def _forks_workers(engine: EngineConfig) -> bool:
    return (engine.scheduler == "processes" and not engine.cluster.kind
            and "forkserver" in multiprocessing.get_all_start_methods())


def prestart_workers(engine: EngineConfig) -> None:
    """Start the fork server that local worker processes are forked from, with the shard task's modules and
    kernels preloaded (engine/worker_preload.py): its imports then overlap the caller's own work,
    and are paid once rather than once per worker. Only for the embedded cluster of worker processes; a
    worker that dies is restarted the dask default way (spawned). Safe to call again."""
    if not _forks_workers(engine):
        return
    import multiprocessing.forkserver

    multiprocessing.get_context("forkserver").set_forkserver_preload(["labelgen.engine.worker_preload"])
    multiprocessing.forkserver.ensure_running()


def _start_cluster(engine: EngineConfig, gpu: bool):
    from distributed import LocalCluster

    if engine.cluster.kind == "slurm":
        cluster = slurm_cluster(engine.cluster, gpu=gpu)
        log.info("SLURM job script:\n%s", cluster.job_script())
        try:
            check_slurm_job(cluster.job_script(), engine.cluster)
        except ConfigError:
            cluster.close()
            raise
        cluster.adapt(minimum_jobs=engine.cluster.minimum_jobs, maximum_jobs=engine.cluster.maximum_jobs)
    else:
        threads = engine.scheduler == "threads"
        cluster = LocalCluster(n_workers=1 if threads else engine.workers,
                               threads_per_worker=engine.workers if threads else 1, processes=not threads,
                               dashboard_address=None, resources={GPU_RESOURCE: 1} if gpu else None,
                               silence_logs=logging.WARNING,
                               # no dashboard, and the scheduler's bare HTTP server on any free port (by
                               # default it tries 8787 and warns when another cluster holds it)
                               scheduler_kwargs={"dashboard_address": ":0"})
    return cluster
