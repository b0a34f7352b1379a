"""SLURM through dask-jobqueue (engine.cluster.kind slurm): worker jobs the run submits, adapts between
engine.cluster.minimum_jobs and maximum_jobs, and cancels at its end. Their logs go to OUT/logs/slurm/
(log_directory in the cluster YAML moves them)."""
from __future__ import annotations

import logging
from pathlib import Path

from ...errors import ConfigError
from ...files.writing import writing_into
from ...output_layout import SLURM_LOGS_DIR
from ...structured import read_yaml
from ..engine_section import ClusterConfig
from ..worker_device import GPU_RESOURCE, PROCESSES_PER_JOB_ENV
from .base import Executor, in_process_scheduler

log = logging.getLogger("labelgen.engine")
SBATCH_CHECK_S = 30   # sbatch retries an unreachable controller for 60 s before it gives up
LOGS_DIR = Path(SLURM_LOGS_DIR)
LOG_DIRECTORY_KEY = "log_directory"


class SlurmJobs(Executor):
    """Worker jobs of engine.cluster's size, with the scheduler in this process."""

    @property
    def cluster(self) -> ClusterConfig:
        return self.engine.cluster

    def describe(self) -> str:
        """The jobs: how many, and each one's resources."""
        kwargs, cluster = self.keywords(), self.cluster
        cores, processes, gpus = int(kwargs["cores"]), int(kwargs["processes"]), cluster.gpus_per_job
        return (f"slurm jobs ({cluster.minimum_jobs} to {cluster.maximum_jobs}; each {cores} core{'s' * (cores != 1)}"
                f", {kwargs['memory']}, {gpus} GPU{'s' * (gpus != 1)}, {processes} worker process"
                f"{'es' * (processes != 1)}, walltime {kwargs['walltime']})")

    def slots(self, client) -> int:
        """The largest size (maximum_jobs x cores), whatever is up at submission: the same command splits shards
        the same way, and so writes the same shard bytes."""
        return self.cluster.maximum_jobs * self.cluster.cores

    def gpu_tasks(self) -> bool:
        """Also device auto on GPU jobs (gpus_per_job > 0): the device resolves on the job's node."""
        return super().gpu_tasks() or (self.engine.device == "auto" and self.cluster.gpus_per_job > 0)

    def startup_wait(self) -> str:
        return (f"asking the SLURM controller to accept the worker job (`sbatch --test-only`, up to {SBATCH_CHECK_S} "
                "s), then waiting for the first job to start (as long as the queue holds it; Ctrl-C cancels)")

    def import_backend(self) -> None:
        """Import dask_jobqueue now, in the calling (main) thread: it installs a SIGINT handler at import, which
        fails in any other thread (the workers start in a helper thread) and would replace the run's own. Its
        handlers are put back as they were."""
        from ..interrupts import keeping_signal_handlers

        with keeping_signal_handlers():
            _jobqueue()

    def keywords(self) -> dict:
        """The SLURMCluster keywords of the config, the cluster YAML (--cluster-config) winning over them."""
        cluster = self.cluster
        kwargs = {"cores": cluster.cores, "processes": cluster.processes, "memory": cluster.memory,
                  "walltime": cluster.walltime, LOG_DIRECTORY_KEY: str(self.out_dir / LOGS_DIR)}
        for key in ("queue", "account", "local_directory"):
            if getattr(cluster, key):
                kwargs[key] = getattr(cluster, key)
        extra = read_yaml(cluster.config_file) if cluster.config_file else {}
        if LOG_DIRECTORY_KEY in extra:
            extra[LOG_DIRECTORY_KEY] = _log_directory(extra[LOG_DIRECTORY_KEY], cluster.config_file)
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
        if self.gpu_tasks() or cluster.gpus_per_job:
            extra_args += ["--resources", f"{GPU_RESOURCE}=1"]
        # the job's worker processes share CUDA_VISIBLE_DEVICES; each takes the GPU of its rank (worker_device)
        prologue.append(f"export {PROCESSES_PER_JOB_ENV}={kwargs['processes']}")
        kwargs.update(job_extra_directives=directives, worker_extra_args=extra_args, job_script_prologue=prologue)
        return kwargs

    def new_cluster(self):
        """A dask_jobqueue.SLURMCluster from the config (not yet scaled), its log folder made. One dask worker
        per GPU: set processes = gpus_per_job so each worker process owns one device."""
        kwargs = self.keywords()
        self._make_log_folder(Path(kwargs[LOG_DIRECTORY_KEY]))
        try:
            return _jobqueue().SLURMCluster(**kwargs)
        except TypeError as err:
            raise ConfigError(f"bad SLURMCluster setting: {err}", path=self.cluster.config_file) from None

    def _make_log_folder(self, folder: Path) -> None:
        """Made here, not by dask-jobqueue: a folder that cannot be made, or a file there, is one error now
        rather than jobs that fail to open their logs."""
        option = "--out" if folder == self.out_dir / LOGS_DIR else f"{LOG_DIRECTORY_KEY} in --cluster-config"
        with writing_into(folder, "creating it", option=option,
                          what="the SLURM jobs' log folder"):
            folder.mkdir(parents=True, exist_ok=True)

    def open_client(self):
        return in_process_scheduler(self.engine, self._start_jobs)

    def _start_jobs(self):
        cluster = self.new_cluster()
        log.info("SLURM job script:\n%s", cluster.job_script())
        try:
            check_job(cluster.job_script(), self.cluster)
        except ConfigError:
            cluster.close()
            raise
        cluster.adapt(minimum_jobs=self.cluster.minimum_jobs, maximum_jobs=self.cluster.maximum_jobs)
        return cluster


def _jobqueue():
    try:
        import dask_jobqueue
    except ImportError:
        raise ConfigError("--cluster slurm needs dask-jobqueue", hint="pip install 'labelgen[cluster]'") from None
    return dask_jobqueue


def _log_directory(value, config_file) -> str:
    """The cluster YAML's log_directory as an absolute path (a relative one is under the working directory,
    where sbatch starts the jobs)."""
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"{LOG_DIRECTORY_KEY} must be a folder path, not {value!r}", path=config_file,
                          hint=f"set {LOG_DIRECTORY_KEY}: DIR, or drop it for OUT/{LOGS_DIR.as_posix()}")
    return str(Path(value).absolute())


def _seconds(walltime: str) -> int:
    """SLURM [D-]HH:MM:SS (or MM:SS) -> seconds."""
    days, _, clock = walltime.rpartition("-")
    parts = [int(p) for p in clock.split(":")]
    while len(parts) < 3:
        parts.insert(0, 0)
    return int(days or 0) * 86400 + parts[0] * 3600 + parts[1] * 60 + parts[2]


def check_job(job_script: str, cluster: ClusterConfig) -> None:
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
