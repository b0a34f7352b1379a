"""pipelines/train_gess.sbatch on the test suite's real single-node SLURM (tests/services.py): `sbatch --ntasks 2`
runs two srun tasks of `labelgen train` (SLURM's variables, CPU, gloo) that train and checkpoint, and a second
submission of the same script resumes the run. Run under `flock /tmp/labelgen-slurm.lock` (one slurmctld)."""
import os
import subprocess
import sys
from pathlib import Path

import torch

from .test_distributed import TINY, _env, _rows

SCRIPT = Path(__file__).resolve().parents[2] / "pipelines" / "train_gess.sbatch"
CPU_JOB = ["--ntasks", "2", "--ntasks-per-node", "2", "--gpus-per-node", "0", "--cpus-per-task", "1"]


def _submit(slurm, run: Path, data: Path, logs: Path, steps: int) -> str:
    """sbatch the script with 2 CPU tasks and wait for the job; returns its output."""
    env = _env(DATA=str(data), RUN_DIR=str(run), SLURM_CONF=str(slurm.conf),
               PATH=os.pathsep.join((str(Path(sys.executable).parent), os.environ["PATH"])))
    log = logs / f"job-{steps}.out"
    job = subprocess.run(["sbatch", "--wait", *CPU_JOB, "--time", "10", "--output", str(log), str(SCRIPT),
                          "--steps", str(steps), *TINY, "--set", "train.checkpoint_every=2"], env=env,
                         capture_output=True, text=True, timeout=300, check=False)
    output = log.read_text() if log.is_file() else ""
    assert job.returncode == 0, (job.stdout, job.stderr, output)
    return output


def test_an_sbatch_of_the_pipelines_script_trains_checkpoints_and_resumes(slurm_clean, ddp_data, tmp_path):
    run = tmp_path / "run"
    first = _submit(slurm_clean, run, ddp_data, tmp_path, steps=3)
    assert "on 2 ranks (cpu, 2 pairs each)" in first and first.count("labelgen train: 3 steps on cpu x 2 ranks") == 1
    assert torch.load(run / "checkpoints" / "last.pt", weights_only=True)["ranks"] == 2
    second = _submit(slurm_clean, run, ddp_data, tmp_path, steps=5)
    assert "5 steps on cpu x 2 ranks" in second and "resumed" not in second  # same ranks: nothing changed
    rows = _rows(run)
    assert [r["step"] for r in rows] == [1, 2, 3, 4, 5] and [r["epoch"] for r in rows] == [0, 0, 1, 1, 2]
    assert torch.load(run / "checkpoints" / "last.pt", weights_only=True)["step"] == 5
