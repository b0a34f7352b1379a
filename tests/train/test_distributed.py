"""Data-parallel training on CPU with gloo: who a process is (torchrun's and srun's variables), each rank's slice
of the global batch, and real 2-rank runs of `labelgen train`: equal to 1 rank in grad_accum micro-batches, a
rank killed by SIGKILL named by the survivor, --resume with another number of ranks, no file written by rank 1."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from labelgen.cli import main
from labelgen.errors import ConfigError
from labelgen.train.data.loader import EpochBatchSampler
from labelgen.train.distributed import Placement, first_host, placement_from
from labelgen.train.train_recipe import TrainConfig, micro_batch

from ..services import free_port, wait_until

TINY = ["--set", "model.widths=[8, 16, 16, 32]", "--set", "model.depths=[1, 1, 1]", "--set", "model.fused=16",
        "--set", "model.descriptor_dim=16", "--set", "data.crop=16", "--set", "data.grid=4",
        "--set", "train.batch_size=4", "--set", "train.num_workers=0", "--set", "train.log_every=1",
        "--set", "train.tensorboard=false", "--device", "cpu", "--no-progress"]
# every write a process makes under RUN_DIR (open for writing, rename, mkdir, remove) goes to $AUDIT_LOG
AUDITED = """
import os, sys
run_dir, log = os.path.realpath(os.environ["AUDIT_RUN_DIR"]), os.environ["AUDIT_LOG"]
def hook(event, args):
    if event == "open" and isinstance(args[0], (str, os.PathLike)):
        mode, flags = args[1] or "r", args[2] or 0
        if not (set(str(mode)) & set("wax+") or flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT)):
            return
    elif event not in ("os.rename", "os.replace", "os.mkdir", "os.remove", "os.unlink"):
        return
    path = os.fspath(args[0]) if isinstance(args[0], (str, os.PathLike)) else ""
    if path and os.path.realpath(path).startswith(run_dir) and path != log:
        with open(log, "a") as f:
            f.write(event + " " + path + "\\n")
sys.addaudithook(hook)
from labelgen.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SLURM_", "RANK", "WORLD_SIZE", "LOCAL_RANK",
                                                                     "MASTER_", "TORCHELASTIC"))}
    pythonpath = os.pathsep.join(p for p in (str(Path(__file__).resolve().parents[2]), env.get("PYTHONPATH")) if p)
    return {**env, "PYTHONPATH": pythonpath, "OMP_NUM_THREADS": "1", **extra}


def _rank(rank: int, size: int, port: int, args: list[str], tmp_path: Path, run_dir: Path) -> subprocess.Popen:
    """Rank `rank` of `size` as srun would start it (rank 0 hosts the store), writes audited into its own log."""
    script = tmp_path / "audited.py"
    script.write_text(AUDITED)
    env = _env(RANK=str(rank), WORLD_SIZE=str(size), LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1",
               MASTER_PORT=str(port), AUDIT_RUN_DIR=str(run_dir), AUDIT_LOG=str(tmp_path / f"writes-{rank}.log"))
    return subprocess.Popen([sys.executable, str(script), *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _rows(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "losses.jsonl").read_text().splitlines()]


def _parameters(run_dir: Path) -> dict[str, torch.Tensor]:
    """The checkpoint's learned tensors (BatchNorm's running statistics are rank 0's: not compared)."""
    state = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)["model"]
    return {k: v for k, v in state.items() if not k.endswith(("running_mean", "running_var", "num_batches_tracked"))}


# ------------------------------------------------------------------------------------------- placement
def test_the_first_host_of_a_slurm_node_list():
    assert first_host("gpu[003-004,9],cpu1") == "gpu003"
    assert first_host("node7,node8") == "node7"
    assert first_host("localhost") == "localhost"


def test_placement_from_torchrun_srun_or_none():
    torchrun = {"RANK": "3", "WORLD_SIZE": "8", "LOCAL_RANK": "1", "MASTER_ADDR": "n1", "MASTER_PORT": "1234"}
    assert placement_from(torchrun) == Placement(3, 8, 1, "n1", 1234, "torchrun")
    srun = {"SLURM_PROCID": "5", "SLURM_NTASKS": "8", "SLURM_LOCALID": "1", "SLURM_STEP_ID": "0",
            "SLURM_JOB_ID": "123", "SLURM_STEP_NODELIST": "gpu[07-08]"}
    assert placement_from(srun) == Placement(5, 8, 1, "gpu07", 29500 + 123, "srun")
    assert placement_from({**srun, "MASTER_ADDR": "head", "MASTER_PORT": "999"}).address == "head"
    # a batch script that runs labelgen without srun is one process, whatever --ntasks
    batch = {k: v for k, v in srun.items() if k != "SLURM_STEP_ID"}
    assert placement_from(batch) == Placement() and placement_from({}).size == 1
    with pytest.raises(ConfigError, match="outside a world of 2"):
        placement_from({"RANK": "2", "WORLD_SIZE": "2"})


# ------------------------------------------------------------------------------------------- batches
def test_ranks_read_disjoint_slices_that_cover_each_global_batch():
    dataset = list(range(13))
    whole = EpochBatchSampler(dataset, 4, seed=7, shuffle=True, drop_last=True)
    ranks = [EpochBatchSampler(dataset, 4, seed=7, shuffle=True, drop_last=True, rank=r, world=2) for r in (0, 1)]
    for epoch, start in ((0, 0), (3, 1)):
        for sampler in (whole, *ranks):
            sampler.set_position(epoch, start)
        merged = [a + b for a, b in zip(*(list(r) for r in ranks))]
        assert merged == list(whole) and len(merged) == 3 - start
        assert all(len(batch) == 2 for r in ranks for batch in r)


def test_a_batch_that_does_not_divide_is_refused_naming_both():
    with pytest.raises(ConfigError, match=r"batch_size=6 does not divide into 2 rank\(s\) x train.grad_accum=2"):
        micro_batch(TrainConfig(batch_size=6, grad_accum=2), ranks=2)
    assert micro_batch(TrainConfig(batch_size=8, grad_accum=2), ranks=2) == 2


def test_sync_bn_on_the_cpu_is_refused_naming_it(ddp_data, tmp_path, capsys):
    assert main(["train", "--data", str(ddp_data), "--run-dir", str(tmp_path / "r"), "--steps", "1", *TINY,
                 "--set", "model.sync_bn=true"]) == 2
    err = capsys.readouterr().err
    assert "model.sync_bn needs CUDA" in err and "cpu" in err and "Traceback" not in err


# ------------------------------------------------------------------------------------------- real runs
def test_two_gloo_ranks_equal_one_rank_in_two_micro_batches(ddp_data, tmp_path):
    """torchrun, 2 ranks x 2 pairs, BatchNorm per rank == 1 rank, grad_accum 2 micro-batches of 2, 5 steps."""
    args = ["train", "--data", str(ddp_data), "--steps", "5", *TINY]
    two = subprocess.Popen([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
                            "-m", "labelgen.cli", *args, "--run-dir", str(tmp_path / "two")], env=_env(),
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    one = subprocess.run([sys.executable, "-m", "labelgen.cli", *args, "--run-dir", str(tmp_path / "one"),
                          "--set", "train.grad_accum=2"], env=_env(), capture_output=True, text=True, timeout=240, check=False)
    out, _ = two.communicate(timeout=240)
    assert one.returncode == 0 and two.returncode == 0, (one.stderr, out)
    assert "on 2 ranks (cpu, 2 pairs each)" in out and "in 2 micro-batches of 2" in one.stderr
    assert out.count("steps on cpu x 2 ranks") == 1  # the end message from rank 0 alone
    rows_one, rows_two = _rows(tmp_path / "one"), _rows(tmp_path / "two")
    assert [r["step"] for r in rows_two] == [1, 2, 3, 4, 5] and [r["epoch"] for r in rows_two] == [0, 0, 1, 1, 2]
    for a, b in zip(rows_one, rows_two):
        assert {k: b[k] for k in a} == pytest.approx(a, rel=1e-5, abs=1e-6)
    weights_one, weights_two = _parameters(tmp_path / "one"), _parameters(tmp_path / "two")
    assert weights_one.keys() == weights_two.keys()
    for key, value in weights_one.items():
        torch.testing.assert_close(weights_two[key], value, rtol=1e-5, atol=1e-5, msg=key)


def test_a_killed_rank_is_named_and_resume_goes_on_with_one_rank(ddp_data, tmp_path):
    """Rank 1 SIGKILLed mid-run: rank 0 stops within a timeout with one line naming rank 1; neither rank had
    written anything but rank 0's files; --resume continues from the last checkpoint with 1 rank at the same
    global batch, and its first line says the per-rank batch changed."""
    run = tmp_path / "run"
    port = free_port()
    args = ["train", "--data", str(ddp_data), "--run-dir", str(run), "--steps", "400", *TINY,
            "--set", "train.checkpoint_every=2"]
    ranks = [_rank(r, 2, port, args, tmp_path, run) for r in (0, 1)]
    try:
        wait_until(lambda: (run / "losses.jsonl").is_file() and len(_rows(run)) >= 3, 120, "3 steps")
        ranks[1].send_signal(signal.SIGKILL)
        killed = time.monotonic()
        _, err = ranks[0].communicate(timeout=60)
    finally:
        for process in ranks:
            process.kill()
    assert time.monotonic() - killed < 30 and ranks[0].returncode == 2
    errors = [line for line in err.splitlines() if "error" in line]
    assert len(errors) == 1 and "rank 1 of 2 stopped" in errors[0] and "--resume" in errors[0], err
    assert "Traceback" not in err
    assert not (tmp_path / "writes-1.log").exists()  # rank 1 never wrote into the run directory
    assert "checkpoints/last.pt" in (tmp_path / "writes-0.log").read_text()

    checkpointed = torch.load(run / "checkpoints" / "last.pt", weights_only=True)
    assert checkpointed["ranks"] == 2 and checkpointed["step"] % 2 == 0 and checkpointed["step"] >= 2
    at = checkpointed["step"]
    resumed = subprocess.run([sys.executable, "-m", "labelgen.cli", "train", "--data", str(ddp_data), "--run-dir",
                              str(run), "--resume", "--steps", str(at + 2), "--device", "cpu", "--no-progress"],
                             env=_env(), capture_output=True, text=True, timeout=120, check=False)
    assert resumed.returncode == 0, resumed.stderr
    first = resumed.stderr.splitlines()[0]
    assert "resumed from 2 rank(s) to 1: 2 -> 4 pairs per rank" in first and "BatchNorm" in first
    rows = _rows(run)
    assert [r["step"] for r in rows] == list(range(1, at + 3))
    assert [r["epoch"] for r in rows][at:] == [at // 2, at // 2]  # the data position carried over


def test_a_sigterm_to_one_rank_stops_every_rank_after_the_same_step_with_a_checkpoint(ddp_data, tmp_path):
    """The ranks agree on a signal at every step's end: a SIGTERM that reaches rank 1 alone stops both after
    the same step (rank 0 checkpoints it); neither waits for the other."""
    run = tmp_path / "run"
    args = ["train", "--data", str(ddp_data), "--run-dir", str(run), "--steps", "400", *TINY,
            "--set", "train.checkpoint_every=100"]
    port = free_port()
    ranks = [_rank(r, 2, port, args, tmp_path, run) for r in (0, 1)]
    try:
        wait_until(lambda: (run / "losses.jsonl").is_file() and len(_rows(run)) >= 2, 120, "2 steps")
        ranks[1].send_signal(signal.SIGTERM)
        outputs = [process.communicate(timeout=60) for process in ranks]
    finally:
        for process in ranks:
            process.kill()
    assert [process.returncode for process in ranks] == [128 + signal.SIGTERM] * 2, outputs
    step = torch.load(run / "checkpoints" / "last.pt", weights_only=True)["step"]
    assert f"stopped by SIGTERM after step {step}, checkpointed" in outputs[0][1]
    assert "stopped by" not in outputs[1][1] and _rows(run)[-1]["step"] == step
    assert not (tmp_path / "writes-1.log").exists() and "last.pt" in (tmp_path / "writes-0.log").read_text()


def test_each_rank_gets_an_indexed_gpu_and_a_shared_cuda_n_is_refused(monkeypatch):
    """DDP needs the index: a task that sees one GPU (srun --gpus-per-task) gets cuda:0, not plain cuda."""
    from labelgen import device as device_module
    from labelgen.train.cli import _device

    monkeypatch.setattr(device_module, "resolve_device", lambda name, rank=0: "cuda")
    assert _device("auto", Placement(1, 2, 1)) == torch.device("cuda", 0)
    assert _device("auto", Placement()) == torch.device("cuda")
    with pytest.raises(ConfigError, match="every rank of a node on one GPU"):
        _device("cuda:1", Placement(0, 2))


@pytest.fixture
def group_of_one():
    """A real gloo process group (of one process) for a World that claims two ranks."""
    torch.distributed.init_process_group("gloo", store=torch.distributed.HashStore(), rank=0, world_size=1)
    yield
    torch.distributed.destroy_process_group()


def test_a_signal_while_a_rank_awaits_its_batch_stops_at_once(tmp_path, group_of_one):
    """The signal killed the DataLoader's workers between steps: alone, a process checkpoints its whole steps;
    a rank cannot (the others may be inside the next step's collectives), so it stops at once."""
    from labelgen.testing.train_batches import synthetic_batches
    from labelgen.train.distributed import World
    from labelgen.train.loop import train
    from labelgen.train.model import GESS
    from labelgen.train.stopping import StopRequest, TrainingStopped

    from .test_loop import tiny_config

    [batch] = synthetic_batches(1, 2, hw=(16, 16), n_points=8)
    stop = StopRequest()

    def source(epoch, start):
        yield batch
        yield batch
        stop.signum = signal.SIGTERM
        raise RuntimeError("DataLoader worker (pid 1) is killed by signal: Terminated")

    config = tiny_config(5, checkpoint_every=100, tensorboard=False)
    with pytest.raises(TrainingStopped) as stopped:
        train(GESS(config.model), source, config, tmp_path, steps_per_epoch=5, progress=False, stop=stop,
              world=World(Placement(0, 2)))
    assert stopped.value.step is None and not (tmp_path / "checkpoints" / "last.pt").exists()
