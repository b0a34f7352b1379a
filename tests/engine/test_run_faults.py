"""What `labelgen run` says and leaves behind when it is interrupted, its workers or fork server are killed, the
output disk fills up, or a worker cannot see the output folder. Every run goes through the `labelgen` command
in a process of its own."""
import os
import shutil
import signal
import subprocess
import sys

import psutil
import pytest

from labelgen.output_layout import OWNER_FILE
from labelgen.shards.verify import verify_dataset

from ..services import dask_cluster, unavailable, wait_until
from .runs import FAST, SLOW, command, digests, finish, markers, start, temps


@pytest.fixture(scope="module")
def baseline(tree, tmp_path_factory):
    out = tmp_path_factory.mktemp("baseline")
    code, _, err = finish(start(command(tree, out, SLOW, "--set", "engine.workers=1"), out.parent))
    assert code == 0, err
    return digests(out)


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_to_the_process_group_ends_in_one_line_and_the_rerun_resumes(tree, baseline, tmp_path, signum,
                                                                              code):
    out = tmp_path / "out"
    args = command(tree, out, SLOW, "--set", "engine.workers=1")
    proc = start(args, tmp_path)
    wait_until(lambda: markers(out) >= 2, 120, "two shards")
    run_processes = psutil.Process(proc.pid).children(recursive=True)   # fork server, workers
    os.killpg(proc.pid, signum)   # as a terminal's Ctrl-C reaches every process of the group
    returned, _, err = finish(proc)
    assert returned == code
    line = one_line(err)
    assert line.startswith("labelgen run: interrupted: ") and "/120 shards complete; rerun the same command" in line
    assert int(line.split("interrupted: ")[1].split("/")[0]) >= 2
    assert temps(out) == [] and not (out / OWNER_FILE).exists()
    assert run_processes   # all gone soon after (multiprocessing's resource tracker waits for its pipe to close)
    wait_until(lambda: not [p for p in run_processes if p.is_running() and p.status() != psutil.STATUS_ZOMBIE],
               10, "the run's worker processes to end")
    returned, _, err = finish(start(args, tmp_path))
    assert returned == 0, err
    assert verify_dataset(out) == [] and digests(out) == baseline


def _shard_workers(proc: subprocess.Popen) -> list:
    """The run's dask worker processes: children of its fork server (which the run itself started)."""
    procs = psutil.Process(proc.pid).children(recursive=True)
    servers = [p for p in procs if "forkserver" in " ".join(p.cmdline())]
    return [child for server in servers for child in server.children()]


def test_workers_killed_while_a_shard_temp_exists_cost_a_retry_and_leave_no_temp(tree, tmp_path):
    """In parts mode (2 shards on 2 workers) the parts' temp files stay until their shard's merge."""
    out = tmp_path / "out"
    settings = SLOW.plus("output.shard_size=60")
    proc = start(command(tree, out, settings, "--set", "engine.workers=2"), tmp_path)
    wait_until(lambda: list((out / "shards").glob("*.tmp-*")) if (out / "shards").is_dir() else [], 120,
               "a temp file in shards/")
    for worker in _shard_workers(proc):
        worker.kill()
    code, _, err = finish(proc)
    assert code == 0, err
    assert verify_dataset(out) == [] and len(digests(out)) == 2
    assert temps(out) == []


def test_a_killed_fork_server_while_workers_start_is_retried_or_one_line(tree, tmp_path):
    out = tmp_path / "out"
    proc = start(command(tree, out, FAST), tmp_path)

    def fork_server():
        try:
            return [p for p in psutil.Process(proc.pid).children() if "forkserver" in " ".join(p.cmdline())]
        except psutil.NoSuchProcess:
            return []
    for server in wait_until(fork_server, 60, "the fork server", poll=0.01):
        server.kill()
    code, _, err = finish(proc)
    assert "Traceback" not in err, err
    if code != 0:
        assert "could not start" in one_line(err)
    else:
        assert verify_dataset(out) == []


@pytest.fixture
def tiny_disk(tmp_path):
    mount = tmp_path / "disk"
    mount.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", str(mount)], capture_output=True,
                             check=False)
    if mounted.returncode != 0:
        unavailable(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


def test_a_full_output_disk_stops_the_run_at_once_in_one_line_and_a_rerun_resumes(tree, tmp_path, tiny_disk):
    out = tiny_disk / "out"
    args = command(tree, out, FAST.plus("output.shard_size=1"))
    code, _, err = finish(start(args, tmp_path))
    assert code == 2
    line = one_line(err)   # no dask "Compute Failed" block, no retries' tracebacks
    assert "disk_full" in line or "No space left" in line, line
    assert temps(out) == []
    kept = markers(out)
    moved = tmp_path / "moved"   # "free space": move the folder to a disk with room, rerun there
    shutil.copytree(out, moved)
    code, _, err = finish(start(command(tree, moved, FAST.plus("output.shard_size=1")), tmp_path))
    assert code == 0, err
    assert verify_dataset(moved) == [] and markers(moved) == 12 and kept < 12


@pytest.mark.parametrize("shard_size", [1, 12])   # 12 shards: whole-shard tasks; 1 shard: labelled in parts
def test_a_worker_that_cannot_see_the_output_folder_stops_the_run_naming_the_cause(tree, tmp_path, shard_size):
    """The worker runs in a mount namespace of its own, with an empty file system over the output's parent."""
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-m", "true"], check=False).returncode != 0:
        unavailable("needs unshare -m (root) to give a worker its own view of the file system")
    hidden = tmp_path / "hidden"
    hidden.mkdir()
    out = hidden / "out"
    logs = tmp_path / "logs"
    with dask_cluster(logs, n_workers=1) as cluster, open(logs / "blind.log", "w") as log:
        script = (f"mount -t tmpfs none {hidden} && exec {sys.executable} -m distributed.cli.dask_worker "
                  f"{cluster.address} --host 127.0.0.1 --nthreads 1 --name blind --dashboard-address :0")
        blind = subprocess.Popen(["unshare", "-m", "--propagation", "private", "sh", "-c", script], stdout=log,
                                 stderr=subprocess.STDOUT, start_new_session=True)
        try:
            wait_until(lambda: cluster.connected_workers() >= 2, 60, "the blind worker")
            code, _, err = finish(start(command(tree, out, FAST.plus(f"output.shard_size={shard_size}"),
                                                "--scheduler", cluster.address), tmp_path))
        finally:
            os.killpg(blind.pid, signal.SIGKILL)
            blind.wait()
    assert code == 2
    assert "output_not_visible" in one_line(err) or "does not see the run's output folder" in one_line(err)
    assert "shared by all nodes" in err
    assert not (out / "index.json").exists()


def test_run_id_overwritten_mid_run_is_one_line_once_naming_the_take_over(tree, tmp_path):
    """OUT/.run-id overwritten under a live run printed a multi-line error 8 times that called the live run
    ended."""
    out = tmp_path / "out"
    proc = start(command(tree, out, SLOW, "--set", "engine.workers=2"), tmp_path)
    wait_until(lambda: markers(out) >= 2, 120, "two shards")
    ours = (out / OWNER_FILE).read_text()
    (out / OWNER_FILE).write_text("intruder0000")
    code, _, err = finish(proc)
    assert code == 2
    line = one_line(err)
    assert "intruder0000" in line and ours in line and f"run {ours} has ended" not in line, line
    assert "rerun" in line and str(out / OWNER_FILE) in line
