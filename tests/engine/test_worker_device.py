"""A worker's device is decided once: its teachers load on it, every shard task of it labels on it, with as many
images per labelling call as that device takes."""
import pytest

from labelgen.engine import worker_device
from labelgen.engine.stages import pack
from labelgen.engine.stages.labels import LabelStageConfig
from labelgen.engine.stages.task import PackConfig, ShardTask


@pytest.fixture
def resolutions(monkeypatch):
    """The worker_device calls made (a fresh process: nothing decided yet); the k-th resolves to cuda:k."""
    calls = []
    monkeypatch.setattr(worker_device, "_DEVICES", {})
    monkeypatch.setattr(worker_device, "worker_device",
                        lambda name, worker_name=None: calls.append((name, worker_name)) or f"cuda:{len(calls)}")
    monkeypatch.setattr(pack, "one_thread_per_task", lambda device: None)  # leave this process's pools
    return calls


def _task(device: str) -> ShardTask:
    return ShardTask(shard_no=0, records=(), root="", out_dir="", meta={}, fingerprint="",
                     labels=LabelStageConfig(device=device, batch_size=4), pack=PackConfig())


def test_the_device_the_setup_decided_is_every_task_s(resolutions):
    assert worker_device.worker_process_device("cuda", "job-7-1") == "cuda:1"
    for _ in range(2):
        labels = pack._on_worker(_task("cuda")).labels
        assert (labels.device, labels.batch_size) == ("cuda:1", 4)
    assert resolutions == [("cuda", "job-7-1")]


def test_the_cpu_labels_one_image_per_call(resolutions, monkeypatch):
    monkeypatch.setattr(worker_device, "worker_device", lambda name, worker_name=None: "cpu")
    labels = pack._on_worker(_task("auto")).labels
    assert (labels.device, labels.batch_size) == ("cpu", 1)
    assert LabelStageConfig(batch_size=8).on_device("cuda:0").batch_size == 8
