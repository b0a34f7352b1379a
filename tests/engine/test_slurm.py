import pytest

from labelgen.engine import worker_device
from labelgen.engine.engine_section import ClusterConfig, EngineConfig
from labelgen.engine.executors.slurm import SlurmJobs

pytest.importorskip("dask_jobqueue")


LOOPBACK = "scheduler_options: {host: 127.0.0.1}\n"  # the test scheduler listens on loopback only


def slurm_cluster(cluster: ClusterConfig, out_dir):
    """The SLURMCluster a run into out_dir would start (not scaled: no job is submitted)."""
    return SlurmJobs(EngineConfig(cluster=cluster), out_dir).new_cluster()


def test_slurm_job_script_has_gpu_lifetime_and_resources(tmp_path):
    extra = tmp_path / "slurm.yaml"
    extra.write_text(LOOPBACK)
    cluster = slurm_cluster(ClusterConfig(kind="slurm", queue="gpu", account="proj", cores=4, processes=1,
                                          memory="16GB", gpus_per_job=1, lifetime="1h", lifetime_stagger="2m",
                                          job_extra_directives=["--exclusive"], config_file=str(extra)), tmp_path)
    try:
        script = cluster.job_script()
    finally:
        cluster.close()
    for expected in ("#SBATCH -p gpu", "#SBATCH -A proj", "#SBATCH --gres=gpu:1", "#SBATCH --exclusive",
                     "--lifetime 1h", "--lifetime-stagger 2m", "--resources GPU=1", "--nthreads 4"):
        assert expected in script, expected


def test_cluster_yaml_wins_and_lifetime_follows_walltime(tmp_path):
    extra = tmp_path / "slurm.yaml"
    extra.write_text(LOOPBACK + "walltime: '02:00:00'\nmemory: 200GB\ncores: 32\n"
                     "job_extra_directives: ['--constraint=a100']\n")
    cluster = slurm_cluster(ClusterConfig(kind="slurm", config_file=str(extra)), tmp_path)
    try:
        script = cluster.job_script()
    finally:
        cluster.close()
    for expected in ("#SBATCH -t 02:00:00", "#SBATCH --constraint=a100", "--lifetime 6480s", "--nthreads 32",
                     "#SBATCH --mem=187G", "tcp://127.0.0.1:"):  # 200 GB = 186.3 GiB
        assert expected in script, expected


def test_each_worker_process_of_a_gpu_job_takes_its_own_gpu(tmp_path, monkeypatch):
    """gpus_per_job 2, processes 2: both processes of a job see CUDA_VISIBLE_DEVICES=0,1; `dask worker
    --nworkers 2` names them JOB-0 and JOB-1, and each takes the GPU of that rank. A one-process job is rank 0
    whatever its job number (its name ends in the job's)."""
    import distributed

    extra = tmp_path / "slurm.yaml"
    extra.write_text(LOOPBACK)
    cluster = slurm_cluster(ClusterConfig(kind="slurm", cores=2, processes=2, gpus_per_job=2,
                                          config_file=str(extra)), tmp_path)
    try:
        script = cluster.job_script()
    finally:
        cluster.close()
    for expected in ("#SBATCH --gres=gpu:2", "--nworkers 2", "--resources GPU=1",
                     f"export {worker_device.PROCESSES_PER_JOB_ENV}=2"):
        assert expected in script, expected

    class Named:
        def __init__(self, name):
            self.name = name
    for name, processes, rank in (("SLURMCluster-7-0", "2", 0), ("SLURMCluster-7-1", "2", 1),
                                  ("SLURMCluster-7", "1", 0), ("3", None, 3)):
        monkeypatch.setattr(distributed, "get_worker", lambda name=name: Named(name))
        if processes is None:
            monkeypatch.delenv(worker_device.PROCESSES_PER_JOB_ENV, raising=False)
        else:
            monkeypatch.setenv(worker_device.PROCESSES_PER_JOB_ENV, processes)
        assert worker_device._worker_rank() == rank, name


def test_the_first_line_names_the_jobs_resources(tmp_path):
    extra = tmp_path / "slurm.yaml"
    extra.write_text("memory: 64GB\n")
    line = SlurmJobs(EngineConfig(cluster=ClusterConfig(kind="slurm", cores=8, processes=2, gpus_per_job=2,
                                                        maximum_jobs=4, config_file=str(extra))), tmp_path).describe()
    assert line == ("slurm jobs (1 to 4; each 8 cores, 64GB, 2 GPUs, 2 worker processes, walltime 04:00:00)")


def test_the_jobs_log_under_out_or_where_the_cluster_yaml_says(tmp_path):
    """sbatch's default, slurm-JOB.out in the working directory, left the logs where the user does not look."""
    extra = tmp_path / "slurm.yaml"
    extra.write_text(LOOPBACK)
    out = tmp_path / "out"
    cluster = slurm_cluster(ClusterConfig(kind="slurm", config_file=str(extra)), out)
    try:
        script = cluster.job_script()
    finally:
        cluster.close()
    logs = out / "logs" / "slurm"
    for expected in (f"#SBATCH -o {logs}/dask-worker-%J.out", f"#SBATCH -e {logs}/dask-worker-%J.err"):
        assert expected in script, expected
    assert logs.is_dir()
    extra.write_text(LOOPBACK + f"log_directory: {tmp_path / 'elsewhere'}\n")
    cluster = slurm_cluster(ClusterConfig(kind="slurm", config_file=str(extra)), out)
    try:
        script = cluster.job_script()
    finally:
        cluster.close()
    assert f"#SBATCH -o {tmp_path / 'elsewhere'}/dask-worker-%J.out" in script
