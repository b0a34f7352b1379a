"""RUN/tb that cannot be written: one line naming it, never the writer thread's traceback, and a full disk
met by TensorBoard never costs the next checkpoint."""
import errno
import os

import pytest

import labelgen
from labelgen.cli import main
from labelgen.train.checkpoint import load_checkpoint

from .test_cli import TINY, FakeOutput

pytest.importorskip("tensorboard", reason="the `train` extra (tensorboard) is not installed")


@pytest.fixture
def failing_tb(monkeypatch):
    """Make the writes of tensorboard's file system into */tb/* fail with `error` (an errno) from write number
    `after` on; returns a setter (errno, after)."""
    from tensorboard.compat.tensorflow_stub.io import gfile

    monkeypatch.setattr(labelgen, "open_dataset", lambda path: FakeOutput(), raising=False)
    real, plan, count = gfile.LocalFileSystem._write, {}, [0]

    def write(self, filename, content, mode):
        if "/tb/" in os.fsdecode(filename):
            count[0] += 1
            if "errno" in plan and count[0] > plan["after"]:
                raise OSError(plan["errno"], os.strerror(plan["errno"]), filename)  # bytes, as io.open gets them
        return real(self, filename, content, mode)

    monkeypatch.setattr(gfile.LocalFileSystem, "_write", write)
    return lambda code, after: plan.update(errno=code, after=after)


def _train(tmp_path, steps, *more):
    return main(["train", "--data", str(tmp_path / "out"), "--run-dir", str(tmp_path / "run"), "--steps", str(steps),
                 *TINY, "--set", "train.log_every=1", *more])


def test_a_read_only_tb_folder_is_one_line_at_the_start(tmp_path, failing_tb, capfd):
    failing_tb(errno.EACCES, 0)
    assert _train(tmp_path, 2) == 2
    err = capfd.readouterr().err
    assert "Traceback" not in err and "Exception in thread" not in err, err
    line = err.strip().splitlines()[-1]
    assert line.startswith("labelgen train: error: ") and str(tmp_path / "run" / "tb") in line
    assert "Permission denied" in line and "train.tensorboard=false" in line
    assert not (tmp_path / "run" / "checkpoints" / "last.pt").exists()


def test_a_full_disk_under_tb_mid_run_is_one_warning_and_the_next_checkpoint_is_written(tmp_path, failing_tb,
                                                                                        capfd):
    """A full RUN/tb printed a thread traceback at step 9, then the step-10 checkpoint was not written and the run
    ended with `No space left on device` naming no path."""
    failing_tb(errno.ENOSPC, 5)
    assert _train(tmp_path, 4) == 0
    err = capfd.readouterr().err
    assert "Traceback" not in err and "Exception in thread" not in err, err
    warnings = [line for line in err.splitlines() if "TensorBoard logging stops" in line]
    assert len(warnings) == 1 and str(tmp_path / "run" / "tb") in warnings[0] and "No space left" in warnings[0]
    assert load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")["step"] == 4
