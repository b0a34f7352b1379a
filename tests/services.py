"""Real services for the cluster tests, started on this machine: a single-node SLURM (munge, slurmctld,
slurmd from Debian's packages) and an external dask cluster (`dask scheduler` + `dask worker` processes), all on
127.0.0.1. Registered as a pytest plugin by tests/conftest.py; the fixtures are session-scoped where starting
is slow.

Where a service cannot start (not root, packages missing) its tests skip with the reason; with
LABELGEN_REQUIRE_SERVICES=1 (set by .ci/run) they fail instead, so CI never passes them by skipping.

By hand, the same daemons (as root; conf written by `write_slurm_conf`):
    runuser -u munge -- munged --force
    slurmctld -f CONF; slurmd -f CONF; SLURM_CONF=CONF sinfo      # until the node is idle
    kill $(cat STATE/slurmd.pid) $(cat STATE/slurmctld.pid); runuser -u munge -- munged --stop
"""
from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

REQUIRE_ENV = "LABELGEN_REQUIRE_SERVICES"
SLURM_BINARIES = ("munged", "munge", "slurmctld", "slurmd", "sinfo", "squeue", "scancel", "sbatch")


def unavailable(reason: str):
    """Skip the test with the reason, or fail it where the services are required (CI)."""
    if os.environ.get(REQUIRE_ENV) == "1":
        pytest.fail(f"{reason} ({REQUIRE_ENV}=1: this test must run here)", pytrace=False)
    pytest.skip(reason)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_until(check, timeout: float, what: str, poll: float = 0.2):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = check()
        if value:
            return value
        time.sleep(poll)
    raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")


# ---------------------------------------------------------------------------------------------- SLURM
def _node_line() -> str:
    """`NodeName=... CPUs=... RealMemory=...` as slurmd -C reads this machine, on 127.0.0.1."""
    fields = subprocess.run(["slurmd", "-C"], capture_output=True, text=True, check=True).stdout.split()
    wanted = [f for f in fields if f.split("=")[0] in ("NodeName", "CPUs", "RealMemory")]
    return " ".join(wanted + ["NodeAddr=127.0.0.1", "State=UNKNOWN"])


def write_slurm_conf(state: Path) -> Path:
    """slurm.conf (+ cgroup.conf) for one node on this machine, with its state, spool, logs and pid files
    under `state` and ports of its own. Fits a machine without systemd and with a read-only cgroup tree."""
    host = socket.gethostname().split(".")[0]
    for sub in ("state", "spool", "log"):
        (state / sub).mkdir(parents=True, exist_ok=True)
    conf, node = state / "slurm.conf", _node_line()
    conf.write_text("\n".join([
        "ClusterName=labelgen-test", f"SlurmctldHost={host}(127.0.0.1)", "SlurmUser=root",
        "AuthType=auth/munge", "ProctrackType=proctrack/linuxproc", "TaskPlugin=task/none",
        "JobAcctGatherType=jobacct_gather/none", "AccountingStorageType=accounting_storage/none",
        "SelectType=select/cons_tres", "SelectTypeParameters=CR_Core_Memory", "ReturnToService=2",
        "MpiDefault=none", f"SlurmctldPort={free_port()}", f"SlurmdPort={free_port()}",
        f"StateSaveLocation={state / 'state'}", f"SlurmdSpoolDir={state / 'spool'}",
        f"SlurmctldPidFile={state / 'slurmctld.pid'}", f"SlurmdPidFile={state / 'slurmd.pid'}",
        f"SlurmctldLogFile={state / 'log' / 'slurmctld.log'}", f"SlurmdLogFile={state / 'log' / 'slurmd.log'}",
        "SchedulerParameters=sched_interval=1", "MinJobAge=2",
        node, f"PartitionName=debug Nodes={node.split()[0].split('=')[1]} Default=YES MaxTime=INFINITE State=UP",
        ""]))
    (state / "cgroup.conf").write_text("CgroupPlugin=cgroup/v1\n")
    return conf


@dataclass
class Slurm:
    """A running single-node SLURM; its commands read `conf` (exported as SLURM_CONF for the session)."""

    conf: Path
    state: Path

    def _command(self, *args: str) -> str:
        return subprocess.run(list(args), capture_output=True, text=True, check=True, timeout=30,
                              env={**os.environ, "SLURM_CONF": str(self.conf)}).stdout

    def jobs(self) -> list[tuple[str, str]]:
        """(job id, state) of every job squeue lists."""
        lines = self._command("squeue", "-h", "-o", "%i %T").split("\n")
        return [tuple(line.split()) for line in lines if line.strip()]

    def running_jobs(self) -> list[str]:
        return [job for job, state in self.jobs() if state == "RUNNING"]

    def cancel(self, *jobs: str) -> None:
        if jobs:
            self._command("scancel", *jobs)

    def cancel_all(self) -> None:
        self.cancel(*[job for job, _ in self.jobs()])
        wait_until(lambda: not self.jobs(), 30, "squeue to empty")

    def node_state(self) -> str:
        return self._command("sinfo", "-h", "-o", "%T").strip()


def _munge_works() -> bool:
    encoded = subprocess.run(["munge", "-n"], capture_output=True, timeout=10, check=False)
    return encoded.returncode == 0 and subprocess.run(["unmunge"], input=encoded.stdout, capture_output=True,
                                                      timeout=10, check=False).returncode == 0


def _start_munge() -> bool:
    """Start munged unless one answers; returns whether this call started it."""
    if _munge_works():
        return False
    key = Path("/etc/munge/munge.key")
    if not key.exists():
        subprocess.run(["mungekey", "--create", "--keyfile", str(key)], check=True)
        shutil.chown(key, "munge", "munge")
        key.chmod(0o400)
    run_dir = Path("/run/munge")
    run_dir.mkdir(parents=True, exist_ok=True)
    shutil.chown(run_dir, "munge", "munge")
    subprocess.run(["runuser", "-u", "munge", "--", "munged", "--force"], check=True, capture_output=True)
    wait_until(_munge_works, 15, "munged to answer")
    return True


def _stop_pid_file(pid_file: Path) -> None:
    with contextlib.suppress(OSError, ValueError):
        pid = int(pid_file.read_text())
        os.kill(pid, signal.SIGTERM)
        wait_until(lambda: not Path(f"/proc/{pid}").exists(), 15, f"process {pid} to exit")


@pytest.fixture(scope="session")
def slurm(tmp_path_factory):
    """A single-node SLURM on this machine for the session; skipped (failed under CI) where it cannot start."""
    missing = [name for name in SLURM_BINARIES if shutil.which(name) is None]
    if missing:
        unavailable(f"SLURM tests need Debian's slurmctld slurmd slurm-client munge (missing: {', '.join(missing)})")
    if os.geteuid() != 0:
        unavailable("SLURM tests start slurmctld/slurmd/munged and must run as root")
    state = tmp_path_factory.mktemp("slurm")
    started_munge = False
    try:
        started_munge = _start_munge()
        conf = write_slurm_conf(state)
        env = {**os.environ, "SLURM_CONF": str(conf)}
        subprocess.run(["slurmctld", "-f", str(conf)], check=True, env=env, capture_output=True, timeout=30)
        subprocess.run(["slurmd", "-f", str(conf)], check=True, env=env, capture_output=True, timeout=30)
        cluster = Slurm(conf, state)
        wait_until(lambda: cluster.node_state() == "idle", 60, "sinfo to report the node idle")
    except (subprocess.SubprocessError, OSError, TimeoutError) as err:
        logs = " | ".join(p.read_text()[-400:] for p in (state / "log").glob("*.log")) if (state / "log").is_dir() else ""
        _stop_slurm(state, started_munge)
        unavailable(f"the SLURM daemons could not start: {err} {logs}")
    previous = os.environ.get("SLURM_CONF")
    os.environ["SLURM_CONF"] = str(conf)
    try:
        yield cluster
    finally:
        with contextlib.suppress(Exception):
            cluster.cancel_all()
        if previous is None:
            os.environ.pop("SLURM_CONF", None)
        else:
            os.environ["SLURM_CONF"] = previous
        _stop_slurm(state, started_munge)


def _stop_slurm(state: Path, started_munge: bool) -> None:
    _stop_pid_file(state / "slurmd.pid")
    _stop_pid_file(state / "slurmctld.pid")
    if started_munge:
        subprocess.run(["runuser", "-u", "munge", "--", "munged", "--stop"], capture_output=True, check=False)


@pytest.fixture
def slurm_clean(slurm):
    """The session's SLURM with an empty queue before and after the test."""
    slurm.cancel_all()
    yield slurm
    slurm.cancel_all()


# ---------------------------------------------------------------------------------------------- dask
@dataclass
class DaskCluster:
    """An external dask cluster: one `dask scheduler` and its `dask worker` processes on 127.0.0.1."""

    address: str
    scheduler: subprocess.Popen
    workers: list[subprocess.Popen]
    logs: Path

    def kill_worker(self, k: int) -> None:
        """SIGKILL worker k's whole process group (its nanny and the worker process)."""
        os.killpg(self.workers[k].pid, signal.SIGKILL)
        self.workers[k].wait(timeout=30)

    def connected_workers(self) -> int:
        from distributed import Client

        with Client(self.address, timeout="10s") as client:
            return len(client.scheduler_info()["workers"])

    def stop(self) -> None:
        for proc in [*self.workers, self.scheduler]:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in [*self.workers, self.scheduler]:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


def _dask_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "distributed.cli.dask_" + args[0], *args[1:]]


@contextlib.contextmanager
def dask_cluster(logs: Path, n_workers: int = 2, nthreads: int = 1):
    """Start `dask scheduler` and n `dask worker` processes on 127.0.0.1 (each in a process group of its
    own, so a test can kill one); stop them all afterwards."""
    logs.mkdir(parents=True, exist_ok=True)
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"

    def start(name: str, *args: str) -> subprocess.Popen:
        out = open(logs / f"{name}.log", "w")  # noqa: SIM115 - the process keeps it
        return subprocess.Popen(_dask_command(*args), stdout=out, stderr=subprocess.STDOUT, start_new_session=True)

    scheduler = start("scheduler", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                      "--dashboard-address", ":0", "--no-show")
    cluster = DaskCluster(address, scheduler, [], logs)
    try:
        cluster.workers = [start(f"worker{k}", "worker", address, "--host", "127.0.0.1", "--nthreads",
                                 str(nthreads), "--nworkers", "1", "--name", f"external-{k}",
                                 "--dashboard-address", ":0", "--memory-limit", "4GB")
                           for k in range(n_workers)]
        wait_until(lambda: _connected(cluster) >= n_workers, 90, f"{n_workers} dask workers to connect")
        yield cluster
    finally:
        cluster.stop()


def _connected(cluster: DaskCluster) -> int:
    try:
        return cluster.connected_workers()
    except OSError:
        return 0
