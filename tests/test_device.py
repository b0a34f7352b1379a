import pytest

from labelgen.device import resolve_device
from labelgen.errors import ConfigError


@pytest.mark.parametrize("name", ["gpu", "cuda0", "CPU", "cuda:x", ""])
def test_a_name_that_is_no_device_is_one_config_error(name):
    with pytest.raises(ConfigError, match="is not a device") as caught:
        resolve_device(name)
    assert "auto, cpu, cuda or cuda:N" in caught.value.hint


def test_a_gpu_number_past_the_gpus_there_are_is_refused(monkeypatch):
    import torch

    monkeypatch.setattr("labelgen.device._cuda_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert resolve_device("cuda:1") == "cuda:1"
    assert resolve_device("cuda", rank=3) == "cuda:1"
    with pytest.raises(ConfigError, match="cuda:2 asked for, but torch sees 2 CUDA device"):
        resolve_device("cuda:2")
