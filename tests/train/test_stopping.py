"""Ctrl-C and SIGTERM while training: the step under way ends, is checkpointed, and --resume goes on as if
nothing had happened; a second signal stops at once; DataLoader workers dying of the same signal do not fail
the step."""
import multiprocessing
import os
import signal
import subprocess

import pytest
import torch

from labelgen.testing.train_batches import synthetic_batches, synthetic_pair
from labelgen.train import loop
from labelgen.train.loop import checkpoint_path, epoch_batches, train
from labelgen.train.model import GESS
from labelgen.train.stopping import TrainingStopped

from .test_loop import tiny_config


@pytest.fixture
def signal_in_step(monkeypatch):
    """signal_in_step(step, *signums, then=None): send this process `signums` (and call then()) inside the
    training step that makes step `step`, before its forward pass."""
    torch.set_num_threads(1)  # tiny convolutions run fastest single-threaded

    def arrange(step: int, *signums, then=None):
        real_step = loop._Trainer.train_step

        def train_step(trainer, batch):
            if trainer.step + 1 == step:
                for signum in signums:
                    os.kill(os.getpid(), signum)
                if then is not None:
                    then()
            real_step(trainer, batch)

        monkeypatch.setattr(loop._Trainer, "train_step", train_step)

    threads = torch.get_num_threads()
    yield arrange
    torch.set_num_threads(threads)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_checkpoints_the_step_under_way_and_resume_goes_on_unchanged(tmp_path, signal_in_step, signum):
    batches = synthetic_batches(2, 2, hw=(16, 16), n_points=8)
    config = tiny_config(3, checkpoint_every=100)
    torch.manual_seed(0)
    straight = train(GESS(config.model), batches, config, tmp_path / "a", progress=False).read()

    torch.manual_seed(0)
    signal_in_step(2, signum)
    with pytest.raises(TrainingStopped) as stopped:
        train(GESS(config.model), batches, config, tmp_path / "b", progress=False)
    assert stopped.value.step == 2 and stopped.value.exit_code == 128 + signum
    assert "after step 2" in stopped.value.line() and "--resume" in stopped.value.line()
    assert torch.load(checkpoint_path(tmp_path / "b"), weights_only=True)["step"] == 2
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # the handlers are put back
    resumed = train(GESS(config.model), batches, config, tmp_path / "b", resume=True, progress=False).read()
    assert [r["total"] for r in resumed] == pytest.approx([r["total"] for r in straight], rel=1e-5)


def test_a_second_signal_stops_at_once(tmp_path, signal_in_step):
    config = tiny_config(4, checkpoint_every=100)
    signal_in_step(2, signal.SIGINT, signal.SIGINT)
    with pytest.raises(TrainingStopped) as stopped:
        train(GESS(config.model), synthetic_batches(2, 2, hw=(16, 16), n_points=8), config, tmp_path,
              progress=False)
    assert stopped.value.step is None and not checkpoint_path(tmp_path).exists()


def test_workers_killed_by_the_same_signal_do_not_fail_the_step_being_finished(tmp_path, signal_in_step):
    """scancel signals every process of the job: torch's workers die of SIGTERM, and torch's SIGCHLD handler
    raised in the middle of the step the main process was finishing."""
    dataset = [synthetic_pair((16, 16), 8, seed=i) for i in range(6)]
    source, per_epoch = epoch_batches(dataset, 2, num_workers=1, seed=0)

    def kill_the_workers():  # from another process: a SIGTERM from its parent is an order to exit cleanly
        for worker in multiprocessing.active_children():
            subprocess.run(["kill", "-TERM", str(worker.pid)], check=True)
            worker.join(5)

    signal_in_step(2, signal.SIGTERM, then=kill_the_workers)
    config = tiny_config(3, checkpoint_every=100)
    with pytest.raises(TrainingStopped) as stopped:
        train(GESS(config.model), source, config, tmp_path, steps_per_epoch=per_epoch, progress=False)
    assert stopped.value.step == 2
    assert torch.load(checkpoint_path(tmp_path), weights_only=True)["step"] == 2


def test_the_cli_says_where_it_stopped_in_one_line_and_exits_128_plus_the_signal(tmp_path, signal_in_step,
                                                                                   monkeypatch, capsys):
    import labelgen
    from labelgen.cli import main

    from .test_cli import TINY, FakeOutput

    monkeypatch.setattr(labelgen, "open_dataset", lambda path: FakeOutput(), raising=False)
    signal_in_step(2, signal.SIGTERM)
    args = ["train", "--data", str(tmp_path / "out"), "--run-dir", str(tmp_path / "run"), "--steps", "3", *TINY]
    assert main(args) == 128 + signal.SIGTERM
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == ("labelgen train: stopped by SIGTERM after step 2, checkpointed in checkpoints/last.pt; "
                       "rerun with --resume") and "Traceback" not in "".join(err)
    assert main([*args, "--resume"]) == 0
