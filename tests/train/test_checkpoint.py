import errno

import pytest
import torch

from labelgen.errors import ConfigError, InputError, OutputError
from labelgen.files.lock import exclusive
from labelgen.train.checkpoint import CHECKSUM, load_checkpoint, save_checkpoint
from labelgen.train.export import load_model
from labelgen.train.files import locked_run_dir


def test_a_full_disk_mid_checkpoint_keeps_the_old_one_and_leaves_no_temp(tmp_path, monkeypatch):
    path = tmp_path / "checkpoints" / "last.pt"
    save_checkpoint(path, {"step": 1})
    real_save = torch.save

    def fill_the_disk(state, handle):
        handle.write(b"x" * 1000)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", fill_the_disk)
    with pytest.raises(OutputError) as caught:
        save_checkpoint(path, {"step": 2})
    assert caught.value.kind == "disk_full" and "last.pt" in str(caught.value)
    monkeypatch.setattr(torch, "save", real_save)
    assert [p.name for p in path.parent.iterdir()] == ["last.pt"]
    assert torch.load(path, weights_only=True)["step"] == 1



class _FillingDisk:
    """A file whose disk fills up after `room` bytes (torch.save's zip writer then raises a RuntimeError of
    its own, the OSError only its __context__)."""

    def __init__(self, handle, room: int):
        self.handle, self.room = handle, room

    def write(self, data) -> int:
        self.room -= len(data)
        if self.room < 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        return self.handle.write(data)

    def flush(self) -> None:
        self.handle.flush()


def test_a_real_torch_save_onto_a_full_disk_is_one_disk_full_error(tmp_path, monkeypatch):
    import contextlib

    from labelgen.train import files

    path = tmp_path / "checkpoints" / "last.pt"
    save_checkpoint(path, {"step": 1})
    real_open = files.atomic_open

    @contextlib.contextmanager
    def filling(target):
        with real_open(target) as handle:
            yield _FillingDisk(handle, room=100_000)

    monkeypatch.setattr(files, "atomic_open", filling)
    with pytest.raises(OutputError) as caught:
        save_checkpoint(path, {"step": 2, "weights": torch.zeros(100_000)})
    assert caught.value.kind == "disk_full" and "--resume" in caught.value.hint
    assert [p.name for p in path.parent.iterdir()] == ["last.pt"]
    assert torch.load(path, weights_only=True)["step"] == 1

def test_the_run_dir_lock_refuses_a_second_trainer(tmp_path):
    second = pytest.raises(ConfigError, match="another labelgen train.*--run-dir")
    with locked_run_dir(tmp_path), second, locked_run_dir(tmp_path):
        pass
    with exclusive(tmp_path / "out"), pytest.raises(ConfigError, match="another labelgen run.*--out"), \
            exclusive(tmp_path / "out"):
        pass


def _altered(tiny_checkpoint, tmp_path, change) -> str:
    """A checkpoint changed by `change` and saved with a checksum of its new content (a consistent file of
    another version or model, not a damaged one)."""
    state = torch.load(tiny_checkpoint, weights_only=True)
    change(state)
    path = tmp_path / "altered.pt"
    save_checkpoint(path, state)
    return path


def _half_the_weights(state):
    keys = list(state["model"])
    for key in keys[::2]:
        del state["model"][key]


@pytest.mark.parametrize("change, message", [
    (lambda s: s["config"]["model"].update(descriptor_dim=64), r"of another shape.*descriptor.net.1.weight \(16, 16, 1, 1\) vs \(64, 16"),
    (_half_the_weights, r"the checkpoint's weights do not fit the model \(\d+ missing: "),
    (lambda s: s["config"]["model"].update(heads=3), r"model config does not fit this labelgen.*'model.heads'"),
    (lambda s: s["config"].pop("model"), "no model section"),
    (lambda s: s.pop("position"), "not a labelgen training checkpoint .missing position"),
])
def test_a_foreign_checkpoint_names_what_differs(tiny_checkpoint, tmp_path, change, message):
    with pytest.raises(InputError, match=message) as caught:
        load_model(_altered(tiny_checkpoint, tmp_path, change))
    assert "altered.pt" in str(caught.value)


def test_an_older_checkpoint_with_a_scheduler_entry_still_loads(tiny_checkpoint, tmp_path):
    path = _altered(tiny_checkpoint, tmp_path, lambda s: s.update(scheduler={"last_epoch": 1}))
    assert load_checkpoint(path)["step"] == 1 and load_model(path).config.descriptor_dim == 16


def _flip_bytes_in_a_tensor(path, tmp_path, name="flipped.pt"):
    """A copy of a checkpoint with 4 bytes of one stored weight tensor flipped (the zip's CRCs are not checked
    by torch.load, so it loads)."""
    import zipfile

    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        entry = max((info for info in archive.infolist() if "/data/" in info.filename), key=lambda i: i.file_size)
    name_length, extra_length = (int.from_bytes(data[entry.header_offset + k:entry.header_offset + k + 2], "little")
                                 for k in (26, 28))  # of the local header: torch pads it for alignment
    start = entry.header_offset + 30 + name_length + extra_length
    for k in range(start + 8, start + 12):
        data[k] ^= 0xFF
    flipped = tmp_path / name
    flipped.write_bytes(bytes(data))
    return flipped


def _tensors(value):
    if isinstance(value, torch.Tensor):
        yield value
    elif isinstance(value, dict):
        for key in sorted(value, key=repr):
            yield from _tensors(value[key])
    elif isinstance(value, (list, tuple)):
        for item in value:
            yield from _tensors(item)


def test_a_checkpoint_with_flipped_bytes_is_refused_naming_it_wherever_loaded(tiny_checkpoint, tmp_path):
    flipped = _flip_bytes_in_a_tensor(tiny_checkpoint, tmp_path)
    loaded, original = (torch.load(p, weights_only=True) for p in (flipped, tiny_checkpoint))  # torch: no error
    assert any(not torch.equal(a, b) for a, b in zip(_tensors(loaded), _tensors(original)))
    for load in (load_checkpoint, load_model):
        with pytest.raises(InputError, match="checkpoint damaged") as caught:
            load(flipped)
        assert caught.value.kind == "bad_checkpoint" and str(flipped) in str(caught.value)


def test_a_changed_value_outside_the_tensors_is_refused_too(tiny_checkpoint, tmp_path):
    state = torch.load(tiny_checkpoint, weights_only=True)
    state["step"] = 2  # the checksum written with the state stays
    torch.save(state, tmp_path / "edited.pt")
    with pytest.raises(InputError, match="checkpoint damaged"):
        load_checkpoint(tmp_path / "edited.pt")


def test_a_checkpoint_without_a_checksum_loads_with_a_warning_naming_it(tiny_checkpoint, tmp_path, capsys):
    state = torch.load(tiny_checkpoint, weights_only=True)
    del state[CHECKSUM]
    torch.save(state, tmp_path / "old.pt")
    assert load_model(tmp_path / "old.pt").config.descriptor_dim == 16
    err = capsys.readouterr().err
    assert "warning" in err and "old.pt" in err and "without a checksum" in err
    load_checkpoint(tiny_checkpoint)
    assert capsys.readouterr().err == ""


def test_taking_the_lock_removes_a_killed_runs_temp_files(tmp_path):
    (tmp_path / "checkpoints").mkdir()
    stale = [tmp_path / "checkpoints" / "last.pt.tmp-0123456789ab", tmp_path / "losses.jsonl.tmp-ba9876543210"]
    for path in stale:
        path.write_bytes(b"x" * 100)
    (tmp_path / "checkpoints" / "last.pt").write_bytes(b"kept")
    with locked_run_dir(tmp_path):
        assert not any(path.exists() for path in stale)
    assert (tmp_path / "checkpoints" / "last.pt").read_bytes() == b"kept"


def test_a_run_dir_that_cannot_be_made_names_the_option_of_train(tmp_path):
    (tmp_path / "a-file").write_text("")
    with pytest.raises(OutputError) as caught, locked_run_dir(tmp_path / "a-file" / "run"):
        pass
    assert "give --run-dir a folder" in caught.value.hint and "--out" not in caught.value.hint


def test_resume_from_a_last_pt_with_flipped_bytes_is_refused_naming_it(tmp_path):
    import shutil

    from labelgen.testing.train_batches import synthetic_batches
    from labelgen.train.loop import checkpoint_path, train
    from labelgen.train.model import GESS

    from .test_loop import tiny_config

    config = tiny_config(1)
    batches = synthetic_batches(1, 2, hw=(16, 16))
    train(GESS(config.model), batches, config, tmp_path / "run", progress=False)
    last = checkpoint_path(tmp_path / "run")
    shutil.move(_flip_bytes_in_a_tensor(last, tmp_path), last)
    with pytest.raises(InputError, match="checkpoint damaged") as caught:
        train(GESS(config.model), batches, tiny_config(2), tmp_path / "run", resume=True, progress=False)
    assert str(last) in str(caught.value)


@pytest.mark.parametrize("command", [
    ["export-features", "--checkpoint", "{ckpt}", "--images", "{tmp}/images", "--out", "{tmp}/f.h5"],
    ["export-model", "{ckpt}", "--format", "torchscript", "--out", "{tmp}/m.pt"],
    ["eval", "homography", "--root", "{tmp}", "--extractor", "{ckpt}", "--out", "{tmp}/eval"],
])
def test_every_command_loading_a_checkpoint_refuses_a_damaged_one_in_one_line(tiny_checkpoint, tmp_path, capsys,
                                                                            command):
    import cv2
    import numpy as np

    from labelgen.cli import main

    flipped = _flip_bytes_in_a_tensor(tiny_checkpoint, tmp_path)
    (tmp_path / "images").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "a.png"), np.full((32, 32, 3), 128, np.uint8))  # something to describe
    assert main([word.format(ckpt=flipped, tmp=tmp_path) for word in command]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{flipped}: checkpoint damaged" in err
