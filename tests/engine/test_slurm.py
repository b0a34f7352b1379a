import pytest

from labelgen.engine.engine_config import ClusterConfig
from labelgen.engine.scheduler import slurm_cluster

pytest.importorskip("dask_jobqueue")


LOOPBACK = "scheduler_options: {host: 127.0.0.1}\n"  # the test scheduler listens on loopback only


def test_slurm_job_script_has_gpu_lifetime_and_resources(tmp_path):
    extra = tmp_path / "slurm.yaml"
    extra.write_text(LOOPBACK)
    cluster = slurm_cluster(ClusterConfig(kind="slurm", queue="gpu", account="proj", cores=4, processes=1,
                                          memory="16GB", gpus_per_job=1, lifetime="1h", lifetime_stagger="2m",
                                          job_extra_directives=["--exclusive"], config_file=str(extra)), gpu=True)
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
    cluster = slurm_cluster(ClusterConfig(kind="slurm", config_file=str(extra)), gpu=False)
    try:
        script = cluster.job_script()
    finally:
        cluster.close()
    for expected in ("#SBATCH -t 02:00:00", "#SBATCH --constraint=a100", "--lifetime 6480s", "--nthreads 32",
                     "#SBATCH --mem=187G", "tcp://127.0.0.1:"):  # 200 GB = 186.3 GiB
        assert expected in script, expected
