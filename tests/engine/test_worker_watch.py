"""`--scheduler tcp://` with every worker gone: the run says so once a minute (here once a second) and goes on
when workers come back."""
import subprocess
import threading
import time

from labelgen.cli import main
from labelgen.engine import worker_watch
from labelgen.shards.verify import verify_dataset

from ..services import _dask_command, dask_cluster, wait_until
from .runs import FAST, Run, command, markers

# 12 one-sample shards, each slow enough that the run is still under way once two are complete
TWELVE = Run(("keypoints.num_homographies=24", "output.shard_size=1"))


def _start_worker(cluster, log_path) -> None:
    log = open(log_path, "w")  # noqa: SIM115 - the process keeps it
    cluster.workers.append(subprocess.Popen(
        _dask_command("worker", cluster.address, "--host", "127.0.0.1", "--nthreads", "1", "--name", log_path.stem,
                      "--dashboard-address", ":0"), stdout=log, stderr=subprocess.STDOUT, start_new_session=True))


def _no_worker_notes(capfd) -> tuple[str, list[str]]:
    """The run's stderr and its lines noting that no worker is connected."""
    err = capfd.readouterr().err
    return err, [line for line in err.splitlines() if "no dask worker connected to" in line]


def test_a_run_whose_workers_are_all_gone_says_so_and_resumes_when_one_comes_back(tree, tmp_path, monkeypatch,
                                                                                  capfd):
    monkeypatch.setattr(worker_watch, "NO_WORKER_NOTE_S", 1.0)
    monkeypatch.setattr(worker_watch, "POLL_S", 0.2)
    out = tmp_path / "out"
    with dask_cluster(tmp_path / "logs", n_workers=1) as cluster:
        def take_the_worker_away_a_while():
            wait_until(lambda: markers(out) >= 2 if (out / "shards").is_dir() else False, 120, "two shards")
            cluster.kill_worker(0)
            time.sleep(3.5)
            _start_worker(cluster, tmp_path / "logs" / "worker-back.log")

        helper = threading.Thread(target=take_the_worker_away_a_while)
        helper.start()
        code = main(command(tree, out, TWELVE, "--scheduler", cluster.address)[3:])
        helper.join()
    assert code == 0
    err, notes = _no_worker_notes(capfd)
    assert len(notes) >= 2 and all(cluster.address in line and "shard(s) wait for one" in line for line in notes)
    assert "dask worker(s) connected to" in err and "now; the run goes on" in err
    assert verify_dataset(out) == []


def test_a_run_on_a_scheduler_without_workers_says_so_until_one_connects(tree, tmp_path, monkeypatch, capfd):
    monkeypatch.setattr(worker_watch, "NO_WORKER_NOTE_S", 1.0)
    out = tmp_path / "out"
    with dask_cluster(tmp_path / "logs", n_workers=0) as cluster:
        helper = threading.Timer(3.5, _start_worker, (cluster, tmp_path / "logs" / "late.log"))
        helper.start()
        code = main(command(tree, out, FAST, "--scheduler", cluster.address)[3:])
        helper.join()
    assert code == 0
    err, notes = _no_worker_notes(capfd)
    assert notes and all("the run starts when one connects" in line for line in notes)
    assert "now; the run goes on" in err and verify_dataset(out) == []
