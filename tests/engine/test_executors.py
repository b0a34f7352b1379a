"""The executors (engine/executors/): what each tells the run, picked from the engine section, without starting
a cluster or a scheduler. SLURM's job script: tests/engine/test_slurm.py; real runs: test_clusters.py."""
from pathlib import Path

import pytest

from labelgen.cli import main
from labelgen.device import resolve_device
from labelgen.engine.engine_section import ClusterConfig, EngineConfig
from labelgen.engine.executors import executor_for, scheduler_problem
from labelgen.engine.executors.external import ExternalScheduler
from labelgen.engine.executors.local import EmbeddedCluster
from labelgen.engine.executors.slurm import SlurmJobs
from labelgen.errors import ConfigError, OutputError

RECIPE = Path(__file__).resolve().parents[2] / "pipelines" / "demo.yaml"
SLURM = ClusterConfig(kind="slurm", cores=4, maximum_jobs=3)


class Connected:
    """A dask Client's nthreads() of the workers connected: worker address -> threads."""

    def __init__(self, threads: dict):
        self.threads = threads

    def nthreads(self) -> dict:
        return self.threads


@pytest.mark.parametrize("engine, kind", [
    (EngineConfig(), EmbeddedCluster),
    (EngineConfig(scheduler="threads"), EmbeddedCluster),
    (EngineConfig(scheduler="tcp://host:8786"), ExternalScheduler),
    (EngineConfig(cluster=SLURM), SlurmJobs),
])
def test_the_engine_section_picks_the_executor(tmp_path, engine, kind):
    executor = executor_for(engine, tmp_path / "out")
    assert type(executor) is kind and executor.engine == engine and executor.out_dir == tmp_path / "out"


def test_the_output_folder_is_made_absolute(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert executor_for(EngineConfig(), "out").out_dir == tmp_path / "out"


@pytest.mark.parametrize("engine, expected", [
    (EngineConfig(workers=2), "2 workers (processes)"),
    (EngineConfig(scheduler="threads", workers=1), "1 worker (threads)"),
])
def test_the_embedded_cluster(tmp_path, engine, expected):
    executor = executor_for(engine, tmp_path)
    assert executor.describe() == expected
    assert executor.slots(None) == engine.workers    # from the config, whatever is up
    assert executor.runs_here and executor.startup_wait() is None and executor.missing_workers() is None
    assert executor.workers_log_to_console() == (engine.scheduler == "processes")


@pytest.mark.parametrize("device", ["auto", "cpu"])
def test_the_embedded_cluster_resolves_the_device_here(tmp_path, device):
    executor = executor_for(EngineConfig(device=device), tmp_path)
    assert executor.worker_device() == resolve_device(device)
    assert executor.gpu_tasks() == resolve_device(device).startswith("cuda")


def test_a_cuda_device_without_a_gpu_is_refused_by_the_embedded_cluster(tmp_path):
    if resolve_device("auto") != "cpu":
        pytest.skip("this machine has a GPU")
    with pytest.raises(ConfigError, match="torch sees no CUDA device"):
        executor_for(EngineConfig(device="cuda"), tmp_path).worker_device()


def test_an_external_scheduler(tmp_path):
    executor = executor_for(EngineConfig(scheduler="tcp://10.0.0.1:8786", device="cuda"), tmp_path)
    assert executor.describe() == "the dask cluster at tcp://10.0.0.1:8786"
    assert executor.slots(Connected({"a": 2, "b": 3})) == 5   # the worker threads connected
    assert executor.slots(Connected({})) == 1
    # resolved on each worker, whose GPUs this machine need not have
    assert executor.worker_device() == "cuda" and executor.gpu_tasks()
    assert executor_for(EngineConfig(scheduler="tcp://h:1"), tmp_path).worker_device() == "auto"
    assert executor.startup_wait() == ("connecting to the dask scheduler at tcp://10.0.0.1:8786 (waits up to 30 s "
                                       "for it to answer)")
    assert executor.missing_workers().address == "tcp://10.0.0.1:8786"
    assert not executor.runs_here and not executor.workers_log_to_console()


def test_slurm_jobs(tmp_path):
    executor = executor_for(EngineConfig(cluster=SLURM), tmp_path)
    assert executor.slots(Connected({})) == 12   # the largest size, maximum_jobs x cores, whatever is up
    assert executor.describe() == "slurm jobs (1 to 3; each 4 cores, 32GB, 0 GPUs, 1 worker process, walltime 04:00:00)"
    assert executor.worker_device() == "auto" and not executor.gpu_tasks()
    assert executor.startup_wait().startswith("asking the SLURM controller to accept the worker job")
    assert not executor.runs_here and not executor.workers_log_to_console() and executor.missing_workers() is None


@pytest.mark.parametrize("device, gpus_per_job, gpu", [("auto", 1, True), ("auto", 0, False), ("cuda", 0, True),
                                                       ("cpu", 2, False)])
def test_slurm_shard_tasks_ask_for_gpu_workers(tmp_path, device, gpus_per_job, gpu):
    cluster = ClusterConfig(kind="slurm", gpus_per_job=gpus_per_job)
    executor = executor_for(EngineConfig(device=device, cluster=cluster), tmp_path)
    assert executor.worker_device() == device and executor.gpu_tasks() == gpu


def test_slurm_job_logs_go_under_out_unless_the_cluster_yaml_moves_them(tmp_path, monkeypatch):
    out = tmp_path / "out"
    assert executor_for(EngineConfig(cluster=SLURM), out).keywords()["log_directory"] == str(out / "logs" / "slurm")
    extra = tmp_path / "slurm.yaml"
    extra.write_text("log_directory: job-logs\n")
    monkeypatch.chdir(tmp_path)   # a relative folder: under the working directory, where sbatch starts the jobs
    moved = ClusterConfig(kind="slurm", config_file=str(extra))
    assert executor_for(EngineConfig(cluster=moved), out).keywords()["log_directory"] == str(tmp_path / "job-logs")


@pytest.mark.parametrize("value", ["[1, 2]", "''", "null"])
def test_a_log_directory_that_is_not_a_path_names_the_cluster_yaml(tmp_path, value):
    extra = tmp_path / "slurm.yaml"
    extra.write_text(f"log_directory: {value}\n")
    executor = executor_for(EngineConfig(cluster=ClusterConfig(kind="slurm", config_file=str(extra))), tmp_path)
    with pytest.raises(ConfigError) as caught:
        executor.describe()
    assert str(caught.value.path) == str(extra)
    assert "log_directory must be a folder path" in caught.value.message
    assert "OUT/logs/slurm" in caught.value.hint


def test_a_file_where_the_slurm_log_folder_goes_is_one_error_before_any_job(tmp_path):
    pytest.importorskip("dask_jobqueue")
    (tmp_path / "logs").write_text("a file")
    with pytest.raises(OutputError, match="cannot write the SLURM jobs' log folder while creating it: Not a") as caught:
        executor_for(EngineConfig(cluster=SLURM), tmp_path).new_cluster()
    assert "--out" in caught.value.hint


@pytest.mark.parametrize("engine, problem", [
    (EngineConfig(), None),
    (EngineConfig(scheduler="tcp://h:1"), None),
    (EngineConfig(cluster=SLURM), None),
    (EngineConfig(scheduler="threads", cluster=SLURM), None),  # the cluster's kind decides; as before
    (EngineConfig(scheduler="slurm"), "engine.scheduler must be threads, processes or tcp://HOST:PORT"),
    (EngineConfig(scheduler="tcp://h:1", cluster=SLURM),
     ("engine.cluster.kind=slurm starts its own dask scheduler, so engine.scheduler (--scheduler) tcp://h:1 would "
      "go unused")),
])
def test_the_engine_section_names_one_place_to_run(engine, problem):
    assert scheduler_problem(engine) == problem


def test_an_external_scheduler_and_slurm_at_once_is_one_line(tmp_path, capsys):
    """Both used to be half taken: the client connected to the scheduler, the plan was made for SLURM's size."""
    args = ["run", str(RECIPE), "--out", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:9", "--cluster",
            "slurm"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("labelgen run: error: engine.cluster.kind=slurm starts its own dask scheduler") and \
        "\n" not in err
    assert not (tmp_path / "out").exists()


def test_picking_the_executor_imports_nothing_heavy(tmp_path):
    """The CLI picks one first thing, to start the local fork server: tqdm alone delayed that by 0.1 s."""
    import subprocess
    import sys

    code = ("import sys; from labelgen.engine.engine_section import EngineConfig; "
            "from labelgen.engine.executors import executor_for; executor_for(EngineConfig(), 'out'); "
            "print(sorted(m for m in ('tqdm', 'distributed', 'dask', 'dask_jobqueue', 'torch', 'h5py', 'cv2') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path)
    assert out.stdout.strip() == "[]"
