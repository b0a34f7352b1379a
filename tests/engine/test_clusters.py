"""`labelgen run` against real engines (tests/services.py): a single-node SLURM through dask-jobqueue and an
external dask cluster, with worker jobs cancelled, retired and killed in the middle of a run. Each run goes
through the `labelgen` command in a process of its own, as a user would start it."""
import json
import os
import signal
import subprocess
import time

import pytest

from labelgen.shards.verify import verify_dataset

from ..services import dask_cluster, wait_until
from .runs import FAST, RECIPE, SLOW, command, digests, finish, markers, start, temps

pytest.importorskip("dask_jobqueue")

def assert_clean_complete(out, expected_digests):
    """Verified, the same shard bytes as the local run, and no temp file left."""
    assert verify_dataset(out) == []
    assert digests(out) == expected_digests
    assert temps(out) == []


@pytest.fixture(scope="module")
def local(tree, tmp_path_factory):
    """Shard digests of local runs (embedded cluster, 2 processes) of the FAST and SLOW recipes."""
    found = {}
    for name, settings in (("fast", FAST), ("slow", SLOW)):
        out = tmp_path_factory.mktemp(f"local_{name}")
        code, _, err = finish(start(command(tree, out, settings), out.parent))
        assert code == 0, err
        found[name] = digests(out)
    return found


# ------------------------------------------------------------------------------------------------- SLURM
def slurm_args(tmp_path, *settings) -> list[str]:
    """--cluster slurm on the test node: 1-core jobs, at most 2 at once, scheduler and workers on loopback."""
    logs = tmp_path / "slurm-logs"
    logs.mkdir(exist_ok=True)
    extra = tmp_path / "slurm.yaml"
    extra.write_text(f"interface: lo\nlog_directory: {logs}\n")
    cluster = ["engine.cluster.cores=1", "engine.cluster.memory=2GB", "engine.cluster.maximum_jobs=2",
               "engine.cluster.walltime=00:10:00", *settings]
    return [*[arg for setting in cluster for arg in ("--set", setting)], "--cluster", "slurm", "--cluster-config",
            str(extra)]


def test_a_slurm_run_gives_the_local_run_bit_for_bit_and_leaves_no_job(slurm_clean, tree, local, tmp_path):
    out = tmp_path / "out"
    code, stdout, err = finish(start(command(tree, out, FAST, *slurm_args(tmp_path)), tmp_path))
    assert code == 0, err
    assert "on slurm jobs (1 to 2; each 1 core, 2GB, 0 GPUs, 1 worker process" in stdout
    assert "Traceback" not in err
    # "workers ready" is when the first job's worker is up, not when the scheduler is
    assert "labelgen.engine: first worker ready: SLURMCluster-" in (out / "run.log").read_text()
    assert_clean_complete(out, local["fast"])
    wait_until(lambda: not slurm_clean.jobs(), 30, "squeue to empty (a cancelled job is COMPLETING briefly)")


def test_a_slurm_run_leaves_nothing_in_its_working_directory_and_its_job_logs_under_out(slurm_clean, tree, tmp_path):
    """sbatch's default put a slurm-JOB.out per worker job into the directory `labelgen run` was started from."""
    cwd, out = tmp_path / "cwd", tmp_path / "out"
    cwd.mkdir()
    extra = tmp_path / "slurm.yaml"
    extra.write_text("interface: lo\n")   # no log_directory: the default place
    args = [*command(tree, out, FAST), "--set", "engine.cluster.cores=1", "--set", "engine.cluster.memory=2GB",
            "--set", "engine.cluster.maximum_jobs=1", "--cluster", "slurm", "--cluster-config", str(extra)]
    code, _, err = finish(start(args, cwd))
    assert code == 0, err
    wait_until(lambda: not slurm_clean.jobs(), 30, "squeue to empty (a cancelled job is COMPLETING briefly)")
    assert list(cwd.iterdir()) == []
    logs = out / "logs" / "slurm"
    assert {path.suffix for path in logs.iterdir()} == {".err", ".out"}   # each job's --error and --output
    assert "Start worker at" in "".join(path.read_text() for path in logs.glob("*.err"))
    assert verify_dataset(out) == []


def test_a_job_slurm_refuses_is_one_line_at_once_and_no_job(slurm_clean, tree, tmp_path):
    # dask-jobqueue would only log each refused sbatch and try again: the run would wait for workers forever
    args = command(tree, tmp_path / "out", FAST, *slurm_args(tmp_path, "engine.cluster.queue=no_such_partition"))
    code, _, err = finish(start(args, tmp_path), timeout=120)
    assert code != 0 and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert "SLURM refuses the run's worker job (queue no_such_partition, cores 1, memory 2GB" in err
    assert "Invalid partition" in err
    assert slurm_clean.jobs() == []


def test_ctrl_c_while_the_first_job_waits_in_the_queue_stops_at_once_and_cancels_it(slurm_clean, tree, tmp_path):
    args = command(tree, tmp_path / "out", FAST, *slurm_args(tmp_path))
    (tmp_path / "slurm.yaml").write_text((tmp_path / "slurm.yaml").read_text()
                                         + "job_extra_directives: ['--begin=now+1hour']\n")  # queued, not run
    proc = start(args, tmp_path)
    wait_until(lambda: slurm_clean.jobs(), 120, "the run's job in the queue")
    proc.send_signal(signal.SIGINT)
    code, _, err = finish(proc, timeout=60)
    assert code == 130, err
    assert err.strip().startswith("labelgen run: interrupted: ") and len(err.strip().splitlines()) == 1, err
    wait_until(lambda: not slurm_clean.jobs(), 30, "the queued job cancelled")


def test_no_sbatch_on_the_path_is_one_line(tree, tmp_path):
    env = {**os.environ, "PATH": str(tmp_path)}   # no SLURM client here
    proc = subprocess.run(command(tree, tmp_path / "out", FAST, "--cluster", "slurm"), cwd=tmp_path, env=env,
                          check=False, capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr, proc.stderr
    assert "sbatch is not on this machine's PATH" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_a_worker_job_cancelled_mid_run_costs_nothing(slurm_clean, tree, local, tmp_path):
    out = tmp_path / "out"
    proc = start(command(tree, out, SLOW, *slurm_args(tmp_path)), tmp_path)
    wait_until(lambda: markers(out) >= 2 and slurm_clean.running_jobs(), 180, "two shards and a running job")
    victim = slurm_clean.running_jobs()[0]
    slurm_clean.cancel(victim)
    code, _, err = finish(proc)
    if code != 0:  # allowed: one clear line, and the rerun completes
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
        code, _, err = finish(start(command(tree, out, SLOW, *slurm_args(tmp_path)), tmp_path))
    assert code == 0, err
    assert_clean_complete(out, local["slow"])
    assert victim not in [job for job, _ in slurm_clean.jobs()]
    wait_until(lambda: not slurm_clean.jobs(), 30, "squeue to empty")


def test_worker_jobs_past_their_lifetime_retire_and_the_run_completes_on_new_ones(slurm_clean, tree, local,
                                                                                   tmp_path):
    out = tmp_path / "out"
    # 40 of the 120 one-sample shards: a few 3-second jobs, each replaced after SLURM and dask's adapt take
    # their time (about 20 s a job here), so the run stays well inside the wait below
    proc = start(command(tree, out, SLOW.plus("engine.limit=40"),
                         *slurm_args(tmp_path, "engine.cluster.lifetime=3s", "engine.cluster.lifetime_stagger=null",
                                     "engine.cluster.maximum_jobs=1")), tmp_path)
    seen: set = set()

    def watch():
        seen.update(job for job, _ in slurm_clean.jobs())
        return proc.poll() is not None
    wait_until(watch, 240, "the run to end", poll=0.5)
    code, _, err = finish(proc)
    assert code == 0, err
    # one job at a time: each retires at its lifetime and the next one goes on with the run
    assert len(seen) >= 2, f"jobs seen: {sorted(seen)}"
    logs = "".join(path.read_text() for path in (tmp_path / "slurm-logs").iterdir())
    assert "Reason: worker-lifetime-reached" in logs
    assert verify_dataset(out) == [] and temps(out) == []
    assert len(digests(out)) == 40
    wait_until(lambda: not slurm_clean.jobs(), 30, "squeue to empty")


def test_no_job_is_left_after_a_failed_run_or_sigint(slurm_clean, tree, tmp_path):
    broken = tmp_path / "broken"   # every image missing: the run fails (exit 1) after its jobs started
    broken.mkdir()
    lines = (tree / "manifest.jsonl").read_text().splitlines()
    (broken / "manifest.jsonl").write_text("\n".join(lines) + "\n")
    (broken / "recipe.yaml").write_text(RECIPE)
    failed = command(broken, tmp_path / "failed", FAST, *slurm_args(tmp_path))
    code, _, err = finish(start(failed, tmp_path))
    assert code == 1 and "Traceback" not in err, err
    wait_until(lambda: not slurm_clean.jobs(), 30, "squeue to empty (a cancelled job is COMPLETING briefly)")

    out = tmp_path / "interrupted"
    proc = start(command(tree, out, SLOW, *slurm_args(tmp_path)), tmp_path)
    wait_until(lambda: markers(out) >= 1 and slurm_clean.running_jobs(), 180, "a shard and a running job")
    proc.send_signal(signal.SIGINT)
    code, _, err = finish(proc)
    assert code == 130, err
    assert err.strip().startswith("labelgen run: interrupted: ") and len(err.strip().splitlines()) == 1, err
    assert temps(out) == []
    wait_until(lambda: not slurm_clean.jobs(), 30, "squeue to empty after SIGINT")


# ---------------------------------------------------------------------------------------- external dask
def test_an_external_cluster_survives_a_sigkilled_worker(tree, local, tmp_path):
    out = tmp_path / "out"
    with dask_cluster(tmp_path / "dask-logs", n_workers=2) as cluster:
        proc = start(command(tree, out, SLOW, "--scheduler", cluster.address), tmp_path)
        wait_until(lambda: markers(out) >= 2, 180, "two shards")
        cluster.kill_worker(0)
        code, _, err = finish(proc)
    assert code == 0, err
    assert_clean_complete(out, local["slow"])


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGKILL])
def test_an_external_cluster_run_stopped_then_rerun_at_once(tree, local, tmp_path, signum):
    """The stopped run's tasks still running on the workers write nothing into OUT: after SIGTERM the run
    released the folder; after kill -9 of the client the rerun owns it (its temps carry its own run id)."""
    out = tmp_path / "out"
    settings = SLOW.plus("output.shard_size=60")   # 2 shards on 2 worker threads: labelled in parts
    with dask_cluster(tmp_path / "dask-logs", n_workers=2) as cluster:
        proc = start(command(tree, out, settings, "--scheduler", cluster.address), tmp_path)
        wait_until(lambda: list((out / "shards").glob("*.part*.tmp-*")) if (out / "shards").is_dir() else [],
                   180, "a part written")
        proc.send_signal(signum)
        code, _, err = finish(proc)
        if signum == signal.SIGTERM:
            assert code == 143 and err.strip().startswith("labelgen run: interrupted:"), err
            # a part task that started before the run's end drops its temp file when it ends
            wait_until(lambda: temps(out) == [], 60, "the stopped run's part tasks to drop their temp files")
        else:
            assert code == -signal.SIGKILL
        code, _, err = finish(start(command(tree, out, settings, "--scheduler", cluster.address), tmp_path))
        assert code == 0, err
        time.sleep(3)   # the stopped run's orphaned part tasks end on the workers meanwhile
        assert verify_dataset(out) == [] and temps(out) == []
    assert json.loads((out / "shards" / "shard-00000.json").read_text())["parts"] == 2
