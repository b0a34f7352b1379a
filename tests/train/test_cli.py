import json
from importlib.util import find_spec

import cv2
import h5py
import numpy as np
import pytest

import labelgen
from labelgen.cli import main
from labelgen.fields import STABILITY_VALID
from labelgen.train.data.source import InMemoryDataset
from labelgen.train.log import RowLog

H, W = 24, 32
TINY = ["--set", "model.widths=[8, 16, 16, 32]", "--set", "model.depths=[1, 1, 1]", "--set", "model.fused=16",
        "--set", "model.descriptor_dim=16", "--set", "data.crop=16", "--set", "data.grid=4",
        "--set", "train.batch_size=2", "--set", "train.num_workers=0", "--device", "cpu", "--no-progress"]


def _sample(name, seed):
    """A read-contract sample: a fronto-parallel plane seen by the identity camera."""
    rng = np.random.default_rng(seed)
    normal = np.zeros((H, W, 3), np.float32)
    normal[..., 2] = -1.0
    semantic = np.ones((H, W), np.uint8)
    return {"name": name, "image": rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
            "depth": np.full((H, W), 4.0, np.float32), "K": np.array([[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]]),
            "pose": np.eye(4), "normal": normal, "normal_valid": np.ones((H, W), bool), "semantic": semantic,
            "semantic_weight": np.ones((H, W), np.float32), "stability": np.ones((H, W), np.float32),
            STABILITY_VALID: np.ones((H, W), bool), "sn_vector": normal.copy(), "sn_valid": np.ones((H, W), bool),
            "keypoints": rng.uniform(0, [W - 1, H - 1], (6, 2)).astype(np.float32),
            "keypoint_scores": np.ones(6, np.float32)}


class FakeOutput(InMemoryDataset):
    """labelgen.open_dataset's interface over four in-memory samples and four pairs."""

    def __init__(self):
        super().__init__([_sample(f"s/{i}", i) for i in range(4)],
                         [("s/0", "s/1", 0.9), ("s/1", "s/2", 0.8), ("s/2", "s/3", 0.7), ("s/3", "s/0", 0.6)])


@pytest.fixture
def data_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(labelgen, "open_dataset", lambda path: FakeOutput(), raising=False)
    return tmp_path / "out"


def test_train_resume_and_export(data_dir, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--data", str(data_dir), "--run-dir", str(run), "--steps", "2", *TINY]) == 0
    captured = capsys.readouterr()
    assert "2 steps of 2 pairs (4 crops of 16 x 16 px) on cpu" in captured.err.splitlines()[0]
    assert "step 1 took" in captured.err and "GiB peak memory" in captured.err
    out = captured.out.splitlines()
    assert out[0].startswith("labelgen train: 2 steps on cpu; last step: det ")
    assert all(term in out[0] for term in ("des", "normal", "seg", "sta", "total"))
    assert f"last checkpoint:   {run / 'checkpoints' / 'last.pt'}" in captured.out
    assert f"loss curves:       {run / 'losses.png'}" in captured.out
    if find_spec("tensorboard"):
        assert f"tensorboard --logdir {run / 'tb'}" in captured.out
    else:  # the train extra is missing: said once, and no TensorBoard line points at an empty folder
        assert "tensorboard is not installed" in captured.err and "tensorboard --logdir" not in captured.out
    assert (run / "config.yaml").is_file() and (run / "losses.png").is_file()
    # a second start without --resume refuses to overwrite; --resume continues (config from the run)
    assert main(["train", "--data", str(data_dir), "--run-dir", str(run), "--steps", "3", *TINY]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["train", "--data", str(data_dir), "--run-dir", str(run), "--steps", "3", "--resume",
                 "--device", "cpu", "--no-progress"]) == 0
    assert [json.loads(line)["step"] for line in (run / "losses.jsonl").read_text().splitlines()] == [1, 2, 3]

    images = tmp_path / "imgs"
    images.mkdir()
    cv2.imwrite(str(images / "x.png"), np.random.default_rng(0).integers(0, 256, (20, 28, 3), dtype=np.uint8))
    out = tmp_path / "feats.h5"
    assert main(["export-features", "--checkpoint", str(run / "checkpoints" / "last.pt"), "--images", str(images),
                 "--out", str(out), "--top-k", "10", "--device", "cpu", "--no-progress"]) == 0
    with h5py.File(out) as h5:
        assert h5["x.png/descriptors"].shape[1] == 16 and h5["x.png/keypoints"].shape[0] <= 10


def test_unknown_setting_is_reported_with_the_valid_keys(data_dir, tmp_path, capsys):
    code = main(["train", "--data", str(data_dir), "--run-dir", str(tmp_path / "r"), "--set", "data.crops=8"])
    assert code == 2
    assert "valid keys of data: crop, grid" in capsys.readouterr().err


def test_cuda_without_a_gpu_is_a_clear_error(data_dir, tmp_path, capsys):
    import torch

    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    assert main(["train", "--data", str(data_dir), "--run-dir", str(tmp_path / "r"), "--device", "cuda"]) == 2
    assert "no CUDA device" in capsys.readouterr().err


def test_a_dataset_without_semantic_labels_is_named_in_a_warning(monkeypatch, tmp_path, capsys):
    class Unlabelled(FakeOutput):
        def has_semantic_labels(self):
            return False

        def describe(self):
            return "unlabelled-out"

    monkeypatch.setattr(labelgen, "open_dataset", lambda path: Unlabelled(), raising=False)
    data = tmp_path / "plain"
    assert main(["train", "--data", str(data), "--run-dir", str(tmp_path / "r"), "--steps", "1", *TINY]) == 0
    err = capsys.readouterr().err
    assert err.count("has semantic labels") == 1 and "L_seg" in err and "plain" in err


def _shard_dataset(out):
    """Real shards of the four plane samples (semantic all 255 in the last two)."""
    from labelgen.shards.index import write_dataset

    samples = [_sample(f"s/{i}", i) for i in range(4)]
    keys = ("name", "image", "depth", "K", "pose", "normal", "normal_valid", "semantic", "stability",
            STABILITY_VALID, "keypoints", "keypoint_scores")
    write_dataset(out, [{k: s[k] for k in keys} for s in samples], shard_size=2,
                  pairs=[("s/0", "s/1", 0.9), ("s/2", "s/3", 0.8)])


def test_a_corrupt_shard_stops_training_naming_it(tmp_path, capsys):
    out = tmp_path / "out"
    _shard_dataset(out)
    with h5py.File(out / "shards/shard-00001.h5", "r") as handle:
        info = handle["samples/00000/depth"].id.get_chunk_info(0)
    with open(out / "shards/shard-00001.h5", "r+b") as f:
        f.seek(info.byte_offset + info.size // 2)
        f.write(b"\xff\x00\xff")
    for workers in ("0", "1"):
        args = ["train", "--data", str(out), "--run-dir", str(tmp_path / f"r{workers}"), "--steps", "4", *TINY,
                "--set", f"train.num_workers={workers}", "--set", "train.batch_size=1", "--set", "data.overlap=[0, 1]"]
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert "shard-00001.h5" in err and "s/2" in err and "corrupt" in err
        errors = [line for line in err.splitlines() if "error" in line]
        assert errors == err.splitlines()[-1:] and "Traceback" not in err, err


def test_the_same_seed_gives_the_same_losses(data_dir, tmp_path):
    import torch

    runs = []
    for k in range(2):
        torch.manual_seed(100 + k)  # whatever state the process is in, train --seed decides the model
        assert main(["train", "--data", str(data_dir), "--run-dir", str(tmp_path / f"r{k}"), "--steps", "2",
                     *TINY, "--set", "train.num_workers=1"]) == 0
        runs.append(RowLog(tmp_path / f"r{k}").read())
    assert runs[0] == runs[1]
    assert main(["train", "--data", str(data_dir), "--run-dir", str(tmp_path / "r2"), "--steps", "2", *TINY,
                 "--set", "train.seed=1"]) == 0
    assert RowLog(tmp_path / "r2").read()[0]["total"] != runs[0][0]["total"]


def test_resume_with_another_model_names_the_setting(data_dir, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--data", str(data_dir), "--run-dir", str(run), "--steps", "1", *TINY]) == 0
    before = (run / "config.yaml").read_text()
    capsys.readouterr()
    assert main(["train", "--data", str(data_dir), "--run-dir", str(run), "--steps", "2", "--resume", *TINY,
                 "--set", "model.descriptor_dim=64"]) == 2
    err = capsys.readouterr().err.strip()
    assert "model.descriptor_dim: 16 -> 64" in err and err.splitlines()[-1].startswith("labelgen train: error:")
    assert (run / "config.yaml").read_text() == before


def test_fewer_pairs_than_a_batch_says_so(data_dir, tmp_path, capsys):
    args = ["train", "--data", str(data_dir), "--run-dir", str(tmp_path / "r"), "--steps", "1", *TINY]
    assert main([*args, "--set", "train.batch_size=8"]) == 2
    err = capsys.readouterr().err.strip()
    assert "4 pair(s) < batch size 8" in err and "train.batch_size=4" in err and len(err.splitlines()) == 1
    assert main(["train", "--run-dir", str(tmp_path / "r")]) == 2
    assert "--data and --run-dir are required" in capsys.readouterr().err


def test_held_out_data_that_does_not_exist_is_named_by_its_key_and_the_refused_start_leaves_no_run_dir(
        data_dir, tmp_path, monkeypatch, capsys):
    """train.val.data naming no folder said "run `labelgen run` to completion" and left RUN_DIR/.lock behind."""
    from labelgen.shards.reader import open_dataset

    monkeypatch.setattr(labelgen, "open_dataset", lambda path: FakeOutput() if path == data_dir else open_dataset(path))
    run, held = tmp_path / "run", tmp_path / "demo_val"
    args = ["train", "--data", str(data_dir), "--run-dir", str(run), "--steps", "1", *TINY]
    assert main([*args, "--set", f"train.val.data={held}", "--set", "train.val.best=loss"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"labelgen train: error: {held}: train.val.data: no such folder (give the folder a `labelgen run "
                   "--out DIR` over held-out scenes wrote: --set train.val.data=DIR; or --set train.val.data=null to "
                   "validate without it)")
    assert not run.exists()
    assert main([*args, "--set", "train.batch_size=8"]) == 2 and not run.exists()   # too few pairs: refused too
    assert "4 pair(s) < batch size 8" in capsys.readouterr().err
